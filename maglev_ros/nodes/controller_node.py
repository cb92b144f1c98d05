"""controller: the gap controller (V = V0 + kp z + kd dz + ka z'') as an rclpy node.

Thin wrapper over :class:`maglev_ros.control.GapController`. Answers each
``/maglev/sensor/measurement`` with exactly one ``/maglev/controller/command`` (JointState
``voltage``, ``bias_voltage``) carrying the measurement's stamp. The lift feed-forward uses the
``/maglev/aero/state`` of the same stamp: in lockstep a measurement whose lift has not arrived yet
waits for it (so the result never depends on arrival order); in realtime the latest lift is used.

Stale inputs: no measurement for ``stale_timeout`` (realtime) or ``handshake_timeout`` (lockstep,
where a pause of the whole graph is not an error) -> an ERROR status on ``/diagnostics`` and, in
realtime, the safe output of :meth:`GapController.hold_safe` is published. A lift that does not
arrive within the timeout -> the last known lift is used and a WARN status says so.
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.clock import Clock as RclClock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import params, qos, ros_params
from .. import topics as T
from ..control import GapController
from ._common import ERROR, OK, WARN, diagnostic, joint_state, run_main, stamp_ns, wait_matched

KEYS = tuple(params.PHYSICS_KEYS) + (
    'clock_mode', 'handshake_timeout', 'voltage_limit', 'bias_mode', 'integral_gain', 'velocity_filter_cutoff',
    'stale_timeout', 'wait_for_nodes',
    # latency compensation predicts the L-step-old sample away: it needs the sensor's mode and latency
    'sensor_mode', 'sensor_latency', 'latency_compensation')
CHECK_PERIOD = 0.05  # s wall


class ControllerNode(Node):
    """One command per measurement; stale-input supervision on a wall timer."""

    def __init__(self):
        super().__init__('controller')
        cfg = ros_params.declare(self, KEYS)
        self.run_nodes = cfg['wait_for_nodes']
        try:
            self.ctrl = GapController.from_config(cfg)
        except ValueError as exc:
            raise params.ConfigError(str(exc)) from None
        self.rate = float(cfg['control_rate'])
        self.dt = 1.0 / self.rate
        self.realtime = cfg['clock_mode'] == 'realtime'
        self.timeout = float(cfg['stale_timeout'] if self.realtime else cfg['handshake_timeout'])
        self.lifts = {}          # stamp ns -> lift
        self.latest_lift = None
        self.pending = None      # (stamp, measurement) waiting for its lift (lockstep)
        self.pending_since = 0.0
        self.meas = {}
        self.index = None
        self.last_meas_wall = None
        self.last_stamp = None
        self.stale = False
        self.lift_missing = 0
        self.commands = 0
        self.saturated = 0
        self.errors = 0
        self.last_diag = 0.0
        self.msg = joint_state(T.COMMAND_FIELDS)
        self.pub = self.create_publisher(JointState, T.CONTROLLER_COMMAND, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(type(diagnostic(0, '', OK, '', {})), T.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.sub_meas = self.create_subscription(JointState, T.SENSOR_MEASUREMENT, self.on_measurement, qos.LOCKSTEP)
        self.sub_aero = self.create_subscription(JointState, T.AERO_STATE, self.on_aero, qos.LOCKSTEP)
        # a steady (wall) clock: with use_sim_time the node's clock stops when the graph stops
        self.timer = self.create_timer(CHECK_PERIOD, self.on_check, clock=RclClock(clock_type=ClockType.STEADY_TIME))

    def on_aero(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        lift = msg.position[list(msg.name).index('lift')] if len(msg.position) != 3 else msg.position[2]
        self.lifts[ns] = lift
        self.latest_lift = lift
        if len(self.lifts) > 64:
            for s in sorted(self.lifts)[:32]:
                del self.lifts[s]
        if self.pending is not None and self.pending[2] == ns:
            stamp, meas, _ = self.pending
            self.pending = None
            self.respond(stamp, meas, lift)

    def on_measurement(self, msg: JointState) -> None:
        if self.index is None:
            self.index = tuple(msg.name)
        meas = self.meas
        for name, value in zip(self.index, msg.position):
            meas[name] = value
        self.last_meas_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.report(OK, 'inputs resumed')
        ns = stamp_ns(msg.header.stamp)
        if self.realtime:
            self.respond(msg.header.stamp, meas, self.latest_lift)
            return
        lift = self.lifts.get(ns)
        if lift is None:
            self.pending = (msg.header.stamp, dict(meas), ns)
            self.pending_since = time.monotonic()
            return
        self.respond(msg.header.stamp, meas, lift)

    def respond(self, stamp, meas, lift) -> None:
        if not self.commands:
            wait_matched(self, self.pub, T.CONTROLLER_COMMAND, self.run_nodes)
        try:
            v, v0 = self.ctrl.command(meas, lift, self.dt)
        except ValueError as exc:
            self.errors += 1
            self.report(ERROR, f'invalid measurement, holding the safe output: {exc}')
            v, v0 = self.ctrl.hold_safe()
        m = self.msg
        m.header.stamp = stamp
        m.position = [v, v0]
        self.pub.publish(m)
        self.last_stamp = stamp
        self.commands += 1
        if self.ctrl.saturated:
            self.saturated += 1

    def report(self, level: bytes, message: str) -> None:
        ns = stamp_ns(self.last_stamp) if self.last_stamp is not None else 0
        self.pub_diag.publish(diagnostic(ns, 'maglev/controller', level, message, {
            'commands': self.commands, 'saturated_commands': self.saturated, 'lift_missing': self.lift_missing,
            'invalid_inputs': self.errors, 'bias_source': self.ctrl.bias_source, 'rate_source': self.ctrl.rate_source,
            'stale': self.stale}))

    def on_check(self) -> None:
        now = time.monotonic()
        if self.pending is not None and now - self.pending_since > self.timeout:
            stamp, meas, _ = self.pending
            self.pending = None
            self.lift_missing += 1
            self.report(WARN, f'no aero state for the measurement stamped {stamp_ns(stamp) * 1e-9:.3f} s within '
                              f'{self.timeout:g} s: using the last known lift')
            self.respond(stamp, meas, None)
        if self.last_meas_wall is not None and not self.stale and now - self.last_meas_wall > self.timeout:
            self.stale = True
            self.report(ERROR, f'inputs stale: no measurement for {now - self.last_meas_wall:.3f} s '
                               f'(> {self.timeout:g} s); holding the safe output (V0)')
            if self.realtime and self.last_stamp is not None:
                v, v0 = self.ctrl.hold_safe()
                self.msg.header.stamp = self.last_stamp
                self.msg.position = [v, v0]
                self.pub.publish(self.msg)
        if now - self.last_diag > 1.0:
            self.last_diag = now
            if self.last_meas_wall is not None:
                self.report(ERROR if self.stale else OK, 'inputs stale' if self.stale else 'running')


def main(args=None) -> int:
    """Entry point: ``controller --ros-args --params-file F -p use_sim_time:=true``."""
    return run_main(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
