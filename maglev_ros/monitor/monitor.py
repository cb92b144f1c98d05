"""
The monitor behind one interface (no rclpy import).

The estimators, the prediction, the flags and the input health.

* :class:`Monitor` -- feed messages (``on_measurement / on_command / on_aero``, or chunks with
  :meth:`Monitor.feed_arrays`) and call :meth:`Monitor.update` at the monitor rate;
* :class:`StampedMonitor` -- a :class:`Monitor` driven by message stamps, what the monitor node
  runs;
* :func:`run_offline` -- the same on aligned per-step arrays (``maglev analyze log``, tests);
* :func:`loop_delay_at` / :data:`DELAY_WINDOW` -- the measured command delay the model uses.

The parts: :mod:`~maglev_ros.monitor.config`, :mod:`~maglev_ros.monitor.model_estimate` (1),
:mod:`~maglev_ros.monitor.identification` (2), :mod:`~maglev_ros.monitor.prediction` (3),
:mod:`~maglev_ros.monitor.flags` (4), :mod:`~maglev_ros.monitor.health`. Their public names,
and the levels of :mod:`maglev_ros.diagnostic_levels`, are re-exported here, so that a user of
the monitor needs one import.
"""

from __future__ import annotations

from collections import deque
import math
from typing import NamedTuple

from maglev_ros.diagnostic_levels import ERROR, LEVEL_NAMES, OK, WARN
from maglev_ros.monitor.config import MonitorConfig, RUNTIME_FIELDS
from maglev_ros.monitor.fields import (
    CRITICAL_SPEED_STATUS,
    KIND_CODES,
    MONITOR_EIGENVALUE_FIELDS,
    MONITOR_MARGIN_FIELDS,
)
from maglev_ros.monitor.flags import critical_message, FlagLogic, Status
from maglev_ros.monitor.health import AERO, COMMAND, InputHealth, SENSOR
from maglev_ros.monitor.identification import DataDrivenEstimator, DataEstimate, identify_armax
from maglev_ros.monitor.model_estimate import (
    critical_speeds_cached,
    LiftCoefficientEstimator,
    ModelBasedEstimator,
    ModelEstimate,
    pair_of,
    real_root_of,
)
from maglev_ros.monitor.prediction import CriticalSpeedPredictor, Prediction
from maglev_ros.params import KMH
import numpy as np

__all__ = [
    'MonitorReport',
    'Monitor',
    'StampedMonitor',
    'run_offline',
    'loop_delay_at',
    'DELAY_WINDOW',
    # re-exported from the parts
    'MonitorConfig',
    'RUNTIME_FIELDS',
    'ModelEstimate',
    'ModelBasedEstimator',
    'LiftCoefficientEstimator',
    'critical_speeds_cached',
    'DataEstimate',
    'identify_armax',
    'DataDrivenEstimator',
    'Prediction',
    'CriticalSpeedPredictor',
    'Status',
    'FlagLogic',
    'critical_message',
    'InputHealth',
    'SENSOR',
    'COMMAND',
    'AERO',
    'OK',
    'WARN',
    'ERROR',
    'LEVEL_NAMES',
]


class MonitorReport(NamedTuple):
    """
    One monitor update: statuses and the two channel vectors.

    Channel names: :mod:`maglev_ros.monitor.fields`.
    """

    stamp: float
    critical: Status
    inputs: Status
    eigenvalues: dict
    margins: dict
    model: ModelEstimate | None
    data: DataEstimate
    prediction: Prediction


class Monitor:
    """
    The monitor's logic: feed messages, call :meth:`update` at the monitor rate.

    Parameters
    ----------
    config : MonitorConfig
    health : InputHealth, optional
        Input counts to carry on (a restart of the estimates keeps them); default: new ones.

    """

    def __init__(self, config: MonitorConfig, health: InputHealth | None = None):
        self.config = config
        self.model = ModelBasedEstimator(config)
        self.data = DataDrivenEstimator(
            config.control_rate,
            config.identification_window,
            root_window=config.root_identification_window,
        )
        self.predictor = CriticalSpeedPredictor()
        self.flags = FlagLogic(config.warn_margin, config.warn_real_part, config.persistence)
        if health is None:
            health = InputHealth((SENSOR, COMMAND, AERO), config.stale_timeout)
        self.health = health
        self._aero = (math.nan, math.nan, math.nan)  # speed, wind, lift (latest valid)
        self._sample_speed = math.nan  # speed paired with the latest measurement
        self._currents: list[tuple[float, float, float]] = []
        self._lifts: list[tuple[float, float]] = []
        self.voltage = math.nan
        self.updates = 0

    def on_aero(self, now: float, speed: float, wind_speed: float, lift: float) -> None:
        """Aero state (m/s, m/s, N) received at node time ``now`` (s)."""
        ok = all(math.isfinite(x) for x in (speed, wind_speed, lift))
        self.health.seen(AERO, now, ok)
        if ok:
            self._aero = (speed, wind_speed, lift)

    def on_measurement(
        self,
        now: float,
        gap: float,
        current: float,
        gap_acceleration: float = 0.0,
        aero: tuple[float, float, float] | None = None,
    ) -> None:
        """
        Sensor measurement (m, A, m/s^2) at node time ``now``.

        Paired with ``aero`` = (speed, wind speed, lift) of the same step when given (the node
        matches stamps, :class:`StampedMonitor`), else with the latest aero state. The paired
        aero state is what the estimates use (speed at the next update, lift for the data-driven
        estimate and the C_L fit), so that they do not depend on which topic arrived first.
        """
        ok = all(math.isfinite(x) for x in (gap, current, gap_acceleration))
        self.health.seen(SENSOR, now, ok)
        if not ok:
            return
        self._currents.append((gap, current, gap_acceleration))
        if aero is not None and all(math.isfinite(x) for x in aero):
            speed, wind, lift = aero
        else:
            speed, wind, lift = self._aero
        if math.isfinite(speed):
            self._sample_speed = speed
            self._lifts.append((lift, speed + wind))
            self.data.add(gap, lift, speed, speed + wind)

    def on_command(self, now: float, voltage: float) -> None:
        """Take the controller's command (V) at ``now`` (health only: no estimate needs it)."""
        ok = math.isfinite(voltage)
        self.health.seen(COMMAND, now, ok)
        if ok:
            self.voltage = voltage

    def feed_arrays(
        self,
        now: float,
        gap,
        current,
        speed,
        wind_speed,
        lift,
        voltage=None,
        gap_acceleration=None,
    ) -> None:
        """
        Feed a chunk of aligned per-step samples at once (offline analysis; vectorised).

        Equivalent to calling :meth:`on_aero` then :meth:`on_measurement` (and :meth:`on_command`)
        for each step; ``now`` (s) is the node time of the chunk's last sample.
        """
        gap, current, speed, wind_speed, lift = (
            np.atleast_1d(np.asarray(a, dtype=float))
            for a in (gap, current, speed, wind_speed, lift)
        )
        if gap.size == 0:
            return
        ok_a = np.isfinite(speed) & np.isfinite(wind_speed) & np.isfinite(lift)
        ok_s = np.isfinite(gap) & np.isfinite(current)
        if gap_acceleration is not None:
            ok_s &= np.isfinite(np.atleast_1d(np.asarray(gap_acceleration, dtype=float)))
        for name, ok in ((AERO, ok_a), (SENSOR, ok_s)):
            self.health.seen_many(name, now, ok.size, int(np.count_nonzero(~ok)))
        if voltage is not None:
            voltage = np.atleast_1d(np.asarray(voltage, dtype=float))
            okv = np.isfinite(voltage)
            self.health.seen_many(COMMAND, now, okv.size, int(np.count_nonzero(~okv)))
            if okv.any():
                self.voltage = float(voltage[okv][-1])
        if ok_a.any():
            j = np.flatnonzero(ok_a)[-1]
            self._aero = (float(speed[j]), float(wind_speed[j]), float(lift[j]))
        acc = (
            np.zeros_like(gap)
            if gap_acceleration is None
            else np.atleast_1d(np.asarray(gap_acceleration, float))
        )
        ok_s &= np.isfinite(acc)
        self.model.add_current(self.model.operating_current(gap[ok_s], current[ok_s], acc[ok_s]))
        both = ok_a & ok_s
        if both.any():
            self._sample_speed = float(speed[np.flatnonzero(both)[-1]])
        self.model.add_lift(lift[both], speed[both] + wind_speed[both])
        self.data.add_arrays(gap[both], lift[both], speed[both], speed[both] + wind_speed[both])

    def set_loop_delay(self, delay_steps: float) -> None:
        """Take the loop's measured sample-to-command delay, steps (``/maglev/plant/timing``)."""
        self.model.set_loop_delay(delay_steps)

    def on_invalid(self, topic: str, now: float) -> None:
        """Count a message of input ``topic`` that could not be read as invalid input."""
        self.health.seen(topic, now, valid=False)

    def reconfigure(self, config: MonitorConfig) -> None:
        """
        Take over new thresholds (:data:`~maglev_ros.monitor.config.RUNTIME_FIELDS`).

        The estimates, the flag level and the input counts carry on.

        Raises
        ------
        ValueError
            ``config`` differs in a field that only a new monitor can take.

        """
        _check_runtime_change(self.config, config)
        self.config = config
        self.flags.set_thresholds(config.warn_margin, config.warn_real_part, config.persistence)
        self.health.stale_timeout = config.stale_timeout

    def update(self, now: float, stamp: float | None = None) -> MonitorReport:
        """
        Run the estimators and the flag logic.

        ``now`` (s) is the time the input ages are measured in (the node uses the wall clock);
        ``stamp`` (s, default ``now``) is the report's time (simulated time in the node).
        """
        stamp = now if stamp is None else stamp
        self.updates += 1
        if self._currents:
            arr = np.asarray(self._currents)
            self.model.add_current(self.model.operating_current(arr[:, 0], arr[:, 1], arr[:, 2]))
            self._currents = []
        if self._lifts:
            arr = np.asarray(self._lifts)
            self.model.add_lift(arr[:, 0], arr[:, 1])
            self._lifts = []
        speed = self._sample_speed if math.isfinite(self._sample_speed) else self._aero[0]
        model = self.model.estimate(speed) if math.isfinite(speed) else None
        data = self.data.estimate()
        if data.valid:
            self.predictor.add(data)
        pred = self.predictor.predict(speed if math.isfinite(speed) else None)
        level = self.flags.update(model, data, stamp, speed, pred)
        delay = self.model.loop_delay_steps
        msg = critical_message(level, speed, model, pred, self.flags.reasons, delay)
        eig = self._eigen_fields(model, data)
        mar = self._margin_fields(speed, model, pred, level, delay)
        shown = (
            'data_pair_real',
            'data_pair_damping',
            'model_pair_real',
            'model_real_root',
            'data_real_root',
        )
        values = {k: _fmt(v) for k, v in {**mar, **{k: eig[k] for k in shown}}.items()}
        values['speed_kmh'] = _fmt(speed * KMH)
        for k in (
            'critical_speed_A',
            'critical_speed_B',
            'continuous_critical_speed_A',
            'continuous_critical_speed_B',
            'speed_margin',
            'data_critical_speed',
        ):
            values[k + '_kmh'] = _fmt(mar[k] * KMH)
        values['nearest_kind'] = str(model.nearest_kind) if model is not None else 'None'
        values['loop_delay_steps'] = _fmt(delay)
        values['data_kind'] = str(pred.kind)
        crit = Status(CRITICAL_SPEED_STATUS, level, msg, values)
        return MonitorReport(stamp, crit, self.health.report(now), eig, mar, model, data, pred)

    @staticmethod
    def _eigen_fields(model: ModelEstimate | None, data: DataEstimate) -> dict:
        nan = math.nan
        out = dict.fromkeys(MONITOR_EIGENVALUE_FIELDS, nan)
        if model is not None:
            pr, cp = model.pair(), pair_of(model.continuous_eigenvalues)
            out.update(
                model_pair_real=pr.real,
                model_pair_imag=pr.imag,
                model_real_root=model.real_root(),
                model_spectral_radius=model.spectral_radius,
                model_continuous_pair_real=cp.real,
                model_continuous_pair_imag=cp.imag,
                model_continuous_real_root=real_root_of(model.continuous_eigenvalues),
                model_current=model.current,
            )
        if data.valid:
            out.update(
                data_pair_real=data.pair.real,
                data_pair_real_std=data.pair_real_std,
                data_pair_imag=data.pair.imag,
                data_pair_imag_std=data.pair_imag_std,
                data_pair_damping=data.damping_ratio,
                data_real_root=data.real_root,
                data_real_root_std=data.real_root_std,
            )
        out['data_valid'] = 1.0 if data.valid else 0.0
        return out

    @staticmethod
    def _margin_fields(
        speed: float, model: ModelEstimate | None, pred: Prediction, level: int, loop_delay: float
    ) -> dict:
        nan = math.nan
        out = dict.fromkeys(MONITOR_MARGIN_FIELDS, nan)
        out['speed'] = speed
        if model is not None:
            c = model.critical_speeds
            f = lambda x: nan if x is None else x  # noqa: E731
            out.update(
                critical_speed_A=f(c['A']),
                critical_speed_B=f(c['B']),
                continuous_critical_speed_A=f(c['A_continuous']),
                continuous_critical_speed_B=f(c['B_continuous']),
                speed_margin=model.speed_margin if math.isfinite(model.speed_margin) else nan,
                speed_margin_fraction=(
                    model.speed_margin_fraction
                    if math.isfinite(model.speed_margin_fraction)
                    else nan
                ),
                continuous_speed_margin=(
                    model.continuous_speed_margin
                    if math.isfinite(model.continuous_speed_margin)
                    else nan
                ),
                continuous_speed_margin_fraction=(
                    model.continuous_speed_margin_fraction
                    if math.isfinite(model.continuous_speed_margin_fraction)
                    else nan
                ),
                hopf_margin=model.routh_hurwitz['hopf_margin'],
                static_margin=model.routh_hurwitz['static_margin'],
                lift_coefficient=model.lift_coefficient,
            )
        out.update(
            data_critical_speed=pred.speed,
            data_critical_speed_low=pred.low,
            data_critical_speed_high=pred.high,
            data_critical_kind=KIND_CODES[pred.kind],
            level=float(level),
            loop_delay_steps=loop_delay,
        )
        return out


class StampedMonitor:
    """
    A :class:`Monitor` driven by message stamps: what the monitor node runs.

    Each measurement is paired with the aero state *of the same stamp* (held back until that
    state has arrived), and the monitor updates at the multiples of ``1/monitor_rate`` of the
    stamps, over the samples stamped up to that instant -- exactly as :func:`run_offline` does
    on a log. So the reports depend on the data only, not on which topic arrived first or on
    how far a loaded monitor lags behind: a live run, its replay at any rate and ``maglev
    analyze log`` give the same flags at the same stamps. (A timer on the node clock instead
    saw whichever samples had arrived, and skipped ticks when it fell behind.)

    Parameters
    ----------
    config : MonitorConfig
    pairing_wait : float, s
        How far (in stamps) the newest measurement may run ahead of the oldest one still waiting
        for its aero state. One topic can be held back for a while (seen: the aero state over
        0.5 s of wall time behind the measurements in a loaded live run; a lagging node takes
        its topics late), so this is generous; beyond it the oldest measurements are used with
        the latest aero state (the aero topic is dead: updates then lag by this much, with the
        inputs status at ERROR). Aero stamps that never match (another source on another grid)
        release waiting measurements as soon as a later aero stamp arrives. Nothing here depends
        on wall time.
    pairing_history : int
        Aero states kept for pairing by stamp.

    Notes
    -----
    A stamp earlier than the last one used (a replay restarted with ``--loop``, a clock reset)
    starts a fresh :class:`Monitor`: estimates from before the jump do not carry over. Measurements
    that arrive after such a jump but before the first aero state after it are paired with the
    aero state of their stamp from before the jump, if any (the same values when a log is looped).

    """

    def __init__(
        self, config: MonitorConfig, pairing_wait: float = 10.0, pairing_history: int = 20_000
    ):
        self.config = config
        self.period_ns = int(round(1e9 / config.monitor_rate))
        self.pairing_wait_ns = int(round(pairing_wait * 1e9))
        self.pairing_history = int(pairing_history)
        self.monitor = Monitor(config)
        self.resets = 0
        self._aero_by_stamp: dict[int, tuple[float, float, float]] = {}
        self._aero_order: deque[int] = deque()
        self._latest_aero_ns: int | None = None
        self._pending: deque[tuple[int, float, float, float, float]] = deque()
        self._last_ns: int | None = None
        self._next_tick_ns: int | None = None
        self._timing: deque[tuple[int, float]] = deque()

    def reset(self) -> None:
        """Forget all estimates and pending data (keeps :attr:`config` and the input counts)."""
        self._restart_estimates()
        self._aero_by_stamp.clear()
        self._aero_order.clear()
        self._latest_aero_ns = None
        self._pending.clear()
        self._timing.clear()

    def reconfigure(self, config: MonitorConfig) -> None:
        """Take over new thresholds (:meth:`Monitor.reconfigure`), also for a later restart."""
        self.monitor.reconfigure(config)
        self.config = config

    def _restart_estimates(self) -> None:
        # time went back: new estimators and update grid; the pairing keeps what has arrived
        # (aero states are keyed by stamp and overwritten by the new ones)
        self.monitor = Monitor(self.config, health=self.monitor.health)
        self.resets += 1
        self._last_ns = None
        self._next_tick_ns = None

    def on_aero(
        self, now: float, stamp_ns: int, speed: float, wind_speed: float, lift: float
    ) -> list[tuple[int, MonitorReport]]:
        """
        Aero state stamped ``stamp_ns`` (integer ns) received at node time ``now`` (s).

        Returns the updates that became due (``(stamp_ns, report)``, usually none).
        """
        self.monitor.on_aero(now, speed, wind_speed, lift)
        if not all(math.isfinite(x) for x in (speed, wind_speed, lift)):
            return []
        stamp_ns = int(stamp_ns)
        if stamp_ns not in self._aero_by_stamp:
            self._aero_order.append(stamp_ns)
        self._aero_by_stamp[stamp_ns] = (speed, wind_speed, lift)
        while len(self._aero_order) > self.pairing_history:
            self._aero_by_stamp.pop(self._aero_order.popleft(), None)
        latest = self._latest_aero_ns
        if latest is None or stamp_ns > latest or stamp_ns < latest - self.period_ns:
            self._latest_aero_ns = stamp_ns  # (the last: time went back, e.g. replay --loop)
        return self._release()

    def on_measurement(
        self, now: float, stamp_ns: int, gap: float, current: float, gap_acceleration: float = 0.0
    ) -> list[tuple[int, MonitorReport]]:
        """
        Sensor measurement stamped ``stamp_ns`` received at ``now``.

        Returns the updates that became due (``(stamp_ns, report)``).
        """
        self._pending.append((int(stamp_ns), now, gap, current, gap_acceleration))
        return self._release()

    def on_command(self, now: float, voltage: float) -> None:
        """Take a controller command (health only)."""
        self.monitor.on_command(now, voltage)

    def on_timing(self, stamp_ns: int, delay_steps: float) -> None:
        """
        Take the plant's measured command delay over the period ending at ``stamp_ns`` (steps).

        An update at stamp ``s`` models the loop with the mean delay of the timing messages
        stamped in ``[s - DELAY_WINDOW, s)`` (:func:`loop_delay_at`); the one stamped ``s``
        itself is left out, so that the result does not depend on whether it arrived before
        the measurement that triggers the update.
        """
        if math.isfinite(delay_steps):
            self._timing.append((int(stamp_ns), float(delay_steps)))
            while len(self._timing) > 1000:
                self._timing.popleft()

    def on_invalid(self, topic: str, now: float) -> None:
        """Count a message that could not be read (wrong layout) as invalid input of ``topic``."""
        self.monitor.on_invalid(topic, now)

    def input_status(self, now: float) -> Status:
        """
        Return the inputs status at ``now`` without an update.

        Reads only: the next report is the same whether or not this was asked.
        """
        return self.monitor.health.status(now)

    def _release(self) -> list[tuple[int, MonitorReport]]:
        out: list[tuple[int, MonitorReport]] = []
        latest = self._latest_aero_ns
        pending = self._pending
        while pending and (
            (latest is not None and pending[0][0] <= latest)
            or pending[-1][0] - pending[0][0] > self.pairing_wait_ns
        ):
            stamp_ns, now, gap, current, acc = self._pending.popleft()
            aero = self._aero_by_stamp.get(stamp_ns)
            out.extend(self._sample(stamp_ns, now, gap, current, acc, aero))
        return out

    def _first_edge_after(self, stamp_ns: int) -> int:
        return (stamp_ns // self.period_ns + 1) * self.period_ns

    def _sample(self, stamp_ns, now, gap, current, acc, aero) -> list[tuple[int, MonitorReport]]:
        if self._last_ns is not None and stamp_ns < self._last_ns:
            self._restart_estimates()
        self._last_ns = stamp_ns
        out = []
        if self._next_tick_ns is not None and stamp_ns > self._next_tick_ns:
            # the update due before this sample (after a gap
            # in the data: one, not one per missed period)
            out.append(self._update(now, self._next_tick_ns))
            self._next_tick_ns = -(-stamp_ns // self.period_ns) * self.period_ns
        self.monitor.on_measurement(now, gap, current, acc, aero)
        if self._next_tick_ns is None:
            self._next_tick_ns = self._first_edge_after(stamp_ns)
        elif stamp_ns == self._next_tick_ns:
            out.append(self._update(now, stamp_ns))
            self._next_tick_ns = stamp_ns + self.period_ns
        return out

    def _update(self, now: float, tick_ns: int) -> tuple[int, MonitorReport]:
        if self._timing:
            stamps = np.fromiter((t for t, _ in self._timing), np.int64, len(self._timing))
            delays = np.fromiter((d for _, d in self._timing), float, len(self._timing))
            d = loop_delay_at(tick_ns, stamps, delays)
            if d is not None:
                self.monitor.set_loop_delay(d)
        return tick_ns, self.monitor.update(now, tick_ns * 1e-9)


DELAY_WINDOW = 1.0
"""s of stamps over which the measured command delay is averaged for the model."""


def loop_delay_at(tick_ns: int, stamps_ns: np.ndarray, delays: np.ndarray) -> float | None:
    """
    Mean measured delay (steps) of the timing messages stamped in the window before a tick.

    The window is ``[tick - DELAY_WINDOW, tick)``.

    None when there is none (the model keeps the delay it has).
    """
    lo = tick_ns - int(round(DELAY_WINDOW * 1e9))
    sel = (stamps_ns >= lo) & (stamps_ns < tick_ns)
    return float(np.mean(delays[sel])) if np.any(sel) else None


def run_offline(
    config: MonitorConfig,
    t,
    gap,
    current,
    speed,
    wind_speed,
    lift,
    voltage=None,
    gap_acceleration=None,
    stride: int = 1,
    timing=None,
) -> list[MonitorReport]:
    """
    Re-run the monitor on aligned per-step arrays (a log or synthetic data).

    Updates at the multiples of ``1/config.monitor_rate`` of the stamps ``t`` (s) after the
    first sample, each over the samples stamped up to that instant (as :class:`StampedMonitor`
    in the node), and, like it, only at those with a sample within one period before them or
    on them: after a gap in the data (a realtime loop that stalled, a dead sensor) one update,
    not one per missed period; ``stride`` > 1 keeps only every stride-th report (the
    estimators still update at the monitor rate). ``timing``: ``(stamps_s,
    command_delay_steps)`` of the plant's timing messages (``/maglev/plant/timing``), used as
    the node uses them (:func:`loop_delay_at`).

    Returns
    -------
    list of MonitorReport

    """
    t = np.asarray(t, dtype=float)
    mon = Monitor(config)
    period_ns = int(round(1e9 / config.monitor_rate))
    first = (int(round(t[0] * 1e9)) // period_ns + 1) * period_ns
    edges = np.arange(first, int(round(t[-1] * 1e9)) + 1, period_ns) * 1e-9
    cut = np.searchsorted(t, edges + 1e-9, side='right')
    # StampedMonitor emits edge e when a sample lies in [e - period, e]: the edge that was due
    # when a sample after a gap arrives, or the one a sample lands on
    near = np.searchsorted(t, edges - period_ns * 1e-9 - 1e-9, side='left') < cut
    opt = {'voltage': voltage, 'gap_acceleration': gap_acceleration}
    arrays = [np.asarray(a, dtype=float) for a in (gap, current, speed, wind_speed, lift)]
    opt = {k: (None if v is None else np.asarray(v, dtype=float)) for k, v in opt.items()}
    timing_ns = timing_d = None
    if timing is not None and len(timing[0]):
        timing_ns = np.round(np.asarray(timing[0], dtype=float) * 1e9).astype(np.int64)
        timing_d = np.asarray(timing[1], dtype=float)
    reports = []
    start = 0
    updates = 0
    for edge, stop, due in zip(edges, cut, near):
        if not due:
            continue  # inside a gap in the data: StampedMonitor skips it too
        mon.feed_arrays(
            edge,
            *(a[start:stop] for a in arrays),
            **{k: (None if v is None else v[start:stop]) for k, v in opt.items()},
        )
        start = stop
        if timing_ns is not None:
            d = loop_delay_at(int(round(edge * 1e9)), timing_ns, timing_d)
            if d is not None:
                mon.set_loop_delay(d)
        rep = mon.update(edge)
        if updates % stride == 0:
            reports.append(rep)
        updates += 1
    return reports


def _fmt(x: float) -> str:
    return 'nan' if x is None or not math.isfinite(x) else f'{x:.6g}'


def _check_runtime_change(old: MonitorConfig, new: MonitorConfig) -> None:
    changed = [
        f
        for f in old.__dataclass_fields__
        if f not in RUNTIME_FIELDS and getattr(old, f) != getattr(new, f)
    ]
    if changed:
        raise ValueError(
            f'a running monitor cannot change {", ".join(changed)}: '
            f'only {", ".join(RUNTIME_FIELDS)}'
        )
