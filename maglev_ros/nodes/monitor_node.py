"""monitor: online closed-loop eigenvalues and critical-speed flags (thin rclpy wrapper).

Subscribes ``SENSOR_MEASUREMENT`` (gap, current, gap acceleration), ``CONTROLLER_COMMAND``
(voltage; input health only) and ``AERO_STATE`` (speed, wind speed, lift); the estimates never use
the true plant state. :class:`maglev_ros.estimation.StampedMonitor` pairs each measurement with
the aero state of the same stamp and updates at every multiple of ``1/monitor_rate`` of the
*message stamps* (simulated time in lockstep), so what it publishes depends on the data alone:
a live run, its replay at any rate and ``maglev analyze log`` agree stamp for stamp, and a
monitor that falls behind catches up instead of skipping updates. Each update publishes

* ``/diagnostics`` -- ``DiagnosticArray`` with the ``critical_speed`` status (OK/WARN/ERROR and
  a one-line message) and the ``inputs`` status (ERROR for missing, stale or NaN/inf inputs);
* ``MONITOR_EIGENVALUES`` / ``MONITOR_MARGINS`` -- ``JointState`` with the channels of
  :mod:`maglev_ros.monitor_fields`,

all stamped with the update's instant. A wall-clock watchdog publishes the inputs status when
no update has come for a second (no measurements: a dead sensor, plant or clock). All
parameters come from :data:`maglev_ros.params.SCHEMA`.
"""
from __future__ import annotations

import dataclasses
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import params, qos, ros_params
from .. import topics as T
from ..estimation import AERO, COMMAND, SENSOR, MonitorConfig, MonitorReport, StampedMonitor, Status, \
    critical_speeds_cached
from ..monitor_fields import MONITOR_EIGENVALUE_FIELDS, MONITOR_MARGIN_FIELDS
from ..physics import MaglevParams
from ._common import run_main

# physics, gains, loop, the monitor group, and what control.LoopModel needs for monitor_model=loop
_LOOP_KEYS = tuple(k for k in ('sensor_mode', 'sensor_latency', 'velocity_filter_cutoff', 'bias_mode', 'integral_gain',
                               'latency_compensation') if k in params.SCHEMA)
KEYS = tuple(dict.fromkeys(params.PHYSICS_KEYS + tuple(params.names('monitor')) + _LOOP_KEYS))
_LEVEL = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}  # bytes on Jazzy


def set_stamp(msg, ns: int) -> None:
    """``msg.header.stamp`` from integer nanoseconds."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)


def stamp_ns(stamp) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _index(names, wanted) -> dict[str, int] | None:
    pos = {n: i for i, n in enumerate(names)}
    if not all(w in pos for w in wanted):
        return None
    return {w: pos[w] for w in wanted}


class MonitorNode(Node):
    """The monitor node (see the module docstring)."""

    def __init__(self):
        super().__init__('monitor')
        self.values = ros_params.declare(self, KEYS, on_change=self._on_change)
        self.config = MonitorConfig.from_mapping(self.values)
        if not self.config.estimate_lift_coefficient:
            # the sampled critical speeds depend on the parameters only: compute them before spinning
            critical_speeds_cached(MaglevParams.from_mapping(self.values), self.config.control_rate,
                                   self.config.control_delay_steps, self.config.loop_model)
        self.feed = StampedMonitor(self.config)
        self._idx: dict[str, dict | None] = {}
        self.malformed = {T.SENSOR_MEASUREMENT: 0, T.CONTROLLER_COMMAND: 0, T.AERO_STATE: 0}
        lockstep = qos.qos_for_topic(T.SENSOR_MEASUREMENT)
        self.create_subscription(JointState, T.SENSOR_MEASUREMENT, self._on_sensor, lockstep)
        self.create_subscription(JointState, T.CONTROLLER_COMMAND, self._on_command,
                                 qos.qos_for_topic(T.CONTROLLER_COMMAND))
        self.create_subscription(JointState, T.AERO_STATE, self._on_aero, qos.qos_for_topic(T.AERO_STATE))
        self.pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, qos.qos_for_topic(T.DIAGNOSTICS))
        self.pub_eig = self.create_publisher(JointState, T.MONITOR_EIGENVALUES, qos.qos_for_topic(T.MONITOR_EIGENVALUES))
        self.pub_mar = self.create_publisher(JointState, T.MONITOR_MARGINS, qos.qos_for_topic(T.MONITOR_MARGINS))
        self._eig = JointState(name=list(MONITOR_EIGENVALUE_FIELDS))
        self._mar = JointState(name=list(MONITOR_MARGIN_FIELDS))
        self._last_publish_wall = time.monotonic()
        self.watchdog = self.create_timer(0.5, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'monitor: {self.config.monitor_rate:g} Hz, model: '
            + (f'sampled loop {self.config.control_rate:g} Hz d={self.config.control_delay_steps}'
               if self.config.loop_model is None else f'full loop {self.config.loop_model}')
            + f', window {self.config.identification_window:g} s')

    # --- parameters ------------------------------------------------------------------------------
    def _on_change(self, changed: dict) -> None:
        self.values.update(changed)
        renamed = {'warn_margin': 'warn_margin', 'warn_real_part': 'warn_real_part',
                   'monitor_persistence': 'persistence', 'monitor_stale_timeout': 'stale_timeout'}
        kw = {field: type(getattr(self.config, field))(changed[key]) for key, field in renamed.items() if key in changed}
        if not kw:
            return
        # the config for a reset (StampedMonitor.reset) and the running monitor alike
        self.config = self.feed.config = dataclasses.replace(self.config, **kw)
        mon = self.feed.monitor
        mon.flags.warn_margin, mon.flags.warn_real_part = self.config.warn_margin, self.config.warn_real_part
        mon.flags.persistence = max(1, self.config.persistence)
        mon.health.stale_timeout = self.config.stale_timeout

    # --- inputs ----------------------------------------------------------------------------------
    def _fields(self, topic: str, msg, wanted) -> dict[str, float] | None:
        idx = self._idx.get(topic)
        if idx is None or len(msg.name) != len(msg.position):
            idx = _index(msg.name, wanted) if len(msg.name) == len(msg.position) else None
            self._idx[topic] = idx
        if idx is None:
            self.malformed[topic] += 1
            return None
        pos = msg.position
        try:
            return {k: float(pos[i]) for k, i in idx.items()}
        except (IndexError, TypeError, ValueError):
            self.malformed[topic] += 1
            return None

    def _on_aero(self, msg: JointState) -> None:
        now = time.monotonic()
        v = self._fields(T.AERO_STATE, msg, ('speed', 'wind_speed', 'lift'))
        if v is None:
            self.feed.on_invalid(AERO, now)
            return
        self._publish(self.feed.on_aero(now, stamp_ns(msg.header.stamp), v['speed'], v['wind_speed'], v['lift']))

    def _on_sensor(self, msg: JointState) -> None:
        now = time.monotonic()
        v = self._fields(T.SENSOR_MEASUREMENT, msg, ('gap', 'current', 'gap_acceleration'))
        if v is None:
            self.feed.on_invalid(SENSOR, now)
            return
        self._publish(self.feed.on_measurement(now, stamp_ns(msg.header.stamp), v['gap'], v['current'],
                                               v['gap_acceleration']))

    def _on_command(self, msg: JointState) -> None:
        now = time.monotonic()
        v = self._fields(T.CONTROLLER_COMMAND, msg, ('voltage',))
        if v is None:
            self.feed.on_invalid(COMMAND, now)
            return
        self.feed.on_command(now, v['voltage'])

    # --- outputs ---------------------------------------------------------------------------------
    def _status(self, st: Status) -> DiagnosticStatus:
        values = dict(st.values)
        if st.name.endswith('inputs'):
            for topic, n in self.malformed.items():
                values[f'{topic} malformed'] = str(n)
        out = DiagnosticStatus(level=_LEVEL[st.level], name=st.name, message=st.message, hardware_id='maglev')
        out.values = [KeyValue(key=str(k), value=str(x)) for k, x in values.items()]
        return out

    def _publish(self, updates: list[tuple[int, MonitorReport]]) -> None:
        for ns, rep in updates:
            arr = DiagnosticArray()
            set_stamp(arr, ns)
            arr.status = [self._status(rep.critical), self._status(rep.inputs)]
            self.pub_diag.publish(arr)
            for msg, fields, values, pub in ((self._eig, MONITOR_EIGENVALUE_FIELDS, rep.eigenvalues, self.pub_eig),
                                             (self._mar, MONITOR_MARGIN_FIELDS, rep.margins, self.pub_mar)):
                set_stamp(msg, ns)
                msg.position = [float(values[k]) for k in fields]
                pub.publish(msg)
            self._last_publish_wall = time.monotonic()

    def _on_watchdog(self) -> None:
        """No update for > 1 s wall (no measurements arrive): publish the inputs status alone."""
        wall = time.monotonic()
        if wall - self._last_publish_wall < 1.0:
            return
        st = self.feed.monitor.health.status(wall)
        arr = DiagnosticArray()
        set_stamp(arr, self.get_clock().now().nanoseconds)
        st = st._replace(message=st.message + ('; ' if st.level else '') + 'no monitor update for '
                         f'{wall - self._last_publish_wall:.1f} s (no measurements: sensor silent or clock stopped?)', level=2)
        arr.status = [self._status(st)]
        self.pub_diag.publish(arr)


def main(args=None) -> int:
    # _common.run_main: Jazzy init/shutdown, ConfigError -> one line and exit status 2, and the
    # lean dispatch loop (~15 us per message instead of ~150 us with SingleThreadedExecutor):
    # the monitor takes three topics at the control rate.
    return run_main(MonitorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
