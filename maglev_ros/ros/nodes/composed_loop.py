"""
composed_loop: plant, aero, sensor and controller as four nodes in one process (composition).

ROS 2's composition idea, for rclpy: each node keeps its name, its parameters and its topics,
and still talks over real DDS (a recorder, a monitor or ``ros2 topic echo`` in another process
sees the same graph as with one process per node), but the four share one process and one
dispatch loop (:class:`maglev_ros.ros.nodes._common.LeanLoop` over all four, or the standard
executor holding all four: ``make_dispatch_loop``), so a message from one to the next is
handled by the same thread without a context switch between processes.
That is ``process_layout = composed`` of ``maglev run``; ``per_node`` (one process per node)
stays the way to swap one node for hardware or another implementation.

Usage: ``composed_loop --ros-args --params-file F -p use_sim_time:=true`` (the same parameter
file as the per-node processes; every node reads its own keys from it).
"""

from __future__ import annotations

import sys

from ._common import run_main
from .aero_node import AeroNode
from .controller_node import ControllerNode
from .plant_node import PlantNode
from .sensor_node import SensorNode

NODE_CLASSES = (ControllerNode, SensorNode, AeroNode, PlantNode)
"""Construction order as the per-node start order (the plant, owner of the clock, last)."""


def build() -> list:
    """Create the four loop nodes (``ConfigError`` from any of them: one line, exit status 2)."""
    nodes = [cls() for cls in NODE_CLASSES]
    share_time_source(nodes[-1], nodes[:-1])
    return nodes


def share_time_source(owner, others) -> int:
    """
    Let ``others`` follow ``/clock`` through ``owner``'s TimeSource; return how many do.

    With ``use_sim_time`` every node's TimeSource subscribes to ``/clock`` on its own: four
    subscriptions in this process taking the same message every step (a delivery and a take
    each). One is enough for a process: the others' clocks are attached to the owner's
    TimeSource (rclpy's ``TimeSource.attach_clock``), which sets them on every ``/clock`` message
    as it sets its own, and their own subscriptions are removed. Their ROS time is the same as
    before at every callback; ``use_sim_time`` reads as it was set. Nodes whose TimeSource is
    not active (wall time) are left alone, as is everything when an rclpy release lacks the
    attributes used.
    """
    owner_ts = getattr(owner, '_time_source', None)
    if owner_ts is None or not getattr(owner_ts, 'ros_time_is_active', False):
        return 0
    shared = 0
    for node in others:
        ts = getattr(node, '_time_source', None)
        if ts is None or not ts.ros_time_is_active or getattr(ts, '_clock_sub', None) is None:
            continue
        try:
            ts.detach_node()  # destroys its /clock subscription
            owner_ts.attach_clock(node.get_clock())
        except (AttributeError, RuntimeError, ValueError):
            continue
        shared += 1
    return shared


def main(args=None) -> int:
    """Entry point: the plant's loop drives all four nodes."""
    return run_main(build, args, spin=lambda nodes, executor: nodes[-1].spin(executor, nodes))


if __name__ == '__main__':
    sys.exit(main())
