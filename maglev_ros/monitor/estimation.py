"""Online eigenvalue estimation and critical-speed flags of the monitor (no rclpy import).

Three estimators and one flag logic, fed sample by sample (or in arrays) and queried at the
monitor rate; the monitor node, ``maglev analyze log`` and the tests all use this module.

1. **Model-based** (:class:`ModelBasedEstimator`): operating current from the *measured* current
   (with the measured gap and acceleration: the equilibrium current at the nominal gap for the load
   carried now) through a first-order filter (``current_filter_tau``), the known parameters, and
   the loop that actually runs -- sampled at ``control_rate`` with ``control_delay_steps``
   (docs/model.md section 7, :mod:`maglev_ros.model.sampled`) -- give the closed-loop eigenvalues
   (s-plane equivalents), the continuous ones for reference, Routh-Hurwitz margins, the sampled and
   the continuous critical speeds and the speed margin to the nearest one. Without a lift
   coefficient it is estimated by least squares of the measured lift against ``(U + v)^2``.
2. **Data-driven** (:class:`DataDrivenEstimator`): an ARMAX(3, 4, 3) model from the measured
   lift (input; the gusts are the excitation) to the measured gap (output), identified over a
   sliding window by pseudo-linear regression after a common low-pass + decimation to 50 Hz.
   No model parameter is used. The three poles are the closed-loop eigenvalues (the loop is
   third order at the suspension's time scale; fast extra poles of sampling, delay or estimator
   filters vanish at 50 Hz), reported as s-plane equivalents with standard deviations propagated
   from the least-squares covariance.
3. **Prediction from data** (:class:`CriticalSpeedPredictor`): the identified real part of the
   pair (A) and of the real root (B) against ``q = (U + v)^2`` (lift is linear in q, and so very
   nearly are the eigenvalues near a crossing), weighted linear fit over the recent history,
   extrapolated to zero, flutter-boundary style; the confidence interval from a parametric
   bootstrap of the fit.
4. **Flags** (:class:`FlagLogic`): OK/WARN/ERROR with persistence (a level is entered only after
   ``persistence`` consecutive updates ask for it and left only after as many updates no longer
   do, with a hysteresis band), and a separate input-health status.

:class:`Monitor` combines them behind ``on_measurement / on_command / on_aero / update``.
"""
from __future__ import annotations

import dataclasses

import math
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping, NamedTuple

import numpy as np
from scipy import signal

from maglev_ros.model import physics, sampled
from maglev_ros.monitor.fields import CRITICAL_SPEED_STATUS, INPUTS_STATUS, KIND_CODES, MONITOR_EIGENVALUE_FIELDS, \
    MONITOR_MARGIN_FIELDS
from maglev_ros.model.physics import MaglevParams

__all__ = ['MonitorConfig', 'ModelEstimate', 'ModelBasedEstimator', 'LiftCoefficientEstimator',
           'DataEstimate', 'identify_armax', 'DataDrivenEstimator', 'Prediction', 'CriticalSpeedPredictor',
           'Status', 'FlagLogic', 'InputHealth', 'MonitorReport', 'Monitor', 'StampedMonitor', 'critical_speeds_cached', 'run_offline', 'loop_delay_at', 'DELAY_WINDOW',
           'critical_message',
           'OK', 'WARN', 'ERROR', 'LEVEL_NAMES']

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')
KMH = 3.6


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MonitorConfig:
    """Everything the monitor needs, SI units.

    Attributes
    ----------
    params : MaglevParams
        Scalar physical parameters and gains (``lift_coefficient`` is ignored when
        ``estimate_lift_coefficient``).
    estimate_lift_coefficient : bool
        Estimate C_L from measured lift vs ``(U + v)^2`` instead of using the given one.
    control_rate : float, Hz
    control_delay_steps : int
    monitor_rate : float, Hz
    warn_margin : float
        WARN when the speed margin to the nearest (sampled) critical speed falls below this fraction.
    warn_real_part : float, 1/s
        WARN when the data-driven real part of the pair or the real root rises above this.
    identification_window : float, s
    current_filter_tau : float, s
    stale_timeout : float, s
        Input age beyond which the inputs status goes to ERROR.
    persistence : int
        Consecutive updates a condition must hold to raise (or clear) a level.
    loop_model : control.LoopModel, optional
        ``monitor_model = loop``: the model-based estimate uses this full loop (sensor latency,
        gap-rate estimator, integral) instead of the sampled loop of rate and delay only.
    """
    params: MaglevParams = field(default_factory=MaglevParams)
    estimate_lift_coefficient: bool = False
    control_rate: float = 1000.0
    control_delay_steps: int = 0
    monitor_rate: float = 10.0
    warn_margin: float = 0.10
    warn_real_part: float = -0.05
    identification_window: float = 8.0
    current_filter_tau: float = 0.05
    stale_timeout: float = 0.5
    persistence: int = 3
    loop_model: Any = None
    realtime: bool = False

    @property
    def designed_delay_steps(self) -> int:
        """The loop's delay before one is measured: ``control_delay_steps`` (+1 in realtime, where a
        command acts at the earliest in the step after its sample)."""
        return self.control_delay_steps + (1 if self.realtime else 0)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'MonitorConfig':
        """From a validated parameter mapping (``params.load_config``); unrelated keys ignored."""
        p = MaglevParams.from_mapping(values)
        keys = {'control_rate', 'monitor_rate', 'warn_margin', 'warn_real_part', 'identification_window',
                'current_filter_tau'}
        kw: dict[str, Any] = {k: float(values[k]) for k in keys if k in values}
        if 'control_delay_steps' in values:
            kw['control_delay_steps'] = int(values['control_delay_steps'])
        if 'monitor_estimate_lift' in values:
            kw['estimate_lift_coefficient'] = bool(values['monitor_estimate_lift'])
        if 'monitor_stale_timeout' in values:
            kw['stale_timeout'] = float(values['monitor_stale_timeout'])
        if 'monitor_persistence' in values:
            kw['persistence'] = int(values['monitor_persistence'])
        if 'clock_mode' in values:
            kw['realtime'] = values['clock_mode'] == 'realtime'
        if values.get('monitor_model') == 'loop':
            from maglev_ros.testbed.control import LoopModel
            kw['loop_model'] = LoopModel.from_config(values)
        return cls(params=p, **kw)


def _none_if_nan(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


# ---------------------------------------------------------------------------------------------
# 1. model-based estimate
# ---------------------------------------------------------------------------------------------

_P_FIELDS = ('mass', 'gravity', 'turns', 'pole_area', 'resistance', 'nominal_gap', 'vacuum_permeability',
             'air_density', 'reference_area', 'wind_speed', 'lift_coefficient', 'kp', 'kd', 'ka')


@lru_cache(maxsize=256)
def _critical_speeds_key(values: tuple, control_rate: float, delay_steps: int, loop_model=None) -> tuple:
    p = MaglevParams(**dict(zip(_P_FIELDS, values)))
    if loop_model is None:
        s = sampled.sampled_critical_speeds(p, control_rate, delay_steps)
    else:
        s = loop_model.critical_speeds(p)
    c = physics.critical_speeds(p)
    return (s.A.speed, s.B.speed, c['A'].speed, c['B'].speed)


def critical_speeds_cached(p: MaglevParams, control_rate: float, delay_steps: int = 0,
                           loop_model=None) -> dict[str, float | None]:
    """Critical speeds of the loop model and the continuous ones (m/s, None if never reached), memoised.

    They depend on the parameters only, so :func:`maglev_ros.model.sampled.sampled_critical_speeds`
    (0.01-1 s) runs once per parameter set. Keys ``A``, ``B`` (sampled loop, or ``loop_model``'s
    full loop) and ``A_continuous``, ``B_continuous`` (the study's closed form).
    """
    key = tuple(float(getattr(p, f)) for f in _P_FIELDS)
    a, b, ac, bc = _critical_speeds_key(key, float(control_rate), int(delay_steps), loop_model)
    return {'A': a, 'B': b, 'A_continuous': ac, 'B_continuous': bc}


class LiftCoefficientEstimator:
    """Least-squares C_L from measured lift ``F = C_L*rho*A_v/2*(U + v)^2`` (through the origin).

    ``U + v`` is the measured air speed (steady wind plus gust plus vehicle speed). Running sums,
    O(1) per sample.
    """

    def __init__(self, air_density: float, reference_area: float):
        self._half_rho_a = 0.5 * air_density * reference_area
        self._sxy = 0.0
        self._sxx = 0.0
        self.count = 0

    def add(self, lift, air_speed) -> None:
        """Add samples (scalars or arrays) of lift (N) and air speed ``U + v`` (m/s)."""
        q = np.square(np.asarray(air_speed, dtype=float))
        f = np.asarray(lift, dtype=float)
        ok = np.isfinite(q) & np.isfinite(f)
        self._sxy += float(np.sum(f[ok] * q[ok]))
        self._sxx += float(np.sum(q[ok] * q[ok]))
        self.count += int(np.count_nonzero(ok))

    def value(self) -> float:
        """Estimated C_L (NaN until the air speed has been non-zero)."""
        if self._sxx <= 0.0:
            return math.nan
        return self._sxy / self._sxx / self._half_rho_a


class ModelEstimate(NamedTuple):
    """Result of :meth:`ModelBasedEstimator.estimate`; speeds in m/s, eigenvalues in 1/s.

    ``nearest_kind`` is the first critical state met as speed grows ('A', 'B' or None);
    margins are ``v_crit - v`` (negative past it) and that divided by ``v_crit``.
    """
    current: float
    lift_coefficient: float
    sampled_eigenvalues: np.ndarray      # s-plane equivalents, (3 + d,), pair first
    spectral_radius: float
    continuous_eigenvalues: np.ndarray   # (3,), pair first
    routh_hurwitz: dict
    critical_speeds: dict                # A, B, A_continuous, B_continuous (m/s or None)
    nearest_kind: str | None
    speed_margin: float
    speed_margin_fraction: float
    continuous_nearest_kind: str | None
    continuous_speed_margin: float
    continuous_speed_margin_fraction: float

    def pair(self) -> complex:
        """Sampled-loop pair (Im > 0), NaN if none."""
        return _pair_of(self.sampled_eigenvalues)

    def real_root(self) -> float:
        """Sampled-loop dominant real root (NaN if none)."""
        return _real_root_of(self.sampled_eigenvalues)


def _pair_of(eig: np.ndarray) -> complex:
    eig = np.asarray(eig, dtype=complex)
    c = eig[(eig.imag > 1e-9) & np.isfinite(eig)]
    return complex(c[np.argmax(c.real)]) if c.size else complex(math.nan, math.nan)


def _real_root_of(eig: np.ndarray) -> float:
    eig = np.asarray(eig, dtype=complex)
    r = eig[(np.abs(eig.imag) <= 1e-9) & np.isfinite(eig)]
    return float(r.real.max()) if r.size else math.nan


def _nearest(speed: float, crit: Mapping[str, float | None], kinds: tuple[str, str]) -> tuple[str | None, float, float]:
    best = None
    for kind, key in zip(('A', 'B'), kinds):
        v = crit.get(key)
        if v is not None and (best is None or v < best[1]):
            best = (kind, v)
    if best is None:
        return None, math.inf, math.inf
    margin = best[1] - speed
    return best[0], margin, margin / best[1] if best[1] > 0 else -math.inf


class ModelBasedEstimator:
    """Closed-loop eigenvalues and margins of the running loop at the measured operating point.

    Parameters
    ----------
    config : MonitorConfig
    """

    def __init__(self, config: MonitorConfig):
        self.config = config
        self.p = config.params
        self._current = math.nan
        self._lift = LiftCoefficientEstimator(float(self.p.air_density), float(self.p.reference_area))
        self.loop_delay_steps = float(config.control_delay_steps)
        self._loop_model, self._delay_steps = config.loop_model, config.control_delay_steps
        self.set_loop_delay(config.designed_delay_steps)

    def set_loop_delay(self, delay_steps: float) -> None:
        """Model the loop with this sample-to-command delay (steps; measured, may be fractional).

        The configured loop (``control_delay_steps``, and ``loop_model``) is used as it is when
        the delay equals ``control_delay_steps`` (lockstep: always); otherwise the loop model
        (the full loop, or the plain sampled loop) gets the delay as whole plus fractional steps
        (:class:`maglev_ros.testbed.control.LoopModel`), rounded to 0.01 step so that its
        critical speeds (~40 ms each) are computed once per value.
        """
        d = round(float(delay_steps), 2)
        if not math.isfinite(d) or d < 0 or d == self.loop_delay_steps:
            return
        cfg = self.config
        self.loop_delay_steps = d
        if d == cfg.control_delay_steps:
            self._loop_model, self._delay_steps = cfg.loop_model, cfg.control_delay_steps
            return
        from maglev_ros.testbed.control import LoopModel
        base = cfg.loop_model if cfg.loop_model is not None else LoopModel(control_rate=cfg.control_rate)
        whole = int(math.floor(d + 1e-9))
        self._loop_model = dataclasses.replace(base, delay_steps=whole, delay_fraction=max(0.0, d - whole))
        self._delay_steps = whole

    @property
    def filtered_current(self) -> float:
        """First-order filtered measured current (A), NaN before the first sample."""
        return self._current

    def operating_current(self, gap, current, gap_acceleration=0.0) -> np.ndarray:
        """Equilibrium current at the nominal gap for the load the magnet carries now (A).

        From the measured current, gap and gap acceleration: the load is
        ``m*g + F_lift = F(I, Z) + m*Z''`` (docs/model.md section 1), so
        ``I0 = delta0*sqrt(load/(mu0*A*N^2/4))``. Along a ramp the feed-forward bias lacks the
        ``L*dI/dt`` term, so the loop runs a little off the nominal gap (about -25 um and
        -0.045 A at 10 km/h/s near v_A); the raw current would then put the operating point
        about 0.05 1/s off in real part, this does not. NaN where the inputs are not usable.
        """
        c = float(self.p.force_constant)
        z = np.asarray(gap, dtype=float)
        i = np.asarray(current, dtype=float)
        a = np.asarray(gap_acceleration, dtype=float)
        with np.errstate(invalid='ignore', divide='ignore'):
            load = c * np.square(i / z) + float(self.p.mass) * a
            return np.where((z > 0) & (load > 0), float(self.p.nominal_gap) * np.sqrt(load / c), np.nan)

    def add_current(self, current, dt: float | None = None) -> None:
        """Filter operating-current samples (see :meth:`operating_current`; or raw measured current) (scalar or array, spaced ``dt``, default 1/control_rate).

        ``y += (1 - exp(-dt/tau))*(x - y)``; non-finite samples are skipped; ``tau = 0`` passes
        the last sample.
        """
        x = np.atleast_1d(np.asarray(current, dtype=float))
        x = x[np.isfinite(x)]
        if x.size == 0:
            return
        dt = 1.0 / self.config.control_rate if dt is None else dt
        tau = self.config.current_filter_tau
        if tau <= 0.0:
            self._current = float(x[-1])
            return
        a = 1.0 - math.exp(-dt / tau)
        y0 = float(x[0]) if not math.isfinite(self._current) else self._current
        y, _ = signal.lfilter([a], [1.0, a - 1.0], x, zi=[(1.0 - a) * y0])
        self._current = float(y[-1])

    def add_lift(self, lift, air_speed) -> None:
        """Feed measured lift (N) and air speed ``U + v`` (m/s) to the C_L estimate."""
        self._lift.add(lift, air_speed)

    def lift_coefficient(self) -> float:
        """C_L in use: the given one, or the least-squares estimate (rounded to 4 significant digits)."""
        if not self.config.estimate_lift_coefficient:
            return float(self.p.lift_coefficient)
        c = self._lift.value()
        return float(f'{c:.4g}') if math.isfinite(c) else math.nan

    def estimate(self, speed: float) -> ModelEstimate | None:
        """Estimate at the present filtered current and the given measured speed (m/s).

        Returns None before a current sample (or a C_L estimate, if needed) is available.
        """
        i0 = self._current
        cl = self.lift_coefficient()
        if not (math.isfinite(i0) and i0 > 0 and math.isfinite(cl) and math.isfinite(speed)):
            return None
        cfg = self.config
        p = self.p.with_(lift_coefficient=cl)
        loop_model = self._loop_model
        if loop_model is None:
            mu = sampled.sampled_eigenvalues(p, current=i0, control_rate=cfg.control_rate,
                                             delay_steps=self._delay_steps)
        else:
            mu = loop_model.multipliers(p, current=i0)
            mu = mu[np.abs(mu) > 1e-12]   # pure delays (mu = 0) have no s-plane equivalent
        s = sampled.s_plane(mu, cfg.control_rate)
        s = s[np.isfinite(s)]
        group = np.where(s.imag > 1e-9, 0, np.where(s.imag < -1e-9, 1, 2))
        order = np.lexsort((-s.real, group))
        s = s[order]
        cont = physics.closed_loop_eigenvalues(p, current=i0)
        rh = {k: float(v) for k, v in physics.routh_hurwitz_margins(p, current=i0).items()}
        crit = critical_speeds_cached(p, cfg.control_rate, self._delay_steps, loop_model)
        k, m, mf = _nearest(speed, crit, ('A', 'B'))
        kc, mc, mfc = _nearest(speed, crit, ('A_continuous', 'B_continuous'))
        return ModelEstimate(i0, cl, s, float(np.abs(mu).max()), cont, rh, crit, k, m, mf, kc, mc, mfc)


# ---------------------------------------------------------------------------------------------
# 2. data-driven estimate
# ---------------------------------------------------------------------------------------------

class DataEstimate(NamedTuple):
    """Identified closed-loop eigenvalues over one window (s-plane equivalents, 1/s).

    ``pair`` is NaN when the model has no complex pair; ``real_root`` NaN when it has no real
    pole. Standard deviations from the least-squares covariance (first order).
    """
    valid: bool
    eigenvalues: np.ndarray
    pair: complex
    pair_real_std: float
    pair_imag_std: float
    damping_ratio: float
    real_root: float
    real_root_std: float
    speed: float          # m/s, mean over the window
    air_speed_sq: float   # m^2/s^2, mean of (U + v)^2 over the window
    samples: int
    fit: float            # 1 - residual variance / output variance


_INVALID = DataEstimate(False, np.full(3, complex(math.nan, math.nan)), complex(math.nan, math.nan),
                        math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, 0, math.nan)


def _lagged(x: np.ndarray, lags, n0: int) -> list[np.ndarray]:
    n = len(x)
    return [x[n0 - j:n - j] for j in lags]


def identify_armax(y: np.ndarray, u: np.ndarray, fs: float, na: int = 3, nb: int = 4, nc: int = 3,
                   iterations: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """ARMAX ``A(q) y = B(q) u + C(q) e`` by pseudo-linear regression (extended least squares).

    Both signals are first differenced (the same LTI filter on input and output keeps their
    relation and removes offsets and ramps) and normalised. The first pass is ARX; each further
    pass adds the lagged residuals as regressors of the C polynomial.

    Parameters
    ----------
    y, u : ndarray
        Output and input, uniformly sampled at ``fs``.
    fs : float, Hz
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
        jac = -np.stack([z ** (na - j) for j in range(1, na + 1)], axis=1) / dp[:, None] / z[:, None] * fs
    ca = cov[:na, :na]
    cov_s = np.empty((na, 2, 2))
    with np.errstate(invalid='ignore', over='ignore'):
        for i in range(na):
            g = np.stack([jac[i].real, jac[i].imag])
            cov_s[i] = g @ ca @ g.T
    fit = 1.0 - float(np.var(resid)) / float(np.var(target))
    return s, cov_s, a, fit


class DataDrivenEstimator:
    """Sliding-window ARMAX identification of the closed loop from measured gap and lift.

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
        inside the band and suppresses sensor noise; 50 Hz doubled the scatter with realistic sensors).
    cutoff : float, Hz
        Low-pass corner (anti-alias; the same filter on input and output leaves their relation intact).
    warmup : float, s
        Data dropped at the start (the start-up transient of a run and of the filter: in a live
        realistic-sensor run the first windows read +0.01..+0.06 1/s against a true -0.07).
    """

    def __init__(self, sample_rate: float = 1000.0, window: float = 8.0, ident_rate: float = 25.0,
                 cutoff: float = 3.0, warmup: float = 2.0):
        self.sample_rate = float(sample_rate)
        self.decimation = max(1, int(round(sample_rate / ident_rate)))
        self.ident_rate = self.sample_rate / self.decimation
        self.window = float(window)
        self._sos = signal.butter(4, min(cutoff, 0.4 * self.ident_rate), fs=self.sample_rate, output='sos')
        self._zi_y = None
        self._zi_u = None
        self._phase = 0
        n = max(int(round(window * self.ident_rate)), 16)
        self._buf = {k: deque(maxlen=n) for k in ('y', 'u', 'v', 'q')}
        self._pending: list[tuple[float, float, float, float]] = []
        self.rejected = 0
        self._skip = int(round(warmup * self.sample_rate))

    def add(self, gap: float, lift: float, speed: float, air_speed: float) -> None:
        """Queue one sample (m, N, m/s, m/s); non-finite samples are counted and dropped."""
        if not (math.isfinite(gap) and math.isfinite(lift) and math.isfinite(speed) and math.isfinite(air_speed)):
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
        if self._skip > 0:      # start-up: run the filters, keep nothing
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
        real = np.flatnonzero(ok & (np.abs(s.imag) <= 1e-9))
        if cpx.size:
            i = cpx[np.argmax(s[cpx].real)]
            pair = complex(s[i])
            prs, pis = math.sqrt(max(cov_s[i, 0, 0], 0.0)), math.sqrt(max(cov_s[i, 1, 1], 0.0))
            damping = -pair.real / abs(pair)
        else:
            pair, prs, pis, damping = complex(math.nan, math.nan), math.nan, math.nan, math.nan
        if real.size:
            j = real[np.argmax(s[real].real)]
            root, rs = float(s[j].real), math.sqrt(max(cov_s[j, 0, 0], 0.0))
        else:
            root, rs = math.nan, math.nan
        # the least-squares fit weighs each instant by the output's energy, which grows through a
        # window along a ramp towards critical: report the energy-weighted speed, not the mean
        v = np.asarray(self._buf['v'])
        q = np.asarray(self._buf['q'])
        w = np.square(np.diff(y))
        w = np.r_[w[0], w] if w.sum() > 0 else np.ones_like(y)
        w = np.convolve(w, np.ones(25) / 25, mode='same')
        return DataEstimate(True, s, pair, prs, pis, damping, root, rs, float(np.average(v, weights=w)),
                            float(np.average(q, weights=w)), len(y), fit)


# ---------------------------------------------------------------------------------------------
# 3. critical-speed prediction from data
# ---------------------------------------------------------------------------------------------

class Prediction(NamedTuple):
    """Data-only critical-speed prediction (m/s); ``kind`` None when none can be made.

    ``real_now``/``real_now_std`` is the trend fit evaluated at the present speed (1/s), for the
    kind closest to instability (NaN without a fit): it pools many windows and removes the
    half-window lag of a single window estimate along a ramp.
    """
    kind: str | None
    speed: float
    low: float
    high: float
    slope_per_kmh: float   # 1/s per km/h of the extrapolated real part at the present speed
    real_now: float = math.nan
    real_now_std: float = math.nan


_NO_PREDICTION = Prediction(None, math.nan, math.nan, math.nan, math.nan)


class CriticalSpeedPredictor:
    """Extrapolate identified real parts to zero against speed (flutter-boundary style).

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

    def __init__(self, span: float = 0.25, min_spread: float = 0.03, min_points: int = 8,
                 confidence: float = 0.9, seed: int = 0):
        self.span, self.min_spread, self.min_points = span, min_spread, min_points
        self.confidence = confidence
        self._hist: deque = deque(maxlen=2000)
        self._rng = np.random.default_rng(seed)

    def add(self, est: DataEstimate) -> None:
        """Add a valid data-driven estimate to the history."""
        if est.valid and math.isfinite(est.speed):
            self._hist.append((est.speed, est.air_speed_sq, est.pair.real, est.pair_real_std, est.real_root,
                               est.real_root_std))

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
        if not c[1] > 2.0 * math.sqrt(max(cov[1, 1], 0.0)):   # no significantly rising trend
            return _NO_PREDICTION._replace(real_now=real_now, real_now_std=real_now_std)

        def speed_of(c0, c1):
            with np.errstate(invalid='ignore', divide='ignore'):
                return to_speed(xs * (1.0 - c0 / c1))
        vc = float(speed_of(c[0], c[1]))
        if vc < max(v[-1], v_now) and re[-1] + 2.0 * sd[-1] < 0.0:
            # a crossing "behind" while the latest window is confidently stable: not a prediction
            return _NO_PREDICTION._replace(real_now=real_now, real_now_std=real_now_std)
        draws = self._rng.multivariate_normal(c, cov, size=400)
        vs = np.where(draws[:, 1] > 0, speed_of(draws[:, 0], draws[:, 1]), np.inf)  # non-rising: never
        vs = np.where(np.isnan(vs), np.inf, vs)
        alpha = (1.0 - self.confidence) / 2.0
        lo, hi = np.quantile(vs, [alpha, 1.0 - alpha], method='nearest')
        slope = float(c[1] / xs * dxdv(v_now) / KMH)   # 1/s per km/h at the present speed
        return Prediction(None, vc, float(lo), float(hi), slope, real_now, real_now_std)

    def predict(self, speed_now: float | None = None) -> Prediction:
        """Predict from the history (uses the latest window speed when ``speed_now`` is None)."""
        if len(self._hist) < self.min_points:
            return _NO_PREDICTION
        h = np.asarray(self._hist, dtype=float)
        v, q = h[:, 0], h[:, 1]
        v_now = float(v[-1]) if speed_now is None else float(speed_now)
        sel = v >= v[-1] * (1.0 - self.span)
        wind = float(np.sqrt(q[-1]) - v[-1])

        def from_q(qq):
            return np.where(qq > 0, np.sqrt(np.maximum(qq, 0.0)) - wind, np.nan)
        best = _NO_PREDICTION
        # A: the pair against q (lift-proportional; the Hopf margin is nearly linear in the load);
        # B: the real root against v (nearly linear in v near the static crossing)
        real_now, real_now_std = math.nan, math.nan
        for kind, ci, si, x, to_speed, to_x, dxdv in (
                ('A', 2, 3, q, from_q, lambda vv: np.square(wind + vv), lambda vv: 2.0 * (wind + vv)),
                ('B', 4, 5, v, lambda vv: vv, lambda vv: vv, lambda vv: 1.0)):
            pr = self._fit(v[sel], x[sel], h[sel, ci], h[sel, si], v_now, to_speed, to_x, dxdv)
            if math.isfinite(pr.real_now) and not pr.real_now <= real_now:
                real_now, real_now_std = pr.real_now, pr.real_now_std
            if math.isfinite(pr.speed) and (best.kind is None or pr.speed < best.speed):
                best = pr._replace(kind=kind)
        return best._replace(real_now=real_now, real_now_std=real_now_std)


# ---------------------------------------------------------------------------------------------
# 4. flags
# ---------------------------------------------------------------------------------------------

class Status(NamedTuple):
    """A diagnostic status: level (OK/WARN/ERROR), one-line message, key/values (strings)."""
    name: str
    level: int
    message: str
    values: dict


class FlagLogic:
    """OK/WARN/ERROR of the critical-speed status, robust to noise.

    Conditions (each update):

    - ERROR asked when the measured speed is at or past the nearest sampled critical speed
      (margin <= 0), or a data-driven real part (pair or real root) is in the right half plane
      with confidence: ``Re - 2*std > 0``.
    - WARN asked when the margin is below ``warn_margin``, or a data-driven real part exceeds
      ``warn_real_part``: the latest window's with confidence (``Re - 2*std``), or the trend fit
      over the recent windows evaluated at the present speed (:class:`Prediction.real_now`, with
      ``std < max_std``; it pools windows, which a single noisy window estimate cannot).

    A level is raised after ``persistence`` consecutive updates ask for it (or more), and lowered
    only after ``persistence`` consecutive updates ask for less with a hysteresis band: margin
    above ``warn_margin + hysteresis_margin`` and real parts below
    ``warn_real_part - hysteresis_real``.
    """

    def __init__(self, warn_margin: float = 0.10, warn_real_part: float = -0.05, persistence: int = 3,
                 hysteresis_margin: float = 0.01, hysteresis_real: float = 0.01, max_std: float = 0.1):
        self.warn_margin, self.warn_real_part = warn_margin, warn_real_part
        self.persistence = max(1, int(persistence))
        self.hm, self.hr, self.max_std = hysteresis_margin, hysteresis_real, max_std
        self.level = OK
        self._up = 0
        self._down = 0
        self.first = {WARN: None, ERROR: None}   # (stamp, speed) when first raised
        self.reasons: list[str] = []

    def _asked(self, model: ModelEstimate | None, data: DataEstimate | None, relaxed: bool,
               pred: Prediction | None = None) -> tuple[int, list[str]]:
        wm = self.warn_margin + (self.hm if relaxed else 0.0)
        wr = self.warn_real_part - (self.hr if relaxed else 0.0)
        level, why = OK, []
        if model is not None and model.nearest_kind is not None:
            if model.speed_margin <= 0.0:
                level = ERROR
                why.append(f'past critical speed {model.nearest_kind} (model)')
            elif model.speed_margin_fraction < wm:
                level = max(level, WARN)
                why.append(f'margin to critical speed {model.nearest_kind} below {100 * self.warn_margin:g} % (model)')
        if data is not None and data.valid:
            for label, re, sd in (('pair', data.pair.real, data.pair_real_std),
                                  ('real root', data.real_root, data.real_root_std)):
                if not (math.isfinite(re) and math.isfinite(sd)):
                    continue
                if re - 2.0 * sd > 0.0:
                    level = ERROR
                    why.append(f'identified {label} in the right half plane (Re {re:+.3f} 1/s)')
                elif re - 2.0 * sd > wr:
                    level = max(level, WARN)
                    why.append(f'identified {label} real part {re:+.3f} 1/s above {self.warn_real_part:g}')
        if pred is not None and math.isfinite(pred.real_now) and pred.real_now_std < self.max_std \
                and pred.real_now > wr:
            level = max(level, WARN)
            why.append(f'trend of identified real part {pred.real_now:+.3f} 1/s at this speed above '
                       f'{self.warn_real_part:g}')
        return level, why

    def update(self, model: ModelEstimate | None, data: DataEstimate | None, stamp: float = math.nan,
               speed: float = math.nan, pred: Prediction | None = None) -> int:
        """Feed one update; returns the (persistent) level."""
        asked, why = self._asked(model, data, False, pred)
        if asked > self.level:
            self._up += 1
            self._down = 0
            if self._up >= self.persistence:
                self.level = asked
                self._up = 0
        else:
            self._up = 0
            relaxed, _ = self._asked(model, data, True, pred)
            if relaxed < self.level:
                self._down += 1
                if self._down >= self.persistence:
                    self.level = relaxed
                    self._down = 0
            else:
                self._down = 0
        for lv in (WARN, ERROR):
            if self.level >= lv and self.first[lv] is None:
                self.first[lv] = (stamp, speed)
        self.reasons = why
        return self.level


def critical_message(level: int, speed: float, model: ModelEstimate | None, pred: Prediction,
                     reasons: list[str], loop_delay_steps: float | None = None) -> str:
    """Human one-liner, e.g. ``approaching critical speed A: 38 km/h (5.2 %) to go (loop delay
    1.00 steps)``; the delay (measured, sample to command acting) is that of the modelled loop."""
    data_driven = bool(reasons) and all('identified' in r for r in reasons)
    if model is not None and model.nearest_kind is not None:
        k = model.nearest_kind
        vc = model.critical_speeds[k]
        if model.speed_margin <= 0:
            head = f'past critical speed {k} ({vc * KMH:.1f} km/h) by {-model.speed_margin * KMH:.1f} km/h'
        elif level >= WARN and data_driven:
            # the data see the loop closer to instability than the model does (unmodelled lag?)
            head = (f'approaching instability (data-driven); model: critical speed {k} '
                    f'{model.speed_margin * KMH:.0f} km/h ({100 * model.speed_margin_fraction:.1f} %) to go')
        else:
            verb = 'approaching' if level >= WARN else 'OK,'
            head = (f'{verb} critical speed {k}: {model.speed_margin * KMH:.0f} km/h '
                    f'({100 * model.speed_margin_fraction:.1f} %) to go')
    elif model is not None:
        head = 'no critical speed ahead (model)'
    else:
        head = 'no model estimate yet'
    if loop_delay_steps is not None and model is not None:
        head += f' (loop delay {loop_delay_steps:.2f} steps)'
    if pred.kind is not None:
        head += f'; data predict {pred.kind} at {pred.speed * KMH:.0f} km/h'
    if level >= WARN and reasons:
        head += ' [' + '; '.join(reasons) + ']'
    return head


class InputHealth:
    """Counts and ages of the monitor's inputs; ERROR when one is stale, missing or invalid.

    Parameters
    ----------
    topics : iterable of str
        Required input names.
    stale_timeout : float, s
    """

    def __init__(self, topics, stale_timeout: float = 0.5):
        self.stale_timeout = stale_timeout
        self.last = {t: None for t in topics}
        self.received = {t: 0 for t in topics}
        self.invalid = {t: 0 for t in topics}
        self._invalid_since_report = {t: 0 for t in topics}

    def seen(self, topic: str, now: float, valid: bool = True) -> None:
        """Record a message (``now`` in s of the node clock); invalid ones are counted, not aged."""
        self.received[topic] = self.received.get(topic, 0) + 1
        if valid:
            self.last[topic] = now
        else:
            self.invalid[topic] = self.invalid.get(topic, 0) + 1
            self._invalid_since_report[topic] = self._invalid_since_report.get(topic, 0) + 1

    def status(self, now: float) -> Status:
        """Status at ``now``: ERROR if any input is missing, stale or had invalid values since the last report."""
        problems = []
        values = {}
        for t, last in self.last.items():
            age = math.inf if last is None else now - last
            values[f'{t} received'] = str(self.received[t])
            values[f'{t} invalid'] = str(self.invalid[t])
            values[f'{t} age_s'] = 'never' if last is None else f'{age:.3f}'
            if last is None:
                problems.append(f'no valid data on {t}')
            elif age > self.stale_timeout:
                problems.append(f'{t} stale ({age:.2f} s)')
            if self._invalid_since_report[t]:
                problems.append(f'{self._invalid_since_report[t]} invalid (NaN/inf) messages on {t}')
                self._invalid_since_report[t] = 0
        level = ERROR if problems else OK
        return Status(INPUTS_STATUS, level, '; '.join(problems) if problems else 'all inputs fresh and valid', values)


# ---------------------------------------------------------------------------------------------
# the monitor
# ---------------------------------------------------------------------------------------------

class MonitorReport(NamedTuple):
    """One monitor update: statuses and the two channel vectors.

    Channel names: :mod:`maglev_ros.monitor.fields`.
    """
    stamp: float
    critical: Status
    inputs: Status
    eigenvalues: dict
    margins: dict
    model: ModelEstimate | None
    data: DataEstimate
    prediction: Prediction


SENSOR, COMMAND, AERO = 'sensor', 'command', 'aero'


class Monitor:
    """The monitor's logic: feed messages, call :meth:`update` at the monitor rate.

    Parameters
    ----------
    config : MonitorConfig
    """

    def __init__(self, config: MonitorConfig):
        self.config = config
        self.model = ModelBasedEstimator(config)
        self.data = DataDrivenEstimator(config.control_rate, config.identification_window)
        self.predictor = CriticalSpeedPredictor()
        self.flags = FlagLogic(config.warn_margin, config.warn_real_part, config.persistence)
        self.health = InputHealth((SENSOR, COMMAND, AERO), config.stale_timeout)
        self._aero = (math.nan, math.nan, math.nan)   # speed, wind, lift (latest valid)
        self._sample_speed = math.nan                  # speed paired with the latest measurement
        self._currents: list[tuple[float, float, float]] = []
        self._lifts: list[tuple[float, float]] = []
        self.voltage = math.nan
        self.updates = 0

    def on_aero(self, now: float, speed: float, wind_speed: float, lift: float) -> None:
        """Aero state (m/s, m/s, N) received at node time ``now`` (s)."""
        ok = all(math.isfinite(x) for x in (speed, wind_speed, lift))
        self.health.seen(AERO, now, ok)
        if ok:
            self._aero = (speed, wind_speed, lift)

    def on_measurement(self, now: float, gap: float, current: float, gap_acceleration: float = 0.0,
                       aero: tuple[float, float, float] | None = None) -> None:
        """Sensor measurement (m, A, m/s^2) at node time ``now``.

        Paired with ``aero`` = (speed, wind speed, lift) of the same step when given (the node
        matches stamps, :class:`StampedMonitor`), else with the latest aero state. The paired
        aero state is what the estimates use (speed at the next update, lift for the data-driven
        estimate and the C_L fit), so that they do not depend on which topic arrived first.
        """
        ok = all(math.isfinite(x) for x in (gap, current, gap_acceleration))
        self.health.seen(SENSOR, now, ok)
        if not ok:
            return
        self._currents.append((gap, current, gap_acceleration))
        if aero is not None and all(math.isfinite(x) for x in aero):
            speed, wind, lift = aero
        else:
            speed, wind, lift = self._aero
        if math.isfinite(speed):
            self._sample_speed = speed
            self._lifts.append((lift, speed + wind))
            self.data.add(gap, lift, speed, speed + wind)

    def on_command(self, now: float, voltage: float) -> None:
        """Controller command (V) at node time ``now`` (health only: the estimates do not need it)."""
        ok = math.isfinite(voltage)
        self.health.seen(COMMAND, now, ok)
        if ok:
            self.voltage = voltage

    def feed_arrays(self, now: float, gap, current, speed, wind_speed, lift, voltage=None,
                    gap_acceleration=None) -> None:
        """Feed a chunk of aligned per-step samples at once (offline analysis; vectorised).

        Equivalent to calling :meth:`on_aero` then :meth:`on_measurement` (and :meth:`on_command`)
        for each step; ``now`` (s) is the node time of the chunk's last sample.
        """
        gap, current, speed, wind_speed, lift = (np.atleast_1d(np.asarray(a, dtype=float))
                                                 for a in (gap, current, speed, wind_speed, lift))
        if gap.size == 0:
            return
        ok_a = np.isfinite(speed) & np.isfinite(wind_speed) & np.isfinite(lift)
        ok_s = np.isfinite(gap) & np.isfinite(current)
        if gap_acceleration is not None:
            ok_s &= np.isfinite(np.atleast_1d(np.asarray(gap_acceleration, dtype=float)))
        for name, ok in ((AERO, ok_a), (SENSOR, ok_s)):
            n_bad = int(np.count_nonzero(~ok))
            self.health.received[name] += ok.size
            self.health.invalid[name] += n_bad
            self.health._invalid_since_report[name] += n_bad
            if ok.any():
                self.health.last[name] = now
        if voltage is not None:
            voltage = np.atleast_1d(np.asarray(voltage, dtype=float))
            okv = np.isfinite(voltage)
            self.health.received[COMMAND] += okv.size
            self.health.invalid[COMMAND] += int(np.count_nonzero(~okv))
            self.health._invalid_since_report[COMMAND] += int(np.count_nonzero(~okv))
            if okv.any():
                self.health.last[COMMAND] = now
                self.voltage = float(voltage[okv][-1])
        if ok_a.any():
            j = np.flatnonzero(ok_a)[-1]
            self._aero = (float(speed[j]), float(wind_speed[j]), float(lift[j]))
        acc = np.zeros_like(gap) if gap_acceleration is None else np.atleast_1d(np.asarray(gap_acceleration, float))
        ok_s &= np.isfinite(acc)
        self.model.add_current(self.model.operating_current(gap[ok_s], current[ok_s], acc[ok_s]))
        both = ok_a & ok_s
        if both.any():
            self._sample_speed = float(speed[np.flatnonzero(both)[-1]])
        self.model.add_lift(lift[both], speed[both] + wind_speed[both])
        self.data.add_arrays(gap[both], lift[both], speed[both], speed[both] + wind_speed[both])

    def set_loop_delay(self, delay_steps: float) -> None:
        """The measured sample-to-command delay of the loop, steps (``/maglev/plant/timing``)."""
        self.model.set_loop_delay(delay_steps)

    def update(self, now: float, stamp: float | None = None) -> MonitorReport:
        """Run the estimators and the flag logic.

        ``now`` (s) is the time the input ages are measured in (the node uses the wall clock);
        ``stamp`` (s, default ``now``) is the report's time (simulated time in the node).
        """
        stamp = now if stamp is None else stamp
        self.updates += 1
        if self._currents:
            arr = np.asarray(self._currents)
            self.model.add_current(self.model.operating_current(arr[:, 0], arr[:, 1], arr[:, 2]))
            self._currents = []
        if self._lifts:
            arr = np.asarray(self._lifts)
            self.model.add_lift(arr[:, 0], arr[:, 1])
            self._lifts = []
        speed = self._sample_speed if math.isfinite(self._sample_speed) else self._aero[0]
        model = self.model.estimate(speed) if math.isfinite(speed) else None
        data = self.data.estimate()
        if data.valid:
            self.predictor.add(data)
        pred = self.predictor.predict(speed if math.isfinite(speed) else None)
        level = self.flags.update(model, data, stamp, speed, pred)
        msg = critical_message(level, speed, model, pred, self.flags.reasons, self.model.loop_delay_steps)
        eig = self._eigen_fields(model, data)
        delay = self.model.loop_delay_steps
        mar = self._margin_fields(speed, model, pred, level, delay)
        values = {k: _fmt(v) for k, v in {**mar, **{k: eig[k] for k in ('data_pair_real', 'data_pair_damping',
                                                                          'model_pair_real', 'model_real_root',
                                                                          'data_real_root')}}.items()}
        values['speed_kmh'] = _fmt(speed * KMH)
        for k in ('critical_speed_A', 'critical_speed_B', 'continuous_critical_speed_A',
                  'continuous_critical_speed_B', 'speed_margin', 'data_critical_speed'):
            values[k + '_kmh'] = _fmt(mar[k] * KMH)
        values['nearest_kind'] = str(model.nearest_kind) if model is not None else 'None'
        values['loop_delay_steps'] = _fmt(delay)
        values['data_kind'] = str(pred.kind)
        crit = Status(CRITICAL_SPEED_STATUS, level, msg, values)
        return MonitorReport(stamp, crit, self.health.status(now), eig, mar, model, data, pred)

    @staticmethod
    def _eigen_fields(model: ModelEstimate | None, data: DataEstimate) -> dict:
        nan = math.nan
        out = dict.fromkeys(MONITOR_EIGENVALUE_FIELDS, nan)
        if model is not None:
            pr, cp = model.pair(), _pair_of(model.continuous_eigenvalues)
            out.update(model_pair_real=pr.real, model_pair_imag=pr.imag, model_real_root=model.real_root(),
                       model_spectral_radius=model.spectral_radius, model_continuous_pair_real=cp.real,
                       model_continuous_pair_imag=cp.imag,
                       model_continuous_real_root=_real_root_of(model.continuous_eigenvalues),
                       model_current=model.current)
        if data.valid:
            out.update(data_pair_real=data.pair.real, data_pair_real_std=data.pair_real_std,
                       data_pair_imag=data.pair.imag, data_pair_imag_std=data.pair_imag_std,
                       data_pair_damping=data.damping_ratio, data_real_root=data.real_root,
                       data_real_root_std=data.real_root_std)
        out['data_valid'] = 1.0 if data.valid else 0.0
        return out

    @staticmethod
    def _margin_fields(speed: float, model: ModelEstimate | None, pred: Prediction, level: int,
                       loop_delay: float) -> dict:
        nan = math.nan
        out = dict.fromkeys(MONITOR_MARGIN_FIELDS, nan)
        out['speed'] = speed
        if model is not None:
            c = model.critical_speeds
            f = lambda x: nan if x is None else x  # noqa: E731
            out.update(critical_speed_A=f(c['A']), critical_speed_B=f(c['B']),
                       continuous_critical_speed_A=f(c['A_continuous']),
                       continuous_critical_speed_B=f(c['B_continuous']),
                       speed_margin=model.speed_margin if math.isfinite(model.speed_margin) else nan,
                       speed_margin_fraction=model.speed_margin_fraction
                       if math.isfinite(model.speed_margin_fraction) else nan,
                       continuous_speed_margin=model.continuous_speed_margin
                       if math.isfinite(model.continuous_speed_margin) else nan,
                       continuous_speed_margin_fraction=model.continuous_speed_margin_fraction
                       if math.isfinite(model.continuous_speed_margin_fraction) else nan,
                       hopf_margin=model.routh_hurwitz['hopf_margin'],
                       static_margin=model.routh_hurwitz['static_margin'],
                       lift_coefficient=model.lift_coefficient)
        out.update(data_critical_speed=pred.speed, data_critical_speed_low=pred.low,
                   data_critical_speed_high=pred.high, data_critical_kind=KIND_CODES[pred.kind],
                   level=float(level), loop_delay_steps=loop_delay)
        return out


class StampedMonitor:
    """A :class:`Monitor` driven by message stamps: what the monitor node runs.

    Each measurement is paired with the aero state *of the same stamp* (held back until that
    state has arrived), and the monitor updates at the multiples of ``1/monitor_rate`` of the
    stamps, over the samples stamped up to that instant -- exactly as :func:`run_offline` does
    on a log. So the reports depend on the data only, not on which topic arrived first or on
    how far a loaded monitor lags behind: a live run, its replay at any rate and ``maglev
    analyze log`` give the same flags at the same stamps. (A timer on the node clock instead
    saw whichever samples had arrived, and skipped ticks when it fell behind.)

    Parameters
    ----------
    config : MonitorConfig
    pairing_wait : float, s
        How far (in stamps) the newest measurement may run ahead of the oldest one still waiting
        for its aero state. One topic can be held back for a while (seen: the aero state over
        0.5 s of wall time behind the measurements in a loaded live run; a lagging node takes
        its topics late), so this is generous; beyond it the oldest measurements are used with the latest aero
        state (the aero topic is dead: updates then lag by this much, with the inputs status at
        ERROR). Aero stamps that never match (another source on another grid) release waiting
        measurements as soon as a later aero stamp arrives. Nothing here depends on wall time.
    pairing_history : int
        Aero states kept for pairing by stamp.

    Notes
    -----
    A stamp earlier than the last one used (a replay restarted with ``--loop``, a clock reset)
    starts a fresh :class:`Monitor`: estimates from before the jump do not carry over. Measurements
    that arrive after such a jump but before the first aero state after it are paired with the
    aero state of their stamp from before the jump, if any (the same values when a log is looped).
    """

    def __init__(self, config: MonitorConfig, pairing_wait: float = 10.0, pairing_history: int = 20_000):
        self.config = config
        self.period_ns = int(round(1e9 / config.monitor_rate))
        self.pairing_wait_ns = int(round(pairing_wait * 1e9))
        self.pairing_history = int(pairing_history)
        self.monitor = Monitor(config)
        self.resets = 0
        self._aero_by_stamp: dict[int, tuple[float, float, float]] = {}
        self._aero_order: deque[int] = deque()
        self._latest_aero_ns: int | None = None
        self._pending: deque[tuple[int, float, float, float, float]] = deque()
        self._last_ns: int | None = None
        self._next_tick_ns: int | None = None
        self._timing: deque[tuple[int, float]] = deque()

    def reset(self) -> None:
        """Forget all estimates and pending data (keeps :attr:`config` and the input counts)."""
        self._restart_estimates()
        self._aero_by_stamp.clear()
        self._aero_order.clear()
        self._latest_aero_ns = None
        self._pending.clear()
        self._timing.clear()

    def _restart_estimates(self) -> None:
        # time went back: new estimators and update grid; the pairing keeps what has arrived
        # (aero states are keyed by stamp and overwritten by the new ones)
        health = self.monitor.health
        self.monitor = Monitor(self.config)
        self.monitor.health = health
        self.resets += 1
        self._last_ns = None
        self._next_tick_ns = None

    def on_aero(self, now: float, stamp_ns: int, speed: float, wind_speed: float, lift: float
                ) -> list[tuple[int, MonitorReport]]:
        """Aero state stamped ``stamp_ns`` (integer ns) received at node time ``now`` (s).

        Returns the updates that became due (``(stamp_ns, report)``, usually none).
        """
        self.monitor.on_aero(now, speed, wind_speed, lift)
        if not all(math.isfinite(x) for x in (speed, wind_speed, lift)):
            return []
        stamp_ns = int(stamp_ns)
        if stamp_ns not in self._aero_by_stamp:
            self._aero_order.append(stamp_ns)
        self._aero_by_stamp[stamp_ns] = (speed, wind_speed, lift)
        while len(self._aero_order) > self.pairing_history:
            self._aero_by_stamp.pop(self._aero_order.popleft(), None)
        latest = self._latest_aero_ns
        if latest is None or stamp_ns > latest or stamp_ns < latest - self.period_ns:
            self._latest_aero_ns = stamp_ns   # (the last: time went back, e.g. replay --loop)
        return self._release()

    def on_measurement(self, now: float, stamp_ns: int, gap: float, current: float,
                       gap_acceleration: float = 0.0) -> list[tuple[int, MonitorReport]]:
        """Sensor measurement stamped ``stamp_ns`` received at ``now``; returns the updates that became due."""
        self._pending.append((int(stamp_ns), now, gap, current, gap_acceleration))
        return self._release()

    def on_command(self, now: float, voltage: float) -> None:
        """Controller command (health only)."""
        self.monitor.on_command(now, voltage)

    def on_timing(self, stamp_ns: int, delay_steps: float) -> None:
        """The plant's measured command delay over the period ending at ``stamp_ns`` (steps).

        An update at stamp ``s`` models the loop with the mean delay of the timing messages
        stamped in ``[s - DELAY_WINDOW, s)`` (:func:`loop_delay_at`); the one stamped ``s``
        itself is left out, so that the result does not depend on whether it arrived before
        the measurement that triggers the update.
        """
        if math.isfinite(delay_steps):
            self._timing.append((int(stamp_ns), float(delay_steps)))
            while len(self._timing) > 1000:
                self._timing.popleft()

    def on_invalid(self, topic: str, now: float) -> None:
        """A message that could not be read (wrong layout): counted as invalid input of ``topic``."""
        self.monitor.health.seen(topic, now, valid=False)

    def _release(self) -> list[tuple[int, MonitorReport]]:
        out: list[tuple[int, MonitorReport]] = []
        latest = self._latest_aero_ns
        pending = self._pending
        while pending and ((latest is not None and pending[0][0] <= latest)
                           or pending[-1][0] - pending[0][0] > self.pairing_wait_ns):
            stamp_ns, now, gap, current, acc = self._pending.popleft()
            out.extend(self._sample(stamp_ns, now, gap, current, acc, self._aero_by_stamp.get(stamp_ns)))
        return out

    def _first_edge_after(self, stamp_ns: int) -> int:
        return (stamp_ns // self.period_ns + 1) * self.period_ns

    def _sample(self, stamp_ns, now, gap, current, acc, aero) -> list[tuple[int, MonitorReport]]:
        if self._last_ns is not None and stamp_ns < self._last_ns:
            self._restart_estimates()
        self._last_ns = stamp_ns
        out = []
        if self._next_tick_ns is not None and stamp_ns > self._next_tick_ns:
            # the update due before this sample (after a gap in the data: one, not one per missed period)
            out.append(self._update(now, self._next_tick_ns))
            self._next_tick_ns = -(-stamp_ns // self.period_ns) * self.period_ns
        self.monitor.on_measurement(now, gap, current, acc, aero)
        if self._next_tick_ns is None:
            self._next_tick_ns = self._first_edge_after(stamp_ns)
        elif stamp_ns == self._next_tick_ns:
            out.append(self._update(now, stamp_ns))
            self._next_tick_ns = stamp_ns + self.period_ns
        return out

    def _update(self, now: float, tick_ns: int) -> tuple[int, MonitorReport]:
        if self._timing:
            stamps = np.fromiter((t for t, _ in self._timing), np.int64, len(self._timing))
            delays = np.fromiter((d for _, d in self._timing), float, len(self._timing))
            d = loop_delay_at(tick_ns, stamps, delays)
            if d is not None:
                self.monitor.set_loop_delay(d)
        return tick_ns, self.monitor.update(now, tick_ns * 1e-9)


DELAY_WINDOW = 1.0
"""s of stamps over which the measured command delay is averaged for the model."""


def loop_delay_at(tick_ns: int, stamps_ns: np.ndarray, delays: np.ndarray) -> float | None:
    """Mean measured delay (steps) of the timing messages stamped in ``[tick - DELAY_WINDOW, tick)``.

    None when there is none (the model keeps the delay it has).
    """
    lo = tick_ns - int(round(DELAY_WINDOW * 1e9))
    sel = (stamps_ns >= lo) & (stamps_ns < tick_ns)
    return float(np.mean(delays[sel])) if np.any(sel) else None


def run_offline(config: MonitorConfig, t, gap, current, speed, wind_speed, lift, voltage=None,
                gap_acceleration=None, stride: int = 1, timing=None) -> list[MonitorReport]:
    """Re-run the monitor on aligned per-step arrays (a log or synthetic data).

    Updates at the multiples of ``1/config.monitor_rate`` of the stamps ``t`` (s) after the
    first sample, each over the samples stamped up to that instant (as :class:`StampedMonitor`
    in the node); ``stride`` > 1 keeps only every stride-th report (the estimators still
    update at the monitor rate). ``timing``: ``(stamps_s, command_delay_steps)`` of the plant's
    timing messages (``/maglev/plant/timing``), used as the node uses them (:func:`loop_delay_at`).

    Returns
    -------
    list of MonitorReport
    """
    t = np.asarray(t, dtype=float)
    mon = Monitor(config)
    period_ns = int(round(1e9 / config.monitor_rate))
    first = (int(round(t[0] * 1e9)) // period_ns + 1) * period_ns
    edges = np.arange(first, int(round(t[-1] * 1e9)) + 1, period_ns) * 1e-9
    cut = np.searchsorted(t, edges + 1e-9, side='right')
    opt = {'voltage': voltage, 'gap_acceleration': gap_acceleration}
    arrays = [np.asarray(a, dtype=float) for a in (gap, current, speed, wind_speed, lift)]
    opt = {k: (None if v is None else np.asarray(v, dtype=float)) for k, v in opt.items()}
    timing_ns = timing_d = None
    if timing is not None and len(timing[0]):
        timing_ns = np.round(np.asarray(timing[0], dtype=float) * 1e9).astype(np.int64)
        timing_d = np.asarray(timing[1], dtype=float)
    reports = []
    start = 0
    for i, (edge, stop) in enumerate(zip(edges, cut)):
        mon.feed_arrays(edge, *(a[start:stop] for a in arrays),
                        **{k: (None if v is None else v[start:stop]) for k, v in opt.items()})
        start = stop
        if timing_ns is not None:
            d = loop_delay_at(int(round(edge * 1e9)), timing_ns, timing_d)
            if d is not None:
                mon.set_loop_delay(d)
        rep = mon.update(edge)
        if i % stride == 0:
            reports.append(rep)
    return reports


def _fmt(x: float) -> str:
    return 'nan' if x is None or not math.isfinite(x) else f'{x:.6g}'
