"""
Integration: the loop that runs is the sampled-data model, and lockstep is deterministic.

* 300 km/h (C_L = -0.03, pair well damped), 10 s lockstep at 1 kHz: the frequency and decay rate
  fitted to the gap oscillation match the sampled-data pair (-0.180 +- 6.320j) within 2 % and 5 %,
  while the continuous pair (-0.216 +- 6.355j) is ~20 % off in decay rate -- the loop adds no
  unexplained delay.
* Determinism: two runs with the same config and seed (gusts and realistic sensors on, so every
  random stream is exercised) give bit-identical plant states at every step; another seed differs.

Five runs, 32 s simulated; about 1.5 min wall on the shared 2-core machine.

* The shipped ramp through A (scenario_ramp_A.yaml, 550 -> 720 km/h): the real part of the pair
  fitted in sliding 3 s windows crosses zero within 1.5 % of v_A,eff = 668.66 km/h.
"""

from __future__ import annotations

from _testbed import private_env, run_graph
from maglev_ros.model import sampled
from maglev_ros.model.physics import closed_loop_eigenvalues, MaglevParams
from maglev_ros.testbed.run_summary import fit_oscillation
import numpy as np
import pytest

RATE = 1000.0


@pytest.fixture(scope='module')
def env():
    return private_env()


@pytest.fixture(scope='module')
def run300(env, tmp_path_factory):
    return run_graph(
        env,
        tmp_path_factory.mktemp('r300'),
        'v300',
        [
            'lift_coefficient=-0.03',
            'ka=50',
            'speed_profile=constant',
            'speed_kmh=300',
            'gusts=false',
            'sensor_mode=ideal',
        ],
        10.0,
    )


def pair(s):
    s = np.asarray(s)
    osc = s[np.abs(s.imag) > 1e-6]
    return complex(osc[np.argmax(osc.imag)])


def test_300kmh_matches_sampled_pair(run300):
    assert run300.rc == 0, run300.stderr[-2000:]
    fit = fit_oscillation(run300.log['t'], run300.z(), t_start=1.5)
    p = MaglevParams(lift_coefficient=-0.03, ka=50.0)
    disc = pair(sampled.s_plane(sampled.sampled_eigenvalues(p, 300 / 3.6, RATE, 0), RATE))
    cont = pair(closed_loop_eigenvalues(p, 300 / 3.6))
    err_w = fit['omega'] / disc.imag - 1
    err_s = fit['sigma'] / disc.real - 1
    print(
        f'300 km/h: fitted {fit["sigma"]:+.4f} +- {fit["omega"]:.4f}j; sampled {disc.real:+.4f} '
        f'+- {disc.imag:.4f}j (errors {err_s:+.2%} decay, {err_w:+.2%} frequency); continuous '
        f'{cont.real:+.4f} +- {cont.imag:.4f}j ({fit["sigma"] / cont.real - 1:+.2%}, '
        f'{fit["omega"] / cont.imag - 1:+.2%})'
    )
    assert abs(err_w) < 0.02
    assert abs(err_s) < 0.05
    # the continuous-time pair is clearly not what runs: its decay rate is ~20 % off
    assert abs(fit['sigma'] / cont.real - 1) > 0.10
    assert run300.summary['stable'] is True and run300.summary['completed'] is True


@pytest.fixture(scope='module')
def twins(env, tmp_path_factory):
    work = tmp_path_factory.mktemp('det')
    sets = [
        'speed_profile=ramp',
        'ramp_start_kmh=400',
        'ramp_end_kmh=450',
        'ramp_rate_kmh_s=50',
        'gusts=true',
        'sensor_mode=realistic',
    ]
    return [
        run_graph(env, work, f'run{i}', sets + [f'seed={seed}'], 1.0)
        for i, seed in enumerate((7, 7, 8))
    ]


def test_lockstep_deterministic(twins):
    a, b, c = twins
    for r in twins:
        assert r.rc == 0, r.stderr[-2000:]
        assert r.summary['steps'] == 1000
    for key in ('gap', 'gap_rate', 'current', 'voltage', 'lift', 'speed', 'command'):
        assert np.array_equal(
            a.log[key], b.log[key], equal_nan=True
        ), f'{key} differs between identical runs'
    # a different seed gives a different run (the comparison above can fail)
    assert not np.array_equal(a.log['gap'], c.log['gap'])
    assert not np.array_equal(a.log['lift'], c.log['lift'])


@pytest.fixture(scope='module')
def ramp_A(env, tmp_path_factory):
    return run_graph(
        env,
        tmp_path_factory.mktemp('rampA'),
        'rampA',
        [],
        19.0,
        extra=['--scenario', 'scenario_ramp_A.yaml'],
    )


def test_ramp_A_scenario_crosses_sampled_critical_speed(ramp_A):
    """Shipped ramp through v_A: the real part (sliding 3 s windows) crosses zero at v_A,eff."""
    assert ramp_A.rc == 0, ramp_A.stderr[-2000:]
    t, z, v = ramp_A.log['t'], ramp_A.z(), ramp_A.log['speed'] * 3.6
    centres, sigmas = [], []
    for t0 in np.arange(2.0, 16.01, 0.5):
        fit = fit_oscillation(t, z, t0, t0 + 3.0)
        centres.append(v[int((t0 + 1.5) * RATE)])
        sigmas.append(fit['sigma'])
    centres, sigmas = np.asarray(centres), np.asarray(sigmas)
    # sigma(v) is smooth and nearly linear over 565..705
    # km/h: a quadratic through the windows, its root
    coef = np.polyfit(centres, sigmas, 2)
    assert (
        np.polyval(np.polyder(coef), centres).min() > 0
    ), 'the pair moves right as the speed grows'
    roots = np.roots(coef)
    roots = roots[np.isreal(roots)].real
    crossing = float(roots[np.argmin(np.abs(roots - centres.mean()))])
    print(
        f'ramp A: windowed real part crosses zero at {crossing:.1f} km/h (sampled-data v_A,eff '
        '668.66, continuous 721.7)'
    )
    assert crossing == pytest.approx(668.66, rel=0.015)
    assert (
        ramp_A.summary['stable'] is False and ramp_A.summary['final_growth_rate'] > 0
    )  # past v_A,eff at the end
