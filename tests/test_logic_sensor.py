"""Unit tests of maglev_ros.testbed.sensor_model (no ROS; ~1 s wall time)."""

from __future__ import annotations

from maglev_ros.io.topics import SENSOR_FIELDS_IDEAL, SENSOR_FIELDS_REALISTIC
from maglev_ros.testbed.sensor_model import latency_steps, quantize, SensorModel
import numpy as np
import pytest

CLEAN = {
    'sensor_mode': 'realistic',
    'gap_noise_std': 0.0,
    'accel_noise_std': 0.0,
    'current_noise_std': 0.0,
    'gap_resolution': 0.0,
    'accel_resolution': 0.0,
    'current_resolution': 0.0,
    'gap_bias': 0.0,
}


def _truth(k):
    return (
        0.01 + 1e-4 * np.sin(0.01 * k),
        1e-3 * np.cos(0.01 * k),
        17.9 + 0.1 * np.sin(0.02 * k),
        0.05 * np.sin(0.03 * k),
    )


@pytest.mark.parametrize(
    'values',
    [
        (0.0101234567, -0.00123, 17.8812345, 0.0456),
        (0.002, 0.0, 0.0, -9.8),
        (0.03, 1e-9, 123.456, 1e3),
    ],
)
def test_ideal_passes_exact_values_with_gap_rate_and_no_latency(values):
    sensor = SensorModel.from_config(
        {'sensor_mode': 'ideal', 'sensor_latency': 0.01, 'gap_noise_std': 1e-3}
    )
    gap, rate, current, acc = values
    out = sensor.measure(3, gap, rate, current, acc)
    assert tuple(out) == SENSOR_FIELDS_IDEAL == sensor.fields
    assert out == {'gap': gap, 'gap_rate': rate, 'current': current, 'gap_acceleration': acc}
    assert sensor.latency_steps == 0


@pytest.mark.parametrize(
    'latency, rate, steps',
    [
        (0.0, 1000.0, 0),
        (0.001, 1000.0, 1),
        (0.0004, 1000.0, 0),
        (0.0005, 1000.0, 1),
        (0.0025, 1000.0, 3),
        (0.01, 200.0, 2),
        (0.003, 2000.0, 6),
    ],
)
def test_latency_rounded_to_whole_steps(latency, rate, steps):
    assert latency_steps(latency, rate) == steps
    assert (
        SensorModel.from_config(dict(CLEAN, sensor_latency=latency), rate).latency_steps == steps
    )


@pytest.mark.parametrize('latency_steps_', [0, 1, 3])
def test_realistic_latency_delivers_sample_k_minus_L(latency_steps_):
    sensor = SensorModel.from_config(dict(CLEAN, sensor_latency=latency_steps_ / 1000.0), 1000.0)
    for k in range(20):
        gap, rate, current, acc = _truth(k)
        out = sensor.measure(k, gap, rate, current, acc)
        assert tuple(out) == SENSOR_FIELDS_REALISTIC == sensor.fields
        src = max(0, k - latency_steps_)
        g, _, c, a = _truth(src)
        assert out == {'gap': g, 'gap_acceleration': a, 'current': c}


def test_realistic_noise_statistics_and_bias():
    cfg = {
        'sensor_mode': 'realistic',
        'sensor_latency': 0.0,
        'gap_noise_std': 2e-6,
        'accel_noise_std': 0.005,
        'current_noise_std': 0.01,
        'gap_bias': 3e-6,
        'gap_resolution': 0.0,
        'accel_resolution': 0.0,
        'current_resolution': 0.0,
        'seed': 11,
    }
    sensor = SensorModel.from_config(cfg)
    n = 20000
    err = np.empty((n, 3))
    for k in range(n):
        gap, rate, current, acc = _truth(k)
        out = sensor.measure(k, gap, rate, current, acc)
        err[k] = (out['gap'] - gap, out['gap_acceleration'] - acc, out['current'] - current)
    # std within 3 % (standard error 0.5 %); means within 4 standard errors
    np.testing.assert_allclose(err.std(axis=0), [2e-6, 0.005, 0.01], rtol=0.03)
    for mean, expected, std in zip(err.mean(axis=0), (3e-6, 0.0, 0.0), (2e-6, 0.005, 0.01)):
        assert abs(mean - expected) < 4 * std / np.sqrt(n)
    # channels independent
    assert abs(np.corrcoef(err.T)[0, 1]) < 0.03 and abs(np.corrcoef(err.T)[1, 2]) < 0.03


@pytest.mark.parametrize(
    'x, res, expected',
    [
        (1.2345678e-3, 1e-6, 1.235e-3),
        (-0.0123, 0.01, -0.01),
        (17.886, 0.01, 17.89),
        (0.3, 0.0, 0.3),
    ],
)
def test_quantize(x, res, expected):
    assert quantize(x, res) == pytest.approx(expected, abs=1e-15)


def test_realistic_quantisation_grid():
    cfg = dict(
        CLEAN,
        sensor_latency=0.0,
        gap_noise_std=2e-6,
        accel_noise_std=0.005,
        current_noise_std=0.01,
        gap_resolution=1e-6,
        accel_resolution=0.001,
        current_resolution=0.01,
    )
    sensor = SensorModel.from_config(cfg)
    for k in range(200):
        gap, rate, current, acc = _truth(k)
        out = sensor.measure(k, gap, rate, current, acc)
        for key, res in (('gap', 1e-6), ('gap_acceleration', 0.001), ('current', 0.01)):
            q = out[key] / res
            assert abs(q - round(q)) < 1e-6, (key, out[key])
        assert abs(out['gap'] - gap) < 2e-6 * 6 + 0.5e-6


def _sequence(seed, n=100, mode='realistic'):
    sensor = SensorModel.from_config({'sensor_mode': mode, 'seed': seed})
    return [tuple(sensor.measure(k, *_truth(k)).values()) for k in range(n)]


def test_deterministic_for_a_seed_and_seed_matters():
    assert _sequence(3) == _sequence(3)
    assert _sequence(3) != _sequence(4)


def test_noise_stream_is_not_the_gust_stream():
    seed = 9
    sensor = SensorModel.from_config(dict(CLEAN, sensor_latency=0.0, gap_noise_std=1.0, seed=seed))
    noise = [sensor.measure(k, 0.0, 0.0, 0.0, 0.0)['gap'] for k in range(5)]
    gust_rng = np.random.Generator(np.random.PCG64(seed)).standard_normal(15)
    assert not np.any(np.isin(noise, gust_rng))


def test_repeat_skip_and_backwards():
    sensor = SensorModel.from_config(dict(CLEAN, sensor_latency=0.002, gap_noise_std=1e-6), 1000.0)
    first = sensor.measure(0, *_truth(0))
    assert sensor.measure(0, *_truth(5)) == first  # repeated step: cached
    out = sensor.measure(3, *_truth(3))  # steps 1, 2 skipped: taken as sampled now
    assert out['current'] == _truth(3)[2]  # delivered = sample of step 1 == step 3 values
    with pytest.raises(ValueError, match='consumed in order'):
        sensor.measure(2, *_truth(2))


def test_skipped_steps_keep_the_noise_aligned_with_the_step_index():
    cfg = dict(CLEAN, sensor_latency=0.0, gap_noise_std=1.0)
    a = SensorModel.from_config(cfg)
    b = SensorModel.from_config(cfg)
    seq = [a.measure(k, 0.0, 0.0, 0.0, 0.0)['gap'] for k in range(6)]
    b.measure(0, 0.0, 0.0, 0.0, 0.0)
    assert b.measure(5, 0.0, 0.0, 0.0, 0.0)['gap'] == seq[5]
