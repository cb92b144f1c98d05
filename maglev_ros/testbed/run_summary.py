"""
Run summaries: oscillation fits of the recorded gap and the stability verdict (no rclpy).

Used by the plant node (summary at the end of a run), the runner and the tests.

* :func:`fit_oscillation` fits the dominant damped oscillation ``e^{sigma t} cos(omega t + phi)``
  of the gap deviation by least squares on a second-order linear recursion (Prony, order 2) of the
  signal decimated to ``~50`` samples per period: exact for a linear decaying or growing pair
  once the faster real root has died out, and independent of the starting phase.
* :func:`envelope_growth` fits ``log`` of the per-half-period peak ``|z|`` against time (a plain
  envelope fit, a cross-check of the Prony rate that also works for a non-oscillating runaway).
* :func:`verdict` decides "stable" from the growth rate of the gap oscillation at the end of the
  run (Prony fit over the last 3 s; the envelope fit over the second half when there is no
  oscillating pair), the limits hit and the excursion from the nominal gap.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = [
    'fit_oscillation',
    'envelope_growth',
    'verdict',
    'realtime_verdict',
    'GROWTH_TOLERANCE',
    'GAP_BAND',
    'REALTIME_MISS_LIMIT',
    'REALTIME_LATE_LIMIT',
]

GROWTH_TOLERANCE = 2e-3
"""1/s: an envelope growth rate above this is growing (the bracket runs see +-0.009 ... 0.25)."""

FINAL_WINDOW = 3.0
"""s: the growth rate at the end of a run is fitted over its last 3 s (about three periods)."""

GAP_BAND = 0.004
"""m: a gap deviation larger than this (40 % of the nominal gap) is a runaway, whatever the fit."""


def fit_oscillation(
    t: np.ndarray,
    z: np.ndarray,
    t_start: float = 0.0,
    t_end: float | None = None,
    decimate: int | None = None,
) -> dict[str, float]:
    """
    Fit the dominant oscillating pair of ``z(t)`` (deviation from the operating point).

    Parameters
    ----------
    t : array, s
        Uniformly sampled times.
    z : array
        Signal (e.g. ``gap - nominal_gap``, m).
    t_start, t_end : float, s
        Fit window (skip the fast real root at the start).
    decimate : int, optional
        Keep every ``decimate``-th sample (default: ~10 ms spacing).

    Returns
    -------
    dict
        ``sigma`` (1/s, real part), ``omega`` (rad/s), ``frequency_hz``, ``residual`` (relative rms
        of the recursion), ``samples``. ``sigma``/``omega`` are NaN if there is no oscillating
        pair.

    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    if t.size < 8:
        return {
            'sigma': math.nan,
            'omega': math.nan,
            'frequency_hz': math.nan,
            'residual': math.nan,
            'samples': 0,
        }
    dt = float(t[1] - t[0])
    sel = (t >= t_start) & (t <= (t[-1] if t_end is None else t_end))
    if decimate is None:
        decimate = max(1, int(round(0.01 / dt)))
    x = z[sel][::decimate]
    h = dt * decimate
    nan = {
        'sigma': math.nan,
        'omega': math.nan,
        'frequency_hz': math.nan,
        'residual': math.nan,
        'samples': int(x.size),
    }
    if x.size < 8 or not np.all(np.isfinite(x)):
        return nan
    # x_{n+2} = c0 x_{n+1} + c1 x_n + c2  (the constant
    # absorbs a small offset of the operating point)
    a = np.column_stack([x[1:-1], x[:-2], np.ones(x.size - 2)])
    b = x[2:]
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    res = b - a @ coef
    roots = np.roots([1.0, -coef[0], -coef[1]]).astype(complex)
    if abs(roots[0].imag) < 1e-12:
        return nan
    s = np.log(roots[np.argmax(roots.imag)]) / h
    return {
        'sigma': float(s.real),
        'omega': float(s.imag),
        'frequency_hz': float(s.imag / (2 * math.pi)),
        'residual': float(np.sqrt(np.mean(res**2)) / max(np.sqrt(np.mean(b**2)), 1e-300)),
        'samples': int(x.size),
    }


def envelope_growth(
    t: np.ndarray,
    z: np.ndarray,
    t_start: float = 0.0,
    t_end: float | None = None,
    window: float = 0.5,
) -> float:
    """
    Growth rate (1/s) of the envelope: fit ``log max|z|`` per ``window`` against time.

    ``window`` should be about half the oscillation period (0.5 s for the ~1 Hz suspension mode).
    NaN if fewer than 3 windows.
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    end = t[-1] if t_end is None else t_end
    edges = np.append(
        np.arange(t_start, end, window), end + 1e-12
    )  # the last window may be shorter
    centres, peaks = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (t >= lo) & (t < hi)
        if m.any():
            peak = float(np.max(np.abs(z[m])))
            if peak > 0 and math.isfinite(peak):
                centres.append(t[m][np.argmax(np.abs(z[m]))])
                peaks.append(peak)
    if len(peaks) < 3:
        return math.nan
    return float(np.polyfit(np.asarray(centres), np.log(np.asarray(peaks)), 1)[0])


def verdict(
    t: np.ndarray,
    gap: np.ndarray,
    nominal_gap: float,
    limits: Mapping[str, Any],
    t_settle: float = 1.0,
) -> dict[str, Any]:
    """
    Stability verdict of one run.

    Unstable when a gap limit (rail contact or the lower stop) was hit, when the gap left
    ``nominal +- GAP_BAND``, or when ``gap - nominal`` grows faster than :data:`GROWTH_TOLERANCE`
    at the end of the run: the Prony rate over the last :data:`FINAL_WINDOW` s, or, without an
    oscillating pair there, the envelope rate over the second half (after ``t_settle``).

    Returns
    -------
    dict
        ``stable`` (bool), ``reason``, ``envelope_growth`` (1/s, second half),
        ``final_growth_rate``
        (1/s, last 3 s), ``max_gap_deviation`` (m), ``final_gap`` (m), and the Prony
        ``sigma``/``omega`` over the second half.

    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(gap, dtype=float) - nominal_gap
    out: dict[str, Any] = {
        'final_gap': float(gap[-1]) if len(gap) else math.nan,
        'max_gap_deviation': float(np.max(np.abs(z))) if len(z) else math.nan,
    }
    start = max(t_settle, 0.5 * float(t[-1])) if len(t) else 0.0
    growth = envelope_growth(t, z, start) if len(t) else math.nan
    fit = fit_oscillation(t, z, start) if len(t) else {'sigma': math.nan, 'omega': math.nan}
    # the rate at the end decides (a ramp may cross the critical speed late in the run)
    end_start = max(start, float(t[-1]) - FINAL_WINDOW) if len(t) else 0.0
    final = fit_oscillation(t, z, end_start)['sigma'] if len(t) else math.nan
    out.update(
        envelope_growth=growth, sigma=fit['sigma'], omega=fit['omega'], final_growth_rate=final
    )
    reasons = []
    for key in ('rail_contact', 'gap_stop', 'lift_exceeds_weight'):
        if limits.get(key, 0):
            reasons.append(f'{key} hit')
    if out['max_gap_deviation'] > GAP_BAND:
        reasons.append(f'gap left nominal +- {GAP_BAND * 1e3:g} mm')
    if math.isfinite(final):
        growth = final
    elif not math.isfinite(growth):  # too short for an envelope: the Prony rate of the second half
        growth = fit['sigma']
    if math.isfinite(growth) and growth > GROWTH_TOLERANCE:
        reasons.append(f'gap deviation grows at {growth:+.4f} 1/s at the end of the run')
    out['stable'] = not reasons
    out['reason'] = (
        '; '.join(reasons)
        if reasons
        else (
            f'growth rate {growth:+.4f} 1/s <= {GROWTH_TOLERANCE:g} at the end'
            if math.isfinite(growth)
            else 'no limit hit'
        )
    )
    return out


REALTIME_MISS_LIMIT = 0.001
"""Largest fraction of steps integrated without their own tick for real time to count as held."""

REALTIME_LATE_LIMIT = 0.01
"""Largest fraction of steps driven by a command older than the designed delay (held)."""


def realtime_verdict(
    steps: int, misses: int, delay_steps: np.ndarray, design_delay: int
) -> dict[str, Any]:
    """
    Whether a realtime run held real time, and the loop it really ran.

    Parameters
    ----------
    steps : int
        Steps integrated.
    misses : int
        Steps integrated without their own tick (the plant woke up a period or more late).
    delay_steps : ndarray of int
        ``d_j`` for every step ``j``: steps from the sample of the command that acted during
        step ``j`` to ``j`` (negative: the bias V0 before the first command).
    design_delay : int
        The delay the loop is built for: ``1 + control_delay_steps`` (a realtime command acts at
        the earliest in the step after its sample).

    Returns
    -------
    dict
        ``held`` (bool), ``reasons`` (list of str, empty when held), ``miss_fraction``,
        ``late_fraction`` (steps with ``d_j > design_delay``), ``delay_steps_mean``,
        ``delay_steps_max`` and ``delay_histogram`` (``{d: steps}``).

    Notes
    -----
    Held means: at most :data:`REALTIME_MISS_LIMIT` of the steps missed their tick and at most
    :data:`REALTIME_LATE_LIMIT` ran on a command older than designed. A run that was not held
    ran another loop than the one designed (a longer and varying delay, so a lower critical
    speed): its stability verdict says nothing about the designed loop.

    """
    d = np.asarray(delay_steps)
    d = d[d >= 0]
    miss_fraction = misses / steps if steps else 0.0
    late = int(np.count_nonzero(d > design_delay))
    late_fraction = late / d.size if d.size else 0.0
    reasons = []
    if miss_fraction > REALTIME_MISS_LIMIT:
        reasons.append(
            f'{misses} of {steps} steps missed their deadline ({100 * miss_fraction:.2f} % > '
            f'{100 * REALTIME_MISS_LIMIT:g} %)'
        )
    if late_fraction > REALTIME_LATE_LIMIT:
        reasons.append(
            f'{late} of {d.size} steps ran on a command older than {design_delay} step(s) '
            f'({100 * late_fraction:.2f} % > {100 * REALTIME_LATE_LIMIT:g} %; max {int(d.max())} '
            'steps)'
        )
    values, counts = np.unique(d, return_counts=True) if d.size else (np.zeros(0), np.zeros(0))
    return {
        'held': not reasons,
        'reasons': reasons,
        'miss_fraction': miss_fraction,
        'late_fraction': late_fraction,
        'delay_steps_mean': float(d.mean()) if d.size else None,
        'delay_steps_max': int(d.max()) if d.size else None,
        'delay_histogram': {str(int(v)): int(c) for v, c in zip(values, counts)},
    }
