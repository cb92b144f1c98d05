"""
aero: vehicle speed profile, head wind (+ Dryden gusts) and the resulting lift, as an rclpy node.

Thin wrapper over :class:`maglev_ros.testbed.aero.AeroModel`. Answers every ``/clock`` tick ``t_k``
with
``/maglev/aero/state`` (JointState ``speed`` m/s, ``wind_speed`` m/s, ``lift`` N positive down)
for ``t_{k+1}`` -- and at the first tick for ``t_k`` as well -- so the lift is one step ahead and
never on the loop's critical path (see :mod:`maglev_ros.io.topics`). Ticks that were skipped (a
realtime plant catching up) are answered too, in order, so the model advances deterministically.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from maglev_ros import params
from maglev_ros.diagnostic_levels import ERROR
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.ros import qos, ros_params
from maglev_ros.testbed.aero import AeroModel
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ._common import diagnostic, RefusedInputs, run_main, wait_matched

KEYS = (
    'wait_for_nodes',
    'control_rate',
    'duration',
    'lift_coefficient',
    'air_density',
    'reference_area',
    'wind_speed',
    'speed_profile',
    'speed_kmh',
    'ramp_start_kmh',
    'ramp_end_kmh',
    'ramp_rate_kmh_s',
    'ramp_start_time',
    'step_kmh',
    'step_hold',
    'speed_csv',
    'gusts',
    'gust_intensity',
    'gust_length_scale',
    'seed',
)


class AeroNode(Node):
    """Publishes the aero state one step ahead of the plant's clock."""

    def __init__(self):
        super().__init__('aero')
        cfg = ros_params.declare(self, KEYS)
        self.run_nodes = cfg['wait_for_nodes']
        try:
            self.model = AeroModel.from_config(cfg)
        except (ValueError, OSError) as exc:
            raise params.ConfigError(str(exc)) from None
        self.rate = float(cfg['control_rate'])
        # a tick beyond the run is not the plant's (a foreign /clock): answering it would
        # publish every step up to it
        self.last_step = int(round(float(cfg['duration']) * self.rate))
        self.next = 0  # next step to publish
        self.matched = False
        # JointState and Clock as CDR bytes (maglev_ros.io.cdr)
        self.out = cdr.JointStateLayout(T.AERO_STATE_FIELDS)
        self.pub = self.create_publisher(JointState, T.AERO_STATE, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.refused = RefusedInputs(
            self,
            lambda msg, counts: self.pub_diag.publish(
                diagnostic(
                    T.stamp_of_step(max(self.next - 1, 0), self.rate),
                    'maglev/aero',
                    ERROR,
                    msg,
                    counts,
                )
            ),
        )
        self.sub = self.create_subscription(
            Clock, T.CLOCK, self.on_clock, qos.CLOCK_HANDSHAKE, raw=True
        )

    def on_clock(self, data: bytes) -> None:
        try:
            k = int(round(cdr.decode_clock(data) * self.rate * 1e-9))
        except cdr.CdrError as exc:
            self.refused.refuse(T.CLOCK, f'malformed ({exc})')
            return
        if not 0 <= k <= self.last_step:
            self.refused.refuse(T.CLOCK, f'tick {k} outside the run (0..{self.last_step})')
            return
        if k + 1 < self.next:
            return  # a repeated tick: already answered
        if k > self.next:
            self.next = (
                k if self.next == 0 else self.next
            )  # first tick after a late start: begin at k
        if not self.matched:
            wait_matched(self, self.pub, T.AERO_STATE, self.run_nodes)
            self.matched = True
        while self.next <= k + 1:
            step = self.next
            self.pub.publish(
                self.out.encode(T.stamp_of_step(step, self.rate), self.model.state_at_step(step))
            )
            self.next += 1


def main(args=None) -> int:
    """Entry point: ``aero --ros-args --params-file F -p use_sim_time:=true``."""
    return run_main(AeroNode, args)


if __name__ == '__main__':
    sys.exit(main())
