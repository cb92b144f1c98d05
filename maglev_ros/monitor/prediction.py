"""
3. Critical-speed prediction from data (no rclpy import).

The identified real part of the pair (A) and of the real root (B) against ``q = (U + v)^2``
(lift is linear in q, and so very nearly are the eigenvalues near a crossing) or against speed,
weighted linear fit over the recent history, extrapolated to zero, flutter-boundary style
(:class:`CriticalSpeedPredictor`); the confidence interval from a parametric bootstrap of the fit.
"""

from __future__ import annotations

from collections import deque
import math
from typing import NamedTuple

from maglev_ros.monitor.identification import DataEstimate
from maglev_ros.params import KMH
import numpy as np

__all__ = ['Prediction', 'CriticalSpeedPredictor']


class Prediction(NamedTuple):
    """
    Data-only critical-speed prediction (m/s); ``kind`` None when none can be made.

    ``real_now``/``real_now_std`` is the trend fit evaluated at the present speed (1/s), for the
    kind closest to instability (NaN without a fit): it pools many windows and removes the
    half-window lag of a single window estimate along a ramp.
    """

    kind: str | None
    speed: float
    low: float
    high: float
    slope_per_kmh: float  # 1/s per km/h of the extrapolated real part at the present speed
    real_now: float = math.nan
    real_now_std: float = math.nan


_NO_PREDICTION = Prediction(None, math.nan, math.nan, math.nan, math.nan)


class CriticalSpeedPredictor:
    """
    Extrapolate identified real parts to zero against speed (flutter-boundary style).

    Keeps the identified (window speed, q = (U + v)^2, real part, std) of the pair and of the
    real root; fits ``Re = c0 + c1*x`` by weighted least squares over the history whose speed lies
    within ``span`` (fraction) below the latest, and solves ``Re = 0``: for the pair (A) with
    ``x = q`` (then v = sqrt(q) - U, U from the latest window's air speed), for the real root (B)
    with ``x = v`` -- the variables in which each is most nearly linear near its crossing at the
    study's parameters (checked: linear extrapolation from 0.70-0.86 of the critical speed lands
    within 0.4 % for A and 0.7 % for B). The interval comes from a parametric bootstrap of the
    fit coefficients (their covariance scaled by the residual scatter, at least the stated one).
    No prediction unless the fitted real part rises with speed and the history spans at least
    ``min_spread`` (fraction of the speed).

    Parameters
    ----------
    span : float
    min_spread : float
    min_points : int
    confidence : float

    """

    def __init__(
        self,
        span: float = 0.25,
        min_spread: float = 0.03,
        min_points: int = 8,
        confidence: float = 0.9,
        seed: int = 0,
    ):
        self.span, self.min_spread, self.min_points = span, min_spread, min_points
        self.confidence = confidence
        self._hist: deque = deque(maxlen=2000)
        self._rng = np.random.default_rng(seed)

    def add(self, est: DataEstimate) -> None:
        """Add a valid data-driven estimate to the history."""
        if est.valid and math.isfinite(est.speed):
            self._hist.append(
                (
                    est.speed,
                    est.air_speed_sq,
                    est.pair.real,
                    est.pair_real_std,
                    est.real_root,
                    est.real_root_std,
                    est.root_speed if math.isfinite(est.root_speed) else est.speed,
                )
            )

    def _fit(self, v, x, re, sd, v_now, to_speed, to_x, dxdv) -> Prediction:
        ok = np.isfinite(re) & np.isfinite(sd) & (sd > 0)
        if np.count_nonzero(ok) < self.min_points:
            return _NO_PREDICTION
        v, x, re, sd = v[ok], x[ok], re[ok], sd[ok]
        if (v.max() - v.min()) < self.min_spread * max(v_now, 1e-6):
            return _NO_PREDICTION
        xs = x.mean()
        xn = x / xs - 1.0
        w = 1.0 / np.square(sd)
        X = np.stack([np.ones_like(xn), xn], axis=1)
        XtW = X.T * w
        try:
            cov = np.linalg.inv(XtW @ X)
        except np.linalg.LinAlgError:
            return _NO_PREDICTION
        c = cov @ (XtW @ re)
        chi2 = float(np.sum(w * np.square(re - X @ c))) / max(len(re) - 2, 1)
        cov = cov * max(chi2, 1.0)
        xnow = np.array([1.0, float(to_x(v_now)) / xs - 1.0])
        real_now = float(xnow @ c)
        real_now_std = float(math.sqrt(max(xnow @ cov @ xnow, 0.0)))
        if not c[1] > 2.0 * math.sqrt(max(cov[1, 1], 0.0)):  # no significantly rising trend
            return _NO_PREDICTION._replace(real_now=real_now, real_now_std=real_now_std)

        def speed_of(c0, c1):
            with np.errstate(invalid='ignore', divide='ignore'):
                return to_speed(xs * (1.0 - c0 / c1))

        vc = float(speed_of(c[0], c[1]))
        if vc < max(v[-1], v_now) and re[-1] + 2.0 * sd[-1] < 0.0:
            # a crossing "behind" while the latest window is confidently stable: not a prediction
            return _NO_PREDICTION._replace(real_now=real_now, real_now_std=real_now_std)
        draws = self._rng.multivariate_normal(c, cov, size=400)
        # a draw whose real part does not rise never crosses
        vs = np.where(draws[:, 1] > 0, speed_of(draws[:, 0], draws[:, 1]), np.inf)
        vs = np.where(np.isnan(vs), np.inf, vs)
        alpha = (1.0 - self.confidence) / 2.0
        lo, hi = np.quantile(vs, [alpha, 1.0 - alpha], method='nearest')
        slope = float(c[1] / xs * dxdv(v_now) / KMH)  # 1/s per km/h at the present speed
        return Prediction(None, vc, float(lo), float(hi), slope, real_now, real_now_std)

    def predict(self, speed_now: float | None = None) -> Prediction:
        """Predict from the history (uses the latest window speed when ``speed_now`` is None)."""
        if len(self._hist) < self.min_points:
            return _NO_PREDICTION
        h = np.asarray(self._hist, dtype=float)
        v, q, v_root = h[:, 0], h[:, 1], h[:, 6]
        v_now = float(v[-1]) if speed_now is None else float(speed_now)
        wind = float(np.sqrt(q[-1]) - v[-1])

        def from_q(qq):
            return np.where(qq > 0, np.sqrt(np.maximum(qq, 0.0)) - wind, np.nan)

        best = _NO_PREDICTION
        # A: the pair against q (lift-proportional; the Hopf margin is nearly linear in the load);
        # B: the real root against v (nearly linear in v near the static crossing), each at the
        # speed of the part of the window it was identified over
        real_now, real_now_std = math.nan, math.nan
        for kind, vv, ci, si, x, to_speed, to_x, dxdv in (
            ('A', v, 2, 3, q, from_q, lambda s: np.square(wind + s), lambda s: 2.0 * (wind + s)),
            ('B', v_root, 4, 5, v_root, lambda s: s, lambda s: s, lambda s: 1.0),
        ):
            sel = vv >= vv[-1] * (1.0 - self.span)
            pr = self._fit(vv[sel], x[sel], h[sel, ci], h[sel, si], v_now, to_speed, to_x, dxdv)
            if math.isfinite(pr.real_now) and not pr.real_now <= real_now:
                real_now, real_now_std = pr.real_now, pr.real_now_std
            if math.isfinite(pr.speed) and (best.kind is None or pr.speed < best.speed):
                best = pr._replace(kind=kind)
        return best._replace(real_now=real_now, real_now_std=real_now_std)
