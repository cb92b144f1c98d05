"""
The monitor's synthetic runs are the testbed's loop: one lockstep graph run, bit for bit.

``tests/helpers/synthetic_loop.py`` chains the testbed's own models (aero, plant start and
``rk4_step``, sensor, controller with its rate estimator) in one process as the nodes chain them.
Here it must reproduce a short lockstep graph run of the same config and seed -- realistic
sensors (noise, quantisation, 1-step latency, the estimated gap rate), gusts, a ramp and one
step of command delay, so every random stream and every delay line is exercised -- exactly:
every column of the plant's state log (``state_log_path``) and every recorded sensor
measurement and aero state (what the monitor reads) equal, not close. One run through real
processes (SHM, private domain); wall time ~10 s.
"""

from __future__ import annotations

import subprocess

from helpers.synthetic_loop import run_lockstep
from maglev_ros import params
from maglev_ros.io import cdr, mcap_io
from maglev_ros.io import topics as T
import numpy as np

SETTINGS = [
    'lift_coefficient=-0.03',
    'speed_profile=ramp',
    'ramp_start_kmh=550',
    'ramp_rate_kmh_s=10',
    'gusts=true',
    'sensor_mode=realistic',
    'seed=3',
    'control_delay_steps=1',
]
SECONDS = 2.0


def _recorded(path, topic: str, fields: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, values by message) of one recorded topic."""
    messages, _report = mcap_io.read_messages(path, [topic], strict=True)
    reader = cdr.JointStateReader(fields)
    rows = [reader.read(m.data) for m in messages]
    return (
        np.array([stamp for stamp, _, _ in rows], dtype=np.int64),
        np.array([values for _, _, values in rows], dtype=float),
    )


def test_synthetic_run_reproduces_a_lockstep_graph_run(ros_env, maglev_cmd, tmp_path):
    state_log, record = tmp_path / 'state.npz', tmp_path / 'run.mcap'
    cmd = [
        *maglev_cmd,
        'run',
        '--duration',
        str(SECONDS),
        '--mode',
        'lockstep',
        '--quiet',
        '--no-monitor',
        '--record',
        str(record),
        '--set',
        f'state_log_path={state_log}',
    ]
    for setting in SETTINGS:
        cmd += ['--set', setting]
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    graph = np.load(state_log)
    log = run_lockstep(params.load_config(overrides=SETTINGS + [f'duration={SECONDS}']))

    columns = {
        't': log.t,
        'gap': log.gap,
        'gap_rate': log.gap_rate,
        'current': log.current,
        'voltage': log.applied_voltage,
        'lift': log.lift,
        'speed': log.speed,
        'command': log.voltage,
    }
    assert len(graph['t']) == len(log.t) == round(SECONDS * 1000)
    for name, synthetic in columns.items():
        assert np.array_equal(
            graph[name], synthetic
        ), f'{name}: max |difference| {np.max(np.abs(graph[name] - synthetic))}'

    # the monitor's inputs: the sensor's measurements and the aero states, as published
    steps = np.round(log.t * 1e9).astype(np.int64)
    stamps, sensor = _recorded(
        record, T.SENSOR_MEASUREMENT, ('gap', 'current', 'gap_acceleration')
    )
    assert np.array_equal(stamps, steps)
    assert np.array_equal(sensor, np.stack([log.gap_meas, log.current_meas, log.accel_meas], 1))
    stamps, aero = _recorded(record, T.AERO_STATE, T.AERO_STATE_FIELDS)
    assert np.array_equal(stamps[: len(steps)], steps)  # the aero node runs one step ahead
    assert np.array_equal(aero[: len(steps)], np.stack([log.speed, log.wind_speed, log.lift], 1))
    # the realistic sensor is not the plant: noise and latency are in the monitor's inputs
    assert not np.array_equal(log.gap_meas, log.gap)
