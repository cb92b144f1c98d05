"""
sensor: samples the plant state and publishes what a gap / accelerometer / current sensor reads.

Thin wrapper over :class:`maglev_ros.testbed.sensor_model.SensorModel`: answers each
``/maglev/plant/state`` (stamped ``t_k``) with exactly one ``/maglev/sensor/measurement`` with the
same stamp. ``ideal`` mode: ``gap, gap_acceleration, current, gap_rate``, exact, no latency (the
loop is then docs/model.md section 7's sampled-data model); ``realistic`` mode: ``gap,
gap_acceleration, current`` with noise, bias, quantisation and ``sensor_latency`` (whole steps).
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from maglev_ros import params
from maglev_ros.diagnostic_levels import ERROR
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.ros import qos, ros_params
from maglev_ros.testbed.sensor_model import SensorModel
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ._common import diagnostic, RefusedInputs, run_main, wait_matched

SAMPLED = (
    'gap',
    'gap_rate',
    'current',
    'gap_acceleration',
)  # what the model samples of the plant state

KEYS = (
    'wait_for_nodes',
    'control_rate',
    'seed',
    'sensor_mode',
    'sensor_latency',
    'gap_noise_std',
    'gap_bias',
    'gap_resolution',
    'accel_noise_std',
    'accel_resolution',
    'current_noise_std',
    'current_resolution',
)


class SensorNode(Node):
    """One measurement per plant state, same stamp."""

    def __init__(self):
        super().__init__('sensor')
        cfg = ros_params.declare(self, KEYS)
        self.run_nodes = cfg['wait_for_nodes']
        try:
            self.model = SensorModel.from_config(cfg)
        except ValueError as exc:
            raise params.ConfigError(str(exc)) from None
        self.rate = float(cfg['control_rate'])
        self.fields = self.model.fields
        # JointState as CDR bytes (maglev_ros.io.cdr): fixed layouts, checked on input
        self.out = cdr.JointStateLayout(self.fields)
        self.state_in = cdr.JointStateReader(SAMPLED)
        self.matched = False
        self.pub = self.create_publisher(JointState, T.SENSOR_MEASUREMENT, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.last_stamp = 0
        self.refused = RefusedInputs(
            self,
            lambda msg, counts: self.pub_diag.publish(
                diagnostic(self.last_stamp, 'maglev/sensor', ERROR, msg, counts)
            ),
        )
        self.sub = self.create_subscription(
            JointState, T.PLANT_STATE, self.on_state, qos.LOCKSTEP, raw=True
        )

    def on_state(self, data: bytes) -> None:
        if not self.matched:
            wait_matched(self, self.pub, T.SENSOR_MEASUREMENT, self.run_nodes)
            self.matched = True
        taken = self.refused.read(self.state_in, data, T.PLANT_STATE)
        if taken is None:
            return
        ns, _, (gap, rate, current, acc) = taken
        k = int(round(ns * self.rate * 1e-9))
        self.last_stamp = ns
        out = self.model.measure(k, gap, rate, current, acc)
        self.pub.publish(self.out.encode(ns, [out[f] for f in self.fields]))


def main(args=None) -> int:
    """Entry point: ``sensor --ros-args --params-file F -p use_sim_time:=true``."""
    return run_main(SensorNode, args)


if __name__ == '__main__':
    sys.exit(main())
