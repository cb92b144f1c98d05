"""
Gap controller, gap-rate estimator and the model of the loop that actually runs (no rclpy).

The controller node is a thin wrapper over :class:`GapController`: for each measurement of step
``k`` it calls :meth:`GapController.command` and publishes ``voltage`` (``V0 + u``, saturated)
and ``bias_voltage`` (``V0``); when its inputs go stale it publishes
:meth:`GapController.hold_safe`.

Control law (docs/model.md sections 2-3)::

    z = gap - nominal_gap,   u = kp*z + kd*dz + ka*z'',   V = sat(V0 + u, +-voltage_limit)

* ``dz``: the measured ``gap_rate`` when the sensor gives one (ideal mode: then the law is
  exactly ``u_k = kp*z_k + kd*dz_k + ka*z''_k``, no filtering, and the loop is
  docs/model.md section 7's sampled-data model); otherwise estimated by :class:`RateEstimator`.
* ``V0``: ``bias_mode = feedforward``: ``V0 = R*I0(F_lift)`` from :func:`physics.equilibrium`
  with the lift of the step (holds the gap at ``delta0`` as the study assumes);
  ``bias_mode = integral``: ``V0 = R*I0(weight only) + integral_gain * sum(z*dt)``, with
  anti-windup.
* ``latency_compensation`` (realistic mode, off by default): the ``L``-step-old sample is
  predicted to the current step from the accelerometer before the law is applied; it brings the
  1 kHz, 1 ms-latency loop's v_A back from 548.1 to 668.7 km/h (docs/logic.md).

:class:`LoopModel` / :func:`estimator_closed_loop_matrix` give the discrete closed loop with the
estimator, the sensor latency, the command delay and the integral built in, and its critical
speeds (:func:`realistic_critical_speeds`): that is the loop the monitor must use.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Any, Mapping

from maglev_ros import params
from maglev_ros.model.physics import (
    equilibrium,
    Instability,
    linearize,
    MaglevParams,
    scan_first_instability,
    state_space,
)
from maglev_ros.model.sampled import (
    critical_speeds_from_abscissa,
    discretize,
    s_plane,
    SampledCriticalSpeeds,
    split_multipliers,
)
from maglev_ros.testbed.sensor_model import latency_steps as _latency_steps
import numpy as np

__all__ = [
    'GapController',
    'RateEstimator',
    'LoopModel',
    'estimator_closed_loop_matrix',
    'estimator_frequency_response',
    'realistic_critical_speeds',
    'VELOCITY_SOURCES',
    'MAX_MODELLED_DELAY_STEPS',
]

MAX_MODELLED_DELAY_STEPS = 10.0
"""Longest command delay (steps) a measured loop is modelled with; a longer one is modelled as it.

The loop's critical speed falls with its delay (default gains, 1 kHz: 548 km/h at 1 step, 395 at
2, 139 at 3, unstable at every speed from 3.5), so the critical speed of a 10-step model is an
upper bound for any longer delay. The model's size grows with the delay, and so does its cost:
0.7 s at 58 steps, 4.7 s at 131 (and then its numbers are no longer sound). A realtime plant
whose controller died saw such delays, and its end-of-run analysis took longer than the run's
shutdown allowed."""

VELOCITY_SOURCES = ('measured', 'complementary', 'difference', 'lowpass')
"""Gap-rate sources the loop model knows: the sensor's gap rate, this module's estimator, and two
naive estimators for comparison (backward difference; first-order low-passed difference)."""


# ---------------------------------------------------------------------------------------------
# Gap-rate estimator
# ---------------------------------------------------------------------------------------------


def _alpha(cutoff_hz: float, dt: float) -> float:
    return math.exp(-2.0 * math.pi * cutoff_hz * dt)


class RateEstimator:
    """
    Low-lag gap-rate estimate from the gap and the accelerometer (complementary filter).

    Parameters
    ----------
    cutoff_hz : float
        Crossover frequency ``f_c`` (Hz): below it the estimate follows the gap's difference
        quotient, above it the integrated accelerometer.

    Notes
    -----
    Continuous prototype: ``dz_hat = (w_c*s*z + z'')/(s + w_c)``, ``w_c = 2*pi*f_c``. With a
    consistent accelerometer (``z'' = s^2 z``) this is exactly ``s*z``: the two paths are
    complementary, so the blend has no phase lag of its own at any frequency. Discretised so
    that both paths are third-order-accurate estimates *of the velocity at the current sample*
    (a plain backward difference is the velocity half a sample earlier -- a T/2 delay in the
    ``kd`` path, which docs/model.md section 7 says moves v_A)::

        alpha  = exp(-w_c*T)
        d_k    = (z_k - z_{k-1})/T + T*(a_k/3 + a_{k-1}/6)       # difference, lag-corrected
        p_k    = dz_hat_{k-1} + T*(a_k + a_{k-1})/2               # integrated accelerometer
        dz_hat_k = alpha*p_k + (1 - alpha)*d_k

    ``d_k`` is exact for an acceleration linear over the step; ``p_k`` is the trapezoidal rule.
    The estimator's phase error is ``O((w*T)^3)``: see :func:`estimator_frequency_response` and
    docs/logic.md for the numbers. The gap noise reaches ``dz_hat`` through ``(1 - alpha)``
    times the difference quotient, the accelerometer noise through the integrator (bounded by
    ``alpha``): a low crossover favours the accelerometer. At the first sample (and after
    :meth:`reset`) the estimate is 0 and the history is primed.

    """

    def __init__(self, cutoff_hz: float):
        if not (cutoff_hz > 0 and math.isfinite(cutoff_hz)):
            raise ValueError(f'cutoff_hz must be > 0 Hz, got {cutoff_hz!r}')
        self.cutoff_hz = float(cutoff_hz)
        self._dt = None
        self._a = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the history; the next update primes it and returns 0."""
        self._z_prev: float | None = None
        self._acc_prev = 0.0
        self._v = 0.0

    @property
    def value(self) -> float:
        """Last estimate (m/s)."""
        return self._v

    @property
    def primed(self) -> bool:
        """Whether a previous sample is held."""
        return self._z_prev is not None

    @property
    def previous_acceleration(self) -> float:
        """Acceleration of the last sample fed (m/s^2; 0 before the first)."""
        return self._acc_prev

    def update(self, z: float, acceleration: float, dt: float) -> float:
        """
        Feed a new sample: gap deviation ``z`` (m) and acceleration (m/s^2).

        The sample comes ``dt`` after the last.
        """
        if self._z_prev is None:
            self._z_prev, self._acc_prev, self._v = z, acceleration, 0.0
            return 0.0
        if dt != self._dt:
            self._dt, self._a = dt, _alpha(self.cutoff_hz, dt)
        a = self._a
        diff = (z - self._z_prev) / dt + dt * (acceleration / 3.0 + self._acc_prev / 6.0)
        pred = self._v + 0.5 * dt * (acceleration + self._acc_prev)
        self._v = a * pred + (1.0 - a) * diff
        self._z_prev, self._acc_prev = z, acceleration
        return self._v


def estimator_frequency_response(
    freq_hz, control_rate: float, cutoff_hz: float, velocity: str = 'complementary'
) -> np.ndarray:
    """
    Steady-state ratio ``dz_hat/dz`` of a gap-rate estimator for ``z = exp(j*w*t)``.

    Sampled at ``control_rate``.

    ``abs`` is the gain error, ``-angle`` the phase lag (rad). ``velocity``: ``complementary``
    (:class:`RateEstimator`), ``difference`` (backward difference), ``lowpass`` (backward
    difference through ``alpha = exp(-w_c*T)``), ``measured`` (1).
    """
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float)
    t = 1.0 / control_rate
    q = np.exp(-1j * w * t)  # one-sample delay
    acc = -(w**2)  # a_k / z_k
    truth = 1j * w
    diff = (1.0 - q) / t
    alpha = _alpha(cutoff_hz, t)
    if velocity == 'measured':
        est = truth
    elif velocity == 'difference':
        est = diff
    elif velocity == 'lowpass':
        est = (1.0 - alpha) * diff / (1.0 - alpha * q)
    elif velocity == 'complementary':
        d = diff + t * acc * (1.0 / 3.0 + q / 6.0)
        p_inc = 0.5 * t * acc * (1.0 + q)
        est = (alpha * p_inc + (1.0 - alpha) * d) / (1.0 - alpha * q)
    else:
        raise ValueError(f'velocity must be one of {VELOCITY_SOURCES}, got {velocity!r}')
    return est / truth


# ---------------------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------------------


class GapController:
    """
    PD + acceleration feedback with a lift feed-forward (or integral) bias and saturation.

    Parameters
    ----------
    physics : MaglevParams
        Gains ``kp, kd, ka``, nominal gap, and the model used for the bias ``V0 = R*I0``.
    bias_mode : {'feedforward', 'integral'}
    integral_gain : float, V/(m s)
        Gain of the gap-error integral (``bias_mode = integral``).
    voltage_limit : float, V
        Output saturation ``|V| <= voltage_limit``.
    velocity_filter_cutoff : float, Hz
        Crossover of the :class:`RateEstimator` used when a measurement has no ``gap_rate``.
    prediction_steps : int
        Latency compensation (``latency_compensation``, realistic mode): the measurement is ``P``
        steps old; predict it to now from the accelerometer (see :meth:`feedback`). 0: off.

    """

    def __init__(
        self,
        physics: MaglevParams,
        *,
        bias_mode: str = 'feedforward',
        integral_gain: float = 0.0,
        voltage_limit: float = 1000.0,
        velocity_filter_cutoff: float = 200.0,
        prediction_steps: int = 0,
    ):
        if bias_mode not in ('feedforward', 'integral'):
            raise ValueError(f"bias_mode must be 'feedforward' or 'integral', got {bias_mode!r}")
        if not voltage_limit > 0:
            raise ValueError(f'voltage_limit must be > 0 V, got {voltage_limit!r}')
        self.physics = physics
        self.kp, self.kd, self.ka = float(physics.kp), float(physics.kd), float(physics.ka)
        self.nominal_gap = float(physics.nominal_gap)
        self.bias_mode = bias_mode
        self.integral_gain = float(integral_gain)
        self.voltage_limit = float(voltage_limit)
        self.estimator = RateEstimator(velocity_filter_cutoff)
        if int(prediction_steps) != prediction_steps or prediction_steps < 0:
            raise ValueError(f'prediction_steps must be an integer >= 0, got {prediction_steps!r}')
        self.prediction_steps = int(prediction_steps)
        self.weight_bias = float(
            equilibrium(physics, lift=0.0).voltage
        )  # V0 holding the weight alone
        # physics.equilibrium as scalars, same operations in the same order (bit-identical V0):
        # it runs every step, and the array version cost ~10 % of the controller node's time
        self._weight = float(physics.weight)
        self._force_constant = float(physics.force_constant)
        self._resistance = float(physics.resistance)
        self.reset()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> 'GapController':
        """
        Build from a parameter mapping (missing keys take the schema defaults).

        ``prediction_steps`` is ``round(sensor_latency*control_rate)`` when
        ``latency_compensation`` is true and ``sensor_mode`` is realistic, else 0.
        """
        c = params.defaults()
        c.update(cfg)
        return cls(
            MaglevParams.from_mapping(c),
            bias_mode=params.validate_value('bias_mode', c['bias_mode']),
            integral_gain=float(c['integral_gain']),
            voltage_limit=float(c['voltage_limit']),
            velocity_filter_cutoff=float(c['velocity_filter_cutoff']),
            prediction_steps=_prediction_steps(c),
        )

    def reset(self) -> None:
        """Back to the start: no lift known, integral zero, estimator unprimed."""
        self._lift: float | None = None
        self._integral = 0.0
        self._bias = self.weight_bias
        self._bias_source = 'weight_only'
        self._saturated = False
        self._rate_source = 'none'
        self.estimator.reset()

    # -- state for the node's diagnostics -------------------------------------------------------
    @property
    def bias_voltage(self) -> float:
        """Last bias ``V0`` (V)."""
        return self._bias

    @property
    def bias_source(self) -> str:
        """
        Where the last ``V0`` came from.

        ``lift`` (this step's), ``last_lift`` (lift missing, the last known used), ``weight_only``
        (no lift known yet: ``I0`` for the weight alone), ``no_equilibrium`` (lift >= weight: ``V0
        = 0``), ``integral``, or ``hold``.
        """
        return self._bias_source

    @property
    def saturated(self) -> bool:
        """Whether the last output was clipped to ``+-voltage_limit``."""
        return self._saturated

    @property
    def rate_source(self) -> str:
        """``measured`` or ``estimated``: where the last ``dz`` came from."""
        return self._rate_source

    @property
    def integral(self) -> float:
        """Integral part of ``V0`` (V), ``bias_mode = integral``."""
        return self._integral

    # -- the law ------------------------------------------------------------------------------
    def _feedforward_bias(self, lift: float | None) -> float:
        if lift is None:
            if self._lift is None:
                self._bias_source = 'weight_only'
                return self.weight_bias
            lift, self._bias_source = self._lift, 'last_lift'
        else:
            self._lift, self._bias_source = lift, 'lift'
        load = self._weight + lift
        if not load > 0.0:
            self._bias_source = 'no_equilibrium'
            return 0.0
        return self._resistance * (self.nominal_gap * math.sqrt(load / self._force_constant))

    def feedback(self, measurement: Mapping[str, float], dt: float) -> float:
        """
        ``u = kp*z + kd*dz + ka*z''`` (V) from one measurement (advances the estimator).

        With ``prediction_steps = P > 0`` and an estimated rate, the ``P``-step-old sample is
        predicted to now (``tau = P*dt``): ``a' = a + P*(a - a_prev)`` (linear extrapolation),
        ``z' = z + tau*dz_hat + tau^2/2*a``, ``dz' = dz_hat + tau*(a + a')/2``, and
        ``u = kp*z' + kd*dz' + ka*a'``.
        """
        gap = float(measurement['gap'])
        acc = float(measurement['gap_acceleration'])
        z = gap - self.nominal_gap
        rate = measurement.get('gap_rate')
        if rate is not None:
            self._rate_source = 'measured'
            return self.kp * z + self.kd * float(rate) + self.ka * acc
        acc_prev = self.estimator.previous_acceleration if self.estimator.primed else acc
        dz = self.estimator.update(z, acc, dt)
        self._rate_source = 'estimated'
        if self.prediction_steps:
            steps = self.prediction_steps
            tau = steps * dt
            acc_pred = acc + steps * (acc - acc_prev)
            z = z + tau * dz + 0.5 * tau * tau * acc
            dz = dz + 0.5 * tau * (acc + acc_pred)
            acc = acc_pred
        return self.kp * z + self.kd * dz + self.ka * acc

    def command(
        self, measurement: Mapping[str, float], lift: float | None, dt: float
    ) -> tuple[float, float]:
        """
        Total voltage and bias for one measurement.

        Parameters
        ----------
        measurement : mapping
            ``gap`` (m), ``gap_acceleration`` (m/s^2), optional ``gap_rate`` (m/s); other keys
            (``current``) are ignored.
        lift : float or None
            Lift of the step (N, positive down); None if not known (the last known is used, at
            the start the weight-only bias: see :attr:`bias_source`). Ignored in integral mode.
        dt : float, s
            Control period (estimator and integral).

        Returns
        -------
        voltage : float
            ``sat(V0 + u)`` (V).
        bias_voltage : float
            ``V0`` (V).

        Raises
        ------
        ValueError
            A non-finite input, or ``dt <= 0``; the node should then count it and use
            :meth:`hold_safe`.

        """
        for key in ('gap', 'gap_acceleration', 'gap_rate'):
            if key in measurement and not math.isfinite(float(measurement[key])):
                raise ValueError(f'non-finite measurement {key!r}: {measurement[key]!r}')
        if 'gap' not in measurement or 'gap_acceleration' not in measurement:
            raise ValueError(
                f"measurement needs 'gap' and 'gap_acceleration', got {sorted(measurement)}"
            )
        if lift is not None and not math.isfinite(float(lift)):
            raise ValueError(f'non-finite lift: {lift!r}')
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be > 0 s, got {dt!r}')
        u = self.feedback(measurement, dt)
        lim = self.voltage_limit
        if self.bias_mode == 'feedforward':
            v0 = self._feedforward_bias(None if lift is None else float(lift))
        else:
            v0 = self.weight_bias + self._integral
            self._bias_source = 'integral'
        v = v0 + u
        out = min(lim, max(-lim, v))
        self._saturated = out != v
        if self.bias_mode == 'integral':
            # anti-windup: integrate only while the output is not pushed further into saturation
            # (conditional integration), and keep V0 itself within the amplifier's range.
            z = float(measurement['gap']) - self.nominal_gap
            step = self.integral_gain * z * dt
            if not (self._saturated and (step > 0) == (v > 0)):
                self._integral = min(
                    lim - self.weight_bias, max(-lim - self.weight_bias, self._integral + step)
                )
        self._bias = v0
        return out, v0

    def hold_safe(self) -> tuple[float, float]:
        """
        Output for stale inputs: hold the bias ``V0``, no feedback. Returns ``(V0, V0)``.

        Notes
        -----
        The magnet is open-loop unstable, so no constant voltage keeps it suspended; the question
        is which output does the least harm until the inputs return or a supervisor acts.
        Feedback on stale data is the worst choice: it is a loop with an unbounded delay, which
        for this plant (critical delay a few ms, docs/model.md section 7) turns the feedback into a
        destabilising push. Zero voltage drops the magnet deliberately (the current decays
        with ``L0/R`` ~ 1.3 s) but also removes the load-carrying force at once, and the
        unipolar chopper cannot brake the fall. Holding ``V0`` keeps the coil at the current
        that carries the present load at the nominal gap: with the voltage (hence, for
        ``R -> 0``, the flux and the force) held, the magnet is almost neutrally stable
        -- the remaining unstable root is ``~ (kc*R/(m*L0))^(1/3) ~ 11.5 1/s`` at the defaults
        instead of ``sqrt(kc/m) ~ 44 1/s`` with the current held -- so it drifts slowly from
        where it was, which is the most time a supervisor (or the returning loop) can get.
        The estimator is re-primed when measurements resume, and the integral is frozen.

        """
        self._bias_source = 'hold'
        self.estimator.reset()
        v0 = min(self.voltage_limit, max(-self.voltage_limit, self._bias))
        return v0, v0


# ---------------------------------------------------------------------------------------------
# The loop that actually runs: sampled plant + latency + estimator + integral + command delay
# ---------------------------------------------------------------------------------------------


def estimator_closed_loop_matrix(
    p: MaglevParams,
    current,
    control_rate: float,
    delay_steps: int = 0,
    latency_steps: int = 0,
    velocity: str = 'complementary',
    cutoff_hz: float = 200.0,
    integral_gain: float = 0.0,
    prediction_steps: int = 0,
    delay_fraction: float = 0.0,
) -> np.ndarray:
    """
    One-step transition matrix of the loop as it runs, at operating current ``I0``.

    The plant is docs/model.md section 7's exact ZOH discretisation (:func:`sampled.discretize` of
    :func:`physics.state_space`). The controller at step ``k`` sees the sample of step ``k - L``
    (``L = latency_steps``), estimates the gap rate as :class:`RateEstimator` does (or uses the
    measured one, or a naive estimator, see :data:`VELOCITY_SOURCES`), adds the integral state
    (``integral_gain > 0``) and the plant applies ``u_{k-d}`` (``d = delay_steps``).

    State: ``[x_k, x_{k-1}, ..., x_{k-H}, dz_hat_{k-1}?, I_k?, u_{k-1}, ..., u_{k-d}]`` with
    ``x = [z, dz, i]``, ``H = L`` (+1 when the estimator needs the previous sample).
    With ``velocity='measured'``, ``L = 0`` and no integral it equals
    :func:`sampled.closed_loop_matrix`.

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    current : float or array, A
        Operating current ``I0`` (broadcasts: one matrix per entry).
    control_rate : float, Hz
        Sampling rate of the loop.
    delay_steps, latency_steps : int
        Extra samples of command delay, and of sensor latency.
    velocity : str
        One of :data:`VELOCITY_SOURCES`.
    cutoff_hz : float
        Estimator crossover (``complementary``) or low-pass corner (``lowpass``).
    integral_gain : float, V/(m s)
        Gain of the bias integral (0: no integral).
    prediction_steps : int
        Latency compensation of :meth:`GapController.feedback` (0: off).
    delay_fraction : float in [0, 1)
        Extra fractional delay ``f``: the command computed from sample ``k`` acts from
        ``t_k + (d + f)*T`` (a realtime loop's measured delay). Over each step the plant sees
        ``u_{k-d-1}`` for ``f*T`` and then ``u_{k-d}`` (modified z-transform:
        ``Gamma_1 = expm(A*(1-f)*T)*Gamma(f*T)``, ``Gamma_2 = Gamma((1-f)*T)``).

    Returns
    -------
    ndarray (..., n, n)

    """
    if not (control_rate > 0 and math.isfinite(control_rate)):
        raise ValueError(f'control_rate must be a positive number of Hz, got {control_rate!r}')
    for name, val in (
        ('delay_steps', delay_steps),
        ('latency_steps', latency_steps),
        ('prediction_steps', prediction_steps),
    ):
        if int(val) != val or val < 0:
            raise ValueError(f'{name} must be an integer >= 0, got {val!r}')
    if velocity not in VELOCITY_SOURCES:
        raise ValueError(f'velocity must be one of {VELOCITY_SOURCES}, got {velocity!r}')
    if not 0.0 <= delay_fraction < 1.0:
        raise ValueError(f'delay_fraction must be in [0, 1), got {delay_fraction!r}')
    d, lat = int(delay_steps), int(latency_steps)
    t = 1.0 / control_rate
    a_mat, b_vec, _ = state_space(p, current)
    phi, gamma = discretize(a_mat, b_vec, t)
    frac = float(delay_fraction)
    if frac > 0.0:
        phi_late, gamma_late = discretize(a_mat, b_vec, (1.0 - frac) * t)
        gamma_early = np.einsum(
            '...ij,...j->...i', phi_late, discretize(a_mat, b_vec, frac * t)[1]
        )
        slots = d + 1  # u_{k-1} .. u_{k-d-1}
    else:
        gamma_late, gamma_early = gamma, None
        slots = d
    shape = phi.shape[:-2]
    lin = linearize(p, current)
    m = np.broadcast_to(p.mass, shape)
    kc_m = np.broadcast_to(lin.gap_stiffness, shape) / m
    ki_m = np.broadcast_to(lin.current_gain, shape) / m
    kp, kd, ka = (np.broadcast_to(g, shape) for g in (p.kp, p.kd, p.ka))

    npred = int(prediction_steps)
    needs_prev = velocity != 'measured' or npred > 0
    hist = lat + (1 if needs_prev else 0)
    nx = 3 * (hist + 1)
    idx = nx
    iv = None
    if velocity in ('complementary', 'lowpass'):
        iv, idx = idx, idx + 1
    ii = None
    if integral_gain > 0:
        ii, idx = idx, idx + 1
    iu = idx
    n = iu + slots

    def row() -> np.ndarray:
        return np.zeros(shape + (n,))

    def z_row(j: int) -> np.ndarray:
        r = row()
        r[..., 3 * j] = 1.0
        return r

    def v_row(j: int) -> np.ndarray:
        r = row()
        r[..., 3 * j + 1] = 1.0
        return r

    def a_row(j: int) -> np.ndarray:  # z'' = (kc*z - ki*i)/m, a function of the state
        r = row()
        r[..., 3 * j] = kc_m
        r[..., 3 * j + 2] = -ki_m
        return r

    zl, al = z_row(lat), a_row(lat)
    if needs_prev:
        zp, ap = z_row(lat + 1), a_row(lat + 1)
    if velocity == 'measured':
        est = v_row(lat)
    else:
        diff = (zl - zp) / t
        alpha = _alpha(cutoff_hz, t)
        if velocity == 'difference':
            est = diff
        elif velocity == 'lowpass':
            ev = row()
            ev[..., iv] = 1.0
            est = alpha * ev + (1.0 - alpha) * diff
        else:
            ev = row()
            ev[..., iv] = 1.0
            corrected = diff + t * (al / 3.0 + ap / 6.0)
            pred = ev + 0.5 * t * (al + ap)
            est = alpha * pred + (1.0 - alpha) * corrected
    if npred:
        tau = npred * t
        a_pred = al + npred * (al - ap)
        gain = (
            kp[..., None] * (zl + tau * est + 0.5 * tau * tau * al)
            + kd[..., None] * (est + 0.5 * tau * (al + a_pred))
            + ka[..., None] * a_pred
        )
    else:
        gain = kp[..., None] * zl + kd[..., None] * est + ka[..., None] * al
    if ii is not None:
        gain[..., ii] += 1.0

    mat = np.zeros(shape + (n, n))
    mat[..., 0:3, 0:3] = phi
    # u_{k-j} is the current command for j = 0, else delay-line slot iu + j - 1
    if d == 0:
        mat[..., 0:3, :] += gamma_late[..., :, None] * gain[..., None, :]
    else:
        mat[..., 0:3, iu + d - 1] += gamma_late
    if gamma_early is not None:
        mat[..., 0:3, iu + d] += gamma_early
    if slots:
        mat[..., iu, :] = gain
        for j in range(1, slots):
            mat[..., iu + j, iu + j - 1] = 1.0
    for j in range(1, hist + 1):
        for c in range(3):
            mat[..., 3 * j + c, 3 * (j - 1) + c] = 1.0
    if iv is not None:
        mat[..., iv, :] = est
    if ii is not None:
        mat[..., ii, :] = integral_gain * t * zl
        mat[..., ii, ii] += 1.0
    return mat


@dataclass(frozen=True)
class LoopModel:
    """
    The discrete loop that runs: rate, command delay, sensor latency, gap-rate source, integral.

    Attributes
    ----------
    control_rate : float, Hz
    delay_steps : int
        ``control_delay_steps``.
    latency_steps : int
        Sensor latency in steps (realistic mode).
    velocity : str
        ``measured`` (ideal sensor) or ``complementary`` (:class:`RateEstimator`), or a naive
        estimator for comparison (:data:`VELOCITY_SOURCES`).
    cutoff_hz : float
    integral_gain : float, V/(m s)
        0 for the feed-forward bias.
    prediction_steps : int
        Latency compensation (``latency_compensation``), 0: off.
    delay_fraction : float
        Fractional extra command delay in [0, 1) steps (see :meth:`with_delay`).

    """

    control_rate: float = 1000.0
    delay_steps: int = 0
    latency_steps: int = 0
    velocity: str = 'measured'
    cutoff_hz: float = 200.0
    integral_gain: float = 0.0
    prediction_steps: int = 0
    delay_fraction: float = 0.0

    @classmethod
    def with_delay(cls, delay: float, control_rate: float = 1000.0, **kwargs: Any) -> 'LoopModel':
        """
        Loop whose command acts ``delay`` seconds after its sample (whole plus fractional steps).

        E.g. a realtime loop's measured sample-to-command delay.
        """
        return cls(control_rate=control_rate, **kwargs).delayed(delay * control_rate)

    def delayed(self, steps: float) -> 'LoopModel':
        """Return this loop with a command delay of ``steps`` samples (whole plus fractional)."""
        whole = int(math.floor(steps + 1e-9))
        return replace(self, delay_steps=whole, delay_fraction=max(0.0, steps - whole))

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> 'LoopModel':
        """
        Return the loop a config runs.

        Ideal sensor -> measured rate, no latency; realistic -> the estimator and
        ``round(sensor_latency*control_rate)`` steps (predicted away when
        ``latency_compensation``); integral only for ``bias_mode = integral``.
        """
        c = params.defaults()
        c.update(cfg)
        rate = float(c['control_rate'])
        realistic = c['sensor_mode'] == 'realistic'
        return cls(
            control_rate=rate,
            delay_steps=int(c['control_delay_steps']),
            latency_steps=_latency_steps(float(c['sensor_latency']), rate) if realistic else 0,
            velocity='complementary' if realistic else 'measured',
            cutoff_hz=float(c['velocity_filter_cutoff']),
            integral_gain=float(c['integral_gain']) if c['bias_mode'] == 'integral' else 0.0,
            prediction_steps=_prediction_steps(c),
        )

    def matrix(self, p: MaglevParams, current) -> np.ndarray:
        """Transition matrix at operating current(s) ``current`` (A)."""
        return estimator_closed_loop_matrix(
            p,
            current,
            self.control_rate,
            self.delay_steps,
            self.latency_steps,
            self.velocity,
            self.cutoff_hz,
            self.integral_gain,
            self.prediction_steps,
            self.delay_fraction,
        )

    def multipliers(self, p: MaglevParams, speed=0.0, *, current=None) -> np.ndarray:
        """Eigenvalues ``mu`` of the loop, by descending modulus (NaN where no equilibrium)."""
        i0 = equilibrium(p, speed).current if current is None else np.asarray(current, dtype=float)
        ok = np.isfinite(i0)
        mu = np.linalg.eigvals(self.matrix(p, np.where(ok, i0, 1.0)))
        mu = np.take_along_axis(mu, np.argsort(-np.abs(mu), axis=-1, kind='stable'), axis=-1)
        return np.where(np.broadcast_to(ok, mu.shape[:-1])[..., None], mu, np.nan)

    def s_plane(self, p: MaglevParams, speed=0.0, *, current=None) -> np.ndarray:
        """s-plane equivalents ``ln(mu)*rate`` (1/s) of :meth:`multipliers` (zeros: ``-inf``)."""
        return s_plane(self.multipliers(p, speed, current=current), self.control_rate)

    def suspension_pair(self, p: MaglevParams, speed=0.0, *, current=None) -> np.ndarray:
        """s-plane equivalent (1/s) of the oscillatory multiplier (Im > 0) of largest modulus."""
        mu = self.multipliers(p, speed, current=current)
        mu = np.where(mu.imag > 1e-12, mu, 0.0)
        pick = np.take_along_axis(mu, np.argmax(np.abs(mu), axis=-1)[..., None], axis=-1)[..., 0]
        return s_plane(pick, self.control_rate)

    def abscissa(self, p: MaglevParams):
        """Return ``speeds -> (oscillatory, static)`` log-moduli, for the speed scans."""

        def f(speeds):
            return split_multipliers(self.multipliers(p, speeds))

        return f

    def critical_speeds(
        self, p: MaglevParams, max_speed: float = 10000 / 3.6, points: int = 1001
    ) -> SampledCriticalSpeeds:
        """
        Speeds (m/s) where this loop's oscillatory (A) and static (B) multipliers reach modulus 1.

        Same procedure as :func:`sampled.sampled_critical_speeds` (grid, then Brent to 1e-7 m/s).
        """
        return critical_speeds_from_abscissa(p, self.abscissa(p), max_speed, points)

    def first_instability(
        self, p: MaglevParams, max_speed: float = 10000 / 3.6, points: int = 1001
    ) -> Instability:
        """First loss of stability as speed grows (see :func:`physics.scan_first_instability`)."""
        return scan_first_instability(p, max_speed, points, abscissa=self.abscissa(p))


def _prediction_steps(c: Mapping[str, Any]) -> int:
    """Latency-compensation steps of a (full) config: the sensor latency in steps, if enabled."""
    if c['sensor_mode'] != 'realistic' or not params.validate_value(
        'latency_compensation', c['latency_compensation']
    ):
        return 0
    return _latency_steps(float(c['sensor_latency']), float(c['control_rate']))


def realistic_critical_speeds(
    cfg: Mapping[str, Any], max_speed: float = 10000 / 3.6, points: int = 1001
) -> SampledCriticalSpeeds:
    """Critical speeds (m/s) of the loop a config actually runs (:meth:`LoopModel.from_config`)."""
    c = params.defaults()
    c.update(cfg)
    return LoopModel.from_config(c).critical_speeds(
        MaglevParams.from_mapping(c), max_speed, points
    )
