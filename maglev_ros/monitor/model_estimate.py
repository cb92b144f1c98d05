"""
1. The model-based estimate of the closed-loop eigenvalues (no rclpy import).

Operating current from the *measured* current (with the measured gap and acceleration: the
equilibrium current at the nominal gap for the load carried now) through a first-order filter
(``current_filter_tau``), the known parameters, and the loop that actually runs -- sampled at
``control_rate`` with ``control_delay_steps`` (docs/model.md section 7,
:mod:`maglev_ros.model.sampled`), or with the measured delay
(:meth:`ModelBasedEstimator.set_loop_delay`) -- give the closed-loop eigenvalues (s-plane
equivalents), the continuous ones for reference, Routh-Hurwitz margins, the sampled and the
continuous critical speeds and the speed margin to the nearest one. Without a lift coefficient
it is estimated by least squares of the measured lift against ``(U + v)^2``
(:class:`LiftCoefficientEstimator`).
"""

from __future__ import annotations

from functools import lru_cache
import math
from typing import Mapping, NamedTuple

from maglev_ros.model import physics, sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.config import MonitorConfig
from maglev_ros.params import PHYSICS_KEYS
import numpy as np
from scipy import signal

__all__ = [
    'critical_speeds_cached',
    'LiftCoefficientEstimator',
    'ModelEstimate',
    'ModelBasedEstimator',
    'pair_of',
    'real_root_of',
]

# the scalar fields of MaglevParams: the schema's physics keys without the loop's rate and delay
_P_FIELDS = tuple(k for k in PHYSICS_KEYS if k not in ('control_rate', 'control_delay_steps'))


@lru_cache(maxsize=256)
def _critical_speeds_key(
    values: tuple, control_rate: float, delay_steps: int, loop_model=None
) -> tuple:
    p = MaglevParams(**dict(zip(_P_FIELDS, values)))
    if loop_model is None:
        s = sampled.sampled_critical_speeds(p, control_rate, delay_steps)
    else:
        s = loop_model.critical_speeds(p)
    c = physics.critical_speeds(p)
    return (s.A.speed, s.B.speed, c['A'].speed, c['B'].speed)


def critical_speeds_cached(
    p: MaglevParams, control_rate: float, delay_steps: int = 0, loop_model=None
) -> dict[str, float | None]:
    """
    Critical speeds of the loop model and the continuous ones (m/s, None if never reached).

    Memoised.

    They depend on the parameters only, so :func:`maglev_ros.model.sampled.sampled_critical_speeds`
    (0.01-1 s) runs once per parameter set. Keys ``A``, ``B`` (sampled loop, or ``loop_model``'s
    full loop) and ``A_continuous``, ``B_continuous`` (the study's closed form).
    """
    key = tuple(float(getattr(p, f)) for f in _P_FIELDS)
    a, b, ac, bc = _critical_speeds_key(key, float(control_rate), int(delay_steps), loop_model)
    return {'A': a, 'B': b, 'A_continuous': ac, 'B_continuous': bc}


class LiftCoefficientEstimator:
    """
    Least-squares C_L from measured lift ``F = C_L*rho*A_v/2*(U + v)^2`` (through the origin).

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
    """
    Result of :meth:`ModelBasedEstimator.estimate`; speeds in m/s, eigenvalues in 1/s.

    ``nearest_kind`` is the first critical state met as speed grows ('A', 'B' or None);
    margins are ``v_crit - v`` (negative past it) and that divided by ``v_crit``.
    """

    current: float
    lift_coefficient: float
    sampled_eigenvalues: np.ndarray  # s-plane equivalents, (3 + d,), pair first
    spectral_radius: float
    continuous_eigenvalues: np.ndarray  # (3,), pair first
    routh_hurwitz: dict
    critical_speeds: dict  # A, B, A_continuous, B_continuous (m/s or None)
    nearest_kind: str | None
    speed_margin: float
    speed_margin_fraction: float
    continuous_nearest_kind: str | None
    continuous_speed_margin: float
    continuous_speed_margin_fraction: float

    def pair(self) -> complex:
        """Sampled-loop pair with Im > 0, NaN if none."""
        return pair_of(self.sampled_eigenvalues)

    def real_root(self) -> float:
        """Sampled-loop dominant real root (NaN if none)."""
        return real_root_of(self.sampled_eigenvalues)


def pair_of(eig: np.ndarray) -> complex:
    """Return the oscillatory eigenvalue with Im > 0 of largest real part (NaN if none)."""
    eig = np.asarray(eig, dtype=complex)
    c = eig[(eig.imag > 1e-9) & np.isfinite(eig)]
    return complex(c[np.argmax(c.real)]) if c.size else complex(math.nan, math.nan)


def real_root_of(eig: np.ndarray) -> float:
    """Return the largest real eigenvalue (NaN if none)."""
    eig = np.asarray(eig, dtype=complex)
    r = eig[(np.abs(eig.imag) <= 1e-9) & np.isfinite(eig)]
    return float(r.real.max()) if r.size else math.nan


def _nearest(
    speed: float, crit: Mapping[str, float | None], kinds: tuple[str, str]
) -> tuple[str | None, float, float]:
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
    """
    Closed-loop eigenvalues and margins of the running loop at the measured operating point.

    Parameters
    ----------
    config : MonitorConfig

    """

    def __init__(self, config: MonitorConfig):
        self.config = config
        self.p = config.params
        self._current = math.nan
        self._lift = LiftCoefficientEstimator(
            float(self.p.air_density), float(self.p.reference_area)
        )
        self.loop_delay_steps = float(config.control_delay_steps)
        self._loop_model, self._delay_steps = config.loop_model, config.control_delay_steps
        self.set_loop_delay(config.designed_delay_steps)

    def set_loop_delay(self, delay_steps: float) -> None:
        """
        Model the loop with this sample-to-command delay (steps; measured, may be fractional).

        The configured loop (``control_delay_steps``, and ``loop_model``) is used as it is when
        the delay equals ``control_delay_steps`` (lockstep: always); otherwise the loop model
        (the full loop, or the plain sampled loop) gets the delay as whole plus fractional steps
        (:class:`maglev_ros.testbed.control.LoopModel`), rounded to 0.01 step so that its
        critical speeds (~40 ms each) are computed once per value.
        """
        d = round(float(delay_steps), 2)
        if not math.isfinite(d) or d < 0:
            return
        from maglev_ros.testbed.control import MAX_MODELLED_DELAY_STEPS

        # a longer delay (a dead controller) is modelled as the longest: an upper bound of its
        # critical speed, at a bounded cost per update
        d = min(d, MAX_MODELLED_DELAY_STEPS)
        if d == self.loop_delay_steps:
            return
        cfg = self.config
        self.loop_delay_steps = d
        if d == cfg.control_delay_steps:
            self._loop_model, self._delay_steps = cfg.loop_model, cfg.control_delay_steps
            return
        from maglev_ros.testbed.control import LoopModel

        base = (
            cfg.loop_model
            if cfg.loop_model is not None
            else LoopModel(control_rate=cfg.control_rate)
        )
        self._loop_model = base.delayed(d)
        self._delay_steps = self._loop_model.delay_steps

    @property
    def filtered_current(self) -> float:
        """First-order filtered measured current (A), NaN before the first sample."""
        return self._current

    def operating_current(self, gap, current, gap_acceleration=0.0) -> np.ndarray:
        """
        Equilibrium current at the nominal gap for the load the magnet carries now (A).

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
            return np.where(
                (z > 0) & (load > 0), float(self.p.nominal_gap) * np.sqrt(load / c), np.nan
            )

    def add_current(self, current, dt: float | None = None) -> None:
        """
        Filter operating-current samples (scalar or array, spaced ``dt``, default the period).

        The samples are those of :meth:`operating_current` (or raw measured current).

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
        """C_L in use: the given one, or the least-squares estimate (to 4 significant digits)."""
        if not self.config.estimate_lift_coefficient:
            return float(self.p.lift_coefficient)
        c = self._lift.value()
        return float(f'{c:.4g}') if math.isfinite(c) else math.nan

    def estimate(self, speed: float) -> ModelEstimate | None:
        """
        Estimate at the present filtered current and the given measured speed (m/s).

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
            mu = sampled.sampled_eigenvalues(
                p, current=i0, control_rate=cfg.control_rate, delay_steps=self._delay_steps
            )
        else:
            mu = loop_model.multipliers(p, current=i0)
            mu = mu[np.abs(mu) > 1e-12]  # pure delays (mu = 0) have no s-plane equivalent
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
        return ModelEstimate(
            i0, cl, s, float(np.abs(mu).max()), cont, rh, crit, k, m, mf, kc, mc, mfc
        )
