"""End-to-end tests of ``maglev analyze log`` (offline monitor on a log). Wall time ~20 s."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess

from helpers.synthetic_loop import ramp_profile, simulate
from maglev_ros.model.physics import MaglevParams
import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


def _analyze(maglev_cmd, *args):
    return subprocess.run(
        maglev_cmd + ['analyze', 'log', *map(str, args)],
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_npz_synthetic_ramp(maglev_cmd, tmp_path):
    p = MaglevParams(lift_coefficient=-0.03)
    log = simulate(p, 14.0, ramp_profile(560 / 3.6, 10 / 3.6), seed=2)
    path = tmp_path / 'synthetic.npz'
    np.savez(
        path,
        t=log.t,
        gap=log.gap_meas,
        current=log.current_meas,
        speed=log.speed,
        wind_speed=log.wind_speed,
        lift=log.lift,
        voltage=log.voltage,
        gap_acceleration=log.accel_meas,
    )
    proc = _analyze(maglev_cmd, path, '--json', '--out', tmp_path)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep['critical_speed_A_kmh'] == pytest.approx(668.66, abs=0.05)
    assert rep['critical_speed_B_kmh'] is None
    assert rep['continuous_critical_speed_A_kmh'] == pytest.approx(721.67, abs=0.05)
    assert 0.8 * 668.66 <= rep['first_warn']['speed_kmh'] <= 0.95 * 668.66
    assert rep['first_error']['speed_kmh'] >= 0.99 * 668.66
    assert rep['data_prediction']['kind'] == 'A'
    assert abs(rep['data_prediction']['speed_kmh'] / 668.66 - 1) < 0.03
    png = Path(rep['png'])
    assert png.is_file() and png.stat().st_size > 10_000


def test_sample_bag_ramp_a(maglev_cmd, tmp_path):
    """The shipped recording of the graph (no gusts): model-based flags at 0.9 and 1.0 v_A,eff."""
    proc = _analyze(maglev_cmd, REPO / 'bags' / 'ramp_A.mcap', '--json', '--out', tmp_path)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert 'complete' in rep['read']
    assert rep['first_warn']['speed_kmh'] == pytest.approx(0.9 * 668.66, abs=3.0)
    assert 668.66 <= rep['first_error']['speed_kmh'] <= 1.01 * 668.66
    assert rep['inputs_invalid'] == {'sensor': 0, 'command': 0, 'aero': 0}
    assert Path(rep['png']).is_file()
    text = _analyze(maglev_cmd, REPO / 'bags' / 'ramp_A.mcap', '--no-plot')
    assert (
        text.returncode == 0
        and 'first WARN: t = ' in text.stdout
        and 'critical speeds (sampled loop): A 668.7' in text.stdout
    )


def test_bad_inputs(maglev_cmd, tmp_path):
    proc = _analyze(maglev_cmd, tmp_path / 'missing.mcap')
    assert proc.returncode == 2 and 'not found' in proc.stderr and 'Traceback' not in proc.stderr
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not an mcap file at all')
    proc = _analyze(maglev_cmd, junk)
    assert (
        proc.returncode == 2 and 'cannot be read' in proc.stderr and 'Traceback' not in proc.stderr
    )
    npz = tmp_path / 'partial.npz'
    np.savez(npz, t=np.arange(10.0), gap=np.zeros(10))
    proc = _analyze(maglev_cmd, npz)
    assert proc.returncode == 2 and 'lacks arrays' in proc.stderr
    proc = _analyze(maglev_cmd, REPO / 'bags' / 'ramp_A.mcap', '--set', 'warn_margin=7')
    assert proc.returncode == 2 and 'warn_margin' in proc.stderr


def test_truncated_log_gives_the_readable_part(maglev_cmd, tmp_path):
    data = (REPO / 'bags' / 'ramp_A.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: len(data) // 2])
    proc = _analyze(maglev_cmd, cut, '--json', '--no-plot')
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert 'DAMAGED' in rep['read']
    assert 5.0 < rep['duration_s'] < 15.0


@pytest.mark.parametrize('bag', ['ramp_A.mcap', 'ramp_B.mcap'])
def test_offline_monitor_reproduces_the_live_flags_of_the_sample_bags(bag):
    """
    The monitor node and ``analyze log`` run the same stamp-driven updates.

    On the shipped recordings every live ``critical_speed`` status (stamp, level, message) is
    reproduced offline.
    """
    from maglev_ros import params
    from maglev_ros.commands import analyze_log

    arrays, log_values, live, _read = analyze_log.read_mcap(str(REPO / 'bags' / bag))
    values = params.defaults()
    values.update(log_values)
    reps, _summary = analyze_log.analyze(arrays, values)
    offline = {round(r.stamp * 1e9): (r.critical.level, r.critical.message) for r in reps}
    recorded = {round(stamp * 1e9): (level, message) for stamp, level, message, _speed in live}
    assert len(recorded) >= 100 and {lv for lv, _m in recorded.values()} == {0, 1, 2}
    assert set(recorded) <= set(offline) and len(offline) - len(recorded) <= 1
    assert [s for s in recorded if recorded[s] != offline[s]] == []
