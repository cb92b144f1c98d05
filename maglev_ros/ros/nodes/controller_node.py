"""
controller: the gap controller (V = V0 + kp z + kd dz + ka z'') as an rclpy node.

Thin wrapper over :class:`maglev_ros.testbed.control.GapController`. Answers each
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

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from maglev_ros import params
from maglev_ros.diagnostic_levels import ERROR, OK, WARN
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.ros import qos, ros_params
from maglev_ros.testbed.control import GapController
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ._common import (
    announces_run_complete,
    diagnostic,
    RefusedInputs,
    run_main,
    wait_matched,
)

KEYS = tuple(params.PHYSICS_KEYS) + (
    'clock_mode',
    'handshake_timeout',
    'voltage_limit',
    'bias_mode',
    'integral_gain',
    'velocity_filter_cutoff',
    'stale_timeout',
    'wait_for_nodes',
    # latency compensation predicts the L-step-old sample
    # away: it needs the sensor's mode and latency
    'sensor_mode',
    'sensor_latency',
    'latency_compensation',
)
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
        self.lifts = {}  # stamp ns -> lift
        self.latest_lift = None
        self.pending = None  # (stamp ns, measurement) waiting for its lift (lockstep)
        self.pending_since = 0.0
        self.meas = {}
        self.last_meas_wall = None
        self.last_stamp = None  # ns
        self.stale = False
        self.lift_missing = 0
        self.commands = 0
        self.saturated = 0
        self.errors = 0
        self.last_diag = 0.0
        # JointState as CDR bytes (maglev_ros.io.cdr): fixed layouts, checked on input
        self.out = cdr.JointStateLayout(T.COMMAND_FIELDS)
        self.meas_in = cdr.JointStateReader()  # every channel, by name (ideal or realistic sensor)
        self.aero_in = cdr.JointStateReader(('lift',))
        self.pub = self.create_publisher(JointState, T.CONTROLLER_COMMAND, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(
            type(diagnostic(0, '', OK, '', {})), T.DIAGNOSTICS, qos.DIAGNOSTICS
        )
        self.refused = RefusedInputs(self, lambda msg, counts: self.report(ERROR, msg))
        self.sub_meas = self.create_subscription(
            JointState, T.SENSOR_MEASUREMENT, self.on_measurement, qos.LOCKSTEP, raw=True
        )
        self.sub_aero = self.create_subscription(
            JointState, T.AERO_STATE, self.on_aero, qos.LOCKSTEP, raw=True
        )
        if (
            not self.realtime
        ):  # the lift is taken with the measurement; waited for only when missing
            self.lazy_subscriptions = [(self.sub_aero, lambda: self.pending is not None)]
        # the plant announces the end of the run on /diagnostics: the silence after it is not a
        # stale input
        self.run_complete = False
        self.sub_end = self.create_subscription(
            DiagnosticArray, T.DIAGNOSTICS, self.on_diagnostics, qos.DIAGNOSTICS
        )
        # a steady (wall) clock: with use_sim_time the node's clock stops when the graph stops
        self.timer = self.create_timer(
            CHECK_PERIOD, self.on_check, clock=RclClock(clock_type=ClockType.STEADY_TIME)
        )

    def on_diagnostics(self, msg) -> None:
        if not self.run_complete and announces_run_complete(msg):
            self.run_complete = True
            self.report(OK, f'run complete: {self.commands} commands; inputs ended with the run')

    def on_aero(self, data: bytes) -> None:
        taken = self.refused.read(self.aero_in, data, T.AERO_STATE)
        if taken is None:
            return
        ns, _, (lift,) = taken
        self.lifts[ns] = lift
        self.latest_lift = lift
        if len(self.lifts) > 64:
            for s in sorted(self.lifts)[:32]:
                del self.lifts[s]
        if self.pending is not None and self.pending[0] == ns:
            _, meas = self.pending
            self.pending = None
            self.respond(ns, meas, lift)

    def on_measurement(self, data: bytes) -> None:
        # refused before it is answered: a command for a foreign sample would race the real one
        taken = self.refused.read(self.meas_in, data, T.SENSOR_MEASUREMENT)
        if taken is None:
            return
        ns, names, values = taken
        meas = self.meas
        for name, value in zip(names, values):
            meas[name] = value
        self.last_meas_wall = time.monotonic()
        if self.stale:
            self.stale = False
            self.report(OK, 'inputs resumed')
        if self.realtime:
            self.respond(ns, meas, self.latest_lift)
            return
        lift = self.lifts.get(ns)
        if lift is None:
            self.pending = (ns, dict(meas))
            self.pending_since = time.monotonic()
            return
        self.respond(ns, meas, lift)

    def respond(self, stamp: int, meas: dict, lift) -> None:
        """Publish the command for the measurement stamped ``stamp`` (ns)."""
        if not self.commands:
            wait_matched(self, self.pub, T.CONTROLLER_COMMAND, self.run_nodes)
        try:
            v, v0 = self.ctrl.command(meas, lift, self.dt)
        except ValueError as exc:
            self.errors += 1
            self.report(ERROR, f'invalid measurement, holding the safe output: {exc}')
            v, v0 = self.ctrl.hold_safe()
        self.pub.publish(self.out.encode(stamp, (v, v0)))
        self.last_stamp = stamp
        self.commands += 1
        if self.ctrl.saturated:
            self.saturated += 1

    def report(self, level: int, message: str) -> None:
        ns = self.last_stamp if self.last_stamp is not None else 0
        self.pub_diag.publish(
            diagnostic(
                ns,
                'maglev/controller',
                level,
                message,
                {
                    'commands': self.commands,
                    'saturated_commands': self.saturated,
                    'lift_missing': self.lift_missing,
                    'invalid_inputs': self.errors,
                    'bias_source': self.ctrl.bias_source,
                    'rate_source': self.ctrl.rate_source,
                    'stale': self.stale,
                },
            )
        )

    def on_check(self) -> None:
        if self.run_complete:
            return  # the run is over: no input is expected any more
        now = time.monotonic()
        if self.pending is not None and now - self.pending_since > self.timeout:
            stamp, meas = self.pending
            self.pending = None
            self.lift_missing += 1
            self.report(
                WARN,
                f'no aero state for the measurement stamped {stamp * 1e-9:.3f} s within '
                f'{self.timeout:g} s: using the last known lift',
            )
            self.respond(stamp, meas, None)
        if (
            self.last_meas_wall is not None
            and not self.stale
            and now - self.last_meas_wall > self.timeout
        ):
            self.stale = True
            self.report(
                ERROR,
                f'inputs stale: no measurement for {now - self.last_meas_wall:.3f} s '
                f'(> {self.timeout:g} s); holding the safe output (V0)',
            )
            if self.realtime and self.last_stamp is not None:
                v, v0 = self.ctrl.hold_safe()
                self.pub.publish(self.out.encode(self.last_stamp, (v, v0)))
        if now - self.last_diag > 1.0:
            self.last_diag = now
            if self.last_meas_wall is not None:
                self.report(
                    ERROR if self.stale else OK, 'inputs stale' if self.stale else 'running'
                )


def main(args=None) -> int:
    """Entry point: ``controller --ros-args --params-file F -p use_sim_time:=true``."""
    return run_main(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
