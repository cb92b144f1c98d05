"""
Physics core against docs/model.md.

The study's tables, derived values, sampled loop, trends, nonlinear plant.

Pure unit tests (no ROS). Reference numbers are copied from docs/model.md here on purpose (not
imported from the code under test). Wall time: about 3 s on an idle core.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault(
    'OPENBLAS_NUM_THREADS', '1'
)  # batched small expm is much slower with BLAS threads

from maglev_ros.model import physics as ph  # noqa: E402
from maglev_ros.model import sampled as sp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

KMH = 3.6
LIFT = (0.01, 0.02, 0.03, 0.04, 0.05, 0.06)
# docs/model.md section 6 (the study's Table 2)
TABLE_A = {
    50.0: (1278.2, 892.5, 721.7, 619.8, 550.3, 499.0),
    60.0: (1821.0, 1276.3, 1035.1, 891.2, 793.1, 720.6),
}
TABLE_B = (3264.4, 2297.0, 1868.4, 1613.0, 1438.6, 1309.9)  # study Table 3
SAMPLED = [
    (1000.0, 0, 668.7),
    (1000.0, 1, 548.1),
    (1000.0, 2, 395.0),  # docs/model.md section 7
    (2000.0, 0, 695.6),
    (10000.0, 0, 716.5),
    (200.0, 0, 397.5),
]
P0 = ph.MaglevParams()

CELLS_A = [(ka, cl, TABLE_A[ka][j]) for ka in (50.0, 60.0) for j, cl in enumerate(LIFT)]
CELLS_B = [(ka, cl, TABLE_B[j]) for ka in (50.0, 60.0) for j, cl in enumerate(LIFT)]


def kmh(speed_and_reached):
    speed, reached = speed_and_reached
    assert bool(reached)
    return float(speed) * KMH


# --- the study's tables ---------------------------------------------------------------------


@pytest.mark.parametrize('ka, cl, printed', CELLS_A)
def test_table2_critical_speed_A_closed_form(ka, cl, printed):
    assert kmh(ph.critical_speed_A(P0.with_(ka=ka, lift_coefficient=-cl))) == pytest.approx(
        printed, abs=0.05
    )


@pytest.mark.parametrize('ka, cl, printed', CELLS_B)
def test_table3_critical_speed_B_closed_form(ka, cl, printed):
    assert kmh(ph.critical_speed_B(P0.with_(ka=ka, lift_coefficient=cl))) == pytest.approx(
        printed, abs=0.05
    )


@pytest.mark.parametrize(
    'kind, ka, cl',
    [('A', ka, -cl) for ka, cl, _ in CELLS_A] + [('B', ka, cl) for ka, cl, _ in CELLS_B],
)
def test_eigenvalue_scan_matches_closed_form(kind, ka, cl):
    p = P0.with_(ka=ka, lift_coefficient=cl)
    closed = kmh((ph.critical_speed_A if kind == 'A' else ph.critical_speed_B)(p))
    scan = ph.scan_first_instability(p)
    assert scan.kind == kind
    assert scan.speed * KMH == pytest.approx(closed, abs=0.1)


def test_eq22_misprint_extra_delta0_squared_is_wrong():
    p = P0.with_(lift_coefficient=0.03)
    # the study's printed Eq. 22: F_B divided by an extra delta0^2
    printed_load = (
        p.vacuum_permeability
        * p.pole_area
        * p.turns**2
        * p.kp**2
        / (4 * p.resistance**2 * p.nominal_gap**2)
    )
    printed = (
        math.sqrt(
            (printed_load - p.mass * p.gravity)
            / (0.5 * p.lift_coefficient * p.air_density * p.reference_area)
        )
        - p.wind_speed
    ) * KMH
    assert abs(printed - 1868.4) > 1e5  # ~426 000 km/h: nowhere near the study's Table 3
    assert kmh(ph.critical_speed_B(p)) == pytest.approx(1868.4, abs=0.05)
    from maglev_ros.commands.analyze import printed_vb_formula

    assert printed_vb_formula(p) * KMH == pytest.approx(printed, rel=1e-9)


# --- "never reached" is None / not reached, never a NaN for the user ------------------------


@pytest.mark.parametrize(
    'kind, changes',
    [
        ('A', {'lift_coefficient': +0.03}),  # downward lift never reaches A (F_A < m g)
        ('B', {'lift_coefficient': -0.03}),  # upward lift never reaches B (F_B > m g)
        ('A', {'lift_coefficient': 0.0}),  # no lift
        ('B', {'lift_coefficient': 0.0}),
        ('A', {'air_density': 0.0}),
        ('A', {'kp': 25000.0}),  # F_A > m g: radicand < 0 (unstable at rest)
        ('A', {'kp': 300.0}),  # kp < R kd / L0: no Hopf boundary at I0 > 0
        (
            'B',
            {'kp': 10000.0, 'lift_coefficient': 0.03},
        ),  # F_B < m g: radicand < 0 for downward lift
        (
            'A',
            {'lift_coefficient': -1.0, 'wind_speed': 50.0},
        ),  # sqrt(radicand) < U: critical speed < 0
    ],
)
def test_never_reached(kind, changes):
    p = P0.with_(**changes)
    speed, reached = (ph.critical_speed_A if kind == 'A' else ph.critical_speed_B)(p)
    assert not bool(reached)
    assert ph.critical_speeds(p)[kind].speed is None
    assert ph.critical_speeds(p)[kind].speed_kmh is None


def test_radicand_negative_means_already_past_the_boundary():
    p = P0.with_(kp=25000.0)  # F_A > m g: the Hopf boundary lies at a load above the weight
    assert float(ph.critical_load_A(p)) > float(p.weight)
    assert ph.scan_first_instability(p) == ph.Instability('A', 0.0)


def test_hold_first_instability():
    # magnet that cannot be held even at rest (upward lift > weight of 1 kg)
    assert ph.scan_first_instability(P0.with_(mass=1.0)) == ph.Instability('hold', 0.0)
    # gains stable all the way until the lift exceeds the weight
    p = P0.with_(kp=5.0e4, kd=1.0e5)
    hold = ph.max_holdable_speed(p)
    assert hold * KMH == pytest.approx(3771.36, abs=0.05)
    assert ph.scan_first_instability(p) == ph.Instability('hold', hold)
    # no lift, default gains: stable over the whole range
    assert ph.scan_first_instability(P0.with_(lift_coefficient=0.0)) == ph.Instability(None, None)


# --- docs/model.md section 5 derived values ------------------------------------------------------


def test_derived_values_at_rest():
    assert float(ph.inductance(P0)) == pytest.approx(12.868, abs=5e-4)
    eq = ph.equilibrium(P0, 0.0)
    assert bool(eq.exists)
    assert float(eq.current) == pytest.approx(17.88, abs=5e-3)
    assert float(eq.voltage) == pytest.approx(10.0 * float(eq.current))
    eig = ph.closed_loop_eigenvalues(P0, 0.0)
    np.testing.assert_allclose(eig, [-0.272 + 6.329j, -0.272 - 6.329j, -4.490], atol=1e-3)


def test_eigenvalues_at_critical_speed_A():
    va = float(ph.critical_speed_A(P0)[0])
    eig = ph.closed_loop_eigenvalues(P0, va)
    np.testing.assert_allclose(eig, [6.46j, -6.46j, -4.95], atol=5e-3)
    assert abs(eig[0].real) < 1e-9
    # and the beta^2 = a2 of docs/model.md section 4
    assert eig[0].imag ** 2 == pytest.approx(
        float(ph.routh_hurwitz_margins(P0, va)['a2']), rel=1e-9
    )


def test_no_equilibrium_gives_nan_eigenvalues_not_exceptions():
    p = P0.with_(mass=1.0)
    assert not bool(ph.equilibrium(p, 0.0).exists)
    assert np.isnan(ph.closed_loop_eigenvalues(p, 0.0)).all()
    assert np.isnan(sp.sampled_eigenvalues(p, 0.0, 1000.0)).all()


# --- docs/model.md section 7: sampled, delayed loop ----------------------------------------------


@pytest.mark.parametrize('rate, delay, expected', SAMPLED)
def test_sampled_table(rate, delay, expected):
    r = sp.sampled_critical_speeds(P0, rate, delay)
    assert r.stable_at_rest
    assert r.A.speed_kmh == pytest.approx(expected, abs=0.5)
    assert sp.sampled_first_instability(P0, rate, delay).kind == 'A'


def test_sampled_100hz_unstable_at_rest():
    r = sp.sampled_critical_speeds(P0, 100.0, 0)
    assert not r.stable_at_rest
    assert sp.sampled_first_instability(P0, 100.0, 0) == ph.Instability('A', 0.0)


def test_sampled_converges_to_continuous():
    va = float(ph.critical_speed_A(P0)[0]) * KMH
    errors = [
        va - sp.sampled_critical_speeds(P0, rate, 0).A.speed_kmh for rate in (1e3, 1e4, 1e5, 1e6)
    ]
    assert all(e > 0 for e in errors)  # sampling only lowers v_A here
    assert all(b < a / 5 for a, b in zip(errors, errors[1:]))  # ~1/rate convergence, monotone
    assert errors[-1] < 0.1  # km/h at 1 MHz
    # more delay is always worse at a fixed rate
    d = [sp.sampled_critical_speeds(P0, 1000.0, k).A.speed_kmh for k in (0, 1, 2)]
    assert d[0] > d[1] > d[2]


def test_sampled_pair_at_300kmh():
    s = sp.s_plane(sp.sampled_eigenvalues(P0, 300 / KMH, 1000.0, 0), 1000.0)
    pair = s[np.argmax(s.imag)]
    assert pair.real == pytest.approx(-0.180, abs=1e-3)
    assert pair.imag == pytest.approx(6.320, abs=1e-3)
    cont = ph.closed_loop_eigenvalues(P0, 300 / KMH)[0]
    assert cont.real == pytest.approx(-0.216, abs=1e-3)
    assert cont.imag == pytest.approx(6.355, abs=1e-3)


def test_sampled_multipliers_converge_to_exp_of_continuous():
    rate = 1.0e5
    mu = sp.sampled_eigenvalues(P0, 100 / KMH, rate, 0)
    s = np.sort_complex(sp.s_plane(mu, rate))
    np.testing.assert_allclose(
        s, np.sort_complex(ph.closed_loop_eigenvalues(P0, 100 / KMH)), atol=0.01
    )


@pytest.mark.parametrize('rate, delay', [(1000.0, 0), (1000.0, 2), (200.0, 0), (5000.0, 1)])
def test_sampled_B_unchanged_by_sampling_and_delay(rate, delay):
    p = P0.with_(lift_coefficient=0.03)
    r = sp.sampled_critical_speeds(p, rate, delay)
    assert r.B.speed_kmh == pytest.approx(kmh(ph.critical_speed_B(p)), abs=0.01)


def test_sampled_input_checks():
    with pytest.raises(ValueError, match='control_rate'):
        sp.closed_loop_matrix(P0, 17.88, 0.0)
    with pytest.raises(ValueError, match='delay_steps'):
        sp.closed_loop_matrix(P0, 17.88, 1000.0, 1.5)


# --- docs/model.md section 6 trends (vectorised sweeps) ------------------------------------------


def _sweep(kind, **arrays):
    speed, reached = (ph.critical_speed_A if kind == 'A' else ph.critical_speed_B)(
        P0.with_(**arrays)
    )
    assert np.all(reached)
    return speed


@pytest.mark.parametrize('cl', LIFT)
@pytest.mark.parametrize(
    'kind, gain, values, sign',
    [
        # ranges where the boundary is reached (e.g. kp > 20.4e3 puts F_A above the weight:
        # A-unstable at rest)
        ('A', 'kp', np.linspace(12000.0, 20300.0, 31), -1),
        ('A', 'kd', np.linspace(500.0, 1000.0, 26), +1),
        ('A', 'ka', np.linspace(50.0, 100.0, 26), +1),
        ('B', 'kp', np.linspace(18000.0, 30000.0, 31), +1),
    ],
)
def test_trend_in_gains(cl, kind, gain, values, sign):
    speed = _sweep(kind, **{gain: values}, lift_coefficient=-cl if kind == 'A' else cl)
    assert np.all(sign * np.diff(speed) > 0)


@pytest.mark.parametrize(
    'gain, values', [('kd', np.linspace(100.0, 2000.0, 20)), ('ka', np.linspace(0.0, 200.0, 20))]
)
def test_B_independent_of_kd_and_ka(gain, values):
    speed = _sweep('B', **{gain: values}, lift_coefficient=0.03)
    np.testing.assert_allclose(speed * KMH, 1868.443, atol=1e-3)


@pytest.mark.parametrize('kind', ['A', 'B'])
def test_both_fall_as_lift_grows(kind):
    cl = np.linspace(0.005, 0.1, 40)
    speed = _sweep(kind, lift_coefficient=-cl if kind == 'A' else cl)
    assert np.all(np.diff(speed) < 0)


def test_eigenvalue_trends_with_speed():
    speeds = np.linspace(0.0, 700.0, 50) / KMH  # below v_A = 721.7 km/h
    eig = ph.closed_loop_eigenvalues(P0, speeds)
    assert np.all(np.diff(eig[:, 0].real) > 0)  # upward lift: pair's real part rises
    assert np.all(np.diff(eig[:, 2].real) < 0)  # and the real root falls
    speeds = np.linspace(0.0, 1800.0, 50) / KMH  # below v_B = 1868.4 km/h
    eig = ph.closed_loop_eigenvalues(P0.with_(lift_coefficient=0.03), speeds)
    assert np.all(np.diff(eig[:, 0].real) < 0)  # downward lift: pair's real part falls
    assert np.all(np.diff(eig[:, 2].real) > 0)  # and the real root rises towards zero


# --- vectorised == scalar ------------------------------------------------------------------------


def _random_params(n, seed=1):
    rng = np.random.default_rng(seed)
    return {
        'kp': rng.uniform(1.5e4, 3e4, n),
        'kd': rng.uniform(300, 800, n),
        'ka': rng.uniform(30, 80, n),
        'lift_coefficient': rng.choice([-1, 1], n) * rng.uniform(0.01, 0.06, n),
        'mass': rng.uniform(1.5e4, 3e4, n),
        'wind_speed': rng.uniform(0, 20, n),
    }


def test_vectorised_equals_scalar():
    arrays = _random_params(40)
    vec = ph.MaglevParams(**arrays)
    speeds = np.linspace(0, 600, 40) / KMH
    va, ra = ph.critical_speed_A(vec)
    vb, rb = ph.critical_speed_B(vec)
    eig = ph.closed_loop_eigenvalues(vec, speeds)
    mu = sp.sampled_eigenvalues(vec, speeds, 1000.0, 1)
    for j in range(40):
        p = ph.MaglevParams(**{k: float(v[j]) for k, v in arrays.items()})
        c = ph.critical_speeds(p)
        assert (c['A'].speed is None) == (not ra[j]) and (c['B'].speed is None) == (not rb[j])
        if ra[j]:
            assert c['A'].speed == pytest.approx(va[j], rel=1e-12)
        if rb[j]:
            assert c['B'].speed == pytest.approx(vb[j], rel=1e-12)
        np.testing.assert_allclose(
            ph.closed_loop_eigenvalues(p, speeds[j]), eig[j], rtol=1e-9, atol=1e-12
        )
        np.testing.assert_allclose(
            sp.sampled_eigenvalues(p, speeds[j], 1000.0, 1), mu[j], rtol=1e-9, atol=1e-12
        )
    assert ra.sum() > 5 and rb.sum() > 5  # both kinds are represented


def test_routh_hurwitz_consistent_with_eigenvalues():
    arrays = _random_params(400, seed=7)
    p = ph.MaglevParams(**arrays)
    speeds = np.random.default_rng(3).uniform(0, 3000, 400) / KMH
    m = ph.routh_hurwitz_margins(p, speeds)
    eig = ph.closed_loop_eigenvalues(p, speeds)
    ok = np.isfinite(eig).all(axis=-1)
    abscissa = eig.real.max(axis=-1)
    clear = ok & (np.abs(abscissa) > 1e-6)
    stable = ph.is_stable(p, speeds)
    assert clear.sum() > 300
    np.testing.assert_array_equal(stable[clear], abscissa[clear] < 0)
    assert (stable & clear).any() and (~stable & clear).any()
    # product of the roots is -a3 and the sum is -a1
    np.testing.assert_allclose(np.prod(eig[ok], axis=-1).real, -m['a3'][ok], rtol=1e-7)
    np.testing.assert_allclose(np.sum(eig[ok], axis=-1).real, -m['a1'][ok], rtol=1e-9)
    # the Hopf margin vanishes at v_A and the static margin at v_B
    assert float(
        ph.routh_hurwitz_margins(P0, float(ph.critical_speed_A(P0)[0]))['hopf_margin']
    ) == pytest.approx(0.0, abs=1e-9)
    q = P0.with_(lift_coefficient=0.03)
    assert float(
        ph.routh_hurwitz_margins(q, float(ph.critical_speed_B(q)[0]))['static_margin']
    ) == pytest.approx(0.0, abs=1e-9)


# --- nonlinear plant -----------------------------------------------------------------------------


@pytest.mark.parametrize('speed_kmh', [0.0, 300.0, 700.0])
def test_equilibrium_is_fixed_point(speed_kmh):
    eq = ph.equilibrium(P0, speed_kmh / KMH)
    lift = float(ph.lift_force(P0, speed_kmh / KMH))
    f = ph.dynamics(0.0, [P0.nominal_gap, 0.0, float(eq.current)], [float(eq.voltage), lift], P0)
    np.testing.assert_allclose(f, 0.0, atol=1e-10)


@pytest.mark.parametrize('speed_kmh', [0.0, 500.0])
def test_linearisation_matches_finite_differences(speed_kmh):
    eq = ph.equilibrium(P0, speed_kmh / KMH)
    lift = float(ph.lift_force(P0, speed_kmh / KMH))
    x0 = np.array([P0.nominal_gap, 0.0, float(eq.current)])
    u0 = np.array([float(eq.voltage), lift])
    a, b, k = ph.state_space(P0, float(eq.current))
    steps = np.array([1e-7, 1e-5, 1e-4])
    jac = np.empty((3, 4))
    for j in range(4):
        h = steps[j] if j < 3 else 1e-3
        dx, du = np.zeros(3), np.zeros(2)
        (dx if j < 3 else du)[j if j < 3 else 0] = h
        jac[:, j] = (
            ph.dynamics(0, x0 + dx, u0 + du, P0) - ph.dynamics(0, x0 - dx, u0 - du, P0)
        ) / (2 * h)
    np.testing.assert_allclose(jac[:, :3], a, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(jac[:, 3], b, rtol=1e-6, atol=1e-12)
    # the controller law u = kp z + kd dz + ka z'' with z'' from the plant is u = K x
    x = np.array([1e-4, -2e-3, 0.3])
    zdd = (a @ x)[1]
    assert k @ x == pytest.approx(P0.kp * x[0] + P0.kd * x[1] + P0.ka * zdd, rel=1e-12)


def test_dynamics_checks_arguments():
    with pytest.raises(ValueError, match='gap'):
        ph.dynamics(0.0, [0.0, 0.0, 10.0], [0.0, 0.0], P0)
    with pytest.raises(ValueError, match='shape'):
        ph.dynamics(0.0, [0.01, 0.0], [0.0, 0.0], P0)


def test_rk4_matches_reference_integrator():
    limits = ph.PlantLimits()
    x0 = (0.0105, 0.0, 17.5)
    state, flags = ph.rk4_step(P0, limits, x0, 200.0, 0.0, 1e-3, substeps=10)
    assert flags == ph.StepFlags(False, False, False, False)
    ref = solve_ivp(
        lambda t, x: ph.dynamics(t, x, [200.0, 0.0], P0), (0, 1e-3), x0, rtol=1e-12, atol=1e-14
    )
    np.testing.assert_allclose(state, ref.y[:, -1], rtol=1e-9, atol=1e-12)


def test_rk4_rail_contact():
    limits = ph.PlantLimits()
    state = (0.0025, -0.05, 60.0)  # moving up with a large current: hits the rail
    for _ in range(20):
        state, flags = ph.rk4_step(P0, limits, state, 600.0, 0.0, 1e-3)
        if flags.rail_contact:
            break
    assert flags.rail_contact and not flags.gap_stop
    assert state[0] == limits.contact_gap and state[1] >= 0.0


def test_rk4_mechanical_stop():
    limits = ph.PlantLimits()
    state = (0.02, 0.0, 0.0)  # no current: the magnet falls onto the lower stop
    for _ in range(200):
        state, flags = ph.rk4_step(P0, limits, state, 0.0, 0.0, 1e-3)
        if flags.gap_stop:
            break
    assert flags.gap_stop and not flags.rail_contact
    assert state[0] == limits.stop_gap and state[1] <= 0.0


def test_rk4_voltage_saturation():
    limits = ph.PlantLimits(voltage_limit=1000.0)
    x0 = (0.01, 0.0, 17.88)
    sat, flags = ph.rk4_step(P0, limits, x0, 5000.0, 0.0, 1e-3)
    capped, flags_capped = ph.rk4_step(P0, limits, x0, 1000.0, 0.0, 1e-3)
    assert flags.voltage_saturated and not flags_capped.voltage_saturated
    assert sat == capped
    low, flags = ph.rk4_step(P0, limits, x0, -5000.0, 0.0, 1e-3)
    assert flags.voltage_saturated and low == ph.rk4_step(P0, limits, x0, -1000.0, 0.0, 1e-3)[0]


@pytest.mark.parametrize('unipolar', [True, False])
def test_rk4_unipolar_current(unipolar):
    limits = ph.PlantLimits(unipolar_current=unipolar)
    state, flags = ph.rk4_step(P0, limits, (0.01, 0.0, 0.5), -1000.0, 0.0, 1e-2)
    if unipolar:
        assert flags.current_clamped and state[2] == 0.0
    else:
        assert not flags.current_clamped and state[2] < 0.0


def test_plant_limits_from_mapping_ignores_other_keys():
    lim = ph.PlantLimits.from_mapping({'contact_gap': 0.003, 'kp': 1.0, 'unipolar_current': False})
    assert lim.contact_gap == 0.003 and lim.unipolar_current is False and lim.stop_gap == 0.03
