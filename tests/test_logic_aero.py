"""Unit tests of maglev_ros.testbed.aero: speed profiles, Dryden gusts, lift (no ROS; ~3 s)."""

from __future__ import annotations

import math

from maglev_ros.model.physics import lift_force, MaglevParams
from maglev_ros.params import ConfigError
from maglev_ros.testbed.aero import AeroModel, DrydenGust, load_speed_csv, SpeedProfile
import numpy as np
import pytest

KMH = 1.0 / 3.6


# --- profiles ---------------------------------------------------------------------------------


@pytest.mark.parametrize('kmh', [0.0, 36.0, 300.0, 668.66, 1868.4])
def test_constant_profile_is_speed_kmh_in_m_per_s(kmh):
    prof = SpeedProfile.from_config({'speed_profile': 'constant', 'speed_kmh': kmh})
    for t in (0.0, 1.0, 1e4):
        assert prof.speed(t) == pytest.approx(kmh / 3.6, rel=1e-15, abs=0.0)


def test_km_h_conversion_exact():
    assert SpeedProfile.from_config({'speed_kmh': 360.0}).speed(0.0) == pytest.approx(
        100.0, rel=1e-15
    )


RAMP = {
    'speed_profile': 'ramp',
    'ramp_start_kmh': 100.0,
    'ramp_end_kmh': 400.0,
    'ramp_rate_kmh_s': 10.0,
    'ramp_start_time': 5.0,
}


@pytest.mark.parametrize(
    't, kmh',
    [
        (0.0, 100.0),
        (5.0, 100.0),
        (6.0, 110.0),
        (10.0, 150.0),
        (34.9, 399.0),
        (35.0, 400.0),
        (100.0, 400.0),
    ],
)
def test_ramp_profile(t, kmh):
    assert SpeedProfile.from_config(RAMP).speed(t) == pytest.approx(kmh * KMH, abs=1e-9)


@pytest.mark.parametrize('t, kmh', [(0.0, 400.0), (15.0, 300.0), (40.0, 100.0)])
def test_ramp_down(t, kmh):
    cfg = dict(RAMP, ramp_start_kmh=400.0, ramp_end_kmh=100.0)
    assert SpeedProfile.from_config(cfg).speed(t) == pytest.approx(kmh * KMH, abs=1e-9)


STEPS = {
    'speed_profile': 'steps',
    'ramp_start_kmh': 100.0,
    'ramp_end_kmh': 260.0,
    'step_kmh': 50.0,
    'step_hold': 10.0,
    'ramp_start_time': 5.0,
}


@pytest.mark.parametrize(
    't, kmh',
    [
        (0.0, 100.0),
        (5.0, 100.0),
        (14.99, 100.0),
        (15.0, 150.0),
        (24.99, 150.0),
        (25.0, 200.0),
        (35.0, 250.0),
        (45.0, 260.0),
        (1e3, 260.0),
    ],
)
def test_steps_profile(t, kmh):
    assert SpeedProfile.from_config(STEPS).speed(t) == pytest.approx(kmh * KMH, abs=1e-9)


def test_profile_end_times():
    assert SpeedProfile.from_config(RAMP).duration_to_end() == pytest.approx(35.0)
    assert SpeedProfile.from_config(STEPS).duration_to_end() == pytest.approx(45.0)


def _csv(tmp_path, text, name='profile.csv'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    'text',
    [
        'time_s,speed_kmh\n0,0\n10,360\n20,360\n30,0\n',
        '# a comment\n0,0\n\n10,360\n20,360\n30,0\n',
    ],
)
@pytest.mark.parametrize(
    't, kmh',
    [
        (-1.0, 0.0),
        (0.0, 0.0),
        (5.0, 180.0),
        (15.0, 360.0),
        (25.0, 180.0),
        (30.0, 0.0),
        (99.0, 0.0),
    ],
)
def test_csv_profile_interpolates_and_holds(tmp_path, text, t, kmh):
    prof = SpeedProfile.from_config({'speed_profile': 'csv', 'speed_csv': _csv(tmp_path, text)})
    assert prof.speed(t) == pytest.approx(kmh * KMH, abs=1e-12)


@pytest.mark.parametrize(
    'text, pattern',
    [
        (
            'time_s,speed_kmh\n0,0\n10,100\n5,200\n',
            r"line 4: time 5 s is not after the previous row's 10 s",
        ),
        ('0,0\n10,100\n10,200\n', r'line 3: time 10 s is not after'),
        (
            'time_s,speed_kmh\n0,0\n1,fast\n',
            r"line 3: expected 'time_s,speed_kmh' \(two numbers\), got '1,fast'",
        ),
        ('0,0,0\n1,2\nx,y\n', r'line 3: expected'),
        ('0,0\n1,-5\n', r'line 2: speed must be >= 0 km/h, got -5'),
        ('0,0\n1,nan\n', r'line 2: time and speed must be finite'),
        ('time_s,speed_kmh\n', r'has no .time_s,speed_kmh. rows'),
    ],
)
def test_csv_errors_name_file_and_line(tmp_path, text, pattern):
    path = _csv(tmp_path, text)
    with pytest.raises(ConfigError, match=pattern) as exc:
        SpeedProfile.from_config({'speed_profile': 'csv', 'speed_csv': path})
    assert path in str(exc.value) and '\n' not in str(exc.value)


def test_csv_missing_or_unset_file(tmp_path):
    missing = str(tmp_path / 'nope.csv')
    with pytest.raises(ConfigError, match=r"speed_csv file '.*nope.csv' not found"):
        load_speed_csv(missing)
    with pytest.raises(ConfigError, match=r"invalid value for 'speed_csv': ''"):
        SpeedProfile.from_config({'speed_profile': 'csv'})


def test_bad_profile_values():
    with pytest.raises(ConfigError, match="invalid value for 'speed_profile': 'sine'"):
        SpeedProfile.from_config({'speed_profile': 'sine'})
    with pytest.raises(ConfigError, match="invalid value for 'ramp_rate_kmh_s'"):
        SpeedProfile.from_config(dict(RAMP, ramp_rate_kmh_s=0.0))


# --- Dryden gusts -----------------------------------------------------------------------------


def _run(gust, airspeed, n):
    return np.fromiter((gust.sample(airspeed) for _ in range(n)), float, n)


@pytest.mark.parametrize(
    'sigma, length, airspeed, dt',
    [(1.0, 20.0, 200.0, 0.01), (2.5, 50.0, 100.0, 0.01), (0.5, 10.0, 100.0, 0.001)],
)
def test_dryden_variance_and_correlation_time(sigma, length, airspeed, dt):
    """
    Dryden gust statistics over >= 2000 correlation times.

    Variance within 6 % of sigma^2, lag-1 correlation within 0.005 of exp(-V*dt/L), and the
    correlation time (lag where rho = 1/e) within 8 % of L/V.
    """
    tau = length / airspeed
    n = int(2500 * tau / dt)
    x = _run(DrydenGust(sigma, length, 7, dt), airspeed, n)
    assert x.var() == pytest.approx(sigma**2, rel=0.06)
    x = x - x.mean()

    def rho(lag):
        return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))

    assert rho(1) == pytest.approx(math.exp(-airspeed * dt / length), abs=0.005)
    lag = int(round(tau / dt))
    tau_est = -lag * dt / math.log(rho(lag))
    assert tau_est == pytest.approx(tau, rel=0.08)


def test_dryden_stationary_from_the_first_sample():
    first = np.array([DrydenGust(1.5, 200.0, seed, 0.001).sample(100.0) for seed in range(3000)])
    assert first.std() == pytest.approx(1.5, rel=0.05)  # 3000 draws: 1.3 % standard error


def test_dryden_deterministic_for_a_seed():
    a = _run(DrydenGust(1.0, 200.0, 42, 0.001), 150.0, 500)
    b = _run(DrydenGust(1.0, 200.0, 42, 0.001), 150.0, 500)
    c = _run(DrydenGust(1.0, 200.0, 43, 0.001), 150.0, 500)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_dryden_frozen_at_zero_airspeed_and_zero_intensity():
    g = DrydenGust(1.0, 200.0, 1, 0.001)
    x = _run(g, 0.0, 10)
    assert np.all(x == x[0])
    assert np.all(_run(DrydenGust(0.0, 200.0, 1, 0.001), 100.0, 10) == 0.0)


@pytest.mark.parametrize(
    'args', [(-1.0, 200.0, 0, 0.001), (1.0, 0.0, 0, 0.001), (1.0, 200.0, 0, 0.0)]
)
def test_dryden_bad_arguments(args):
    with pytest.raises(ValueError):
        DrydenGust(*args)


# --- aero model -------------------------------------------------------------------------------

GUSTY = {
    'gusts': True,
    'gust_intensity': 2.0,
    'gust_length_scale': 100.0,
    'seed': 5,
    'speed_kmh': 500.0,
    'lift_coefficient': -0.03,
}


@pytest.mark.parametrize('cfg', [{}, GUSTY, dict(GUSTY, lift_coefficient=0.05, wind_speed=-3.0)])
def test_lift_is_physics_lift_force(cfg):
    model = AeroModel.from_config(cfg, 1000.0)
    p = MaglevParams.from_mapping(dict(cfg))
    for k in (0, 1, 2, 500):
        speed, wind, lift = model.state_at_step(k)
        gust = wind - p.wind_speed
        assert lift == float(lift_force(p, speed + gust))
        assert lift == pytest.approx(
            0.5 * p.lift_coefficient * p.air_density * p.reference_area * (wind + speed) ** 2,
            rel=1e-12,
        )
        if not cfg.get('gusts'):
            assert wind == p.wind_speed


def test_aero_steps_time_and_speed():
    model = AeroModel.from_config(dict(RAMP), 1000.0)
    assert model.state_at_step(0)[0] == pytest.approx(100 * KMH)
    assert model.state_at_step(10000)[0] == pytest.approx(150 * KMH, abs=1e-9)  # t = 10 s


def test_aero_far_ahead_equals_consecutive_and_repeat_is_cached():
    seq = AeroModel.from_config(GUSTY, 1000.0)
    values = [seq.state_at_step(k) for k in range(300)]
    jump = AeroModel.from_config(GUSTY, 1000.0)
    assert jump.state_at_step(0) == values[0]
    assert jump.state_at_step(299) == values[299]
    assert jump.state_at_step(299) == values[299]
    assert jump.state_at_step(250) == values[250]  # still in the cache
    with pytest.raises(ValueError, match='consumed in order'):
        jump.state_at_step(10)


def test_aero_deterministic_for_a_seed_and_seed_matters():
    m1, m2, m3 = (AeroModel.from_config(dict(GUSTY, seed=s), 1000.0) for s in (5, 5, 6))
    w1 = [m1.state_at_step(k)[1] for k in range(200)]
    w2 = [m2.state_at_step(k)[1] for k in range(200)]
    w3 = [m3.state_at_step(k)[1] for k in range(200)]
    assert w1 == w2 and w1 != w3
    assert np.std(w1) > 0.0
