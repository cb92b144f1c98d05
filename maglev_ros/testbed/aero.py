"""
Vehicle speed profiles, head wind with Dryden turbulence, and the resulting lift (no rclpy).

The aero node is a thin wrapper over :class:`AeroModel`: it asks for the state of step ``k``
(``t_k = k / control_rate``) and publishes ``speed``, ``wind_speed`` and ``lift``
(``topics.AERO_STATE_FIELDS``).

* :class:`SpeedProfile` -- ``constant``, ``ramp``, ``steps`` and ``csv`` profiles. Their
  parameters are in km/h (user-facing, see :mod:`maglev_ros.params`, group ``scenario``) and are
  converted to m/s here, once; :meth:`SpeedProfile.speed` returns m/s.
* :class:`DrydenGust` -- longitudinal Dryden turbulence, exactly discretised (see its Notes).
* :class:`AeroModel` -- speed, wind ``U + gust`` and lift ``0.5*C_L*rho*A_v*(U + gust + v)^2``
  (N, positive down) via :func:`maglev_ros.model.physics.lift_force`.
"""

from __future__ import annotations

from collections import OrderedDict
import csv
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping

from maglev_ros import params
from maglev_ros.model.physics import lift_force, MaglevParams
from maglev_ros.params import ConfigError, kmh_to_ms
import numpy as np

__all__ = ['SpeedProfile', 'DrydenGust', 'AeroModel', 'AeroState', 'load_speed_csv', 'full_config']


def full_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Overlay ``cfg`` on the schema defaults (so that partial mappings work in tests, nodes)."""
    merged = params.defaults()
    merged.update(cfg)
    return merged


# ---------------------------------------------------------------------------------------------
# Speed profiles
# ---------------------------------------------------------------------------------------------


def load_speed_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """
    Read a ``time_s,speed_kmh`` CSV file.

    One header line is allowed (a first row that is not two numbers); blank lines and lines
    starting with ``#`` are skipped. Times must be strictly increasing, speeds finite and >= 0.

    Parameters
    ----------
    path : path
        The file; a bare name is also looked up in ``msg_config/``.

    Returns
    -------
    times : ndarray, s
    speeds : ndarray, m/s
        Converted from km/h.

    Raises
    ------
    ConfigError
        Missing/unreadable file, bad row, non-monotonic time; the message names the file and line.

    """
    if not str(path):
        raise ConfigError(
            "invalid value for 'speed_csv': ''; allowed: a CSV file of time_s,speed_kmh rows "
            '(required by speed_profile=csv)'
        )
    resolved = params.resolve_config_path(path)
    try:
        text = Path(resolved).read_text()
    except FileNotFoundError:
        raise ConfigError(f"speed_csv file '{path}' not found") from None
    except OSError as exc:
        raise ConfigError(f"speed_csv file '{path}' cannot be read: {exc.strerror}") from None
    times: list[float] = []
    speeds: list[float] = []
    seen_row = False
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not ''.join(row).strip() or row[0].lstrip().startswith('#'):
            continue
        where = f"speed_csv file '{path}' line {lineno}"
        try:
            if len(row) != 2:
                raise ValueError
            t, v = float(row[0]), float(row[1])
        except ValueError:
            if not seen_row:  # the one allowed header line
                seen_row = True
                continue
            raise ConfigError(
                f"{where}: expected 'time_s,speed_kmh' (two numbers), got {','.join(row)!r}"
            ) from None
        seen_row = True
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ConfigError(f'{where}: time and speed must be finite, got {t!r}, {v!r}')
        if v < 0.0:
            raise ConfigError(f'{where}: speed must be >= 0 km/h, got {v:g}')
        if times and t <= times[-1]:
            raise ConfigError(
                f"{where}: time {t:g} s is not after the previous row's {times[-1]:g} s "
                '(times must increase strictly)'
            )
        times.append(t)
        speeds.append(kmh_to_ms(v))
    if not times:
        raise ConfigError(f"speed_csv file '{path}' has no 'time_s,speed_kmh' rows")
    return np.array(times), np.array(speeds)


@dataclass(frozen=True)
class SpeedProfile:
    """
    Vehicle speed as a function of time (SI inside: s and m/s).

    Attributes
    ----------
    kind : str
        ``constant``, ``ramp``, ``steps`` or ``csv``.
    start : float, m/s
        Constant speed, or first speed of ramp/steps.
    end : float, m/s
        Last speed of ramp/steps (may be below ``start``: the profile then decelerates).
    rate : float, m/s^2
        Ramp acceleration magnitude.
    start_time : float, s
        Ramp/steps start; ``start`` is held before.
    step : float, m/s
        Step height of the steps profile.
    hold : float, s
        Time each level of the steps profile is held.
    times, speeds : tuple of float
        Breakpoints of the csv profile (s, m/s).

    """

    kind: str
    start: float = 0.0
    end: float = 0.0
    rate: float = 1.0
    start_time: float = 0.0
    step: float = 1.0
    hold: float = 1.0
    times: tuple[float, ...] = ()
    speeds: tuple[float, ...] = ()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> 'SpeedProfile':
        """
        Build from the ``scenario`` parameters (km/h keys converted to m/s here).

        ``constant``: ``speed_kmh``. ``ramp``: ``ramp_start_kmh`` held until ``ramp_start_time``,
        then ``ramp_rate_kmh_s`` towards ``ramp_end_kmh``, then held. ``steps``: levels
        ``ramp_start_kmh + j*step_kmh`` (last level clipped to ``ramp_end_kmh``), level ``j``
        from ``ramp_start_time + j*step_hold`` (so the first level, ``ramp_start_kmh``, lasts
        until ``ramp_start_time + step_hold``). ``csv``: ``speed_csv`` (see
        :func:`load_speed_csv`), linear interpolation, held at both ends.
        """
        c = full_config(cfg)
        kind = params.validate_value('speed_profile', c['speed_profile'])
        if kind == 'constant':
            v = kmh_to_ms(params.validate_value('speed_kmh', c['speed_kmh']))
            return cls('constant', start=v, end=v)
        if kind == 'csv':
            t, v = load_speed_csv(c['speed_csv'])
            return cls(
                'csv',
                start=float(v[0]),
                end=float(v[-1]),
                times=tuple(map(float, t)),
                speeds=tuple(map(float, v)),
            )
        start = kmh_to_ms(params.validate_value('ramp_start_kmh', c['ramp_start_kmh']))
        end = kmh_to_ms(params.validate_value('ramp_end_kmh', c['ramp_end_kmh']))
        t0 = float(params.validate_value('ramp_start_time', c['ramp_start_time']))
        if kind == 'ramp':
            rate = kmh_to_ms(params.validate_value('ramp_rate_kmh_s', c['ramp_rate_kmh_s']))
            return cls('ramp', start=start, end=end, rate=rate, start_time=t0)
        step = kmh_to_ms(params.validate_value('step_kmh', c['step_kmh']))
        hold = float(params.validate_value('step_hold', c['step_hold']))
        return cls('steps', start=start, end=end, start_time=t0, step=step, hold=hold)

    def speed(self, t: float) -> float:
        """Vehicle speed in m/s at time ``t`` (s)."""
        if self.kind == 'constant':
            return self.start
        if self.kind == 'csv':
            return float(np.interp(t, self.times, self.speeds))
        direction = 1.0 if self.end >= self.start else -1.0
        span = abs(self.end - self.start)
        if t <= self.start_time:
            return self.start
        if self.kind == 'ramp':
            return self.start + direction * min(span, self.rate * (t - self.start_time))
        levels = math.floor((t - self.start_time) / self.hold + 1e-12)
        return self.start + direction * min(span, levels * self.step)

    def duration_to_end(self) -> float:
        """Time (s) at which the profile reaches its final speed (0 for constant)."""
        if self.kind == 'constant':
            return 0.0
        if self.kind == 'csv':
            return self.times[-1]
        span = abs(self.end - self.start)
        if self.kind == 'ramp':
            return self.start_time + span / self.rate
        return self.start_time + math.ceil(span / self.step - 1e-12) * self.hold


# ---------------------------------------------------------------------------------------------
# Dryden turbulence
# ---------------------------------------------------------------------------------------------


class DrydenGust:
    """
    Longitudinal Dryden gust ``u_g`` (m/s), exactly discretised, seeded.

    Parameters
    ----------
    intensity : float, m/s
        RMS gust speed ``sigma_u`` (stationary standard deviation).
    length_scale : float, m
        Turbulence length scale ``L_u``.
    seed : int or numpy.random.SeedSequence
        Seed of the white-noise source, ``numpy.random.Generator(PCG64(seed))``.
    dt : float, s
        Sample period (the control period).

    Notes
    -----
    The Dryden filter ``H_u(s) = sigma_u*sqrt(2*L_u/(pi*V)) / (1 + (L_u/V)*s)`` driven by white
    noise of unit one-sided spectral density gives the spectrum
    ``Phi_u(w) = sigma_u^2 * (2*L_u/(pi*V)) / (1 + (L_u*w/V)^2)`` whose integral over
    ``w in [0, inf)`` is ``sigma_u^2``. In state form it is the Ornstein-Uhlenbeck process
    ``du = -(u/tau) dt + sigma_u*sqrt(2/tau) dW`` with ``tau = L_u/V``.

    Its exact discretisation (the sampled process has exactly the continuous process's
    distribution at the sample times, for ``V`` held over each step) is

    ``u_{k+1} = a*u_k + sigma_u*sqrt(1 - a^2)*w_k``,  ``a = exp(-V*dt/L_u)``,  ``w_k ~ N(0, 1)``

    which keeps the stationary variance ``sigma_u^2`` for any ``V`` and ``dt`` and has the
    autocorrelation ``exp(-|lag|*V/L_u)``. ``V`` is the airspeed passed to :meth:`sample` (the
    time constant follows the vehicle's speed); at ``V = 0`` the gust is frozen (``a = 1``). The
    first sample is drawn from the stationary distribution ``N(0, sigma_u^2)``.

    """

    def __init__(
        self, intensity: float, length_scale: float, seed: int | np.random.SeedSequence, dt: float
    ):
        if not (intensity >= 0.0 and math.isfinite(intensity)):
            raise ValueError(f'intensity must be a finite number >= 0 m/s, got {intensity!r}')
        if not (length_scale > 0.0 and math.isfinite(length_scale)):
            raise ValueError(f'length_scale must be > 0 m, got {length_scale!r}')
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f'dt must be > 0 s, got {dt!r}')
        self._sigma = float(intensity)
        self._length = float(length_scale)
        self._dt = float(dt)
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._value = self._sigma * float(self._rng.standard_normal())

    @property
    def intensity(self) -> float:
        return self._sigma

    @property
    def length_scale(self) -> float:
        return self._length

    @property
    def value(self) -> float:
        """Return the gust that the next :meth:`sample` returns (m/s)."""
        return self._value

    def coefficient(self, airspeed: float) -> float:
        """One-step correlation ``a = exp(-|V|*dt/L_u)``."""
        return math.exp(-abs(airspeed) * self._dt / self._length)

    def sample(self, airspeed: float) -> float:
        """Return the gust of the current step (m/s) and advance one step at ``airspeed`` (m/s)."""
        out = self._value
        a = self.coefficient(airspeed)
        self._value = a * out + self._sigma * math.sqrt(max(0.0, 1.0 - a * a)) * float(
            self._rng.standard_normal()
        )
        return out


# ---------------------------------------------------------------------------------------------
# Aero model: speed, wind, lift per control step
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AeroState:
    """Aero state of one step (SI)."""

    speed: float  # m/s, vehicle speed v
    wind_speed: float  # m/s, U + gust
    lift: float  # N, positive down

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.speed, self.wind_speed, self.lift)


class AeroModel:
    """
    Speed profile + head wind (+ Dryden gusts) -> lift, per control step.

    Parameters
    ----------
    physics : MaglevParams
        Lift coefficient, air density, reference area and steady wind ``U``.
    profile : SpeedProfile
    control_rate : float, Hz
    gust : DrydenGust, optional
        None for steady wind.
    cache : int
        How many past steps stay available for repeated queries.

    Notes
    -----
    ``t_k = k/control_rate``. The gust of step ``k+1`` is reached from that of step ``k`` with the
    airspeed ``U + v(t_k)``, so the gust sequence is a function of the seed and the steps only:
    asking for step ``k`` far ahead advances the filter through every intermediate step, and the
    values do not depend on how (in which increments) the steps were requested.

    """

    def __init__(
        self,
        physics: MaglevParams,
        profile: SpeedProfile,
        control_rate: float,
        gust: DrydenGust | None = None,
        cache: int = 64,
    ):
        if not (control_rate > 0 and math.isfinite(control_rate)):
            raise ValueError(f'control_rate must be > 0 Hz, got {control_rate!r}')
        self.physics = physics
        self.profile = profile
        self.control_rate = float(control_rate)
        self.gust = gust
        self._cache: OrderedDict[int, tuple[float, float, float]] = OrderedDict()
        self._cache_size = max(1, int(cache))
        self._next = 0  # next step whose gust the filter holds

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], control_rate: float | None = None) -> 'AeroModel':
        """
        Build from a parameter mapping (missing keys take the schema defaults).

        Uses ``lift_coefficient, air_density, reference_area, wind_speed``, the ``scenario``
        profile keys, ``gusts, gust_intensity, gust_length_scale, seed``; ``control_rate``
        defaults to ``cfg['control_rate']``. The gust noise uses ``PCG64(seed)`` directly (the
        sensor derives its own, independent stream from the same seed).
        """
        c = full_config(cfg)
        rate = float(c['control_rate'] if control_rate is None else control_rate)
        p = MaglevParams.from_mapping(c)
        profile = SpeedProfile.from_config(c)
        gust = None
        if params.validate_value('gusts', c['gusts']):
            gust = DrydenGust(
                float(c['gust_intensity']),
                float(c['gust_length_scale']),
                int(c['seed']),
                1.0 / rate,
            )
        return cls(p, profile, rate, gust)

    def time_of_step(self, k: int) -> float:
        """``t_k = k / control_rate`` (s)."""
        return k / self.control_rate

    def state_at_step(self, k: int) -> tuple[float, float, float]:
        """
        ``(speed m/s, wind_speed m/s, lift N positive down)`` at step ``k``.

        Raises
        ------
        ValueError
            ``k`` negative or older than the cache (steps are consumed in order).

        """
        k = int(k)
        hit = self._cache.get(k)
        if hit is not None:
            return hit
        if k < self._next:
            raise ValueError(
                f'aero step {k} is older than the cached steps '
                f'{min(self._cache, default=self._next)}..{self._next - 1}: steps are consumed in '
                'order'
            )
        result = None
        while self._next <= k:
            result = self._compute(self._next)
            self._cache[self._next] = result
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
            self._next += 1
        return result

    def _compute(self, k: int) -> tuple[float, float, float]:
        v = self.profile.speed(self.time_of_step(k))
        u = float(self.physics.wind_speed)
        gust = 0.0 if self.gust is None else self.gust.sample(u + v)
        lift = float(lift_force(self.physics, v + gust))  # 0.5*C_L*rho*A_v*(U + gust + v)^2
        return (v, u + gust, lift)
