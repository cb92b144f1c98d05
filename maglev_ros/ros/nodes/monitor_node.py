"""
monitor: online closed-loop eigenvalues and critical-speed flags (thin rclpy wrapper).

Subscribes ``SENSOR_MEASUREMENT`` (gap, current, gap acceleration), ``CONTROLLER_COMMAND``
(voltage; input health only) and ``AERO_STATE`` (speed, wind speed, lift); the estimates never use
the true plant state. :class:`maglev_ros.monitor.monitor.StampedMonitor` pairs each measurement
with the aero state of the same stamp and updates at every multiple of ``1/monitor_rate`` of the
*message stamps* (simulated time in lockstep), so what it publishes depends on the data alone:
a live run, its replay at any rate and ``maglev analyze log`` agree stamp for stamp, and a
monitor that falls behind catches up instead of skipping updates. Each update publishes

* ``/diagnostics`` -- ``DiagnosticArray`` with the ``critical_speed`` status (OK/WARN/ERROR and
  a one-line message) and the ``inputs`` status (ERROR for missing, stale or NaN/inf inputs);
* ``MONITOR_EIGENVALUES`` / ``MONITOR_MARGINS`` -- ``JointState`` with the channels of
  :mod:`maglev_ros.monitor.fields`,

all stamped with the update's instant. A wall-clock watchdog publishes the inputs status when
no update has come for a second (no measurements: a dead sensor, plant or clock). All
parameters come from :data:`maglev_ros.params.SCHEMA`.
"""

from __future__ import annotations

import dataclasses
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from maglev_ros import params
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.config import MonitorConfig
from maglev_ros.monitor.fields import MONITOR_EIGENVALUE_FIELDS, MONITOR_MARGIN_FIELDS
from maglev_ros.monitor.flags import Status
from maglev_ros.monitor.health import AERO, COMMAND, SENSOR
from maglev_ros.monitor.model_estimate import critical_speeds_cached
from maglev_ros.monitor.monitor import MonitorReport, StampedMonitor
from maglev_ros.ros import qos, ros_params
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ._common import announces_run_complete, diagnostic_level, run_main, set_stamp

# physics, gains, loop, the monitor group, and what control.LoopModel needs for monitor_model=loop
_LOOP_KEYS = tuple(
    k
    for k in (
        'sensor_mode',
        'sensor_latency',
        'velocity_filter_cutoff',
        'bias_mode',
        'integral_gain',
        'latency_compensation',
    )
    if k in params.SCHEMA
)
# clock_mode: in realtime the loop's delay is at least one step before the plant has measured it
# wait_for_nodes: with a recorder in the run, its subscriptions to the outputs are awaited (below)
KEYS = tuple(
    dict.fromkeys(
        params.PHYSICS_KEYS
        + tuple(params.names('monitor'))
        + _LOOP_KEYS
        + ('clock_mode', 'wait_for_nodes')
    )
)
_HEALTH_NAME = {
    T.SENSOR_MEASUREMENT: SENSOR,
    T.AERO_STATE: AERO,
    T.CONTROLLER_COMMAND: COMMAND,
}  # InputHealth's names


class MonitorNode(Node):
    """The monitor node (see the module docstring)."""

    def __init__(self):
        super().__init__('monitor')
        self.values = ros_params.declare(self, KEYS, on_change=self._on_change)
        self.config = MonitorConfig.from_mapping(self.values)
        if not self.config.estimate_lift_coefficient:
            # the sampled critical speeds depend on the
            # parameters only: compute them before spinning
            critical_speeds_cached(
                MaglevParams.from_mapping(self.values),
                self.config.control_rate,
                self.config.control_delay_steps,
                self.config.loop_model,
            )
        self.feed = StampedMonitor(self.config)
        self._readers = {
            T.SENSOR_MEASUREMENT: cdr.JointStateReader(('gap', 'current', 'gap_acceleration')),
            T.AERO_STATE: cdr.JointStateReader(('speed', 'wind_speed', 'lift')),
            T.CONTROLLER_COMMAND: cdr.JointStateReader(('voltage',)),
            T.PLANT_TIMING: cdr.JointStateReader(('command_delay_steps',)),
        }
        self.malformed = dict.fromkeys(self._readers, 0)
        self.pub_diag = self.create_publisher(
            DiagnosticArray, T.DIAGNOSTICS, qos.qos_for_topic(T.DIAGNOSTICS)
        )
        self.pub_eig = self.create_publisher(
            JointState, T.MONITOR_EIGENVALUES, qos.qos_for_topic(T.MONITOR_EIGENVALUES)
        )
        self.pub_mar = self.create_publisher(
            JointState, T.MONITOR_MARGINS, qos.qos_for_topic(T.MONITOR_MARGINS)
        )
        # The loop starts once it has matched this node's input subscriptions, and nothing else
        # waits for the recorder to match these outputs: seen, a recording of a 2 s lockstep run
        # without a single margins message, one of a realtime run without the first 2.1 s. So the
        # outputs are matched with the recorder (if the run has one) before the inputs exist.
        if 'recorder' in [
            n.strip() for n in str(self.values.get('wait_for_nodes', '')).split(',')
        ]:
            self._wait_for_recorder()
        # the plant's timing: the command delay of the loop as it runs, which the model uses
        for topic, callback in (
            (T.SENSOR_MEASUREMENT, self._on_sensor),
            (T.AERO_STATE, self._on_aero),
            (T.CONTROLLER_COMMAND, self._on_command),
            (T.PLANT_TIMING, self._on_timing),
        ):
            self.create_subscription(
                JointState, topic, callback, qos.qos_for_topic(topic), raw=True
            )
        # the plant's end-of-run announcement: the silence after it is the run's end, not a
        # dead sensor (the watchdog says so once, at OK, instead of raising ERROR)
        self.run_complete = False
        self._ended_reported = False
        self.create_subscription(
            DiagnosticArray, T.DIAGNOSTICS, self._on_diagnostics, qos.qos_for_topic(T.DIAGNOSTICS)
        )
        self._eig = JointState(name=list(MONITOR_EIGENVALUE_FIELDS))
        self._mar = JointState(name=list(MONITOR_MARGIN_FIELDS))
        self._last_publish_wall = time.monotonic()
        self.watchdog = self.create_timer(
            0.5, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(
            f'monitor: {self.config.monitor_rate:g} Hz, model: '
            + (
                f'sampled loop {self.config.control_rate:g} Hz d={self.config.control_delay_steps}'
                if self.config.loop_model is None
                else f'full loop {self.config.loop_model}'
            )
            + f', window {self.config.identification_window:g} s'
        )

    def _wait_for_recorder(self, timeout: float = 10.0) -> None:
        """Block until the recorder's subscriptions to the outputs match (or ``timeout`` s)."""
        pubs = (
            (T.DIAGNOSTICS, self.pub_diag),
            (T.MONITOR_EIGENVALUES, self.pub_eig),
            (T.MONITOR_MARGINS, self.pub_mar),
        )
        end = time.monotonic() + timeout
        while True:
            waiting = [
                topic
                for topic, pub in pubs
                if not (
                    any(
                        i.node_name == 'recorder'
                        for i in self.get_subscriptions_info_by_topic(topic)
                    )
                    and pub.get_subscription_count()
                    >= len(self.get_subscriptions_info_by_topic(topic))
                )
            ]
            if not waiting:
                return
            if time.monotonic() > end:
                self.get_logger().warning(
                    f"recorder not matched on {', '.join(waiting)} after {timeout:g} s; "
                    'starting anyway'
                )
                return
            time.sleep(0.005)

    # --- parameters ------------------------------------------------------------------------------
    def _on_change(self, changed: dict) -> None:
        self.values.update(changed)
        renamed = {
            'warn_margin': 'warn_margin',
            'warn_real_part': 'warn_real_part',
            'monitor_persistence': 'persistence',
            'monitor_stale_timeout': 'stale_timeout',
        }
        kw = {
            field: type(getattr(self.config, field))(changed[key])
            for key, field in renamed.items()
            if key in changed
        }
        if not kw:
            return
        # the running monitor and any restart of it (StampedMonitor.reset) take the new thresholds
        self.config = dataclasses.replace(self.config, **kw)
        self.feed.reconfigure(self.config)

    # --- inputs ----------------------------------------------------------------------------------
    # Inputs are taken serialized and read with maglev_ros.io.cdr (fixed layouts at known offsets,
    # every message checked against its layout): three topics at the control rate, and an
    # rclpy JointState object costs ~17 us each to build.
    def _read(self, topic: str, data: bytes) -> tuple[float, int, tuple[float, ...]] | None:
        """``(receive time, stamp ns, values)``, or None for a malformed message (counted)."""
        now = time.monotonic()
        try:
            stamp, _names, values = self._readers[topic].read(data)
        except cdr.CdrError:
            self.malformed[topic] += 1
            self.feed.on_invalid(_HEALTH_NAME[topic], now)
            return None
        return now, stamp, values

    def _on_aero(self, data: bytes) -> None:
        if (msg := self._read(T.AERO_STATE, data)) is not None:
            now, stamp, (speed, wind_speed, lift) = msg
            self._publish(self.feed.on_aero(now, stamp, speed, wind_speed, lift))

    def _on_sensor(self, data: bytes) -> None:
        if (msg := self._read(T.SENSOR_MEASUREMENT, data)) is not None:
            now, stamp, (gap, current, gap_acceleration) = msg
            self._publish(self.feed.on_measurement(now, stamp, gap, current, gap_acceleration))

    def _on_timing(self, data: bytes) -> None:
        try:
            stamp, _names, (delay,) = self._readers[T.PLANT_TIMING].read(data)
        except cdr.CdrError:
            self.malformed[T.PLANT_TIMING] += 1
            return
        self.feed.on_timing(stamp, delay)

    def _on_command(self, data: bytes) -> None:
        if (msg := self._read(T.CONTROLLER_COMMAND, data)) is not None:
            now, _stamp, (voltage,) = msg
            self.feed.on_command(now, voltage)

    # --- outputs ---------------------------------------------------------------------------------
    def _status(self, st: Status) -> DiagnosticStatus:
        values = dict(st.values)
        if st.name.endswith('inputs'):
            for topic, n in self.malformed.items():
                values[f'{topic} malformed'] = str(n)
        out = DiagnosticStatus(
            level=diagnostic_level(st.level),
            name=st.name,
            message=st.message,
            hardware_id='maglev',
        )
        out.values = [KeyValue(key=str(k), value=str(x)) for k, x in values.items()]
        return out

    def _publish(self, updates: list[tuple[int, MonitorReport]]) -> None:
        for ns, rep in updates:
            arr = DiagnosticArray()
            set_stamp(arr, ns)
            arr.status = [self._status(rep.critical), self._status(rep.inputs)]
            self.pub_diag.publish(arr)
            for msg, fields, values, pub in (
                (self._eig, MONITOR_EIGENVALUE_FIELDS, rep.eigenvalues, self.pub_eig),
                (self._mar, MONITOR_MARGIN_FIELDS, rep.margins, self.pub_mar),
            ):
                set_stamp(msg, ns)
                msg.position = [float(values[k]) for k in fields]
                pub.publish(msg)
            self._last_publish_wall = time.monotonic()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        if not self.run_complete and announces_run_complete(msg):
            self.run_complete = True

    def _on_watchdog(self) -> None:
        """No update for > 1 s wall (no measurements arrive): publish the inputs status alone."""
        wall = time.monotonic()
        if wall - self._last_publish_wall < 1.0:
            return
        st = self.feed.input_status(wall)  # a read: the next update's report is unchanged
        if self.run_complete:
            if not self._ended_reported:
                self._ended_reported = True
                arr = DiagnosticArray()
                set_stamp(arr, self.get_clock().now().nanoseconds)
                arr.status = [
                    self._status(
                        st._replace(level=0, message='run complete: inputs ended with the run')
                    )
                ]
                self.pub_diag.publish(arr)
            return
        arr = DiagnosticArray()
        set_stamp(arr, self.get_clock().now().nanoseconds)
        st = st._replace(
            message=st.message + ('; ' if st.level else '') + 'no monitor update for '
            f'{wall - self._last_publish_wall:.1f} s (no measurements: sensor silent or clock '
            'stopped?)',
            level=2,
        )
        arr.status = [self._status(st)]
        self.pub_diag.publish(arr)


def main(args=None) -> int:
    # _common.run_main: Jazzy init/shutdown, ConfigError -> one line and exit status 2, and the
    # lean dispatch loop (~15 us per message instead of ~150 us with SingleThreadedExecutor):
    # the monitor takes three topics at the control rate.
    return run_main(MonitorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
