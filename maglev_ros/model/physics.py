"""
Physics core: EMS magnet model, equilibrium, linearisation, stability and critical speeds.

No rclpy import: the nodes, the runner, replay, the offline analysis and the tests all use this
module. Equations and numbers are those of docs/model.md sections 1-6 (continuous time); the
sampled, delayed loop of section 7 is in :mod:`maglev_ros.model.sampled`.

Every analysis function broadcasts over NumPy arrays: a :class:`MaglevParams` may hold arrays
(one entry per parameter set) and speeds may be arrays, so sweeps over many parameter sets are
single vectorised calls.

Conventions: gap ``Z`` grows when the magnet drops; lift ``F_lift > 0`` pushes the magnet down
(adds to the weight); deviations from the operating point are ``z, dz, i``; the linear state is
``x = [z, dz, i]`` and the control ``u`` is the coil-voltage deviation from ``V0``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math
from typing import Any, Mapping, NamedTuple

import numpy as np

__all__ = [
    'MaglevParams',
    'Equilibrium',
    'LinearModel',
    'CriticalSpeed',
    'Instability',
    'lift_force',
    'inductance',
    'equilibrium',
    'linearize',
    'state_space',
    'characteristic_coefficients',
    'closed_loop_eigenvalues',
    'routh_hurwitz_margins',
    'is_stable',
    'split_eigenvalues',
    'critical_load_A',
    'critical_load_B',
    'critical_speed_A',
    'critical_speed_B',
    'critical_speeds',
    'speed_for_load',
    'max_holdable_speed',
    'scan_first_instability',
    'magnet_force',
    'gap_acceleration',
    'dynamics',
    'PlantLimits',
    'StepFlags',
    'plant_start',
    'rk4_step',
]

ArrayLike = Any


@dataclass(frozen=True)
class MaglevParams:
    """
    Physical parameters and controller gains (SI units).

    Any field may be a NumPy array; the analysis functions broadcast over them.

    Attributes
    ----------
    mass : kg
    gravity : m/s^2
    turns : number of coil turns N
    pole_area : m^2, magnet pole area A
    resistance : ohm, coil resistance R
    nominal_gap : m, operating gap delta0
    vacuum_permeability : N/A^2, mu0
    air_density : kg/m^3, rho
    reference_area : m^2, A_v
    wind_speed : m/s, steady head wind U
    lift_coefficient : C_L (> 0 down, < 0 up)
    kp, kd, ka : controller gains on gap, gap rate and gap acceleration

    """

    mass: ArrayLike = 2.1e4
    gravity: ArrayLike = 9.8
    turns: ArrayLike = 320.0
    pole_area: ArrayLike = 2.0
    resistance: ArrayLike = 10.0
    nominal_gap: ArrayLike = 0.01
    vacuum_permeability: ArrayLike = 4e-7 * math.pi
    air_density: ArrayLike = 1.225
    reference_area: ArrayLike = 10.0
    wind_speed: ArrayLike = 10.7
    lift_coefficient: ArrayLike = -0.03
    kp: ArrayLike = 2.0e4
    kd: ArrayLike = 500.0
    ka: ArrayLike = 50.0

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'MaglevParams':
        """Build from a (validated) parameter mapping; unrelated keys are ignored."""
        names = {f.name for f in fields(cls)}
        return cls(
            **{
                k: (float(v) if np.isscalar(v) else np.asarray(v, dtype=float))
                for k, v in values.items()
                if k in names
            }
        )

    def with_(self, **changes: Any) -> 'MaglevParams':
        """Copy with some fields changed."""
        return replace(self, **changes)

    @property
    def force_constant(self) -> ArrayLike:
        """``mu0*A*N^2/4`` so that ``F = force_constant * I^2 / Z^2``."""
        return self.vacuum_permeability * self.pole_area * np.square(self.turns) / 4.0

    @property
    def weight(self) -> ArrayLike:
        """``m*g`` (N)."""
        return self.mass * self.gravity

    @property
    def lift_gain(self) -> ArrayLike:
        """``C_L*rho*A_v/2`` so that ``F_lift = lift_gain * (U + v)^2``."""
        return 0.5 * self.lift_coefficient * self.air_density * self.reference_area


class Equilibrium(NamedTuple):
    """
    Operating point at the nominal gap for a given lift.

    ``exists`` is False where ``m*g + F_lift <= 0`` (the magnet cannot be held); there current
    and voltage are NaN.
    """

    load: np.ndarray  # N, m*g + F_lift
    current: np.ndarray  # A, I0
    voltage: np.ndarray  # V, V0 = R*I0
    exists: np.ndarray  # bool


class LinearModel(NamedTuple):
    """Linearisation coefficients at an operating point (docs/model.md section 2)."""

    inductance: np.ndarray  # H, L0
    current: np.ndarray  # A, I0
    current_gain: np.ndarray  # N/A, ki
    gap_stiffness: np.ndarray  # N/m, kc (negative stiffness: force grows as gap grows)


def lift_force(p: MaglevParams, speed: ArrayLike) -> np.ndarray:
    """
    Aerodynamic lift ``F_lift = C_L*rho*A_v*(U + v)^2/2`` (N, positive downward).

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    speed : float or array, m/s
        Vehicle speed ``v``.

    """
    return p.lift_gain * np.square(p.wind_speed + np.asarray(speed, dtype=float))


def inductance(p: MaglevParams, gap: ArrayLike | None = None) -> np.ndarray:
    """Coil inductance ``L(Z) = mu0*A*N^2/(2*Z)`` (H), at the nominal gap by default."""
    gap = p.nominal_gap if gap is None else gap
    return 2.0 * p.force_constant / np.asarray(gap, dtype=float)


def equilibrium(
    p: MaglevParams, speed: ArrayLike = 0.0, lift: ArrayLike | None = None
) -> Equilibrium:
    """
    Return the current and voltage that hold the nominal gap against weight plus lift.

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    speed : float or array, m/s
        Vehicle speed (ignored when ``lift`` is given).
    lift : float or array, N, optional
        Lift force directly (e.g. a measured one).

    Returns
    -------
    Equilibrium
        ``I0 = (2*delta0/N)*sqrt((m*g + F_lift)/(mu0*A))``, ``V0 = R*I0``.

    """
    f_lift = lift_force(p, speed) if lift is None else np.asarray(lift, dtype=float)
    load = np.asarray(p.weight + f_lift, dtype=float)
    exists = load > 0.0
    with np.errstate(invalid='ignore'):
        current = np.where(
            exists,
            p.nominal_gap * np.sqrt(np.where(exists, load, np.nan) / p.force_constant),
            np.nan,
        )
    return Equilibrium(load, current, p.resistance * current, exists)


def linearize(p: MaglevParams, current: ArrayLike) -> LinearModel:
    """Linearisation coefficients ``L0, ki = L0*I0/delta0, kc = L0*I0^2/delta0^2`` at ``I0``."""
    current = np.asarray(current, dtype=float)
    l0 = inductance(p)
    ki = l0 * current / p.nominal_gap
    kc = l0 * np.square(current) / np.square(p.nominal_gap)
    return LinearModel(np.broadcast_to(l0, np.shape(ki)), current, ki, kc)


def state_space(p: MaglevParams, current: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Linear plant ``dx/dt = A x + B u`` and feedback ``u = K x`` for ``x = [z, dz, i]``.

    From ``m*z'' = -ki*i + kc*z`` and ``u = R*i + L0*di/dt - ki*dz``; the controller
    ``u = kp*z + kd*dz + ka*z''`` with ``z''`` replaced by the plant equation.

    Returns
    -------
    A : ndarray (..., 3, 3)
    B : ndarray (..., 3)
    K : ndarray (..., 3)

    """
    lin = linearize(p, current)
    shape = np.broadcast_shapes(
        np.shape(lin.current_gain),
        np.shape(p.mass),
        np.shape(p.resistance),
        np.shape(p.kp),
        np.shape(p.kd),
        np.shape(p.ka),
    )
    m = np.broadcast_to(p.mass, shape)
    l0 = np.broadcast_to(lin.inductance, shape)
    ki = np.broadcast_to(lin.current_gain, shape)
    kc = np.broadcast_to(lin.gap_stiffness, shape)
    r = np.broadcast_to(p.resistance, shape)
    a = np.zeros(shape + (3, 3))
    a[..., 0, 1] = 1.0
    a[..., 1, 0] = kc / m
    a[..., 1, 2] = -ki / m
    a[..., 2, 1] = ki / l0
    a[..., 2, 2] = -r / l0
    b = np.zeros(shape + (3,))
    b[..., 2] = 1.0 / l0
    k = np.empty(shape + (3,))
    k[..., 0] = np.broadcast_to(p.kp, shape) + np.broadcast_to(p.ka, shape) * kc / m
    k[..., 1] = np.broadcast_to(p.kd, shape)
    k[..., 2] = -np.broadcast_to(p.ka, shape) * ki / m
    return a, b, k


def characteristic_coefficients(
    p: MaglevParams, current: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Coefficients of ``lambda^3 + a1*lambda^2 + a2*lambda + a3`` of the closed loop at ``I0``.

    ``a1 = R/L0 + ka*I0/(delta0*m)``, ``a2 = kd*I0/(delta0*m)``,
    ``a3 = kp*I0/(delta0*m) - R*I0^2/(delta0^2*m)`` (docs/model.md section 3).
    """
    i0 = np.asarray(current, dtype=float)
    c = i0 / (p.nominal_gap * p.mass)
    a1 = p.resistance / inductance(p) + p.ka * c
    a2 = p.kd * c
    a3 = p.kp * c - p.resistance * np.square(i0) / (np.square(p.nominal_gap) * p.mass)
    return a1, a2, a3


def closed_loop_eigenvalues(
    p: MaglevParams, speed: ArrayLike = 0.0, *, current: ArrayLike | None = None
) -> np.ndarray:
    """
    Continuous closed-loop eigenvalues (1/s), shape ``(..., 3)``.

    Sorted as ``[pair with Im > 0, pair with Im < 0, real root]`` when there is a complex pair,
    otherwise by descending real part. NaN where no equilibrium exists.

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    speed : float or array, m/s
        Vehicle speed ``v``.
    current : float or array, A, optional
        Operating current instead of the one implied by the speed (e.g. a measured current).

    """
    i0 = equilibrium(p, speed).current if current is None else np.asarray(current, dtype=float)
    a1, a2, a3 = np.broadcast_arrays(*characteristic_coefficients(p, i0))
    companion = np.zeros(a1.shape + (3, 3))
    companion[..., 0, :] = -np.stack([a1, a2, a3], axis=-1)
    companion[..., 1, 0] = 1.0
    companion[..., 2, 1] = 1.0
    bad = ~np.isfinite(companion).all(axis=(-1, -2))
    companion[bad] = 0.0
    eig = np.linalg.eigvals(companion)
    eig = _sort_eigenvalues(eig)
    eig[bad] = np.nan
    return eig


def _sort_eigenvalues(eig: np.ndarray) -> np.ndarray:
    """Order a cubic's roots as ``[pair (+Im), pair (-Im), real]`` or descending real part."""
    key = np.where(np.abs(eig.imag) > 1e-12 * np.maximum(1.0, np.abs(eig)), -eig.imag, 0.0)
    # complex roots first by imaginary part (positive
    # first), then real roots by descending real part
    is_real = key == 0.0
    order = np.lexsort((-eig.real, key, is_real), axis=-1)
    return np.take_along_axis(eig, order, axis=-1)


def split_eigenvalues(eig: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """
    Split continuous eigenvalues into the oscillatory and the non-oscillatory spectral abscissa.

    Returns
    -------
    oscillatory : ndarray
        Largest real part among eigenvalues with a non-zero imaginary part (-inf if none).
    static : ndarray
        Largest real part among real eigenvalues (-inf if none).

    """
    complex_mask = np.abs(eig.imag) > tol * np.maximum(1.0, np.abs(eig))
    osc = np.where(complex_mask, eig.real, -np.inf).max(axis=-1)
    sta = np.where(~complex_mask, eig.real, -np.inf).max(axis=-1)
    return osc, sta


def routh_hurwitz_margins(
    p: MaglevParams, speed: ArrayLike = 0.0, *, current: ArrayLike | None = None
) -> dict[str, np.ndarray]:
    """
    Routh-Hurwitz quantities: stable iff ``a1 > 0``, ``a3 > 0`` and ``a1*a2 - a3 > 0``.

    Returns
    -------
    dict
        ``a1``, ``a2``, ``a3`` and ``hopf_margin = a1*a2 - a3`` (1/s^3; zero at critical
        state A) and ``static_margin = a3`` (zero at critical state B).

    """
    i0 = equilibrium(p, speed).current if current is None else np.asarray(current, dtype=float)
    a1, a2, a3 = characteristic_coefficients(p, i0)
    return {'a1': a1, 'a2': a2, 'a3': a3, 'hopf_margin': a1 * a2 - a3, 'static_margin': a3}


def is_stable(p: MaglevParams, speed: ArrayLike = 0.0) -> np.ndarray:
    """Routh-Hurwitz stability of the continuous loop at ``speed`` (False where no equilibrium)."""
    m = routh_hurwitz_margins(p, speed)
    with np.errstate(invalid='ignore'):
        return (m['a1'] > 0) & (m['a3'] > 0) & (m['hopf_margin'] > 0)


def critical_load_A(p: MaglevParams) -> np.ndarray:
    """
    Total load ``m*g + F_lift`` (N) at the Hopf boundary ``a1*a2 = a3``.

    docs/model.md section 4.
    """
    l0 = inductance(p)
    return (
        p.vacuum_permeability
        * p.pole_area
        * np.square(p.turns)
        * np.square(p.mass)
        * np.square(p.kp - p.resistance * p.kd / l0)
        / (4.0 * np.square(p.mass * p.resistance + p.ka * p.kd))
    )


def critical_load_B(p: MaglevParams) -> np.ndarray:
    """Total load (N) at the static boundary ``a3 = 0``: ``mu0*A*N^2*kp^2/(4*R^2)``."""
    return (
        p.vacuum_permeability
        * p.pole_area
        * np.square(p.turns)
        * np.square(p.kp)
        / (4.0 * np.square(p.resistance))
    )


def speed_for_load(p: MaglevParams, load: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """
    Vehicle speed at which weight plus lift equals ``load``.

    ``v = sqrt((load - m*g)/(C_L*rho*A_v/2)) - U``; it is reached only where the radicand is
    positive and ``v >= 0``.

    Returns
    -------
    speed : ndarray, m/s
        NaN where not reached (use ``reached``; never report the NaN to a user).
    reached : ndarray of bool

    """
    with np.errstate(divide='ignore', invalid='ignore'):
        radicand = (np.asarray(load, dtype=float) - p.weight) / p.lift_gain
        speed = np.sqrt(np.where(radicand > 0, radicand, np.nan)) - p.wind_speed
    reached = np.isfinite(speed) & (speed >= 0.0)
    return np.where(reached, speed, np.nan), reached


def critical_speed_A(p: MaglevParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Critical speed of type A (Hopf), closed form. Returns ``(speed m/s, reached)``.

    Reached only as a *loss* of stability: the Hopf margin ``a1*a2 - a3`` is
    ``c*((R*kd/L0 - kp) + (ka*kd + m*R)*c)`` with ``c = I0/(delta0*m)``, so a boundary at positive
    current needs ``kp > R*kd/L0`` (``I_A > 0``; ``F_A`` alone squares the sign away), and it is
    crossed towards instability only while the current falls, i.e. under upward lift (C_L < 0).
    """
    speed, reached = speed_for_load(p, critical_load_A(p))
    reached = reached & (p.kp - p.resistance * p.kd / inductance(p) > 0) & (p.lift_coefficient < 0)
    return np.where(reached, speed, np.nan), reached


def critical_speed_B(p: MaglevParams) -> tuple[np.ndarray, np.ndarray]:
    """
    Critical speed of type B (static), closed form. Returns ``(speed m/s, reached)``.

    Note: the study's printed formula (its Eq. 22) divides by an extra ``delta0^2``; that is
    dimensionally wrong and does not reproduce its Table 3. This is the corrected formula.

    Reached only as a loss of stability: ``a3 = c*(kp - m*R*c)`` falls through zero only while the
    current grows, i.e. under downward lift (C_L > 0); it needs ``kp > 0``.
    """
    speed, reached = speed_for_load(p, critical_load_B(p))
    reached = reached & (p.kp > 0) & (p.lift_coefficient > 0)
    return np.where(reached, speed, np.nan), reached


@dataclass(frozen=True)
class CriticalSpeed:
    """A scalar critical speed for reports: ``speed`` is None when never reached."""

    kind: str  # 'A' (Hopf, oscillatory) or 'B' (static)
    speed: float | None  # m/s
    load: float | None = None  # N, total load at the boundary (closed form)

    @property
    def speed_kmh(self) -> float | None:
        return None if self.speed is None else self.speed * 3.6


def _scalar(x: np.ndarray, ok: np.ndarray) -> float | None:
    return float(x) if bool(ok) else None


def critical_speeds(p: MaglevParams) -> dict[str, CriticalSpeed]:
    """Closed-form critical speeds A and B of a scalar parameter set."""
    va, ra = critical_speed_A(p)
    vb, rb = critical_speed_B(p)
    return {
        'A': CriticalSpeed('A', _scalar(va, ra), float(critical_load_A(p))),
        'B': CriticalSpeed('B', _scalar(vb, rb), float(critical_load_B(p))),
    }


def max_holdable_speed(p: MaglevParams) -> float:
    """
    Speed (m/s) beyond which upward lift exceeds the weight (inf for downward or no lift).

    0 when the magnet cannot be held even at rest (``m*g + F_lift(0) <= 0``).
    """
    v, reached = speed_for_load(p, 0.0)
    if bool(reached):
        return float(v)
    return 0.0 if not bool(equilibrium(p, 0.0).exists) else math.inf


class Instability(NamedTuple):
    """First loss of stability found by a scan: ``kind`` None when stable over the whole range."""

    kind: str | None  # 'A' oscillatory, 'B' static, 'hold' (lift exceeds weight), None
    speed: float | None  # m/s


def scan_first_instability(
    p: MaglevParams,
    max_speed: float = 10000 / 3.6,
    points: int = 2001,
    abscissa=None,
    xtol: float = 1e-7,
) -> Instability:
    """
    Find the first speed at which the loop loses stability, by an eigenvalue scan.

    The spectral abscissa (largest real part, or for a sampled loop ``log`` of the spectral
    radius) is evaluated on a grid of speeds from 0 to ``max_speed`` (or to where the lift
    exceeds the weight), the first sign change is refined with Brent's method, and the kind is
    read off the critical eigenvalue: complex -> 'A' (Hopf), real -> 'B' (static).

    Parameters
    ----------
    p : MaglevParams
        A scalar parameter set.
    max_speed : float, m/s
        Upper end of the scan.
    points : int
        Grid size of the coarse scan.
    abscissa : callable, optional
        ``abscissa(speeds) -> (oscillatory, static)`` arrays; default the continuous loop's
        (:func:`split_eigenvalues` of :func:`closed_loop_eigenvalues`).
        :mod:`maglev_ros.model.sampled` passes the sampled loop's.
    xtol : float, m/s
        Tolerance of the refined speed.

    Returns
    -------
    Instability
        ``Instability('A'|'B', speed)``, ``Instability('hold', speed)`` when the lift exceeds the
        weight before any loss of stability, or ``Instability(None, None)``.

    """
    from scipy.optimize import brentq

    if abscissa is None:

        def abscissa(v):
            return split_eigenvalues(closed_loop_eigenvalues(p, v))

    hold = max_holdable_speed(p)
    top = min(max_speed, hold * (1.0 - 1e-9)) if math.isfinite(hold) else max_speed
    grid = np.linspace(0.0, top, points)
    osc, sta = abscissa(grid)
    worst = np.maximum(osc, sta)
    unstable = np.flatnonzero(worst >= 0.0)
    if unstable.size == 0:
        return Instability('hold', hold) if hold <= max_speed else Instability(None, None)
    j = int(unstable[0])
    if j == 0:
        return Instability('A' if osc[0] >= sta[0] else 'B', 0.0)
    kind = (
        'A'
        if osc[j] >= 0.0 and (sta[j] < 0.0 or osc[j] - osc[j - 1] >= sta[j] - sta[j - 1])
        else 'B'
    )

    def f(v: float) -> float:
        o, s = abscissa(np.array([v]))
        return float((o if kind == 'A' else s)[0])

    speed = brentq(f, grid[j - 1], grid[j], xtol=xtol)
    return Instability(kind, float(speed))


# ---------------------------------------------------------------------------------------------
# Nonlinear plant (docs/model.md section 1) -- plain floats: it runs once per step in a node.
# ---------------------------------------------------------------------------------------------


def magnet_force(p: MaglevParams, current: float, gap: float) -> float:
    """Attraction ``F(I, Z) = mu0*A*N^2*I^2/(4*Z^2)`` (N, pulls the magnet up)."""
    return float(p.force_constant) * current * current / (gap * gap)


def gap_acceleration(p: MaglevParams, gap: float, current: float, lift: float) -> float:
    """``Z'' = g - F(I, Z)/m + F_lift/m`` (m/s^2, positive when the magnet drops)."""
    return float(p.gravity) - magnet_force(p, current, gap) / float(p.mass) + lift / float(p.mass)


def dynamics(t: float, x: ArrayLike, u: ArrayLike, p: MaglevParams) -> np.ndarray:
    """
    Evaluate the nonlinear plant ``dx/dt = f(t, x, u)`` (the checked public form).

    Parameters
    ----------
    t : float
        Time (s), unused (the plant is time-invariant).
    x : array (3,)
        ``[Z (m), dZ/dt (m/s), I (A)]``; the gap must be positive.
    u : array (2,)
        ``[V (V), F_lift (N)]``.
    p : MaglevParams
        Physics and gains.

    Returns
    -------
    ndarray (3,)
        ``[dZ/dt, Z'', dI/dt]`` with ``L(Z)*dI/dt = V - R*I + L(Z)*I*dZ/dt/Z``.

    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape != (3,) or u.shape != (2,):
        raise ValueError(f'x must have shape (3,) and u shape (2,), got {x.shape} and {u.shape}')
    if not x[0] > 0:
        raise ValueError(f'gap must be > 0 m, got {x[0]!r}')
    c = _PlantConstants.of(p)
    return np.array(_rhs(c, x[0], x[1], x[2], u[0], u[1]))


class _PlantConstants(NamedTuple):
    force_constant: float
    mass: float
    gravity: float
    resistance: float

    @classmethod
    def of(cls, p: MaglevParams) -> '_PlantConstants':
        return cls(float(p.force_constant), float(p.mass), float(p.gravity), float(p.resistance))

    def gap_acceleration(self, gap: float, current: float, lift: float) -> float:
        """
        ``Z''`` (m/s^2) in plain floats.

        The same operations as the integrator's right-hand side (the plant publishes it with each
        state).
        """
        return (
            self.gravity
            - self.force_constant * current * current / (gap * gap * self.mass)
            + lift / self.mass
        )


def _rhs(
    c: _PlantConstants, gap: float, rate: float, current: float, voltage: float, lift: float
) -> tuple[float, float, float]:
    """Fast private right-hand side used inside the integrator (no checks)."""
    accel = c.gravity - c.force_constant * current * current / (gap * gap * c.mass) + lift / c.mass
    inductance_ = 2.0 * c.force_constant / gap
    di = (voltage - c.resistance * current) / inductance_ + current * rate / gap
    return rate, accel, di


@dataclass(frozen=True)
class PlantLimits:
    """Limits a real plant has and the linear study ignores (docs/model.md section 1)."""

    contact_gap: float = 0.002  # m, rail contact (magnet rests on its skids)
    stop_gap: float = 0.03  # m, lower mechanical stop
    voltage_limit: float = 1000.0  # V, amplifier saturation |V| <= limit
    unipolar_current: bool = True  # chopper cannot reverse the current

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'PlantLimits':
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in names})


class StepFlags(NamedTuple):
    """Which limits were active during a step."""

    rail_contact: bool
    gap_stop: bool
    voltage_saturated: bool
    current_clamped: bool


def plant_start(
    p: MaglevParams, lift: float, gap_offset: float = 0.0
) -> tuple[tuple[float, float, float], float, bool]:
    """
    Where the plant starts: at rest at ``delta0 + gap_offset``, carrying the load there.

    The magnet displaced statically, with the current that carries the load at that gap
    (``F ~ (I/Z)^2``, so ``I = I0*(delta0 + offset)/delta0``): a clean excitation of the
    suspension pair whose peak deviation is the offset itself (starting with ``I0`` instead would
    let the magnet fall ~40x the offset before the loop catches it, into the stop at 0.5 mm).

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    lift : float, N
        Lift of the first step (positive down).
    gap_offset : float, m
        Start offset from the nominal gap ``delta0``.

    Returns
    -------
    state : tuple
        ``(Z, dZ/dt, I)``.
    bias_voltage : float, V
        ``V0`` of the equilibrium for that lift (0 when there is none).
    exists : bool
        Whether an equilibrium exists (lift below the weight); if not, ``I = V0 = 0``.

    """
    eq = equilibrium(p, lift=lift)
    exists = bool(eq.exists)
    if exists:
        i0, v0 = float(eq.current), float(eq.voltage)
    else:
        i0, v0 = 0.0, 0.0
    nominal = float(p.nominal_gap)
    gap0 = nominal + float(gap_offset)
    return (gap0, 0.0, i0 * gap0 / nominal), v0, exists


def rk4_step(
    p: MaglevParams,
    limits: PlantLimits,
    state: tuple[float, float, float],
    voltage: float,
    lift: float,
    dt: float,
    substeps: int = 10,
) -> tuple[tuple[float, float, float], StepFlags]:
    """
    Advance the nonlinear plant by ``dt`` with fixed-step RK4, voltage and lift held.

    Limits are applied after every sub-step: voltage saturated, gap clamped to
    ``[contact_gap, stop_gap]`` with the gap rate zeroed into the limit (inelastic contact),
    and current clamped at zero for a unipolar amplifier.

    Returns
    -------
    state : tuple
        ``(Z, dZ/dt, I)`` after the step.
    flags : StepFlags

    """
    c = _PlantConstants.of(p)
    sat = abs(voltage) > limits.voltage_limit
    v = max(-limits.voltage_limit, min(limits.voltage_limit, voltage))
    z, r, i = state
    h = dt / substeps
    contact = stop = clamped = False
    # _rhs written out four times (the plant's hot loop: ~40 % of its step in calls and tuples).
    # Every expression is _rhs's, in its order, so the result is the same to the last bit.
    g, fc, m, res = c.gravity, c.force_constant, c.mass, c.resistance
    lift_accel = lift / m
    two_fc = 2.0 * fc
    half_h = 0.5 * h
    sixth_h = h / 6.0
    contact_gap, stop_gap = limits.contact_gap, limits.stop_gap
    unipolar = limits.unipolar_current
    for _ in range(substeps):
        # k1 = _rhs(z, r, i)
        a1 = g - fc * i * i / (z * z * m) + lift_accel
        d1 = (v - res * i) / (two_fc / z) + i * r / z
        # k2 = _rhs(z + h/2 k1, ...)
        z2, r2, i2 = z + half_h * r, r + half_h * a1, i + half_h * d1
        a2 = g - fc * i2 * i2 / (z2 * z2 * m) + lift_accel
        d2 = (v - res * i2) / (two_fc / z2) + i2 * r2 / z2
        # k3
        z3, r3, i3 = z + half_h * r2, r + half_h * a2, i + half_h * d2
        a3 = g - fc * i3 * i3 / (z3 * z3 * m) + lift_accel
        d3 = (v - res * i3) / (two_fc / z3) + i3 * r3 / z3
        # k4
        z4, r4, i4 = z + h * r3, r + h * a3, i + h * d3
        a4 = g - fc * i4 * i4 / (z4 * z4 * m) + lift_accel
        d4 = (v - res * i4) / (two_fc / z4) + i4 * r4 / z4
        z += sixth_h * (r + 2.0 * r2 + 2.0 * r3 + r4)
        r += sixth_h * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        i += sixth_h * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        if z <= contact_gap:
            z, r, contact = contact_gap, max(r, 0.0), True
        elif z >= stop_gap:
            z, r, stop = stop_gap, min(r, 0.0), True
        if unipolar and i < 0.0:
            i, clamped = 0.0, True
    return (z, r, i), StepFlags(contact, stop, sat, clamped)
