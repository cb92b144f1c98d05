"""
Sampled-data (digital, delayed) closed loop and its critical speeds (docs/model.md section 7).

No rclpy import. The convention, used everywhere in the project: the controller samples
``z, dz, z''`` at ``t_k = k*T`` (``T = 1/control_rate``), computes ``u_k = kp*z_k + kd*dz_k +
ka*z''_k`` and the plant sees ``u_{k-d}`` held constant over ``[t_k, t_{k+1})`` (zero-order hold,
``d = control_delay_steps``; ``d = 0``: the command computed from sample k acts during step k).

The linearised plant is discretised exactly (matrix exponential), the loop is closed on the
augmented state ``[x_k, u_{k-1}, ..., u_{k-d}]``, and the suspension is stable while the
spectral radius is below 1. As ``control_rate`` grows the results converge to the continuous
ones of :mod:`maglev_ros.model.physics`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from maglev_ros.model.physics import (
    CriticalSpeed,
    equilibrium,
    Instability,
    MaglevParams,
    max_holdable_speed,
    scan_first_instability,
    state_space,
)
import numpy as np
from scipy.linalg import expm

__all__ = [
    'discretize',
    'closed_loop_matrix',
    'sampled_eigenvalues',
    's_plane',
    'spectral_radius',
    'split_multipliers',
    'sampled_abscissa',
    'sampled_first_instability',
    'sampled_critical_speeds',
    'critical_speeds_from_abscissa',
    'SampledCriticalSpeeds',
]


def discretize(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Exact zero-order-hold discretisation of ``dx/dt = A x + B u``.

    Parameters
    ----------
    a : ndarray (..., n, n)
        System matrix ``A``.
    b : ndarray (..., n)
        Input vector ``B``.
    period : float, s
        Sampling period (the hold time).

    Returns
    -------
    phi : ndarray (..., n, n)
        ``expm(A*T)``.
    gamma : ndarray (..., n)
        ``integral_0^T expm(A*s) ds B``, from the block exponential ``expm([[A, B], [0, 0]]*T)``.

    """
    n = a.shape[-1]
    block = np.zeros(a.shape[:-2] + (n + 1, n + 1))
    block[..., :n, :n] = a * period
    block[..., :n, n] = b * period
    e = expm(block)
    return e[..., :n, :n], e[..., :n, n]


def closed_loop_matrix(
    p: MaglevParams, current, control_rate: float, delay_steps: int = 0
) -> np.ndarray:
    """
    One-step transition matrix of the sampled loop at operating current ``I0``.

    ``d = 0``: ``x_{k+1} = (Phi + Gamma K) x_k``. ``d >= 1``: state ``[x_k, u_{k-1}, ...,
    u_{k-d}]``, ``x_{k+1} = Phi x_k + Gamma u_{k-d}``, ``u_k = K x_k`` enters the delay line.

    Returns
    -------
    ndarray (..., 3 + d, 3 + d)

    """
    if control_rate <= 0 or not math.isfinite(control_rate):
        raise ValueError(f'control_rate must be a positive number of Hz, got {control_rate!r}')
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f'delay_steps must be an integer >= 0, got {delay_steps!r}')
    d = int(delay_steps)
    a, b, k = state_space(p, current)
    phi, gamma = discretize(a, b, 1.0 / control_rate)
    if d == 0:
        return phi + gamma[..., :, None] * k[..., None, :]
    n = 3 + d
    m = np.zeros(a.shape[:-2] + (n, n))
    m[..., :3, :3] = phi
    m[..., :3, n - 1] = gamma  # u_{k-d} is the oldest entry of the delay line
    m[..., 3, :3] = k  # u_k = K x_k becomes u_{(k+1)-1}
    for j in range(1, d):
        m[..., 3 + j, 3 + j - 1] = 1.0  # shift the delay line
    return m


def sampled_eigenvalues(
    p: MaglevParams, speed=0.0, control_rate: float = 1000.0, delay_steps: int = 0, *, current=None
) -> np.ndarray:
    """
    Eigenvalues (multipliers ``mu``) of the sampled loop, by descending modulus.

    Shape ``(..., 3 + d)``.

    NaN where no equilibrium exists.
    """
    i0 = equilibrium(p, speed).current if current is None else np.asarray(current, dtype=float)
    ok = np.isfinite(i0)
    m = closed_loop_matrix(p, np.where(ok, i0, 1.0), control_rate, delay_steps)
    mu = np.linalg.eigvals(m)
    mu = np.take_along_axis(mu, np.argsort(-np.abs(mu), axis=-1, kind='stable'), axis=-1)
    return np.where(np.broadcast_to(ok, mu.shape[:-1])[..., None], mu, np.nan)


def s_plane(mu: np.ndarray, control_rate: float) -> np.ndarray:
    """s-plane equivalent ``ln(mu)/T`` of sampled multipliers (1/s)."""
    with np.errstate(divide='ignore'):
        return np.log(mu.astype(complex)) * control_rate


def spectral_radius(
    p: MaglevParams, speed=0.0, control_rate: float = 1000.0, delay_steps: int = 0
) -> np.ndarray:
    """Largest multiplier modulus; the loop is stable while it is < 1."""
    return np.abs(sampled_eigenvalues(p, speed, control_rate, delay_steps)).max(axis=-1)


def split_multipliers(mu: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """
    ``log`` of the largest oscillatory and of the largest real-positive multiplier modulus.

    Oscillatory: complex multipliers and real negative ones (a period-2 oscillation), the
    sampled counterpart of critical state A. Static: real positive multipliers (crossing +1,
    critical state B). Zero is the stability boundary for both; ``-inf`` if there is none.
    """
    is_complex = np.abs(mu.imag) > tol * np.maximum(1.0, np.abs(mu))
    osc_mask = is_complex | (mu.real < 0)
    with np.errstate(divide='ignore'):
        logmod = np.log(np.abs(mu))
    osc = np.where(osc_mask, logmod, -np.inf).max(axis=-1)
    sta = np.where(~osc_mask, logmod, -np.inf).max(axis=-1)
    return osc, sta


def sampled_abscissa(p: MaglevParams, control_rate: float, delay_steps: int = 0):
    """``abscissa(speeds) -> (oscillatory, static)`` of the sampled loop for the scans."""

    def abscissa(speeds):
        return split_multipliers(sampled_eigenvalues(p, speeds, control_rate, delay_steps))

    return abscissa


def sampled_first_instability(
    p: MaglevParams,
    control_rate: float,
    delay_steps: int = 0,
    max_speed: float = 10000 / 3.6,
    points: int = 1001,
) -> Instability:
    """First loss of stability of the sampled loop as speed grows (``scan_first_instability``)."""
    return scan_first_instability(
        p, max_speed, points, abscissa=sampled_abscissa(p, control_rate, delay_steps)
    )


class SampledCriticalSpeeds(NamedTuple):
    """Critical speeds of the sampled loop; ``speed`` None when never reached in the range."""

    A: CriticalSpeed
    B: CriticalSpeed
    stable_at_rest: bool


def sampled_critical_speeds(
    p: MaglevParams,
    control_rate: float,
    delay_steps: int = 0,
    max_speed: float = 10000 / 3.6,
    points: int = 1001,
) -> SampledCriticalSpeeds:
    """
    Speeds at which the sampled loop's oscillatory (A) and static (B) multipliers reach modulus 1.

    Each kind is located separately: the first grid speed where its measure becomes >= 0,
    refined by Brent's method (1e-7 m/s). A kind already unstable at rest is reported at 0 m/s.
    B must equal the continuous closed form (at ``lambda = 0`` a delay has no effect); the tests
    check that it does.

    Parameters
    ----------
    p : MaglevParams
        A scalar parameter set.
    control_rate : float, Hz
        Sampling rate of the loop.
    delay_steps : int
        Extra samples of command delay (``control_delay_steps``).
    max_speed : float, m/s
        Upper end of the scan (also limited by where lift exceeds weight).
    points : int
        Coarse-grid size.

    """
    return critical_speeds_from_abscissa(
        p, sampled_abscissa(p, control_rate, delay_steps), max_speed, points
    )


def critical_speeds_from_abscissa(
    p: MaglevParams, abscissa, max_speed: float = 10000 / 3.6, points: int = 1001
) -> SampledCriticalSpeeds:
    """
    Critical speeds A and B of any discrete loop given its ``abscissa(speeds) -> (osc, static)``.

    The scan of :func:`sampled_critical_speeds`, shared with loop models that add an estimator or
    latency (:class:`maglev_ros.testbed.control.LoopModel`).
    """
    from scipy.optimize import brentq

    hold = max_holdable_speed(p)
    top = min(max_speed, hold * (1.0 - 1e-9)) if math.isfinite(hold) else max_speed
    grid = np.linspace(0.0, top, points)
    osc, sta = abscissa(grid)
    result = {}
    for kind, measure, index in (('A', osc, 0), ('B', sta, 1)):
        hits = np.flatnonzero(measure >= 0.0)
        if hits.size == 0:
            result[kind] = CriticalSpeed(kind, None)
            continue
        j = int(hits[0])
        if j == 0:
            result[kind] = CriticalSpeed(kind, 0.0)
            continue

        def f(v: float, index=index) -> float:
            return float(abscissa(np.array([v]))[index][0])

        result[kind] = CriticalSpeed(kind, float(brentq(f, grid[j - 1], grid[j], xtol=1e-7)))
    return SampledCriticalSpeeds(result['A'], result['B'], bool(osc[0] < 0 and sta[0] < 0))
