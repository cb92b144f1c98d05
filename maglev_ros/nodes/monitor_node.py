"""monitor: online closed-loop eigenvalues and critical-speed flags (thin rclpy wrapper).

Subscribes ``SENSOR_MEASUREMENT`` (gap, current, gap acceleration), ``CONTROLLER_COMMAND``
(voltage; input health only) and ``AERO_STATE`` (speed, wind speed, lift); the estimates never use
the true plant state. Every ``1/monitor_rate`` s of the node clock (simulated time under
``use_sim_time``) it runs :class:`maglev_ros.estimation.Monitor` and publishes

* ``/diagnostics`` -- ``DiagnosticArray`` with the ``critical_speed`` status (OK/WARN/ERROR and
  a one-line message) and the ``inputs`` status (ERROR for missing, stale or NaN/inf inputs);
* ``MONITOR_EIGENVALUES`` / ``MONITOR_MARGINS`` -- ``JointState`` with the channels of
  :mod:`maglev_ros.monitor_fields`.

Measurements are paired with the aero state of the same stamp. A wall-clock watchdog
publishes the inputs status even when simulated time stops (a dead plant or controller). All
parameters come from :data:`maglev_ros.params.SCHEMA`.
"""
from __future__ import annotations

import time
from collections import OrderedDict

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import params, qos, ros_params
from .. import topics as T
from ..estimation import Monitor, MonitorConfig, Status, critical_speeds_cached
from ..monitor_fields import MONITOR_EIGENVALUE_FIELDS, MONITOR_MARGIN_FIELDS
from ..physics import MaglevParams
from ._common import run_main

# physics, gains, loop, the monitor group, and what control.LoopModel needs for monitor_model=loop
_LOOP_KEYS = tuple(k for k in ('sensor_mode', 'sensor_latency', 'velocity_filter_cutoff', 'bias_mode', 'integral_gain',
                               'latency_compensation') if k in params.SCHEMA)
KEYS = tuple(dict.fromkeys(params.PHYSICS_KEYS + tuple(params.names('monitor')) + _LOOP_KEYS))
_LEVEL = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}  # bytes on Jazzy
_PAIRING = 4000  # aero states kept for stamp pairing (4 s at 1 kHz)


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
        self.monitor = Monitor(self.config)
        self._aero_by_stamp: OrderedDict[int, tuple[float, float, float]] = OrderedDict()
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
        self.timer = self.create_timer(1.0 / self.config.monitor_rate, self._on_timer)
        self._last_publish_wall = time.monotonic()
        self.watchdog = self.create_timer(0.5, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.update_times: list[float] = []
        self.get_logger().info(
            f'monitor: {self.config.monitor_rate:g} Hz, model: '
            + (f'sampled loop {self.config.control_rate:g} Hz d={self.config.control_delay_steps}'
               if self.config.loop_model is None else f'full loop {self.config.loop_model}')
            + f', window {self.config.identification_window:g} s')

    # --- parameters ------------------------------------------------------------------------------
    def _on_change(self, changed: dict) -> None:
        self.values.update(changed)
        f = self.monitor.flags
        if 'warn_margin' in changed:
            f.warn_margin = float(changed['warn_margin'])
        if 'warn_real_part' in changed:
            f.warn_real_part = float(changed['warn_real_part'])
        if 'monitor_persistence' in changed:
            f.persistence = int(changed['monitor_persistence'])
        if 'monitor_stale_timeout' in changed:
            self.monitor.health.stale_timeout = float(changed['monitor_stale_timeout'])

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
            self.monitor.health.seen('aero', now, valid=False)
            return
        self.monitor.on_aero(now, v['speed'], v['wind_speed'], v['lift'])
        self._aero_by_stamp[stamp_ns(msg.header.stamp)] = (v['speed'], v['wind_speed'], v['lift'])
        while len(self._aero_by_stamp) > _PAIRING:
            self._aero_by_stamp.popitem(last=False)

    def _on_sensor(self, msg: JointState) -> None:
        now = time.monotonic()
        v = self._fields(T.SENSOR_MEASUREMENT, msg, ('gap', 'current', 'gap_acceleration'))
        if v is None:
            self.monitor.health.seen('sensor', now, valid=False)
            return
        aero = self._aero_by_stamp.get(stamp_ns(msg.header.stamp))  # the lift of the same step
        self.monitor.on_measurement(now, v['gap'], v['current'], v['gap_acceleration'], aero)

    def _on_command(self, msg: JointState) -> None:
        now = time.monotonic()
        v = self._fields(T.CONTROLLER_COMMAND, msg, ('voltage',))
        if v is None:
            self.monitor.health.seen('command', now, valid=False)
            return
        self.monitor.on_command(now, v['voltage'])

    # --- outputs ---------------------------------------------------------------------------------
    def _status(self, st: Status) -> DiagnosticStatus:
        values = dict(st.values)
        if st.name.endswith('inputs'):
            for topic, n in self.malformed.items():
                values[f'{topic} malformed'] = str(n)
        out = DiagnosticStatus(level=_LEVEL[st.level], name=st.name, message=st.message, hardware_id='maglev')
        out.values = [KeyValue(key=str(k), value=str(x)) for k, x in values.items()]
        return out

    def _on_timer(self) -> None:
        t0 = time.perf_counter()
        wall = time.monotonic()
        try:
            rep = self.monitor.update(wall, self.get_clock().now().nanoseconds * 1e-9)
        except Exception as exc:  # never crash the monitor on odd data; say so
            self.get_logger().error(f'monitor update failed: {exc!r}')
            return
        ns = self.get_clock().now().nanoseconds
        arr = DiagnosticArray()
        set_stamp(arr, ns)
        arr.status = [self._status(rep.critical), self._status(rep.inputs)]
        self.pub_diag.publish(arr)
        for msg, fields, values, pub in ((self._eig, MONITOR_EIGENVALUE_FIELDS, rep.eigenvalues, self.pub_eig),
                                         (self._mar, MONITOR_MARGIN_FIELDS, rep.margins, self.pub_mar)):
            set_stamp(msg, ns)
            msg.position = [float(values[k]) for k in fields]
            pub.publish(msg)
        self._last_publish_wall = wall
        self.update_times.append(time.perf_counter() - t0)

    def _on_watchdog(self) -> None:
        """Simulated time stopped (no timer update for > 1 s wall): publish the inputs status alone."""
        wall = time.monotonic()
        if wall - self._last_publish_wall < 1.0:
            return
        st = self.monitor.health.status(wall)
        arr = DiagnosticArray()
        set_stamp(arr, self.get_clock().now().nanoseconds)
        st = st._replace(message=st.message + ('; ' if st.level else '') + 'no monitor update for '
                         f'{wall - self._last_publish_wall:.1f} s (clock stopped?)', level=2)
        arr.status = [self._status(st)]
        self.pub_diag.publish(arr)


def main(args=None) -> int:
    # _common.run_main: Jazzy init/shutdown, ConfigError -> one line and exit status 2, and the
    # lean dispatch loop (~15 us per message instead of ~150 us with SingleThreadedExecutor):
    # the monitor takes three topics at the control rate.
    return run_main(MonitorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
