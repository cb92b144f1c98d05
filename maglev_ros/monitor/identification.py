"""
2. The data-driven estimate: ARMAX identification of the closed loop (no rclpy import).

An ARMAX(3, 4, 3) model from the measured lift (input; the gusts are the excitation) to the
measured gap (output), identified over a sliding window by pseudo-linear regression
(:func:`identify_armax`) after a common low-pass and decimation (:class:`DataDrivenEstimator`).
No model parameter is used. The three poles are the closed-loop eigenvalues (the loop is third
order at the suspension's time scale; fast extra poles of sampling, delay or estimator filters
vanish after decimation), reported as s-plane equivalents with standard deviations propagated
from the least-squares covariance.
"""

from __future__ import annotations

from collections import deque
import math
from typing import NamedTuple

import numpy as np
from scipy import signal

__all__ = ['DataEstimate', 'identify_armax', 'DataDrivenEstimator']


class DataEstimate(NamedTuple):
    """
    Identified closed-loop eigenvalues over one window (s-plane equivalents, 1/s).

    ``pair`` is NaN when the model has no complex pair; ``real_root`` NaN when it has no real
    pole. Standard deviations from the least-squares covariance (first order). The pair comes
    from the whole window (``speed``, ``air_speed_sq``), the real root from its latest part
    (``root_speed``; see :class:`DataDrivenEstimator`).
    """

    valid: bool
    eigenvalues: np.ndarray
    pair: complex
    pair_real_std: float
    pair_imag_std: float
    damping_ratio: float
    real_root: float
    real_root_std: float
    speed: float  # m/s, mean over the window
    air_speed_sq: float  # m^2/s^2, mean of (U + v)^2 over the window
    samples: int
    fit: float  # 1 - residual variance / output variance
    root_speed: float = math.nan  # m/s, over the real root's (shorter) window


_INVALID = DataEstimate(
    False,
    np.full(3, complex(math.nan, math.nan)),
    complex(math.nan, math.nan),
    math.nan,
    math.nan,
    math.nan,
    math.nan,
    math.nan,
    math.nan,
    math.nan,
    0,
    math.nan,
    math.nan,
)


def _lagged(x: np.ndarray, lags, n0: int) -> list[np.ndarray]:
    n = len(x)
    return [x[n0 - j:n - j] for j in lags]


def identify_armax(
    y: np.ndarray,
    u: np.ndarray,
    fs: float,
    na: int = 3,
    nb: int = 4,
    nc: int = 3,
    iterations: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """
    ARMAX ``A(q) y = B(q) u + C(q) e`` by pseudo-linear regression (extended least squares).

    Both signals are first differenced (the same LTI filter on input and output keeps their
    relation and removes offsets and ramps) and normalised. The first pass is ARX; each further
    pass adds the lagged residuals as regressors of the C polynomial.

    Parameters
    ----------
    y, u : ndarray
        Output and input, uniformly sampled at ``fs``.
    fs : float, Hz
        Sampling rate.
    na, nb, nc : int
        Orders (``nb`` coefficients ``b0..b_{nb-1}``, direct feed-through included).
    iterations : int
        Extended-least-squares passes after the ARX one.

    Returns
    -------
    s : ndarray (na,)
        s-plane equivalents ``ln(z_i)*fs`` of the poles.
    cov_s : ndarray (na, 2, 2)
        Covariance of ``(Re s_i, Im s_i)`` propagated from the parameter covariance.
    a : ndarray (na,)
        ``A`` coefficients (without the leading 1).
    fit : float
        ``1 - var(residual)/var(y)`` of the differenced, normalised output.

    """
    dy = np.diff(np.asarray(y, dtype=float))
    du = np.diff(np.asarray(u, dtype=float))
    sy, su = dy.std(), du.std()
    if not (sy > 0 and su > 0):
        raise ValueError('no excitation: input or output is constant over the window')
    dy, du = dy / sy, du / su
    n0 = max(na, nb - 1, nc) + 1
    target = dy[n0:]
    base = _lagged(-dy, range(1, na + 1), n0) + _lagged(du, range(nb), n0)
    e = np.zeros_like(dy)
    for it in range(iterations + 1):
        cols = base + (_lagged(e, range(1, nc + 1), n0) if it and nc else [])
        phi = np.stack(cols, axis=1)
        theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
        resid = target - phi @ theta
        e = np.zeros_like(dy)
        e[n0:] = resid
    dof = max(len(target) - phi.shape[1], 1)
    sigma2 = float(resid @ resid) / dof
    try:
        cov = sigma2 * np.linalg.inv(phi.T @ phi)
    except np.linalg.LinAlgError:
        cov = np.full((phi.shape[1], phi.shape[1]), np.inf)
    a = theta[:na]
    z = np.roots(np.r_[1.0, a]).astype(complex)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = np.log(z) * fs
        # dz_i/da_j = -z_i^(na-j)/P'(z_i); ds = dz/z * fs
        dp = np.polyval(np.polyder(np.r_[1.0, a]), z)
        jac = (
            -np.stack([z ** (na - j) for j in range(1, na + 1)], axis=1)
            / dp[:, None]
            / z[:, None]
            * fs
        )
    ca = cov[:na, :na]
    cov_s = np.empty((na, 2, 2))
    with np.errstate(invalid='ignore', over='ignore'):
        for i in range(na):
            g = np.stack([jac[i].real, jac[i].imag])
            cov_s[i] = g @ ca @ g.T
    fit = 1.0 - float(np.var(resid)) / float(np.var(target))
    return s, cov_s, a, fit


class DataDrivenEstimator:
    """
    Sliding-window ARMAX identification of the closed loop from measured gap and lift.

    Samples are buffered as they come and processed in chunks at :meth:`estimate`: a 4th-order
    Butterworth low-pass (``cutoff`` Hz) applied identically to gap and lift at the sample rate,
    then decimation to ``ident_rate`` Hz into ring buffers of ``window`` seconds.

    Parameters
    ----------
    sample_rate : float, Hz
        Rate of the incoming samples (the control rate).
    window : float, s
    ident_rate : float, Hz
        Rate after decimation (the mode is ~1 Hz, the real root ~5 1/s; 25 Hz keeps both well
        inside the band and suppresses sensor noise; 50 Hz doubled the scatter with realistic
        sensors).
    cutoff : float, Hz
        Low-pass corner (anti-alias; the same filter on input and output leaves their relation
        intact).
    warmup : float, s
        Data dropped at the start (the start-up transient of a run and of the filter: in a live
        realistic-sensor run the first windows read +0.01..+0.06 1/s against a true -0.07).
    root_window : float, s
        The real root is identified over the latest ``root_window`` seconds of the window only
        (the same ARMAX; at most ``window``). Along a speed ramp the loop changes within a
        window, and the slow real root of B (time constant ~1-3 s near v_B) took that change
        in as errors that drifted with the ramp: rms 0.05-0.12 1/s over 8 s windows, which
        tilted the extrapolated crossing by up to +16 % (8 seeds, ramp B at 20 km/h/s). Over
        the latest 4 s the same seeds gave -2.3..+1.5 % (docs/monitor.md, section 3). The pair
        (many cycles per window, ~1 Hz) is best over the whole window, where its variance is
        smallest.

    """

    def __init__(
        self,
        sample_rate: float = 1000.0,
        window: float = 8.0,
        ident_rate: float = 25.0,
        cutoff: float = 3.0,
        warmup: float = 2.0,
        root_window: float = 4.0,
    ):
        self.sample_rate = float(sample_rate)
        self.decimation = max(1, int(round(sample_rate / ident_rate)))
        self.ident_rate = self.sample_rate / self.decimation
        self.window = float(window)
        self._sos = signal.butter(
            4, min(cutoff, 0.4 * self.ident_rate), fs=self.sample_rate, output='sos'
        )
        self._zi_y = None
        self._zi_u = None
        self._phase = 0
        n = max(int(round(window * self.ident_rate)), 16)
        self._buf = {k: deque(maxlen=n) for k in ('y', 'u', 'v', 'q')}
        self._root_n = min(max(int(round(root_window * self.ident_rate)), 16), n)
        self._pending: list[tuple[float, float, float, float]] = []
        self.rejected = 0
        self._skip = int(round(warmup * self.sample_rate))

    def add(self, gap: float, lift: float, speed: float, air_speed: float) -> None:
        """Queue one sample (m, N, m/s, m/s); non-finite samples are counted and dropped."""
        if not (
            math.isfinite(gap)
            and math.isfinite(lift)
            and math.isfinite(speed)
            and math.isfinite(air_speed)
        ):
            self.rejected += 1
            return
        self._pending.append((gap, lift, speed, air_speed))

    def add_arrays(self, gap, lift, speed, air_speed) -> None:
        """Queue arrays of samples (vectorised :meth:`add`)."""
        arr = np.stack([np.asarray(a, dtype=float) for a in (gap, lift, speed, air_speed)], axis=1)
        ok = np.isfinite(arr).all(axis=1)
        self.rejected += int(np.count_nonzero(~ok))
        self._process(arr[ok])

    def _process(self, arr: np.ndarray) -> None:
        if arr.size == 0:
            return
        if self._skip > 0:  # start-up: run the filters, keep nothing
            head, arr = arr[:self._skip], arr[self._skip:]
            self._skip -= len(head)
            self._filter(head[:, 0], head[:, 1])
            if arr.size == 0:
                return
        y, u = arr[:, 0], arr[:, 1]
        yf, uf = self._filter(y, u)
        idx = np.arange((-self._phase) % self.decimation, len(y), self.decimation)
        self._phase = (self._phase + len(y)) % self.decimation
        b = self._buf
        b['y'].extend(yf[idx])
        b['u'].extend(uf[idx])
        b['v'].extend(arr[idx, 2])
        b['q'].extend(np.square(arr[idx, 3]))

    def _filter(self, y: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._zi_y is None:
            zi = signal.sosfilt_zi(self._sos)
            self._zi_y, self._zi_u = zi * y[0], zi * u[0]
        yf, self._zi_y = signal.sosfilt(self._sos, y, zi=self._zi_y)
        uf, self._zi_u = signal.sosfilt(self._sos, u, zi=self._zi_u)
        return yf, uf

    def flush(self) -> None:
        """Process queued samples."""
        if self._pending:
            arr = np.asarray(self._pending, dtype=float)
            self._pending = []
            self._process(arr)

    @property
    def filled(self) -> float:
        """Fraction of the window holding data."""
        return len(self._buf['y']) / self._buf['y'].maxlen

    def estimate(self, min_fill: float = 0.999) -> DataEstimate:
        """Identify over the current window (invalid until the window is ``min_fill`` full)."""
        self.flush()
        if self.filled < min_fill:
            return _INVALID
        y = np.asarray(self._buf['y'])
        u = np.asarray(self._buf['u'])
        try:
            s, cov_s, _, fit = identify_armax(y, u, self.ident_rate)
        except (ValueError, np.linalg.LinAlgError):
            return _INVALID
        nyq = math.pi * self.ident_rate
        ok = np.isfinite(s) & (np.abs(s.imag) < 0.5 * nyq)
        if not ok.any():
            return _INVALID
        cpx = np.flatnonzero(ok & (s.imag > 1e-9))
        if cpx.size:
            i = cpx[np.argmax(s[cpx].real)]
            pair = complex(s[i])
            prs, pis = math.sqrt(max(cov_s[i, 0, 0], 0.0)), math.sqrt(max(cov_s[i, 1, 1], 0.0))
            damping = -pair.real / abs(pair)
        else:
            pair, prs, pis, damping = complex(math.nan, math.nan), math.nan, math.nan, math.nan
        # the least-squares fit weighs each instant by the output's energy, which grows through a
        # window along a ramp towards critical: report the energy-weighted speed, not the mean
        v = np.asarray(self._buf['v'])
        q = np.asarray(self._buf['q'])
        w = _energy_weights(y)
        # the real root from the window's latest part (root_window)
        n = self._root_n
        root_s, root_cov = s, cov_s
        if n < len(y):
            try:
                root_s, root_cov, _, _ = identify_armax(y[-n:], u[-n:], self.ident_rate)
            except (ValueError, np.linalg.LinAlgError):
                root_s = np.full(len(s), complex(math.nan, math.nan))
        real = np.flatnonzero(
            np.isfinite(root_s) & (np.abs(root_s.imag) <= 1e-9) & (np.abs(root_s.imag) < 0.5 * nyq)
        )
        root, rs = math.nan, math.nan
        if real.size:
            j = real[np.argmax(root_s[real].real)]
            root, rs = float(root_s[j].real), math.sqrt(max(root_cov[j, 0, 0], 0.0))
        root_speed = float(np.average(v[-n:], weights=_energy_weights(y[-n:])))
        return DataEstimate(
            True,
            s,
            pair,
            prs,
            pis,
            damping,
            root,
            rs,
            float(np.average(v, weights=w)),
            float(np.average(q, weights=w)),
            len(y),
            fit,
            root_speed,
        )


def _energy_weights(y: np.ndarray) -> np.ndarray:
    """Weights of a window's instants in its fit: the differenced output's energy, smoothed."""
    w = np.square(np.diff(y))
    w = np.r_[w[0], w] if w.sum() > 0 else np.ones_like(y)
    return np.convolve(w, np.ones(25) / 25, mode='same')
