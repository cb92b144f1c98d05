"""
The monitor's model of the loop that runs: the plant's *measured* command delay (no ROS).

``/maglev/plant/timing`` carries the mean delay (steps) from each sample to the step its command
acts in; the monitor averages the messages stamped in the last ``DELAY_WINDOW`` before an update
(the update's own stamp left out) and models the loop with that delay
(:meth:`ModelBasedEstimator.set_loop_delay`). Checked here: the window, that the configured
delay changes nothing (bit for bit), the critical speeds for a delay of 1 and 1.3 steps, the
realtime start at the designed delay, and that the stamp-driven monitor equals ``run_offline``
whichever way the timing messages arrive. Wall time ~3 s.
"""

from __future__ import annotations

import math
import struct

from helpers.synthetic_loop import constant_profile, monitor_offline, simulate
from maglev_ros import params
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.monitor import (
    DELAY_WINDOW,
    ERROR,
    loop_delay_at,
    ModelBasedEstimator,
    Monitor,
    MonitorConfig,
    OK,
    StampedMonitor,
)
from maglev_ros.testbed import control
from maglev_ros.testbed.control import LoopModel
import numpy as np
import pytest

KMH = 3.6
P = MaglevParams(lift_coefficient=-0.03)  # ka = 50, the README's table
V_A_LOCKSTEP = 668.66  # km/h, 1 kHz, d = 0
V_A_ONE_STEP = 548.14  # km/h, 1 kHz, d = 1
S = 1_000_000_000  # ns per s


def _config(model: str, control_delay_steps: int = 0, **extra) -> MonitorConfig:
    """
    Return a monitor config of the given model.

    ``sampled``: rate and delay only (MonitorConfig's default); ``loop``: monitor_model=loop, the
    default of the parameter table (control.LoopModel of the config).
    """
    values = params.defaults()
    values.update(
        lift_coefficient=-0.03,
        control_delay_steps=control_delay_steps,
        monitor_model=model,
        **extra,
    )
    cfg = MonitorConfig.from_mapping(values)
    assert (cfg.loop_model is None) == (model == 'sampled')
    return cfg


def _i0(speed_kmh: float) -> float:
    return float(control.equilibrium(P, speed_kmh / KMH).current)


def _estimate(est: ModelBasedEstimator, speed_kmh: float = 500.0):
    est.add_current(_i0(speed_kmh))
    return est.estimate(speed_kmh / KMH)


def _bits(x):
    """Bit-exact fingerprint of an estimate / report (floats by their IEEE bytes, NaN included)."""
    if isinstance(x, tuple) and hasattr(x, '_fields'):
        return tuple((f, _bits(getattr(x, f))) for f in x._fields)
    if isinstance(x, dict):
        return tuple(sorted((str(k), _bits(v)) for k, v in x.items()))
    if isinstance(x, (list, tuple)):
        return tuple(_bits(v) for v in x)
    if isinstance(x, np.ndarray):
        return (x.dtype.str, x.shape, x.tobytes())
    if isinstance(x, (float, np.floating)):
        return struct.pack('<d', float(x))
    if isinstance(x, complex):
        return struct.pack('<dd', x.real, x.imag)
    return x


# --- loop_delay_at -------------------------------------------------------------------------------


def test_loop_delay_window_is_the_last_second_before_the_tick():
    assert DELAY_WINDOW == 1.0
    stamps = np.array([0.9, 1.0, 1.5, 1.95, 2.0, 2.1]) * S
    stamps = np.round(stamps).astype(np.int64)
    delays = np.array([7.0, 1.0, 2.0, 3.0, 11.0, 13.0])
    # [1.0 s, 2.0 s): 1.0 (the window's start, included), 1.5, 1.95; 0.9 is older, the tick's
    # own message (2.0) and later ones are left out
    assert loop_delay_at(2 * S, stamps, delays) == pytest.approx(2.0, rel=0, abs=0)
    assert loop_delay_at(2 * S + 1, stamps, delays) == (2.0 + 3.0 + 11.0) / 3  # 2.0 now in
    assert loop_delay_at(2 * S - 1, stamps, delays) == 2.0  # 1.95 ns-exact at the edge
    assert loop_delay_at(1 * S + 1, stamps, delays) == 4.0  # [0.9, 1.0]: 7 and 1
    assert loop_delay_at(1 * S, stamps, delays) == 7.0  # 1.0 is the tick's own
    assert loop_delay_at(int(0.9 * S), stamps, delays) is None  # nothing before it
    assert loop_delay_at(int(3.2 * S), stamps, delays) is None  # all older than 1 s
    empty = np.array([], dtype=np.int64)
    assert loop_delay_at(2 * S, empty, np.array([])) is None


# --- the configured delay changes nothing --------------------------------------------------------


@pytest.mark.parametrize('model', ['sampled', 'loop'])
@pytest.mark.parametrize('cds', [0, 1])
def test_configured_delay_gives_the_estimate_bit_for_bit(model, cds):
    cfg = _config(model, cds)
    never = _estimate(ModelBasedEstimator(cfg))
    same = ModelBasedEstimator(cfg)
    same.set_loop_delay(float(cds))
    detour = ModelBasedEstimator(cfg)
    detour.set_loop_delay(cds + 1.0)  # another loop for a while, then the configured one again
    assert _estimate(detour, 500.0).critical_speeds['A'] != never.critical_speeds['A']
    detour = ModelBasedEstimator(cfg)
    detour.set_loop_delay(cds + 1.0)
    detour.set_loop_delay(cds)
    for est in (same, detour):
        assert est.loop_delay_steps == cds
        assert _bits(_estimate(est)) == _bits(never)
    assert never.critical_speeds['A'] * KMH == pytest.approx(
        V_A_LOCKSTEP if cds == 0 else V_A_ONE_STEP, abs=0.05
    )


@pytest.fixture(scope='module')
def log_520():
    """3.5 s at 520 km/h, gusts, ideal sensors, the 1 kHz loop with one step of delay."""
    return simulate(P, 3.5, constant_profile(520 / KMH), delay_steps=1, seed=5)


def _feed_and_update(mon: Monitor, log, t_edge: float, start: int, stop: int):
    mon.feed_arrays(
        t_edge,
        log.gap_meas[start:stop],
        log.current_meas[start:stop],
        log.speed[start:stop],
        log.wind_speed[start:stop],
        log.lift[start:stop],
        log.voltage[start:stop],
        log.accel_meas[start:stop],
    )
    return mon.update(t_edge)


@pytest.mark.parametrize('model', ['sampled', 'loop'])
@pytest.mark.parametrize('cds', [0, 1])
def test_monitor_given_its_configured_delay_reports_bit_for_bit(log_520, model, cds):
    """Every update (eigenvalues, margins incl. loop_delay_steps, statuses, message)."""
    cfg = _config(model, cds)
    never, same, detour = Monitor(cfg), Monitor(cfg), Monitor(cfg)
    for i in range(1, 26):
        start, stop = (0 if i == 1 else (i - 1) * 100 + 1), i * 100 + 1  # t in (t_{i-1}, t_i]
        same.set_loop_delay(float(cds))
        detour.set_loop_delay(cds + 0.37)
        detour.set_loop_delay(cds)
        reps = [_feed_and_update(m, log_520, i / 10, start, stop) for m in (never, same, detour)]
        assert reps[0].margins['loop_delay_steps'] == cds
        assert _bits(reps[1]) == _bits(reps[0]), f'update {i}'
        assert _bits(reps[2]) == _bits(reps[0]), f'update {i}'


# --- the measured delay sets the model -----------------------------------------------------------


@pytest.mark.parametrize('model', ['sampled', 'loop'])
def test_one_step_of_measured_delay_gives_548_km_h(log_520, model):
    cfg = _config(model)
    est = ModelBasedEstimator(cfg)
    assert _estimate(est).critical_speeds['A'] * KMH == pytest.approx(V_A_LOCKSTEP, abs=0.05)
    est.set_loop_delay(1.0)
    got = _estimate(est)
    assert est.loop_delay_steps == 1.0
    assert got.critical_speeds['A'] * KMH == pytest.approx(548.1, abs=0.1)
    # the same through the Monitor, in its published margins
    mon = Monitor(cfg)
    mon.set_loop_delay(1.0)
    rep = _feed_and_update(mon, log_520, 0.1, 0, 101)
    assert rep.margins['critical_speed_A'] * KMH == pytest.approx(548.1, abs=0.1)
    assert rep.margins['loop_delay_steps'] == 1.0
    assert '(loop delay 1.00 steps)' in rep.critical.message


@pytest.mark.parametrize('model', ['sampled', 'loop'])
def test_fractional_delay_is_the_loop_model_with_that_delay(model):
    ref = LoopModel.with_delay(1.3e-3)
    assert (ref.delay_steps, round(ref.delay_fraction, 12)) == (1, 0.3)
    v_ref = ref.critical_speeds(P).A.speed
    est = ModelBasedEstimator(_config(model))
    est.set_loop_delay(1.3)
    got = _estimate(est, 480.0)
    assert est.loop_delay_steps == 1.3
    assert got.critical_speeds['A'] == pytest.approx(v_ref, rel=1e-9)
    assert v_ref * KMH == pytest.approx(506.70, abs=0.05)  # between d = 1 and d = 2
    pair = complex(ref.suspension_pair(P, current=_i0(480.0)))
    assert got.pair() == pytest.approx(pair, rel=1e-9)
    # rounded to 0.01 step: 1.304 is the same loop, 1.31 another one
    est.set_loop_delay(1.304)
    assert est.loop_delay_steps == 1.3
    assert _estimate(est, 480.0).critical_speeds['A'] == got.critical_speeds['A']
    est.set_loop_delay(1.31)
    assert _estimate(est, 480.0).critical_speeds['A'] < got.critical_speeds['A']


@pytest.mark.parametrize('model', ['sampled', 'loop'])
def test_realtime_config_starts_at_the_designed_delay(log_520, model):
    rt = _config(model, clock_mode='realtime')
    assert rt.realtime and rt.designed_delay_steps == 1
    assert _config(model, 1, clock_mode='realtime').designed_delay_steps == 2
    lock = _config(model)
    assert not lock.realtime and lock.designed_delay_steps == 0
    est = ModelBasedEstimator(rt)
    assert est.loop_delay_steps == 1.0
    assert _estimate(est).critical_speeds['A'] * KMH == pytest.approx(548.1, abs=0.1)
    # the node's monitor, before any timing message: the first update already models d = 1
    for cfg, v_a, d in ((rt, 548.1, 1.0), (lock, 668.66, 0.0)):
        feed = StampedMonitor(cfg)
        reps = _deliver_stamped(feed, log_520, None, upto=0.25)
        assert len(reps) == 2
        for _, rep in reps:
            assert rep.margins['loop_delay_steps'] == d
            assert rep.margins['critical_speed_A'] * KMH == pytest.approx(v_a, abs=0.1)


# --- live (stamp-driven, any arrival order) == offline, with timing ------------------------------


def _timing_series(t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a timing message every 0.1 s of stamps (as the plant).

    The delay wanders 1.0..1.3 steps, and one period of 2.6 (a stall), so that the window mean
    changes from update to update.
    """
    ns = np.arange(1, int(round(t_end * 10)) + 1, dtype=np.int64) * (S // 10)
    d = 1.0 + 0.05 * (np.arange(len(ns)) % 7)
    d[17] = 2.6
    return ns, d


def _deliver_stamped(
    feed: StampedMonitor, log, timing, upto: float | None = None, timing_lag_steps: int = 0
):
    """
    Deliver, per step, aero state, command, measurement, and the timing messages.

    The timing message stamped at step k is delivered ``timing_lag_steps`` after it (negative:
    before that step's aero state and measurement).
    """
    stamps = np.round(log.t * S).astype(np.int64)
    n = len(stamps) if upto is None else int(np.searchsorted(log.t, upto, side='right'))
    by_step: dict[int, list[tuple[int, float]]] = {}
    if timing is not None:
        for ns, d in zip(*timing):
            k = int(round(ns * 1e-9 * log.control_rate)) + timing_lag_steps
            by_step.setdefault(k, []).append((int(ns), float(d)))
    out = []
    for k in range(n):
        now = k * 1e-3
        if timing_lag_steps < 0:
            for ns, d in by_step.pop(k, ()):
                feed.on_timing(ns, d)
        out += feed.on_aero(now, stamps[k], log.speed[k], log.wind_speed[k], log.lift[k])
        feed.on_command(now, log.voltage[k])
        out += feed.on_measurement(
            now, stamps[k], log.gap_meas[k], log.current_meas[k], log.accel_meas[k]
        )
        if timing_lag_steps >= 0:
            for ns, d in by_step.pop(k, ()):
                feed.on_timing(ns, d)
    return out


def _same(x: float, y: float) -> bool:
    return (math.isnan(x) and math.isnan(y)) or y == pytest.approx(x, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('model', ['sampled', 'loop'])
def test_stamped_monitor_with_timing_equals_offline_in_either_arrival_order(log_520, model):
    cfg = _config(model, clock_mode='realtime')
    timing = _timing_series(log_520.t[-1])
    offline = monitor_offline(cfg, log_520, timing=(timing[0] * 1e-9, timing[1]))
    delays = [r.margins['loop_delay_steps'] for r in offline]
    # the window mean of the series above, 0.01 step: the model changed often, and so did the flag
    assert delays[0] == 1.0 and len(set(delays)) >= 8 and max(delays) > 1.2
    assert {r.critical.level for r in offline} >= {OK, ERROR}
    assert max(r.margins['critical_speed_A'] for r in offline) * KMH > 530
    assert min(r.margins['critical_speed_A'] for r in offline) * KMH < 515
    for lag in (-3, 50):  # timing 3 steps before its stamp's measurement / 50 steps after it
        live = _deliver_stamped(StampedMonitor(cfg), log_520, timing, timing_lag_steps=lag)
        assert len(offline) - 1 <= len(live) <= len(offline)
        for (ns, rep), ref in zip(live, offline):
            at = f'lag {lag}, update at {ref.stamp:.1f} s'
            assert ns == round(ref.stamp * S), at
            assert rep.margins['loop_delay_steps'] == ref.margins['loop_delay_steps'], at
            assert rep.critical.level == ref.critical.level, at
            assert rep.critical.message == ref.critical.message, at
            for key, x in ref.margins.items():
                assert _same(x, rep.margins[key]), f'{at}: margins {key}'
            for key, x in ref.eigenvalues.items():
                assert _same(x, rep.eigenvalues[key]), f'{at}: eigenvalues {key}'
