"""
rerun_bridge: stream the testbed topics to rerun (live view, or an ``.rrd`` file).

Subscribes to the JointState topics of :mod:`maglev_ros.io.topics` and ``/diagnostics`` and feeds
:class:`maglev_ros.io.rerun_view.RerunView` (timeline ``sim_time`` from the header stamps).
Parameters: ``sink`` (``spawn`` | ``connect`` | ``rrd``), ``url`` (viewer address for
``connect``; empty = rerun's default local address), ``rrd_path`` (for ``rrd``),
``flush_period`` (s between sends of buffered samples). JointState topics are taken as CDR bytes
and read with :mod:`maglev_ros.io.cdr` (five topics at the control rate); the dispatch is
:class:`maglev_ros.ros.nodes._common.LeanLoop` (or the standard executor where rclpy lacks what
it needs, or with ``MAGLEV_DISPATCH=executor``: ``make_dispatch_loop``).
"""

from __future__ import annotations

import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from maglev_ros.io import cdr, rerun_view
from maglev_ros.io import topics as T
from maglev_ros.ros import qos as named_qos
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from ._common import make_dispatch_loop

JOINT_STATE_TOPICS = [t for t, ty in T.TOPIC_TYPES.items() if ty == 'sensor_msgs/msg/JointState']


def _qos(topic: str) -> QoSProfile:
    return named_qos.recorder_qos(topic)


class RerunBridgeNode(Node):
    """Thin wrapper: topic callbacks -> RerunView."""

    def __init__(
        self,
        sink: str | None = None,
        rrd_path: str | None = None,
        url: str | None = None,
        view_rate: float | None = None,
    ):
        super().__init__('rerun_bridge')
        self.declare_parameter(
            'sink', sink or 'spawn', ParameterDescriptor(description='spawn | connect | rrd')
        )
        self.declare_parameter(
            'url', url or '', ParameterDescriptor(description='viewer gRPC address for connect')
        )
        self.declare_parameter(
            'rrd_path', rrd_path or '', ParameterDescriptor(description='.rrd file for sink rrd')
        )
        self.declare_parameter(
            'flush_period',
            0.2,
            ParameterDescriptor(
                description='s between sends of buffered samples',
                floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0)],
            ),
        )
        self.declare_parameter(
            'view_rate',
            float(view_rate if view_rate is not None else rerun_view.VIEW_RATE),
            ParameterDescriptor(
                description='Hz at which the 1 kHz series are viewed (0: every sample)',
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=100000.0)],
            ),
        )
        gp = self.get_parameter
        self.view = rerun_view.RerunView(
            gp('sink').value,
            path=gp('rrd_path').value or None,
            url=gp('url').value or None,
            view_rate=gp('view_rate').value,
        )
        self.malformed = dict.fromkeys(JOINT_STATE_TOPICS, 0)
        for topic in JOINT_STATE_TOPICS:
            reader = cdr.JointStateReader()  # every channel, by the message's names
            self.create_subscription(
                JointState,
                topic,
                lambda data, topic=topic, reader=reader: self._joint_state(topic, reader, data),
                _qos(topic),
                raw=True,
            )
        self.create_subscription(
            DiagnosticArray, T.DIAGNOSTICS, self._diagnostics, _qos(T.DIAGNOSTICS)
        )
        if gp('sink').value != 'rrd':
            # live: send every flush_period; a file is sent in batches of flush_samples (fewer,
            # larger chunks: rerun loads it faster) and at the end
            self.create_timer(
                gp('flush_period').value,
                self.view.flush,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.get_logger().info(
            f'streaming {len(JOINT_STATE_TOPICS) + 1} topics to rerun ({gp("sink").value})'
        )

    @staticmethod
    def _stamp(msg) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def _joint_state(self, topic: str, reader: cdr.JointStateReader, data: bytes) -> None:
        self.view.at_wall_time(time.time_ns())
        try:
            stamp, names, values = reader.read(data)
        except cdr.CdrError:
            self.malformed[topic] += 1
            return
        self.view.joint_state(topic, stamp, names, values)

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        self.view.at_wall_time(time.time_ns())
        self.view.diagnostics(
            self._stamp(msg),
            [
                (s.level if isinstance(s.level, int) else ord(s.level), s.name, s.message)
                for s in msg.status
            ],
        )


def run(node_kwargs: dict | None = None, args=None, duration: float | None = None) -> int:
    """Spin a bridge until Ctrl-C / SIGTERM (or ``duration`` s); the view is always closed."""
    rclpy.init(args=args)
    node = None
    try:
        node = RerunBridgeNode(**(node_kwargs or {}))
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        loop = make_dispatch_loop(node, executor)
        if duration is not None:
            import time

            end = time.monotonic() + duration
            while node.context.ok() and time.monotonic() < end:
                loop.spin_once(0.05)
        else:
            while node.context.ok():
                loop.spin_once(0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # rclpy race under load: SIGINT shuts the context down while the executor is taking a
        # message ("Unable to convert call argument"; ros/joint_state_publisher#117). A shutdown
        # is what was asked for; anything else is a real error.
        if rclpy.ok():
            raise
    except (rerun_view.RerunMissing, rerun_view.RerunSinkError) as exc:
        print(f'rerun_bridge: error: {exc}', file=sys.stderr)
        return 2
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        if node is not None:
            try:
                node.view.close()
            except rerun_view.RerunSinkError as exc:
                print(f'rerun_bridge: error: {exc}', file=sys.stderr)
            bad = sum(node.malformed.values())
            print(
                f'rerun_bridge: {sum(node.view.counts.values())} samples sent'
                + (f', {bad} malformed JointState messages skipped' if bad else ''),
                flush=True,
            )
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(args=None) -> int:
    return run(args=args)


if __name__ == '__main__':
    sys.exit(main())
