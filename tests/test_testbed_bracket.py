"""
Integration: the real node graph brackets the critical speeds of docs/model.md section 7.

The real node graph (4 processes, SHM, lockstep 1 kHz, ideal sensors, steady wind) brackets the
sampled-data critical speeds of docs/model.md section 7.

A: C_L = -0.03, ka = 50, v_A,eff = 668.66 km/h (d = 0) and 548.14 km/h (control_delay_steps = 1);
a constant-speed run at 0.97 v decays and at 1.03 v grows. The growth rate of the gap oscillation
is fitted (second-order Prony fit over 2..T s, after the fast real root has died out) and compared
with the real part of the sampled-data pair (+-0.0126 1/s and +-0.0088 1/s there). B: C_L = +0.03,
v_B = 1868.44 km/h: stable at 0.97 v_B, runs away at 1.03 v_B.

Six runs, 80 s simulated in all; about 2-3 min wall on the shared 2-core machine.
"""

from __future__ import annotations

from _testbed import private_env, run_graph
from maglev_ros.model import sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.testbed.run_summary import fit_oscillation
import numpy as np
import pytest

RATE = 1000.0
V_A = {0: 668.66, 1: 548.14}  # km/h, sampled.py at 1 kHz (C_L = -0.03, ka = 50)
V_B = 1868.44  # km/h
T_A = 14.0  # s per A run: +-0.009..0.013 1/s changes the envelope by 12..20 %
T_B = 12.0
SIGMA_TOL = 0.002  # 1/s, fitted vs sampled-data real part


@pytest.fixture(scope='module')
def env():
    return private_env()


def sampled_pair(cl: float, speed_kmh: float, delay: int) -> complex:
    p = MaglevParams(lift_coefficient=cl, ka=50.0)
    s = sampled.s_plane(sampled.sampled_eigenvalues(p, speed_kmh / 3.6, RATE, delay), RATE)
    osc = s[np.abs(s.imag) > 1e-6]
    return complex(osc[np.argmax(osc.imag)])


@pytest.fixture(scope='module')
def runs_A(env, tmp_path_factory):
    work = tmp_path_factory.mktemp('bracket_A')
    out = {}
    for d, v in V_A.items():
        for f in (0.97, 1.03):
            out[d, f] = run_graph(
                env,
                work,
                f'A_d{d}_{f}',
                [
                    'lift_coefficient=-0.03',
                    'ka=50',
                    f'control_delay_steps={d}',
                    'speed_profile=constant',
                    f'speed_kmh={f * v}',
                    'gusts=false',
                    'sensor_mode=ideal',
                ],
                T_A,
            )
    return out


@pytest.fixture(scope='module')
def runs_B(env, tmp_path_factory):
    work = tmp_path_factory.mktemp('bracket_B')
    return {
        f: run_graph(
            env,
            work,
            f'B_{f}',
            [
                'lift_coefficient=0.03',
                'speed_profile=constant',
                f'speed_kmh={f * V_B}',
                'gusts=false',
                'sensor_mode=ideal',
            ],
            T_B,
        )
        for f in (0.97, 1.03)
    }


@pytest.mark.parametrize('delay', [0, 1])
@pytest.mark.parametrize('factor', [0.97, 1.03])
def test_critical_speed_A_bracket(runs_A, delay, factor):
    run = runs_A[delay, factor]
    assert run.rc == 0, run.stderr[-2000:]
    assert run.summary['completed'] and run.summary['steps'] == int(T_A * RATE)
    fit = fit_oscillation(run.log['t'], run.z(), t_start=2.0)
    expected = sampled_pair(-0.03, factor * V_A[delay], delay)
    print(
        f'A d={delay} {factor:.2f} v_A,eff: fitted sigma {fit["sigma"]:+.5f} 1/s, omega '
        f'{fit["omega"]:.4f} rad/s; sampled-data {expected.real:+.5f} {expected.imag:.4f}'
    )
    if factor < 1:
        assert fit['sigma'] < 0, 'below the sampled critical speed the oscillation must decay'
        assert run.summary['stable'] is True
    else:
        assert fit['sigma'] > 0, 'above the sampled critical speed the oscillation must grow'
        assert run.summary['stable'] is False
    assert fit['sigma'] == pytest.approx(expected.real, abs=SIGMA_TOL)
    assert fit['omega'] == pytest.approx(expected.imag, rel=0.01)


def test_critical_speed_B_bracket(runs_B):
    below, above = runs_B[0.97], runs_B[1.03]
    assert below.rc == 0 and above.rc == 0, (below.stderr[-1000:], above.stderr[-1000:])
    assert below.summary['stable'] is True
    assert below.summary['max_gap_deviation'] <= 0.00051  # never beyond the initial 0.5 mm offset
    assert not any(below.summary['limits'][k] for k in ('rail_contact', 'gap_stop'))
    assert above.summary['stable'] is False
    hit = [k for k in ('rail_contact', 'gap_stop') if above.summary['limits'][k]]
    dev = np.abs(above.z())
    print(
        f'B 1.03 v_B: limits hit {hit}, first at step {above.summary["limits_first_step"]}; '
        f'max deviation {dev.max() * 1e3:.2f} mm'
    )
    assert hit or dev.max() > 0.004, 'past v_B the gap must run away (leave +-4 mm or hit a limit)'
    # the runaway is the real root: compare its rate over the first, still linear 2 mm
    t, z = above.log['t'], above.z()
    window = (t > 1.5) & (np.abs(z) < 0.002)
    rate = np.polyfit(t[window], np.log(np.abs(z[window])), 1)[0]
    p = MaglevParams(lift_coefficient=0.03)
    mu = sampled.sampled_eigenvalues(p, 1.03 * V_B / 3.6, RATE, 0)
    real_root = float(np.max(sampled.s_plane(mu, RATE)[np.abs(mu.imag) < 1e-9].real))
    print(
        f'B 1.03 v_B: fitted runaway rate {rate:+.4f} 1/s, sampled-data real root '
        f'{real_root:+.4f} 1/s'
    )
    assert rate == pytest.approx(real_root, rel=0.10)
