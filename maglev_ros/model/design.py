"""
Gains for a target speed: the region of (kp, kd, ka) that keeps the running loop stable.

No rclpy import. The study's Figs 10-13 show how v_A and v_B move with each gain; this module
turns that into a design question: for which gains does the loop that runs (``control_rate``,
``control_delay_steps``: the sampled model of :mod:`maglev_ros.model.sampled`) stay stable up to
``target_speed * (1 + margin)`` for every lift coefficient in a range?

Why a handful of operating currents decide it: speed and lift coefficient act on the loop only
through the load ``m*g + C_L*rho*A_v*(U + v)^2/2``, i.e. through the operating current ``I0``.
Over speeds ``[0, v_max]`` and ``C_L`` in ``[low, high]`` the load spans an interval whose ends
are corners (``C_L`` at an end, ``v`` at 0 or ``v_max``). For the continuous loop the stable
currents are exactly the interval ``(I_A, I_B)`` (``a1*a2 - a3`` rises with ``I0``, ``a3``
falls; docs/model.md section 4), so stability at the two end currents is stability everywhere;
for the sampled loop :func:`feasible_region` also checks currents in between. The check is one
batched eigenvalue computation over the whole gain grid: the plant's discretisation depends on
the current only, the gains enter through ``K``.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
from maglev_ros.model.physics import MaglevParams
import numpy as np

__all__ = [
    'GainGrid',
    'DesignResult',
    'DesignError',
    'load_range',
    'feasible_region',
    'worst_abscissa',
]


class DesignError(ValueError):
    """No gains meet the target; the message says which constraint fails."""


class GainGrid(NamedTuple):
    """Axes of the gain search (V/m, V s/m, V s^2/m)."""

    kp: np.ndarray
    kd: np.ndarray
    ka: np.ndarray

    @classmethod
    def default(cls) -> 'GainGrid':
        """Around the study's gains: kp 5e3-6e4, kd 100-3000, ka 0-300."""
        return cls(
            np.linspace(5e3, 6e4, 89), np.geomspace(100.0, 3000.0, 40), np.linspace(0.0, 300.0, 25)
        )


class DesignResult(NamedTuple):
    """
    Feasible gains of one design question.

    Attributes
    ----------
    grid : GainGrid
    abscissa : ndarray (kp, kd, ka), 1/s
        Worst (largest) s-plane growth rate over the checked currents; < 0 is stable.
    low_abscissa, high_abscissa : ndarray (kp, kd, ka), 1/s
        The same at the lowest current (upward-lift end: critical state A) and at the highest
        (downward-lift end: B) alone.
    currents : ndarray, A
        Operating currents checked (ascending).
    loads : tuple of float, N
        Lowest and highest load over the range.
    max_speed : float, m/s
        ``target_speed * (1 + margin)``.

    """

    grid: GainGrid
    abscissa: np.ndarray
    low_abscissa: np.ndarray
    high_abscissa: np.ndarray
    currents: np.ndarray
    loads: tuple[float, float]
    max_speed: float

    @property
    def feasible(self) -> np.ndarray:
        return self.abscissa < 0.0

    def best(self) -> tuple[float, float, float, float]:
        """``(kp, kd, ka, abscissa)`` of the feasible gains with the fastest worst-case decay."""
        j = np.unravel_index(int(np.argmin(self.abscissa)), self.abscissa.shape)
        g = self.grid
        return float(g.kp[j[0]]), float(g.kd[j[1]]), float(g.ka[j[2]]), float(self.abscissa[j])

    def closest(
        self, kp: float, kd: float, ka: float, min_decay: float = 0.0
    ) -> tuple[float, float, float, float]:
        """
        Feasible gains nearest to ``(kp, kd, ka)`` (relative distance; ka relative to 50).

        Only gains whose worst-case decay rate is at least ``min_decay`` (1/s) count, when there
        are any (otherwise every feasible point): a point on the region's edge meets the margin
        with no decay left at the highest speed.
        """
        g = self.grid
        dk = (g.kp[:, None, None] / kp - 1.0) ** 2 + (g.kd[None, :, None] / kd - 1.0) ** 2
        dist = dk + ((g.ka[None, None, :] - ka) / 50.0) ** 2
        robust = self.abscissa <= -min_decay
        dist = np.where(robust if robust.any() else self.feasible, dist, np.inf)
        j = np.unravel_index(int(np.argmin(dist)), dist.shape)
        return float(g.kp[j[0]]), float(g.kd[j[1]]), float(g.ka[j[2]]), float(self.abscissa[j])


def load_range(
    p: MaglevParams, lift_range: tuple[float, float], max_speed: float
) -> tuple[float, float]:
    """Return the lowest and highest load ``m*g + F_lift`` (N) over the speeds and C_L range."""
    q0 = float(ph.lift_force(p.with_(lift_coefficient=1.0), 0.0))
    q1 = float(ph.lift_force(p.with_(lift_coefficient=1.0), max_speed))
    corners = [c * q for c in lift_range for q in (q0, q1)]
    weight = float(p.weight)
    return weight + min(corners), weight + max(corners)


def worst_abscissa(
    p: MaglevParams,
    kp: np.ndarray,
    kd: np.ndarray,
    ka: np.ndarray,
    currents: Sequence[float],
    control_rate: float,
    delay_steps: int = 0,
) -> np.ndarray:
    """
    s-plane growth rate ``control_rate * ln(max |mu|)`` per gain set and current (1/s).

    ``kp, kd, ka`` broadcast together (shape ``G``); returns shape ``G + (len(currents),)``.
    """
    kp, kd, ka = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (kp, kd, ka)))
    out = np.empty(kp.shape + (len(currents),))
    q = p.with_(kp=kp, kd=kd, ka=ka)
    for j, current in enumerate(currents):
        m = sp.closed_loop_matrix(q, float(current), control_rate, delay_steps)
        mu = np.linalg.eigvals(m)
        with np.errstate(divide='ignore'):
            out[..., j] = np.log(np.abs(mu).max(axis=-1)) * control_rate
    return out


def feasible_region(
    p: MaglevParams,
    target_speed: float,
    margin: float,
    lift_range: tuple[float, float],
    control_rate: float,
    delay_steps: int = 0,
    grid: GainGrid | None = None,
    points: int = 5,
) -> DesignResult:
    """
    Find the gains that keep the sampled loop stable up to ``target_speed*(1 + margin)``.

    Stable for every lift coefficient in ``lift_range``, on the grid.

    Parameters
    ----------
    p : MaglevParams
        Physics (its gains are ignored).
    target_speed : float, m/s
        Highest operating speed.
    margin : float
        Fraction of ``target_speed`` the loop must stay stable beyond it (0.1: 10 %).
    lift_range : (float, float)
        Lowest and highest lift coefficient (C_L < 0: upward).
    control_rate : float, Hz
        Sampling rate of the loop.
    delay_steps : int
        Extra samples of command delay.
    grid : GainGrid, optional
        Gains to search (default :meth:`GainGrid.default`).
    points : int
        Operating currents checked between the two ends (>= 2).

    Returns
    -------
    DesignResult

    Raises
    ------
    DesignError
        Bad arguments, or the load leaves no equilibrium (upward lift above the weight).

    """
    if not (target_speed > 0 and math.isfinite(target_speed)):
        raise DesignError(f'target speed must be > 0, got {target_speed * 3.6!r} km/h')
    if not (0 <= margin < 10 and math.isfinite(margin)):
        raise DesignError(f'margin must be in [0, 10), got {margin!r}')
    low, high = float(lift_range[0]), float(lift_range[1])
    if not low <= high:
        raise DesignError(
            f'lift coefficient range must be low,high with low <= high, got {low},{high}'
        )
    grid = GainGrid.default() if grid is None else grid
    vmax = target_speed * (1.0 + margin)
    load_low, load_high = load_range(p, (low, high), vmax)
    if load_low <= 0:
        raise DesignError(
            f'at C_L = {low:g} the upward lift exceeds the weight below {vmax * 3.6:.1f} km/h '
            f'(load {load_low:.0f} N): no gains can hold the magnet'
        )
    fc = float(p.force_constant)
    i_low = float(p.nominal_gap) * math.sqrt(load_low / fc)
    i_high = float(p.nominal_gap) * math.sqrt(load_high / fc)
    currents = (
        np.linspace(i_low, i_high, max(2, int(points))) if i_high > i_low else np.array([i_low])
    )
    kp = grid.kp[:, None, None]
    kd = grid.kd[None, :, None]
    ka = grid.ka[None, None, :]
    per_current = worst_abscissa(p, kp, kd, ka, currents, control_rate, delay_steps)
    return DesignResult(
        grid,
        per_current.max(axis=-1),
        per_current[..., 0],
        per_current[..., -1],
        currents,
        (load_low, load_high),
        vmax,
    )
