"""
Gains for a target speed (maglev_ros/model/design.py, ``maglev analyze design``).

Numbers from docs/analysis.md, "Gains for a target speed" (600 km/h, 10 % margin, C_L in
[-0.05, 0.05], 1 kHz, d = 0):

* the region check (batched multipliers at five operating currents) agrees with the
  critical-speed scan of both ends of the C_L range on 60 random gain sets (every one);
* the configured gains (kp 2e4, kd 500, ka 50) are outside the region (sampled v_A at C_L = -0.05:
  509.3 km/h); the recommended ones (the feasible gains closest to them that still decay at
  >= 0.25 1/s) are inside, and the scan puts their v_A and v_B above 660 km/h;
* through the running graph, 600 km/h at C_L = -0.05, 8 s lockstep from a 0.5 mm offset: with the
  recommended gains the pair decays at the rate of the sampled model (within 15 %), with the
  configured gains it grows (the model's rate within 15 %);
* bad input: a target no gains meet names the constraint that fails (A end, B end, both, or lift
  above the weight) in one line, exit 2.
"""

from __future__ import annotations

import subprocess

from _testbed import MAGLEV, private_env, run_graph
from maglev_ros.commands.analyze_design import design_report
from maglev_ros.model import design, sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.params import defaults
from maglev_ros.testbed.run_summary import fit_oscillation
import numpy as np
import pytest

P = MaglevParams()
RANGE = (-0.05, 0.05)
TARGET_KMH = 600.0


@pytest.fixture(scope='module')
def report():
    return design_report(defaults(), TARGET_KMH, 0.1, RANGE)


def _scan_ok(p: MaglevParams, vmax: float) -> bool:
    for cl in RANGE:
        s = sampled.sampled_critical_speeds(p.with_(lift_coefficient=cl), 1000.0, 0)
        if not s.stable_at_rest:
            return False
        for c in (s.A, s.B):
            if c.speed is not None and c.speed < vmax:
                return False
    return True


def test_region_agrees_with_the_critical_speed_scan(report):
    _, res = report
    rng = np.random.default_rng(12)
    feasible = 0
    for _ in range(60):
        kp = rng.uniform(1.5e4, 3e4)
        kd = float(np.exp(rng.uniform(np.log(150.0), np.log(3000.0))))
        ka = rng.uniform(0.0, 200.0)
        by_region = bool(
            design.worst_abscissa(P, kp, kd, ka, res.currents, 1000.0, 0).max() < 0
        )
        assert by_region == _scan_ok(P.with_(kp=kp, kd=kd, ka=ka), res.max_speed), (kp, kd, ka)
        feasible += by_region
    assert 5 <= feasible <= 55  # both outcomes were exercised


def test_recommended_gains_are_inside_and_the_configured_ones_outside(report):
    rep, res = report
    assert not rep['configured_feasible']
    rec = rep['recommended']
    assert rec['worst_decay_rate'] >= 0.25
    assert rec['scan']['low']['critical_speed_A_kmh'] > 660.0
    b = rec['scan']['high']['critical_speed_B_kmh']
    assert b is None or b > 660.0
    v_a = sampled.sampled_critical_speeds(P.with_(lift_coefficient=-0.05), 1000.0, 0).A.speed_kmh
    assert v_a == pytest.approx(509.26, abs=0.05)
    assert 0 < rep['feasible_points'] < rep['grid_points']


@pytest.mark.parametrize('which', ['recommended', 'configured'])
def test_graph_run_at_the_target_speed(report, tmp_path, which):
    rep, _ = report
    gains = rep['recommended'] if which == 'recommended' else rep['configured_gains']
    sets = [
        'speed_profile=constant',
        f'speed_kmh={TARGET_KMH}',
        'lift_coefficient=-0.05',
        'gusts=false',
        'sensor_mode=ideal',
        'initial_gap_offset=0.0005',
        f"kp={gains['kp']!r}",
        f"kd={gains['kd']!r}",
        f"ka={gains['ka']!r}",
    ]
    run = run_graph(private_env(), tmp_path, which, sets, 8.0)
    assert run.rc in (0, 1), run.stderr[-2000:]
    q = P.with_(lift_coefficient=-0.05, kp=gains['kp'], kd=gains['kd'], ka=gains['ka'])
    mu = sampled.sampled_eigenvalues(q, TARGET_KMH / 3.6, 1000.0, 0)
    pair = sampled.s_plane(mu, 1000.0)
    model_sigma = float(pair[np.argmax(pair.imag)].real)
    z = run.z()
    end = len(z) if which == 'recommended' else int(np.argmax(np.abs(z) > 2e-3)) or len(z)
    fit = fit_oscillation(run.log['t'][:end], z[:end], t_start=1.0)
    if which == 'recommended':
        assert model_sigma < 0 and fit['sigma'] < 0
    else:
        assert model_sigma > 0 and fit['sigma'] > 0
    assert fit['sigma'] == pytest.approx(model_sigma, rel=0.15)


@pytest.mark.parametrize(
    'args,message',
    [
        (['--target-speed', '3000'], 'exceeds the weight'),
        (['--target-speed', '5000', '--lift-coefficient-range=0.3,0.3'], 'critical speed B'),
        (['--target-speed', '2600', '--lift-coefficient-range=-0.05,0.3'], 'no gains meet both'),
        (['--target-speed', '-5'], "invalid value for '--target-speed'"),
        (['--target-speed', '600', '--margin', 'x'], '--margin'),
        (['--target-speed', '600', '--lift-coefficient-range=0.05,-0.05'], 'LOW <= HIGH'),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    if not any(a.startswith('--lift-coefficient-range') for a in args):
        args = ['--lift-coefficient-range=-0.05,0.05', *args]
    cmd = [*MAGLEV, 'analyze', 'design', *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
