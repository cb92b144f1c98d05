"""
Unit tests of the monitor's estimation code on synthetic data (no ROS). Wall time ~15-30 s.

The synthetic runs (``tests/helpers/synthetic_loop.py``) are the testbed's lockstep loop in one
process -- the nodes' own aero, plant, sensor and controller code, equal to a graph run bit for
bit (``tests/test_synthetic_loop.py``). With ideal sensors it is the nonlinear plant under the
sampled control law at 1 kHz with seeded Dryden gusts -- the loop of docs/model.md section 7 --
so its analytic eigenvalues are :mod:`maglev_ros.model.sampled`'s.
"""

from __future__ import annotations

import dataclasses
import math

from helpers.synthetic_loop import (
    constant_profile,
    monitor_offline,
    ramp_profile,
    realistic_loop_eigenvalues,
    simulate,
)
from maglev_ros.model import sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.fields import (
    CRITICAL_SPEED_STATUS,
    INPUTS_STATUS,
    MONITOR_EIGENVALUE_FIELDS,
    MONITOR_MARGIN_FIELDS,
)
from maglev_ros.monitor.health import InputHealth
from maglev_ros.monitor.monitor import (
    critical_message,
    critical_speeds_cached,
    DataEstimate,
    ERROR,
    FlagLogic,
    identify_armax,
    ModelEstimate,
    Monitor,
    MonitorConfig,
    OK,
    Prediction,
    run_offline,
    StampedMonitor,
    WARN,
)
import numpy as np
import pytest
from scipy import signal

KMH = 3.6
P_A = MaglevParams(lift_coefficient=-0.03)  # upward lift: critical state A
P_B = MaglevParams(lift_coefficient=0.03)  # downward lift: critical state B
V_A_EFF = 668.659 / KMH  # sampled 1 kHz, d = 0 (docs/model.md section 7)
V_B = 1868.443 / KMH


def _run(p, log, **cfg):
    config = MonitorConfig(params=p, **cfg)
    return monitor_offline(config, log)


def _analytic_pair(p, speed):
    s = sampled.s_plane(sampled.sampled_eigenvalues(p, speed, 1000.0, 0), 1000.0)
    return s[np.argmax(s.imag)]


def _analytic_root(p, speed):
    s = sampled.s_plane(sampled.sampled_eigenvalues(p, speed, 1000.0, 0), 1000.0)
    return s[np.abs(s.imag) < 1e-9].real.max()


@pytest.fixture(scope='module')
def ramp_a():
    """Ramp 0.70 -> 1.05 v_A,eff at 10 km/h/s, ideal sensors, gusts 1 m/s rms."""
    dur = 0.35 * V_A_EFF / (10 / KMH)
    log = simulate(P_A, dur, ramp_profile(0.70 * V_A_EFF, 10 / KMH), seed=3)
    return log, _run(P_A, log)


@pytest.fixture(scope='module')
def ramp_b():
    """Ramp 0.70 -> 1.05 v_B at 20 km/h/s, ideal sensors, gusts 1 m/s rms."""
    dur = 0.35 * V_B / (20 / KMH)
    log = simulate(P_B, dur, ramp_profile(0.70 * V_B, 20 / KMH), seed=4)
    return log, _run(P_B, log)


def _first(reports, level):
    for r in reports:
        if r.critical.level >= level:
            return r.margins['speed']
    return math.nan


def _report_at(reports, speed):
    return min(reports, key=lambda r: abs(r.margins['speed'] - speed))


# --- 1. model-based ----------------------------------------------------------------------------


def test_critical_speeds_cached_equal_sampled_analysis():
    c = critical_speeds_cached(P_A, 1000.0, 0)
    assert c['A'] * KMH == pytest.approx(668.66, abs=0.05)
    assert c['A_continuous'] * KMH == pytest.approx(721.7, abs=0.05)
    assert c['B'] is None
    d1 = critical_speeds_cached(P_A, 1000.0, 1)
    assert d1['A'] * KMH == pytest.approx(548.14, abs=0.5)
    cb = critical_speeds_cached(P_B, 1000.0, 0)
    assert cb['B'] * KMH == pytest.approx(1868.44, abs=0.05) and cb['A'] is None


def test_model_based_settled_constant_speed_matches_sampled_within_1e3():
    """
    Settled constant-speed run: eigenvalues at the measured operating point.

    Ideal sensors, no gusts, 20 um start offset: eigenvalues of the model at the filtered measured
    operating point equal the sampled analysis within 1e-3 relative.
    """
    v = 300 / KMH
    log = simulate(P_A, 60.0, constant_profile(v), gust_intensity=0.0, initial_gap_offset=2e-5)
    rep = _run(P_A, log)[-1]
    want = sampled.s_plane(sampled.sampled_eigenvalues(P_A, v, 1000.0, 0), 1000.0)
    got = rep.model.sampled_eigenvalues
    for w in want:
        assert np.min(np.abs(got - w)) / abs(w) < 1e-3
    # docs/model.md section 7: the 1 kHz pair at 300 km/h
    assert rep.eigenvalues['model_pair_real'] == pytest.approx(-0.180, abs=0.002)
    assert rep.eigenvalues['model_continuous_pair_real'] == pytest.approx(-0.216, abs=0.002)
    assert rep.margins['critical_speed_A'] * KMH == pytest.approx(668.66, abs=0.05)
    assert rep.margins['speed_margin'] * KMH == pytest.approx(368.66, abs=0.1)
    assert rep.margins['continuous_speed_margin_fraction'] == pytest.approx(
        (721.7 - 300) / 721.7, abs=1e-3
    )
    assert rep.critical.level == OK and rep.critical.name == CRITICAL_SPEED_STATUS


def test_model_based_current_filter_lag_along_ramp(ramp_a):
    """
    Along the 10 km/h/s ramp with gusts (tau = 50 ms): the estimate's lag.

    Measured median |dRe| ~1e-3 1/s, p90 ~2.6e-3 (the lag alone, without gusts: 2.8e-4 1/s; 2.8e-3
    at tau = 0.5 s, 1.1e-2 at 2 s).
    """
    log, reports = ramp_a
    errs = np.abs(
        [
            r.eigenvalues['model_pair_real'] - _analytic_pair(P_A, r.margins['speed']).real
            for r in reports[20:]
            if r.margins['speed'] < V_A_EFF
        ]
    )
    assert np.median(errs) < 2e-3
    assert np.quantile(errs, 0.9) < 5e-3


def test_model_based_realistic_sensors_constant_speed():
    """
    Realistic sensors (noise, quantisation, latency): model-based estimate.

    Operating point within 1e-3 relative of the analytic one; the eigenvalues are those of the
    sampled model (it does not know the estimator and latency -- the data-driven estimate does).
    """
    v = 300 / KMH
    log = simulate(
        P_A,
        30.0,
        constant_profile(v),
        gust_intensity=0.0,
        initial_gap_offset=1e-4,
        sensor_mode='realistic',
    )
    rep = _run(P_A, log)[-1]
    from maglev_ros.model.physics import equilibrium

    assert rep.model.current == pytest.approx(float(equilibrium(P_A, v).current), rel=1e-3)
    want = _analytic_pair(P_A, v)
    assert abs(rep.model.pair() - want) / abs(want) < 2e-3


def test_lift_coefficient_least_squares_estimate():
    log = simulate(P_A, 6.0, ramp_profile(400 / KMH, 20 / KMH), seed=7)
    reps = _run(
        P_A.with_(lift_coefficient=0.5), log, estimate_lift_coefficient=True
    )  # given C_L ignored
    assert reps[-1].margins['lift_coefficient'] == pytest.approx(-0.03, rel=1e-3)
    assert reps[-1].margins['critical_speed_A'] * KMH == pytest.approx(668.66, abs=0.5)


# --- 2. data-driven ----------------------------------------------------------------------------


def test_identify_armax_recovers_known_poles():
    fs = 25.0
    s_true = np.array([-0.1 + 6.3j, -0.1 - 6.3j, -4.5])
    a = np.real(np.poly(np.exp(s_true / fs)))
    rng = np.random.default_rng(0)
    u = signal.lfilter([1.0], [1.0, -0.9], rng.standard_normal(4000))
    y = signal.lfilter([0.5, 0.2, 0.1], a, u) + 1e-3 * rng.standard_normal(4000)
    s, cov, _, fit = identify_armax(np.cumsum(y), np.cumsum(u), fs)  # it differences its inputs
    pair = s[np.argmax(s.imag)]
    assert pair.real == pytest.approx(-0.1, abs=0.01) and pair.imag == pytest.approx(6.3, rel=2e-3)
    assert fit > 0.99
    with pytest.raises(ValueError, match='no excitation'):
        identify_armax(np.ones(100), np.ones(100), fs)


def test_data_driven_pair_along_ramp_a(ramp_a, capsys):
    """
    Identified pair vs the sampled analytic pair at the window's speed, ramp 0.70-1.05 v_A,eff.

    Measured (seed 3): median |dRe| ~0.002 1/s, p90 ~0.005 1/s; frequency median ~0.05 %,
    p90 ~0.2 %. Goals: 0.05 1/s and 2 %.
    """
    log, reports = ramp_a
    valid = [r for r in reports if r.data.valid and r.data.speed < V_A_EFF]
    assert len(valid) > 100
    d_re = np.array(
        [abs(r.data.pair.real - _analytic_pair(P_A, r.data.speed).real) for r in valid]
    )
    d_f = np.array(
        [abs(r.data.pair.imag / _analytic_pair(P_A, r.data.speed).imag - 1) for r in valid]
    )
    with capsys.disabled():
        print(
            f'\n[data-driven A] |dRe| median {np.median(d_re):.4f} p90 '
            f'{np.quantile(d_re, 0.9):.4f} 1/s; |df/f| median {100 * np.median(d_f):.3f} % p90 '
            f'{100 * np.quantile(d_f, 0.9):.3f} %'
        )
    assert np.median(d_re) <= 0.01 and np.quantile(d_re, 0.9) <= 0.05
    assert np.median(d_f) <= 0.005 and np.quantile(d_f, 0.9) <= 0.02
    # the stated uncertainty is not absurd: most errors within 4 sigma
    z = d_re / np.array([r.data.pair_real_std for r in valid])
    assert np.mean(z < 4.0) > 0.6
    # damping ratio consistent with the pair
    r = valid[-1]
    assert r.data.damping_ratio == pytest.approx(-r.data.pair.real / abs(r.data.pair), rel=1e-9)


def test_data_only_prediction_of_v_a_eff_at_90_percent(ramp_a, capsys):
    log, reports = ramp_a
    r = _report_at(reports, 0.9 * V_A_EFF)
    pred = r.prediction
    err = pred.speed / V_A_EFF - 1.0
    with capsys.disabled():
        print(
            f'\n[prediction A at 0.9 v_A,eff] {pred.speed * KMH:.1f} km/h [{pred.low * KMH:.1f}, '
            f'{pred.high * KMH:.1f}] vs {V_A_EFF * KMH:.1f}: {100 * err:+.2f} %'
        )
    assert pred.kind == 'A'
    assert abs(err) <= 0.03
    assert pred.low <= pred.speed <= pred.high


def test_data_driven_real_root_and_prediction_b(ramp_b, capsys):
    # the real root is identified over the window's latest root_window (4 s), at that part's speed
    log, reports = ramp_b
    valid = [r for r in reports if r.data.valid and 0.75 * V_B < r.data.root_speed < 0.97 * V_B]
    d = np.array([r.data.real_root - _analytic_root(P_B, r.data.root_speed) for r in valid])
    v = np.array([r.data.root_speed for r in valid]) / V_B
    upto = v <= 0.9  # what the prediction at 0.9 v_B fits
    tilt = np.polyfit(v[upto], d[upto], 1)[0] * 0.1  # error drift along the ramp, 1/s per 0.1 v_B
    r = _report_at(reports, 0.9 * V_B)
    err = r.prediction.speed / V_B - 1.0
    with capsys.disabled():
        print(
            f'\n[data-driven B] real root |d| median {np.median(np.abs(d)):.3f} p90 '
            f'{np.quantile(np.abs(d), 0.9):.3f} 1/s, drift {tilt:+.3f} 1/s per 0.1 v_B; '
            f'prediction at 0.9 v_B {r.prediction.speed * KMH:.0f} km/h ({100 * err:+.2f} %)'
        )
    # measured (seed 4): median 0.042, p90 0.141, drift +0.046 (over 8 s windows: 0.050, 0.142,
    # -0.060); across seeds the drift is what moved the prediction (docs/monitor.md, section 3)
    assert np.median(np.abs(d)) < 0.06 and np.quantile(np.abs(d), 0.9) < 0.2
    assert r.prediction.kind == 'B'
    assert abs(err) <= 0.03


@pytest.mark.parametrize('seed', [0, 1, 2, 3, 5])
def test_data_only_v_b_prediction_within_3_percent(seed):
    """
    Data-only v_B at 0.9 v_B within 3 % on more seeds (seed 4 is the fixture's, above).

    Measured: seeds 0-11 -0.73, -0.82, +0.84, -2.97, -1.03, +0.60, +0.15, -0.28, -0.28, +1.81,
    +0.37, +1.19 %; with the real root over the whole 8 s window they were -1.46, +4.73, +7.73,
    -4.45, +0.98, -1.13, -1.39, +16.42, -5.49, -1.76, +0.21, -0.86 % (docs/monitor.md).
    """
    dur = 0.35 * V_B / (20 / KMH)
    log = simulate(P_B, dur, ramp_profile(0.70 * V_B, 20 / KMH), seed=seed)
    reports = _run(P_B, log)
    r = _report_at(reports, 0.9 * V_B)
    err = r.prediction.speed / V_B - 1.0
    print(f'seed {seed}: {r.prediction.speed * KMH:.1f} km/h ({100 * err:+.2f} %)')
    assert r.prediction.kind == 'B'
    assert abs(err) <= 0.03


# --- flags on the synthetic ramps ---------------------------------------------------------------


def test_flags_along_ramp_a(ramp_a):
    _, reports = ramp_a
    warn, err = _first(reports, WARN) / V_A_EFF, _first(reports, ERROR) / V_A_EFF
    assert 0.80 <= warn <= 0.95
    assert 0.99 <= err <= 1.03
    first = next(r for r in reports if r.critical.level == WARN)
    assert first.critical.message.startswith('approaching ')


def test_flags_along_ramp_b(ramp_b):
    _, reports = ramp_b
    warn, err = _first(reports, WARN) / V_B, _first(reports, ERROR) / V_B
    assert 0.80 <= warn <= 0.95
    assert 0.99 <= err <= 1.03


def test_realistic_sensors_warn_before_the_loop_goes_unstable():
    """
    Realistic sensors: the data-driven trend raises WARN before the loop's critical speed.

    Realistic sensors (noise, quantisation, 1-step latency, the controller's estimated gap rate):
    the loop's true v_A drops to 548.1 km/h (control.LoopModel), which the monitor's sampled model
    (668.7 km/h) does not know; the data-driven trend must raise WARN before the loop's critical
    speed (measured: at 0.879 of it, 482 km/h, seed 3).
    """
    from scipy.optimize import brentq

    v_real = brentq(lambda v: realistic_loop_eigenvalues(P_A, v)[0].real, 300 / KMH, 650 / KMH)
    assert 500 < v_real * KMH < 550
    log = simulate(P_A, 22.0, ramp_profile(340 / KMH, 10 / KMH), seed=3, sensor_mode='realistic')
    reports = _run(P_A, log)
    warn = _first(reports, WARN)
    assert warn < 0.97 * v_real
    assert reports[-1].margins['critical_speed_A'] * KMH == pytest.approx(
        668.66, abs=0.05
    )  # model unaware


# --- flag logic (pure) --------------------------------------------------------------------------


def _model(margin_fraction, v_crit=668.66 / KMH, kind='A'):
    speed = v_crit * (1 - margin_fraction)
    crit = {'A': v_crit, 'B': None, 'A_continuous': 721.7 / KMH, 'B_continuous': None}
    return ModelEstimate(
        17.0,
        -0.03,
        np.array([-0.1 + 6j, -0.1 - 6j, -4.0]),
        0.999,
        np.zeros(3),
        {},
        crit,
        kind,
        v_crit - speed,
        margin_fraction,
        kind,
        0.0,
        0.1,
    )


def _data(re, sd=0.005, valid=True):
    return DataEstimate(
        valid, np.zeros(3), complex(re, 6.3), sd, 0.01, 0.02, -4.8, 0.01, 100.0, 1e4, 200, 0.99
    )


def test_flag_persistence_and_hysteresis():
    f = FlagLogic(warn_margin=0.10, warn_real_part=-0.05, persistence=3)
    assert [f.update(_model(0.09), None) for _ in range(3)] == [OK, OK, WARN]
    # in the hysteresis band (10 % .. 11 %) the WARN stays
    assert [f.update(_model(0.105), None) for _ in range(5)] == [WARN] * 5
    # a single good update does not clear it; three do
    assert [f.update(_model(0.2), None) for _ in range(3)] == [WARN, WARN, OK]
    # an isolated spike never raises
    f2 = FlagLogic(persistence=3)
    assert [f2.update(_model(m), None) for m in (0.2, -0.01, 0.2, -0.01, 0.2)] == [OK] * 5


def test_flag_error_conditions_and_messages():
    f = FlagLogic(persistence=2)
    f.update(_model(-0.01), None, 1.0, 670 / KMH)
    assert f.update(_model(-0.01), None, 2.0, 675 / KMH) == ERROR
    assert f.first[ERROR] == (2.0, 675 / KMH) and f.first[WARN] == (2.0, 675 / KMH)
    g = FlagLogic(persistence=1)
    assert g.update(_model(0.5), _data(0.03, sd=0.005)) == ERROR  # confidently in the RHP
    h = FlagLogic(persistence=1)
    assert h.update(_model(0.5), _data(0.03, sd=0.02)) == WARN  # RHP not confident: only WARN
    k = FlagLogic(persistence=1)
    assert k.update(_model(0.5), _data(-0.2)) == OK
    trend = Prediction('A', 700 / KMH, 690 / KMH, 710 / KMH, 1e-4, -0.04, 0.005)
    assert k.update(_model(0.5), _data(-0.2), pred=trend) == WARN  # the trend at this speed
    m = _model(0.052, v_crit=730.8 / KMH)
    msg = critical_message(
        WARN, 692.8 / KMH, m, Prediction(None, math.nan, math.nan, math.nan, math.nan), []
    )
    assert msg == 'approaching critical speed A: 38 km/h (5.2 %) to go'
    past = _model(-0.01)
    assert critical_message(ERROR, 0.0, past, trend, []).startswith(
        'past critical speed A (668.7 km/h) by 6.7 km/h'
    )


# --- bad inputs ---------------------------------------------------------------------------------


def test_monitor_inputs_nan_inf_missing_and_stale():
    mon = Monitor(MonitorConfig(params=P_A))
    rep = mon.update(0.0)  # nothing received yet
    assert rep.inputs.name == INPUTS_STATUS and rep.inputs.level == ERROR
    assert 'no valid data on sensor' in rep.inputs.message
    assert rep.critical.level == OK and rep.critical.message == 'no model estimate yet'
    for k in range(100):
        t = k * 1e-3
        mon.on_aero(t, 100.0, 10.7, -4000.0)
        mon.on_measurement(t, 0.01, 17.7, 0.0)
        mon.on_command(t, 177.0)
    mon.on_measurement(0.1, math.nan, 17.7)
    mon.on_aero(0.1, math.inf, 10.7, -4000.0)
    mon.on_command(0.1, -math.inf)
    rep = mon.update(0.1)
    assert rep.inputs.level == ERROR
    assert rep.inputs.values['sensor invalid'] == '1' and rep.inputs.values['aero invalid'] == '1'
    assert (
        rep.inputs.values['command invalid'] == '1'
        and rep.inputs.values['sensor received'] == '101'
    )
    assert math.isfinite(rep.eigenvalues['model_pair_real'])  # the bad samples were dropped
    rep = mon.update(0.2)  # fresh, no new invalid ones
    assert rep.inputs.level == OK, rep.inputs.message
    rep = mon.update(5.0)  # nothing for 4.9 s
    assert rep.inputs.level == ERROR and 'stale' in rep.inputs.message
    assert set(rep.eigenvalues) == set(MONITOR_EIGENVALUE_FIELDS)
    assert set(rep.margins) == set(MONITOR_MARGIN_FIELDS)


def test_input_status_is_a_read_and_the_report_clears_the_invalid_count():
    """
    InputHealth.status reads only; only the monitor's report clears the count.

    InputHealth.status reads only (the node's watchdog may ask any time); the monitor's update
    reports once (InputHealth.report), and only that clears the invalid-since-report count.
    """
    health = InputHealth(('sensor', 'aero'), stale_timeout=0.5)
    health.seen('sensor', 0.0)
    health.seen('aero', 0.0)
    health.seen('sensor', 0.1, valid=False)
    health.seen_many('aero', 0.2, received=10, invalid=2)
    first, again = health.status(0.3), health.status(0.3)
    assert first == again and first.level == ERROR
    assert '1 invalid (NaN/inf) messages on sensor' in first.message
    assert '2 invalid (NaN/inf) messages on aero' in first.message
    assert health.invalid_since_report == {'sensor': 1, 'aero': 2}
    assert health.received == {'sensor': 2, 'aero': 11} and health.last['aero'] == 0.2
    assert health.report(0.3) == first
    assert health.status(0.3).level == OK
    assert health.invalid_since_report == {'sensor': 0, 'aero': 0}
    health.seen_many('aero', 0.4, received=3, invalid=3)  # all invalid: the age does not restart
    assert health.last['aero'] == 0.2 and health.invalid['aero'] == 5


def test_extra_status_reads_do_not_change_the_monitor_reports():
    """
    Asking for the inputs status between updates does not change the reports.

    Two monitors fed the same messages (invalid ones among them), one also asked for its inputs
    status between updates (as the node's watchdog does): the same reports.
    """
    plain = StampedMonitor(MonitorConfig(params=P_A))
    asked = StampedMonitor(MonitorConfig(params=P_A))
    out = {id(plain): [], id(asked): []}
    for k in range(1500):
        now, ns = k * 1e-3, k * 1_000_000
        for feed in (plain, asked):
            feed.on_aero(now, ns, 100.0, 10.7, -4000.0)
            if k % 300 == 5:
                feed.on_invalid('sensor', now)
            gap = math.nan if k % 400 == 9 else 0.01
            out[id(feed)] += feed.on_measurement(now, ns, gap, 17.7, 0.0)
        asked.input_status(now)
    reports_plain, reports_asked = out[id(plain)], out[id(asked)]
    assert len(reports_plain) == 14
    assert [(s, r.inputs, r.critical) for s, r in reports_plain] == [
        (s, r.inputs, r.critical) for s, r in reports_asked
    ]
    assert any('invalid' in r.inputs.message for _, r in reports_plain)


def test_reconfigure_takes_the_thresholds_and_keeps_the_estimates():
    config = MonitorConfig(params=P_A)
    feed = StampedMonitor(config)
    for k in range(300):
        feed.on_aero(k * 1e-3, k * 1_000_000, 100.0, 10.7, -4000.0)
        feed.on_measurement(k * 1e-3, k * 1_000_000, 0.01, 17.7, 0.0)
    monitor = feed.monitor
    new = dataclasses.replace(
        config, warn_margin=0.2, warn_real_part=-0.1, persistence=0, stale_timeout=2.0
    )
    feed.reconfigure(new)
    assert feed.monitor is monitor and feed.config == new and monitor.config == new
    assert (monitor.flags.warn_margin, monitor.flags.warn_real_part) == (0.2, -0.1)
    assert monitor.flags.persistence == 1 and monitor.health.stale_timeout == 2.0
    assert monitor.health.received['sensor'] == 300 and monitor.updates == 2
    with pytest.raises(ValueError, match='cannot change control_rate'):
        feed.reconfigure(dataclasses.replace(new, control_rate=500.0))
    feed.reset()  # a restart keeps the new thresholds
    assert feed.monitor.flags.warn_margin == 0.2 and feed.monitor.health.stale_timeout == 2.0


def test_monitor_model_loop_uses_the_full_loop():
    """
    monitor_model=loop: the model-based estimate uses control.LoopModel.

    Sensor latency and gap-rate estimator of the realistic loop: v_A 548.1 km/h instead of 668.7.
    """
    from maglev_ros import params
    from maglev_ros.model.physics import equilibrium
    from maglev_ros.monitor.model_estimate import ModelBasedEstimator
    from maglev_ros.testbed import control

    values = params.load_config(
        overrides=['sensor_mode=realistic', 'monitor_model=loop', 'lift_coefficient=-0.03']
    )
    cfg = MonitorConfig.from_mapping(values)
    assert cfg.loop_model == control.LoopModel.from_config(values)
    est = ModelBasedEstimator(cfg)
    v = 400 / KMH
    i0 = float(equilibrium(P_A, v).current)
    est.add_current(np.full(10, i0))
    m = est.estimate(v)
    assert m.critical_speeds['A'] * KMH == pytest.approx(
        control.realistic_critical_speeds(values).A.speed * KMH, abs=0.01
    )
    assert 540 < m.critical_speeds['A'] * KMH < 556
    want = complex(cfg.loop_model.suspension_pair(P_A, v))
    assert abs(m.pair() - want) < 1e-9
    assert (
        MonitorConfig.from_mapping(
            params.load_config(overrides=['monitor_model=sampled'])
        ).loop_model
        is None
    )


def test_config_from_mapping_and_arrays_with_nan():
    from maglev_ros import params

    cfg = MonitorConfig.from_mapping(
        params.load_config(overrides=['control_delay_steps=1', 'warn_margin=0.2'])
    )
    assert cfg.control_delay_steps == 1 and cfg.warn_margin == 0.2 and cfg.control_rate == 1000.0
    log = simulate(P_A, 2.0, constant_profile(300 / KMH), seed=1)
    gap = log.gap_meas.copy()
    gap[::50] = np.nan
    reps = run_offline(
        MonitorConfig(params=P_A),
        log.t,
        gap,
        log.current_meas,
        log.speed,
        log.wind_speed,
        log.lift,
    )
    assert int(reps[-1].inputs.values['sensor invalid']) == np.count_nonzero(
        np.isnan(gap[log.t <= reps[-1].stamp])
    )
    assert math.isfinite(reps[-1].eigenvalues['model_pair_real'])
