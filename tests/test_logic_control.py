"""
Unit tests of maglev_ros.testbed.control.

The law, the bias, the estimator, the loop model, and the pure-Python closed loop (physics.rk4_step
+ SensorModel + GapController, 1 kHz) against the sampled-data analysis. No ROS. Wall time ~10 s
(about 270 s of simulated 1 kHz loop).
"""

from __future__ import annotations

import math

from maglev_ros.model import sampled
from maglev_ros.model.physics import (
    equilibrium,
    gap_acceleration,
    lift_force,
    MaglevParams,
    PlantLimits,
    rk4_step,
)
from maglev_ros.testbed.control import (
    estimator_closed_loop_matrix,
    estimator_frequency_response,
    GapController,
    LoopModel,
    RateEstimator,
    realistic_critical_speeds,
)
from maglev_ros.testbed.sensor_model import SensorModel
import numpy as np
import pytest

P = MaglevParams()
RATE = 1000.0
T = 1.0 / RATE
V_A_1KHZ = 668.66  # km/h, docs/model.md section 7 (1 kHz, d = 0, C_L = -0.03, ka = 50)
CLEAN_REALISTIC = {
    'sensor_mode': 'realistic',
    'gap_noise_std': 0.0,
    'accel_noise_std': 0.0,
    'current_noise_std': 0.0,
    'gap_resolution': 0.0,
    'accel_resolution': 0.0,
    'current_resolution': 0.0,
}


# --- helpers: the closed loop in plain Python and a growth-rate fit ----------------------------


def closed_loop(cfg, speed_kmh, seconds, offset=1e-5, lift_known=True, substeps=1):
    """
    Simulate the nonlinear plant with the sensor and controller classes at 1 kHz.

    RK4, starting in the lift's equilibrium + offset. Return z(t_k) (m), the last V0 and the
    controller.
    """
    p = MaglevParams.from_mapping(cfg)
    ctl = GapController.from_config(cfg)
    sensor = SensorModel.from_config(cfg, RATE)
    limits = PlantLimits()
    lift = float(lift_force(p, speed_kmh / 3.6))
    state = (p.nominal_gap + offset, 0.0, float(equilibrium(p, lift=lift).current))
    n = int(round(seconds * RATE))
    z = np.empty(n)
    bias = 0.0
    for k in range(n):
        acc = gap_acceleration(p, state[0], state[2], lift)
        meas = sensor.measure(k, state[0], state[1], state[2], acc)
        volt, bias = ctl.command(meas, lift if lift_known else None, T)
        z[k] = state[0] - p.nominal_gap
        state, _ = rk4_step(p, limits, state, volt, lift, T, substeps)
    return z, bias, ctl


def growth_rate(z, skip=2.0):
    """Fit the oscillation's growth rate (1/s): log of half peak-to-trough amplitudes vs time."""
    x = z[int(skip * RATE):]
    peaks = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])) + 1
    troughs = np.flatnonzero((x[1:-1] < x[:-2]) & (x[1:-1] <= x[2:])) + 1
    m = min(len(peaks), len(troughs))
    amp = 0.5 * (x[peaks[:m]] - x[troughs[:m]])
    t = (0.5 * (peaks[:m] + troughs[:m]) / RATE) + skip
    return float(np.polyfit(t, np.log(np.abs(amp)), 1)[0])


# --- the law --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'gap, rate, acc, lift',
    [
        (0.0102, -0.003, 0.4, 0.0),
        (0.0095, 0.01, -2.0, -4110.0),
        (0.01, 0.0, 0.0, 2.0e4),
        (0.0123, 0.02, 1.5, 5.0e4),
    ],
)
def test_ideal_law_is_exact(gap, rate, acc, lift):
    ctl = GapController.from_config({})
    volt, bias = ctl.command(
        {'gap': gap, 'gap_rate': rate, 'gap_acceleration': acc, 'current': 1.0}, lift, T
    )
    # I0 = delta0*sqrt(load/k_F), docs/model.md section 2
    i0 = 0.01 * math.sqrt((21000 * 9.8 + lift) / (4e-7 * math.pi * 2.0 * 320**2 / 4))
    assert bias == pytest.approx(10.0 * i0, rel=1e-13)
    assert volt - bias == pytest.approx(
        2e4 * (gap - 0.01) + 500 * rate + 50 * acc, rel=1e-12, abs=1e-12
    )
    assert ctl.rate_source == 'measured' and ctl.bias_source == 'lift'


@pytest.mark.parametrize('lift', [-1.0e5, -4110.0, 0.0, 3.0e4])
def test_feedforward_bias_is_R_times_I0_of_lift(lift):
    ctl = GapController.from_config({})
    _, bias = ctl.command({'gap': 0.01, 'gap_rate': 0.0, 'gap_acceleration': 0.0}, lift, T)
    assert bias == pytest.approx(
        float(P.resistance * equilibrium(P, lift=lift).current), rel=1e-15
    )


def test_bias_without_lift_weight_only_then_last_known():
    ctl = GapController.from_config({})
    m = {'gap': 0.01, 'gap_rate': 0.0, 'gap_acceleration': 0.0}
    _, b0 = ctl.command(m, None, T)
    assert ctl.bias_source == 'weight_only'
    assert b0 == pytest.approx(float(P.resistance * equilibrium(P, lift=0.0).current), rel=1e-15)
    _, b1 = ctl.command(m, -2.0e4, T)
    _, b2 = ctl.command(m, None, T)
    assert ctl.bias_source == 'last_lift' and b2 == b1 != b0
    _, b3 = ctl.command(m, -3.0e5, T)  # lift exceeds weight: no equilibrium
    assert ctl.bias_source == 'no_equilibrium' and b3 == 0.0


@pytest.mark.parametrize('acc, expected', [(100.0, 1000.0), (-100.0, -1000.0), (0.0, None)])
def test_saturation(acc, expected):
    ctl = GapController.from_config({'voltage_limit': 1000.0})
    volt, bias = ctl.command({'gap': 0.0101, 'gap_rate': 0.0, 'gap_acceleration': acc}, 0.0, T)
    if expected is None:
        assert not ctl.saturated and volt == pytest.approx(bias + 2.0)
    else:
        assert ctl.saturated and volt == expected


def test_integral_anti_windup_stops_at_saturation():
    ctl = GapController.from_config(
        {'bias_mode': 'integral', 'integral_gain': 2000.0, 'voltage_limit': 500.0}
    )
    far = {'gap': 0.03, 'gap_rate': 0.0, 'gap_acceleration': 0.0}
    for _ in range(1000):
        volt, _ = ctl.command(far, None, T)
    assert volt == 500.0 and ctl.saturated
    assert ctl.integral == 0.0  # saturated from the first step on: nothing integrated
    near = {'gap': 0.0100005, 'gap_rate': 0.0, 'gap_acceleration': 0.0}
    ctl.command(near, None, T)
    assert ctl.integral == pytest.approx(2000.0 * 5e-7 * T, rel=1e-9)


def test_bad_inputs_raise_and_hold_safe_holds_the_bias():
    ctl = GapController.from_config({'sensor_mode': 'realistic'})
    ctl.command({'gap': 0.0101, 'gap_acceleration': 0.0}, -4000.0, T)
    ctl.command({'gap': 0.0102, 'gap_acceleration': 0.0}, -4000.0, T)
    assert ctl.estimator.value != 0.0 and ctl.rate_source == 'estimated'
    for bad in (
        {'gap': float('nan'), 'gap_acceleration': 0.0},
        {'gap': 0.01},
        {'gap': 0.01, 'gap_acceleration': math.inf},
    ):
        with pytest.raises(ValueError):
            ctl.command(bad, -4000.0, T)
    with pytest.raises(ValueError, match='dt'):
        ctl.command({'gap': 0.01, 'gap_acceleration': 0.0}, -4000.0, 0.0)
    volt, bias = ctl.hold_safe()
    assert (
        volt == bias == pytest.approx(float(P.resistance * equilibrium(P, lift=-4000.0).current))
    )
    assert ctl.bias_source == 'hold'
    ctl.command(
        {'gap': 0.0105, 'gap_acceleration': 0.0}, -4000.0, T
    )  # resumes: estimator re-primed
    assert ctl.estimator.value == 0.0


def test_latency_compensation_prediction_by_hand():
    ctl = GapController.from_config(
        {'sensor_mode': 'realistic', 'sensor_latency': 0.002, 'latency_compensation': True}
    )
    assert ctl.prediction_steps == 2
    assert (
        GapController.from_config(
            {'sensor_mode': 'ideal', 'latency_compensation': True}
        ).prediction_steps
        == 0
    )
    ctl.command({'gap': 0.0101, 'gap_acceleration': 0.2}, 0.0, T)
    volt, bias = ctl.command({'gap': 0.0102, 'gap_acceleration': 0.3}, 0.0, T)
    alpha = math.exp(-2 * math.pi * 200.0 * T)
    dz = alpha * (0.0 + T * (0.3 + 0.2) / 2) + (1 - alpha) * (
        (0.0102 - 0.0101) / T + T * (0.3 / 3 + 0.2 / 6)
    )
    tau, a_pred = 2 * T, 0.3 + 2 * (0.3 - 0.2)
    z_pred, dz_pred = 0.0002 + tau * dz + 0.5 * tau**2 * 0.3, dz + 0.5 * tau * (0.3 + a_pred)
    assert ctl.estimator.value == pytest.approx(dz, rel=1e-12)
    assert volt - bias == pytest.approx(2e4 * z_pred + 500 * dz_pred + 50 * a_pred, rel=1e-12)


# --- the estimator --------------------------------------------------------------------------


def _fit_sinusoid(y, w, t):
    basis = np.column_stack([np.sin(w * t), np.cos(w * t)])
    (s, c), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return math.hypot(s, c), math.atan2(c, s)


@pytest.mark.parametrize(
    'freq, cutoff, max_lag',
    [
        (1.0, 200.0, 1e-6),
        (1.0, 5.0, 1e-6),
        (6.4 / (2 * math.pi), 200.0, 1e-6),
        (10.0, 200.0, 3e-5),
        (200.0, 200.0, 0.08),
    ],
)
def test_estimator_tracks_a_sinusoid_with_bounded_lag(freq, cutoff, max_lag):
    """
    Gap-rate estimator phase lag bounds; the class agrees with the frequency response.

    Bounds (rad): 1e-6 at the suspension mode (~1 Hz), 3e-5 at 10 Hz, 0.08 at the 200 Hz crossover;
    the class agrees with estimator_frequency_response to 1e-6 in gain and phase.
    """
    w = 2 * math.pi * freq
    est = RateEstimator(cutoff)
    n = int(RATE * max(3.0, 10.0 / freq)) + int(20 * RATE / (2 * math.pi * cutoff))
    t = np.arange(n) * T
    z, acc = 1e-4 * np.sin(w * t), -1e-4 * w * w * np.sin(w * t)
    out = np.array([est.update(zk, ak, T) for zk, ak in zip(z, acc)])
    settle = int(20 * RATE / (2 * math.pi * cutoff)) + 10  # 20 time constants
    amp, phase = _fit_sinusoid(out[settle:], w, t[settle:])
    true_amp, true_phase = 1e-4 * w, math.pi / 2
    lag = true_phase - phase
    h = estimator_frequency_response(freq, RATE, cutoff)
    assert abs(lag) < max_lag
    assert lag == pytest.approx(-np.angle(h), abs=1e-6)
    assert amp / true_amp == pytest.approx(abs(h), abs=1e-6)


def test_naive_estimators_lag_as_expected():
    # backward difference: exactly half a sample; low-passed difference: more
    h = estimator_frequency_response(1.0, RATE, 200.0, 'difference')
    assert -np.angle(h) == pytest.approx(math.pi * 1.0 * T, rel=1e-9)
    assert -np.angle(estimator_frequency_response(1.0, RATE, 200.0, 'lowpass')) > 1.7 * math.pi * T
    assert -np.angle(estimator_frequency_response(1.0, RATE, 200.0, 'complementary')) < 1e-7


# --- the loop model -------------------------------------------------------------------------


@pytest.mark.parametrize('speed_kmh, delay', [(0.0, 0), (300.0, 0), (600.0, 1), (300.0, 2)])
def test_loop_matrix_reduces_to_sampled_closed_loop_matrix(speed_kmh, delay):
    i0 = equilibrium(P, speed_kmh / 3.6).current
    ours = estimator_closed_loop_matrix(P, i0, RATE, delay, 0, 'measured')
    np.testing.assert_allclose(
        ours, sampled.closed_loop_matrix(P, i0, RATE, delay), rtol=1e-12, atol=1e-12
    )


@pytest.mark.parametrize(
    'loop, v_a_kmh, tol',
    [
        (LoopModel(), 668.66, 0.02),  # docs/model.md section 7
        (LoopModel(delay_steps=1), 548.14, 0.02),
        (LoopModel(velocity='complementary'), 668.66, 0.02),  # estimator: no shift
        (LoopModel(velocity='complementary', cutoff_hz=5.0), 668.67, 0.02),
        (
            LoopModel(velocity='complementary', latency_steps=1),
            548.14,
            0.02,
        ),  # latency = a delay step
        (LoopModel(velocity='difference'), 658.16, 0.05),  # naive: -1.6 %
        (LoopModel(velocity='lowpass', cutoff_hz=50.0), 596.93, 0.05),  # naive filtered: -11 %
        (LoopModel(integral_gain=200.0), 643.83, 0.05),
        (
            LoopModel(control_rate=200.0, velocity='complementary'),
            397.56,
            0.05,
        ),  # other rates: estimator
        (LoopModel(control_rate=2000.0, velocity='complementary'), 695.63, 0.02),  # stays lag-free
        (
            LoopModel(velocity='complementary', latency_steps=1, prediction_steps=1),
            668.75,
            0.02,
        ),  # compensated
        (LoopModel(velocity='complementary', latency_steps=2, prediction_steps=2), 668.93, 0.02),
        (LoopModel(integral_gain=2000.0), 299.67, 0.05),
    ],
)
def test_loop_critical_speed_A(loop, v_a_kmh, tol):
    cs = loop.critical_speeds(P, points=201)
    assert cs.A.speed_kmh == pytest.approx(v_a_kmh, abs=tol)
    assert cs.B.speed is None and cs.stable_at_rest


def test_loop_critical_speed_B_unmoved_by_estimator_and_latency():
    p = P.with_(lift_coefficient=0.03)
    for loop in (
        LoopModel(),
        LoopModel(velocity='complementary', latency_steps=1),
        LoopModel(delay_steps=1),
    ):
        assert loop.critical_speeds(p, points=201).B.speed_kmh == pytest.approx(1868.4, abs=0.05)


def test_realistic_critical_speeds_from_config():
    assert realistic_critical_speeds(
        {'sensor_mode': 'realistic'}, points=201
    ).A.speed_kmh == pytest.approx(548.14, abs=0.02)
    assert realistic_critical_speeds({}, points=201).A.speed_kmh == pytest.approx(668.66, abs=0.02)
    loop = LoopModel.from_config(
        {
            'sensor_mode': 'realistic',
            'sensor_latency': 0.002,
            'control_delay_steps': 1,
            'bias_mode': 'integral',
        }
    )
    assert (loop.latency_steps, loop.delay_steps, loop.velocity, loop.integral_gain) == (
        2,
        1,
        'complementary',
        100.0,
    )
    assert loop.prediction_steps == 0


# --- closed loop in plain Python: the logic reproduces the analysis ---------------------------


@pytest.mark.parametrize('speed_kmh', [0.0, 300.0, 600.0])
@pytest.mark.parametrize('lift_coefficient', [-0.03, 0.03])
def test_feedforward_holds_the_nominal_gap(speed_kmh, lift_coefficient):
    cfg = {'lift_coefficient': lift_coefficient}
    z, bias, _ = closed_loop(cfg, speed_kmh, 2.0, offset=0.0)
    assert np.abs(z).max() < 1e-7
    p = P.with_(lift_coefficient=lift_coefficient)
    assert bias == pytest.approx(
        float(p.resistance * equilibrium(p, speed_kmh / 3.6).current), rel=1e-15
    )


def test_without_feedforward_the_gap_is_not_held():
    z, _, _ = closed_loop({}, 600.0, 2.0, offset=0.0, lift_known=False)
    assert abs(z[-1]) > 1e-4  # the weight-only bias leaves ~0.5 mm of error at 600 km/h


def test_integral_mode_converges_to_the_nominal_gap():
    """
    The integral bias supplies the lift's bias within 60 s.

    Controller starts with the weight-only bias at 300 km/h (plant in the lift's equilibrium): with
    integral_gain = 200 V/(m s) the slowest loop root is -0.093 1/s, so within 60 s the gap error
    falls below 2e-6 m and the integral supplies the lift's bias within 1 %.
    """
    cfg = {'bias_mode': 'integral', 'integral_gain': 200.0}
    z, bias, ctl = closed_loop(cfg, 300.0, 60.0, offset=0.0)
    assert np.abs(z).max() > 1e-4  # it did have an error to remove
    assert np.abs(z[-1000:]).max() < 2e-6
    needed = float(
        P.resistance * (equilibrium(P, 300 / 3.6).current - equilibrium(P, lift=0.0).current)
    )
    assert ctl.integral == pytest.approx(needed, rel=0.01)


@pytest.mark.parametrize('factor', [0.97, 1.03])
def test_ideal_loop_reproduces_the_sampled_bracket_around_v_A(factor):
    """
    Ideal sensing, 1 kHz, d = 0, C_L = -0.03: decays at 0.97*668.66 km/h, grows at 1.03*.

    The fitted growth rate equals the sampled-data pair's real part (s-plane) within 0.001 1/s.
    """
    speed = factor * V_A_1KHZ
    z, _, _ = closed_loop({}, speed, 20.0)
    fitted = growth_rate(z)
    pair = sampled.s_plane(sampled.sampled_eigenvalues(P, speed / 3.6, RATE), RATE)[0]
    assert fitted == pytest.approx(pair.real, abs=1e-3)
    assert (fitted < 0) == (factor < 1)
    assert abs(pair.real) > 0.01


@pytest.mark.parametrize('factor', [0.97, 1.03])
@pytest.mark.parametrize('compensation, v_a_kmh', [(False, 548.14), (True, 668.75)])
def test_realistic_loop_with_latency_matches_the_loop_model(factor, compensation, v_a_kmh):
    """
    Realistic sensor without noise: the loop's critical speed is the LoopModel's.

    Latency 1 ms = 1 step, estimated gap rate: the critical speed is the LoopModel's (548.14 km/h;
    668.75 with latency compensation), and the fitted growth rate equals its pair's real part
    within 0.001 1/s on both sides.
    """
    cfg = dict(CLEAN_REALISTIC, latency_compensation=compensation)
    loop = LoopModel.from_config(cfg)
    assert loop.prediction_steps == (1 if compensation else 0)
    v_a = loop.critical_speeds(P, points=201).A.speed_kmh
    assert v_a == pytest.approx(v_a_kmh, abs=0.02)
    speed = factor * v_a
    z, _, _ = closed_loop(cfg, speed, 20.0)
    fitted = growth_rate(z)
    pair = loop.suspension_pair(P, speed / 3.6)
    assert fitted == pytest.approx(pair.real, abs=1e-3)
    assert (fitted < 0) == (factor < 1)


def test_integral_loop_matches_the_loop_model():
    """Integral bias (gain 2000) at 250 km/h: pair real part from the LoopModel within 2e-3 1/s."""
    cfg = {'bias_mode': 'integral', 'integral_gain': 2000.0}
    loop = LoopModel.from_config(cfg)
    z, _, _ = closed_loop(cfg, 250.0, 25.0, offset=2e-5)
    assert growth_rate(z, skip=5.0) == pytest.approx(
        loop.suspension_pair(P, 250 / 3.6).real, abs=2e-3
    )


# --- fractional delay (a realtime loop's measured sample-to-command delay) ---------------------


@pytest.mark.parametrize(
    'delay, steps, fraction, v_a_kmh',
    [
        (0.0, 0, 0.0, 668.66),
        (0.0005, 0, 0.5, 611.16),
        (0.001, 1, 0.0, 548.14),
        (0.0015, 1, 0.5, 477.24),
        (0.002, 2, 0.0, 395.00),
    ],
)
def test_fractional_delay_critical_speed(delay, steps, fraction, v_a_kmh):
    loop = LoopModel.with_delay(delay, RATE)
    assert (loop.delay_steps, loop.delay_fraction) == (steps, pytest.approx(fraction, abs=1e-9))
    assert loop.critical_speeds(P, points=201).A.speed_kmh == pytest.approx(v_a_kmh, abs=0.02)


def test_fractional_delay_is_continuous_and_monotonic():
    speeds = [
        LoopModel(delay_fraction=f).critical_speeds(P, points=201).A.speed_kmh
        for f in (0.0, 0.25, 0.5, 0.75, 0.999)
    ]
    assert all(a > b for a, b in zip(speeds, speeds[1:]))
    assert speeds[-1] == pytest.approx(548.14, abs=0.3)  # f -> 1 is one whole step


@pytest.mark.parametrize('factor', [0.97, 1.03])
def test_fractional_delay_matches_a_plant_switching_mid_step(factor):
    """
    Half a step of delay: the fitted growth rate equals the LoopModel's within 0.001 1/s.

    Over [t_k, t_k + T/2) the plant gets the previous command, then the new one (two RK4 pieces).
    """
    loop = LoopModel(delay_fraction=0.5)
    speed = factor * loop.critical_speeds(P, points=201).A.speed_kmh
    ctl = GapController.from_config({})
    limits = PlantLimits()
    lift = float(lift_force(P, speed / 3.6))
    state = (P.nominal_gap + 1e-5, 0.0, float(equilibrium(P, lift=lift).current))
    previous = ctl.weight_bias
    z = np.empty(20000)
    for k in range(len(z)):
        acc = gap_acceleration(P, state[0], state[2], lift)
        volt, _ = ctl.command(
            {'gap': state[0], 'gap_rate': state[1], 'gap_acceleration': acc}, lift, T
        )
        z[k] = state[0] - P.nominal_gap
        state, _ = rk4_step(P, limits, state, previous if k else volt, lift, T / 2, 1)
        state, _ = rk4_step(P, limits, state, volt, lift, T / 2, 1)
        previous = volt
    assert growth_rate(z) == pytest.approx(loop.suspension_pair(P, speed / 3.6).real, abs=1e-3)
    assert (growth_rate(z) < 0) == (factor < 1)
