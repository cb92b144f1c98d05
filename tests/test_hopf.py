"""
Past critical speed A: the Hopf bifurcation's type and the limit cycle (maglev_ros/model/hopf.py).

Numbers from docs/analysis.md, "Past critical speed A" (study defaults: C_L = -0.03, ka = 50):

* normal form of the continuous loop at v_A = 721.67 km/h: pair +-6.4596j, cubic coefficient
  c1 = -0.01597 - 0.02492j, first Lyapunov coefficient l1 = -0.002472 (supercritical), cycle
  amplitude 63.3 mm * sqrt(v/v_A - 1); c1 does not depend on the finite-difference step (0.2 %),
  and l1 does not depend on C_L at all (at v_A the operating current I_A is fixed by the gains);
* the simulated nonlinear loop at 1.005 v_A settles on a cycle of 4.63 mm against 4.48 mm
  predicted (tolerance 10 %); below v_A every start decays;
* the sampled loop (1 kHz, d = 0): the growth of small oscillations in the simulation equals the
  linear model's multiplier (5 %), and falls with the amplitude (beta = -113 1/(s m^2), within
  15 % of the continuous loop's -121.5): supercritical too;
* through the running graph (lockstep, composed, 40 s at 1.005 v_A,eff = 672.0 km/h): a run
  below the cycle grows and one above it decays, each at the rate the rclpy-free simulation has
  at that amplitude (measured: 0.1 % apart; tolerance 10 %), so the cycle (4.31 mm) lies between;
* past B (C_L = +0.03, v_B = 1868.44 km/h), at 1.05 v_B from 0.5 mm: the real root (0.382 1/s,
  sampled 0.389) carries the magnet onto the rail in 7.25 s (sampled 7.12) or onto the stop,
  within 2 % of the linear runaway ``ln(distance/offset)/root``;
* bad input: no critical speed A (downward lift), a --png path that is not .png: one line, exit 2.
"""

from __future__ import annotations

import subprocess
import sys

from _testbed import MAGLEV, private_env, run_graph
from maglev_ros.commands.analyze_hopf import hopf_report
from maglev_ros.model import hopf
from maglev_ros.model.physics import MaglevParams
from maglev_ros.params import defaults
import numpy as np
import pytest

P = MaglevParams()


@pytest.fixture(scope='module')
def normal_form():
    return hopf.hopf_normal_form(P)


def test_normal_form_at_the_study_default(normal_form):
    nf = normal_form
    assert nf.speed * 3.6 == pytest.approx(721.67, abs=0.01)
    assert nf.omega == pytest.approx(6.4596, abs=1e-3)
    assert nf.c1.real == pytest.approx(-0.01597, rel=0.01)
    assert nf.c1.imag == pytest.approx(-0.02492, rel=0.01)
    assert nf.first_lyapunov_coefficient == pytest.approx(-0.002472, rel=0.01)
    assert nf.hopf_type == 'supercritical'
    assert nf.amplitude_coefficient == pytest.approx(0.0633, rel=0.02)
    assert nf.amplitude(nf.speed * 0.999) is None


def test_normal_form_does_not_depend_on_the_difference_step(normal_form):
    other = hopf.hopf_normal_form(P, step=1e-3)
    assert other.c1.real == pytest.approx(normal_form.c1.real, rel=2e-3)


@pytest.mark.parametrize('lift_coefficient', [-0.01, -0.02, -0.05, -0.06])
def test_first_lyapunov_coefficient_depends_on_the_gains_only(normal_form, lift_coefficient):
    nf = hopf.hopf_normal_form(P.with_(lift_coefficient=lift_coefficient))
    assert nf.first_lyapunov_coefficient == pytest.approx(
        normal_form.first_lyapunov_coefficient, rel=1e-3
    )
    assert nf.speed != pytest.approx(normal_form.speed, rel=0.01)  # a different speed
    # another ka is another operating point at v_A: another coefficient
    assert hopf.hopf_normal_form(P.with_(ka=60.0)).first_lyapunov_coefficient == pytest.approx(
        -0.00159, rel=0.02
    )


def test_continuous_cycle_matches_the_normal_form(normal_form):
    v = 1.005 * normal_form.speed
    orbit = hopf.orbit_amplitude(P, v, duration=30.0)
    assert orbit.kind == 'cycle'
    assert orbit.amplitude == pytest.approx(normal_form.amplitude(v), rel=0.10)
    below = hopf.orbit_amplitude(P, 0.99 * normal_form.speed, duration=16.0, starts=[1e-3, 4e-3])
    assert below.kind == 'decays'


def test_sampled_loop_is_supercritical_and_matches_its_linear_model(normal_form):
    va = hopf.effective_critical_speed_A(P, 1000.0, 0)
    assert va * 3.6 == pytest.approx(668.66, abs=0.01)
    env = hopf.envelope_growth(
        P, 1.005 * va, np.geomspace(2e-4, 3e-3, 6), control_rate=1000.0, duration=24.0
    )
    alpha, beta = hopf.growth_curvature(env)
    linear = float(hopf.linear_growth_rate(P, 1.005 * va, 1000.0, 0))
    assert alpha == pytest.approx(linear, rel=0.05)
    beta_normal_form = normal_form.c1.real / (2 * normal_form.gap_share * 0.01) ** 2
    assert beta < 0
    assert beta == pytest.approx(beta_normal_form, rel=0.15)


def _envelope_rate(z: np.ndarray, period: float, settle: float = 4.0, rate: float = 1000.0):
    n = int(round(period * rate))
    z = np.abs(z[int(settle * rate):])
    cycles = len(z) // n
    peaks = z[: cycles * n].reshape(cycles, n).max(axis=1)
    slope = np.polyfit(np.arange(cycles) * period, np.log(peaks), 1)[0]
    return float(np.exp(np.log(peaks).mean())), float(slope)


def test_graph_runs_bracket_the_limit_cycle(tmp_path):
    va = hopf.effective_critical_speed_A(P, 1000.0, 0)
    v = 1.005 * va
    _, period = hopf._mode_shape(P, v)
    curve = hopf.envelope_growth(
        P, v, np.geomspace(1e-3, 7e-3, 8), control_rate=1000.0, duration=40.0
    )
    orbit = hopf.orbit_amplitude(P, v, control_rate=1000.0, duration=30.0)
    assert orbit.kind == 'cycle'
    env = private_env()
    measured = []
    for offset in (0.0025, 0.009):  # peak deviation ~1.6 mm (below the cycle), ~5.4 mm (above)
        run = run_graph(
            env,
            tmp_path,
            f'offset{offset}',
            [
                'speed_profile=constant',
                f'speed_kmh={v * 3.6!r}',
                'gusts=false',
                'sensor_mode=ideal',
                f'initial_gap_offset={offset}',
                'lift_coefficient=-0.03',
                'ka=50',
            ],
            40.0,
        )
        assert run.rc == 0, run.stderr[-2000:]
        assert run.summary['limits']['rail_contact'] == 0
        amplitude, rate = _envelope_rate(run.z(), period)
        expected = float(np.interp(amplitude, curve.amplitude, curve.growth_rate))
        assert rate == pytest.approx(expected, rel=0.10), (offset, amplitude)
        measured.append((amplitude, rate))
    (low_a, low_rate), (high_a, high_rate) = measured
    assert low_rate > 0 > high_rate
    assert low_a < orbit.amplitude < high_a


@pytest.mark.parametrize('control_rate', [None, 1000.0])
def test_past_b_the_magnet_runs_away_exponentially_to_a_limit(control_rate):
    q = P.with_(lift_coefficient=0.03)
    vb = 1868.44 / 3.6
    r = hopf.runaway(q, 1.05 * vb, [-5e-4, 5e-4], control_rate=control_rate, duration=30.0)
    assert r.limit == ['rail', 'stop']  # a smaller gap ends on the rail, a larger on the stop
    assert r.growth_rate == pytest.approx(0.382 if control_rate is None else 0.389, abs=0.003)
    assert np.allclose(r.time, r.predicted_time, rtol=0.02)  # ln(distance/offset)/root
    assert r.time[0] == pytest.approx(7.25 if control_rate is None else 7.12, abs=0.1)


def test_report_keys_and_types():
    report = hopf_report(defaults(), ratios=(1.005,), touch=False, duration=20.0)
    assert report['hopf_type'] == 'supercritical'
    assert report['sampled_hopf_type'] == 'supercritical'
    assert report['first_lyapunov_coefficient'] == pytest.approx(-0.002472, rel=0.01)
    assert report['amplitude_coefficient_m'] == pytest.approx(0.0633, rel=0.02)
    assert report['sampled_amplitude_coefficient_m'] == pytest.approx(0.0612, rel=0.10)
    assert len(report['across_lift']) == 12


@pytest.mark.parametrize(
    'args,message',
    [
        (['--set', 'lift_coefficient=0.03'], 'critical speed A is never reached'),
        (['--png', 'out.txt'], "invalid value for '--png'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    proc = subprocess.run(
        [*MAGLEV, 'analyze', 'hopf', '--quiet', *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not list(tmp_path.iterdir())


if __name__ == '__main__':  # pragma: no cover
    sys.exit(pytest.main([__file__, '-q']))
