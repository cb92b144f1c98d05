"""
Past critical speed A: the type of the Hopf bifurcation and the limit cycle beyond it.

No rclpy import (numpy/scipy only). Two independent routes, for the study's continuous loop and
for the sampled loop that the testbed runs (``control_rate``, ``control_delay_steps``):

* **Normal form** (continuous loop): the first Lyapunov coefficient of the nonlinear closed loop
  at ``v_A`` (:func:`hopf_normal_form`), from the Jacobian and the second and third derivatives
  of the loop's right-hand side on the critical eigenvectors (Kuznetsov, *Elements of Applied
  Bifurcation Theory*, 3rd ed., section 3.5). Negative: supercritical, a stable limit cycle whose
  amplitude grows like ``sqrt(v - v_A)``; positive: subcritical, no small stable cycle (the
  oscillation grows until something else -- rail contact -- stops it).
* **Envelope of the simulated loop** (both loops, :func:`envelope_growth`): the nonlinear loop is
  started on the oscillatory mode at several amplitudes and run for a few tens of seconds; each
  cycle's peak gap deviation gives the local growth rate ``sigma(a) = d ln(a)/dt`` as a function
  of the amplitude ``a``. ``sigma(a) = 0`` with ``sigma`` falling through zero is the stable cycle
  (:func:`orbit_amplitude`); the sign of ``d sigma / d a^2`` at small amplitude is the type. Near
  ``v_A`` the growth is slow (0.01 1/s), so waiting for a run to settle on the orbit would take
  many minutes of simulated time; the growth rate of each cycle is enough to find the orbit.

The sampled loop's simulation is the testbed's loop with ideal sensors: samples of gap, gap rate
and gap acceleration at ``t_k``, the controller's ``V = V0 + kp*z + kd*dz + ka*z''`` (lift
feed-forward bias ``V0``, saturation), the command acting ``d`` samples later over one period
(zero-order hold), the plant integrated by RK4 with the plant node's limits (rail contact at
``contact_gap``, lower stop at ``stop_gap``, unipolar current). It is vectorised over the starting
amplitudes. The continuous loop is the same plant with the control law inside the right-hand side.

The amplitude everywhere is the peak gap deviation on the cycle, ``max |Z - delta0|`` (m).
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple, Sequence

from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
from maglev_ros.model.physics import MaglevParams, PlantLimits
import numpy as np

__all__ = [
    'HopfNormalForm',
    'EnvelopeGrowth',
    'OrbitAmplitude',
    'loop_rhs',
    'hopf_normal_form',
    'envelope_growth',
    'orbit_amplitude',
    'effective_critical_speed_A',
    'growth_curvature',
    'touch_speed',
    'amplitude_coefficient_fit',
    'linear_growth_rate',
    'Runaway',
    'runaway',
]


class HopfNormalForm(NamedTuple):
    """
    Normal form of the continuous loop's Hopf bifurcation at ``v_A``.

    Attributes
    ----------
    speed : float, m/s
        ``v_A`` (closed form).
    omega : float, rad/s
        Frequency of the critical pair.
    c1 : complex
        Cubic coefficient of ``dw/dt = lambda(v)*w + c1*w*|w|^2`` for the complex amplitude ``w``
        of the critical mode, in coordinates scaled by ``(delta0, delta0*omega, I0)``.
    first_lyapunov_coefficient : float
        ``Re(c1)/omega`` (Kuznetsov's ``l1``, dimensionless in the scaled coordinates): < 0
        supercritical, > 0 subcritical.
    growth_slope : float, 1/s per m/s
        ``d Re(lambda) / dv`` at ``v_A``.
    gap_share : float
        ``|q_Z|`` of the critical eigenvector (unit length in scaled coordinates).
    amplitude_coefficient : float or None, m
        ``a ~ amplitude_coefficient * sqrt(v/v_A - 1)`` just past ``v_A`` (supercritical only).

    """

    speed: float
    omega: float
    c1: complex
    first_lyapunov_coefficient: float
    growth_slope: float
    gap_share: float
    amplitude_coefficient: float | None

    @property
    def hopf_type(self) -> str:
        return 'supercritical' if self.first_lyapunov_coefficient < 0 else 'subcritical'

    def amplitude(self, speed: float) -> float | None:
        """Predict the peak gap deviation (m) at ``speed`` (m/s); None below v_A or subcritical."""
        if self.amplitude_coefficient is None or speed <= self.speed:
            return None
        return self.amplitude_coefficient * math.sqrt(speed / self.speed - 1.0)


class EnvelopeGrowth(NamedTuple):
    """
    Local growth rate of the oscillation's envelope, pooled over the runs of one speed.

    Attributes
    ----------
    amplitude : ndarray, m
        Peak gap deviation of a stretch of cycles (ascending).
    growth_rate : ndarray, 1/s
        ``d ln(amplitude)/dt`` over that stretch.
    touched : ndarray of bool, one per start
        The run reached rail contact or the lower stop.
    starts : ndarray, m
        The starting amplitudes.
    period : float, s
        Cycle length used (from the critical pair).

    """

    amplitude: np.ndarray
    growth_rate: np.ndarray
    touched: np.ndarray
    starts: np.ndarray
    period: float


class OrbitAmplitude(NamedTuple):
    """
    The stable oscillation at one speed, from :func:`envelope_growth`.

    ``kind``: ``'cycle'`` (a stable limit cycle of ``amplitude`` m), ``'decays'`` (every start
    decays: no stable oscillation), ``'contact'`` (every start grows until it touches the rail or
    the stop within the amplitudes tried).
    """

    kind: str
    amplitude: float | None
    growth: EnvelopeGrowth


def _constants(p: MaglevParams, speed: float):
    lift = float(ph.lift_force(p, speed))
    eq = ph.equilibrium(p, lift=lift)
    if not bool(eq.exists):
        raise ValueError(f'no equilibrium at {speed * 3.6:.2f} km/h (lift exceeds the weight)')
    return (
        float(p.gravity),
        float(p.force_constant),
        float(p.mass),
        float(p.resistance),
        float(p.nominal_gap),
        float(p.kp),
        float(p.kd),
        float(p.ka),
        lift,
        float(eq.voltage),
        float(eq.current),
    )


def loop_rhs(p: MaglevParams, speed: float):
    """
    Right-hand side of the continuous nonlinear closed loop at a constant ``speed`` (m/s).

    Returns ``(f, x0)``: ``f(x)`` for ``x = [Z, dZ/dt, I]`` (arrays broadcast along the last
    axes: ``x`` of shape ``(3, ...)``), and the equilibrium ``x0 = [delta0, 0, I0]``. The control
    law ``V = V0 + kp*(Z - delta0) + kd*dZ/dt + ka*Z''`` uses the true acceleration (no
    saturation: the normal form is local).
    """
    g, fc, m, r, d0, kp, kd, ka, lift, v0, i0 = _constants(p, speed)

    def f(x):
        z, w, i = x
        acc = g - fc * i * i / (z * z * m) + lift / m
        volt = v0 + kp * (z - d0) + kd * w + ka * acc
        di = (volt - r * i) / (2.0 * fc / z) + i * w / z
        return np.array([w, acc, di])

    return f, np.array([d0, 0.0, i0])


def _multilinear(g, h: float):
    """Symmetric second and third derivatives of ``g`` at 0 as functions of complex vectors."""

    def b_real(u, v):
        return (g(h * (u + v)) - g(h * (u - v)) - g(-h * (u - v)) + g(-h * (u + v))) / (4 * h * h)

    def c_real(u, v, w):
        total = 0.0
        for s, t, r in itertools.product((1.0, -1.0), repeat=3):
            total = total + s * t * r * g(h * (s * u + t * v + r * w))
        return total / (8.0 * h**3)

    def parts(u):
        return ((u.real, 1.0), (u.imag, 1j))

    def b(u, v):
        return sum(
            cu * cv * b_real(a, c)
            for (a, cu), (c, cv) in itertools.product(parts(u), parts(v))
        )

    def c(u, v, w):
        return sum(
            cu * cv * cw * c_real(a, bb, cc)
            for (a, cu), (bb, cv), (cc, cw) in itertools.product(parts(u), parts(v), parts(w))
        )

    return b, c


def _critical_pair(p: MaglevParams, speed: float):
    """Scaled Jacobian, scaling, eigenvalue and eigenvector of the oscillatory pair."""
    _, x0 = loop_rhs(p, speed)
    a, b, k = ph.state_space(p, x0[2])
    jac = a + b[:, None] * k[None, :]
    lam = np.linalg.eigvals(jac)
    omega = float(np.max(lam.imag))
    scale = np.array([x0[0], x0[0] * max(omega, 1.0), x0[2]])
    # in coordinates y = (x - x0)/scale the Jacobian is S^-1 J S
    jac_s = jac * scale[None, :] / scale[:, None]
    return jac_s, scale, x0


def hopf_normal_form(p: MaglevParams, step: float = 2e-3) -> HopfNormalForm:
    """
    First Lyapunov coefficient of the continuous loop at its critical speed A.

    Parameters
    ----------
    p : MaglevParams
        A scalar parameter set whose continuous loop reaches ``v_A``.
    step : float
        Finite-difference step of the second and third derivatives, in the scaled coordinates
        (``delta0``, ``delta0*omega``, ``I0``); 2e-3 gives ``c1`` to 4 digits here.

    Returns
    -------
    HopfNormalForm

    Raises
    ------
    ValueError
        The continuous loop never reaches ``v_A`` with these parameters.

    """
    va = ph.critical_speeds(p)['A'].speed
    if va is None:
        raise ValueError('the continuous loop never reaches critical speed A with these gains')
    f, x0 = loop_rhs(p, va)
    jac, scale, _ = _critical_pair(p, va)

    def g(y):
        return f(x0 + scale * y) / scale

    bform, cform = _multilinear(g, step)
    lam, vec = np.linalg.eig(jac)
    k = int(np.argmax(lam.imag))
    omega = float(lam[k].imag)
    q = vec[:, k] / np.linalg.norm(vec[:, k])
    lam_t, vec_t = np.linalg.eig(jac.T)
    pv = vec_t[:, int(np.argmin(np.abs(lam_t - np.conj(lam[k]))))]
    pv = pv / np.conj(np.vdot(pv, q))  # <p, q> = conj(p) . q = 1
    eye = np.eye(3)
    h20 = np.linalg.solve(2j * omega * eye - jac, bform(q, q))
    h11 = -np.linalg.solve(jac, bform(q, np.conj(q)))
    g21 = (
        np.vdot(pv, cform(q, q, np.conj(q)))
        + 2.0 * np.vdot(pv, bform(q, h11))
        + np.vdot(pv, bform(np.conj(q), h20))
    )
    c1 = complex(g21 / 2.0)
    dv = 1e-3 * va
    slope = float(
        (
            np.max(ph.closed_loop_eigenvalues(p, va + dv).real)
            - np.max(ph.closed_loop_eigenvalues(p, va - dv).real)
        )
        / (2.0 * dv)
    )
    share = float(abs(q[0]))
    coef = None
    if c1.real < 0 and slope > 0:
        # |w|^2 = -Re(lambda)/Re(c1), Re(lambda) = slope*(v - v_A); Z - delta0 = 2 Re(w q_Z) delta0
        coef = 2.0 * share * scale[0] * math.sqrt(slope * va / -c1.real)
    return HopfNormalForm(va, omega, c1, c1.real / omega, slope, share, coef)


def effective_critical_speed_A(p: MaglevParams, control_rate: float | None, delay_steps: int = 0):
    """``v_A`` (m/s) of the continuous loop (``control_rate=None``) or of the sampled loop."""
    if control_rate is None:
        return ph.critical_speeds(p)['A'].speed
    return sp.sampled_critical_speeds(p, control_rate, delay_steps).A.speed


def _mode_shape(
    p: MaglevParams, speed: float, mode: str = 'oscillatory'
) -> tuple[np.ndarray, float]:
    """
    Real start direction along a mode (gap component 1) and the cycle length (s).

    ``mode='oscillatory'``: the complex pair, its period. ``'static'``: the real root, and the
    pair's period (cycles then only pace the peak bookkeeping).
    """
    _, x0 = loop_rhs(p, speed)
    a, b, k = ph.state_space(p, x0[2])
    lam, vec = np.linalg.eig(a + b[:, None] * k[None, :])
    j = int(np.argmax(lam.imag))
    period = 2.0 * math.pi / float(lam[j].imag) if lam[j].imag > 0 else 1.0
    if mode == 'static':
        j = int(np.argmin(np.abs(lam.imag) + 1e9 * (np.abs(lam.imag) > 1e-9)))
    q = vec[:, j] / vec[0, j]
    return q.real, period


def _simulate_peaks(
    p: MaglevParams,
    limits: PlantLimits,
    speed: float,
    starts: np.ndarray,
    duration: float,
    control_rate: float | None,
    delay_steps: int,
    dt: float,
    substeps: int,
    signs=None,
    mode: str = 'oscillatory',
    touch_out: list | None = None,
):
    """Per-cycle peak |Z - delta0| of runs started at ``starts`` (m); and which touched a limit."""
    g, fc, m, r, d0, kp, kd, ka, lift, v0, i0 = _constants(p, speed)
    shape, period = _mode_shape(p, speed, mode)
    n = starts.size
    amp = starts if signs is None else starts * signs
    z = d0 + amp * shape[0]
    w = amp * shape[1]
    i = i0 + amp * shape[2]
    vlim = limits.voltage_limit
    lift_acc = lift / m
    two_fc = 2.0 * fc
    touched = np.zeros(n, dtype=bool)
    touch_time = np.full(n, np.nan)
    touch_kind = np.zeros(n, dtype=int)  # 1 rail contact, 2 lower stop
    steps = int(round(duration / dt))
    cycle = max(1, int(round(period / dt)))
    cycles = steps // cycle
    peaks = np.zeros((cycles, n))
    sampled = control_rate is not None
    d = int(delay_steps)
    line = [None] * d  # commands waiting to act (oldest first)
    h = dt / substeps

    def control(z, w, i):
        acc = g - fc * i * i / (z * z * m) + lift_acc
        return np.clip(v0 + kp * (z - d0) + kd * w + ka * acc, -vlim, vlim)

    def rhs(z, w, i, volt):
        if volt is None:
            volt = control(z, w, i)
        acc = g - fc * i * i / (z * z * m) + lift_acc
        return w, acc, (volt - r * i) / (two_fc / z) + i * w / z

    running = np.zeros(n)
    for k in range(steps):
        volt = None
        if sampled:
            volt = control(z, w, i)
            if d:
                line.append(volt)
                volt = line.pop(0)
                if volt is None:
                    volt = np.full(n, v0)
        for _ in range(substeps):
            k1 = rhs(z, w, i, volt)
            k2 = rhs(z + 0.5 * h * k1[0], w + 0.5 * h * k1[1], i + 0.5 * h * k1[2], volt)
            k3 = rhs(z + 0.5 * h * k2[0], w + 0.5 * h * k2[1], i + 0.5 * h * k2[2], volt)
            k4 = rhs(z + h * k3[0], w + h * k3[1], i + h * k3[2], volt)
            z = z + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w = w + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            i = i + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            low = z <= limits.contact_gap
            high = z >= limits.stop_gap
            if low.any() or high.any():
                first_touch = (low | high) & ~touched
                if first_touch.any():
                    touch_time[first_touch] = (k + 1) * dt
                    touch_kind[first_touch & low] = 1
                    touch_kind[first_touch & high] = 2
                touched |= low | high
                z = np.clip(z, limits.contact_gap, limits.stop_gap)
                w = np.where(low, np.maximum(w, 0.0), np.where(high, np.minimum(w, 0.0), w))
            if limits.unipolar_current:
                i = np.maximum(i, 0.0)
        if mode == 'static' and touched.all():
            break  # every runaway has ended at a limit
        running = np.maximum(running, np.abs(z - d0))
        if (k + 1) % cycle == 0:
            j = (k + 1) // cycle - 1
            if j < cycles:
                peaks[j] = running
            running = np.zeros(n)
    if touch_out is not None:
        touch_out.extend([touch_time, touch_kind])
    return peaks, touched, cycle * dt


class Runaway(NamedTuple):
    """
    Past critical speed B: where each start ends and when.

    Attributes
    ----------
    offsets : ndarray, m
        Starting gap offsets along the static mode (> 0: gap larger, magnet lower).
    time : ndarray, s
        First time at the rail or the stop (NaN: neither within the run).
    limit : list of str
        ``'rail'``, ``'stop'`` or ``'none'`` per start.
    growth_rate : float, 1/s
        The linearised loop's real root at that speed (its e-folding rate).
    predicted_time : ndarray, s
        ``ln(distance to the limit / |offset|) / growth_rate`` (the linear runaway).

    """

    offsets: np.ndarray
    time: np.ndarray
    limit: list
    growth_rate: float
    predicted_time: np.ndarray


def runaway(
    p: MaglevParams,
    speed: float,
    offsets: Sequence[float],
    *,
    duration: float = 120.0,
    control_rate: float | None = None,
    delay_steps: int = 0,
    limits: PlantLimits | None = None,
) -> Runaway:
    """
    Simulate the loop past critical speed B (a positive real root) from small gap offsets.

    Past B no other equilibrium exists (with the feed-forward bias the only one is the nominal
    gap: ``(Z - delta0)*(kp - R*I0/delta0) = 0``), so a start on either side drifts away until a
    limit stops it: a larger gap drifts to the lower stop, a smaller one onto the rail.
    """
    limits = PlantLimits() if limits is None else limits
    offsets = np.asarray(offsets, dtype=float)
    if control_rate is None:
        dt, sub = 1e-3, 4
        eig = ph.closed_loop_eigenvalues(p, speed)
        rate = float(np.where(np.abs(eig.imag) < 1e-9, eig.real, -np.inf).max())
    else:
        dt, sub = 1.0 / control_rate, 2
        mu = sp.sampled_eigenvalues(p, speed, control_rate, delay_steps)
        s = sp.s_plane(mu, control_rate)
        rate = float(np.where(np.abs(s.imag) < 1e-9, s.real, -np.inf).max())
    touch: list = []
    _simulate_peaks(
        p, limits, speed, np.abs(offsets), duration, control_rate, delay_steps, dt, sub,
        signs=np.sign(offsets), mode='static', touch_out=touch,
    )
    time_, kind = touch
    d0 = float(p.nominal_gap)
    distance = np.where(offsets > 0, limits.stop_gap - d0, d0 - limits.contact_gap)
    with np.errstate(divide='ignore', invalid='ignore'):
        predicted = np.log(distance / np.abs(offsets)) / rate if rate > 0 else np.full_like(
            offsets, np.inf
        )
    names = ['none', 'rail', 'stop']
    return Runaway(offsets, time_, [names[k] for k in kind], rate, predicted)


def envelope_growth(
    p: MaglevParams,
    speed: float,
    starts: Sequence[float],
    *,
    duration: float = 24.0,
    settle: float = 4.0,
    control_rate: float | None = None,
    delay_steps: int = 0,
    limits: PlantLimits | None = None,
    substeps: int | None = None,
    stretch: int = 4,
) -> EnvelopeGrowth:
    """
    Growth rate of the oscillation's envelope against its amplitude, from simulated runs.

    Parameters
    ----------
    p : MaglevParams
        A scalar parameter set.
    speed : float, m/s
        Constant speed (the lift of that speed, the feed-forward bias for it).
    starts : sequence of float, m
        Starting gap deviations along the oscillatory mode (one run each, simulated together).
    duration : float, s
        Simulated time of each run.
    settle : float, s
        Cycles before this are skipped (the other modes decay at ~5 1/s).
    control_rate : float or None, Hz
        None: the continuous loop (control law inside the right-hand side, RK4 at 1 ms with 4
        sub-steps). Otherwise the sampled loop at this rate, 2 RK4 sub-steps per period.
    delay_steps : int
        Sampled loop: extra samples of command delay.
    limits : PlantLimits, optional
        Rail contact, lower stop, voltage limit, unipolar current (the plant node's defaults).
    substeps : int, optional
        RK4 sub-steps per period (see ``control_rate``).
    stretch : int
        Cycles per growth-rate sample (the log-amplitude slope over this many cycles).

    Returns
    -------
    EnvelopeGrowth
        Samples from runs that never touched a limit, sorted by amplitude.

    """
    limits = PlantLimits() if limits is None else limits
    starts = np.asarray(starts, dtype=float)
    if starts.ndim != 1 or not starts.size or not np.all(starts > 0):
        raise ValueError(f'starts must be positive gap deviations (m), got {starts!r}')
    if control_rate is None:
        dt, sub = 1e-3, 4 if substeps is None else int(substeps)
    else:
        if not control_rate > 0:
            raise ValueError(f'control_rate must be > 0 Hz, got {control_rate!r}')
        dt, sub = 1.0 / control_rate, 2 if substeps is None else int(substeps)
    peaks, touched, period = _simulate_peaks(
        p, limits, speed, starts, duration, control_rate, delay_steps, dt, sub
    )
    first = int(math.ceil(settle / period))
    logs = np.log(np.maximum(peaks[first:], 1e-12))
    amps, rates = [], []
    for j in range(0, logs.shape[0] - stretch):
        slope = (logs[j + stretch] - logs[j]) / (stretch * period)
        mid = np.exp(0.5 * (logs[j + stretch] + logs[j]))
        amps.append(mid)
        rates.append(slope)
    amps_a = np.array(amps).T  # (starts, samples)
    rates_a = np.array(rates).T
    keep = ~touched
    a = amps_a[keep].ravel()
    s = rates_a[keep].ravel()
    order = np.argsort(a)
    return EnvelopeGrowth(a[order], s[order], touched, starts, period)


def orbit_amplitude(
    p: MaglevParams,
    speed: float,
    *,
    control_rate: float | None = None,
    delay_steps: int = 0,
    starts: Sequence[float] | None = None,
    **options,
) -> OrbitAmplitude:
    """
    Find the stable oscillation at ``speed``: a limit cycle and its amplitude, decay, or contact.

    The growth-rate samples of :func:`envelope_growth` are smoothed over amplitude (a
    quadratic in ``a^2`` fitted locally) and the largest amplitude at which the rate falls
    through zero is the stable cycle.
    """
    limits = options.get('limits') or PlantLimits()
    if starts is None:
        reach = float(p.nominal_gap) - limits.contact_gap
        starts = np.geomspace(2e-4, 0.99 * reach, 12)
    env = envelope_growth(
        p, speed, starts, control_rate=control_rate, delay_steps=delay_steps, **options
    )
    a, s = env.amplitude, env.growth_rate
    if a.size < 4:
        return OrbitAmplitude('contact', None, env)
    # bin by amplitude (log-spaced), median rate per bin
    edges = np.geomspace(a[0], a[-1] * (1 + 1e-9), 25)
    idx = np.clip(np.searchsorted(edges, a, side='right') - 1, 0, len(edges) - 2)
    centers, rates = [], []
    for b in range(len(edges) - 1):
        sel = idx == b
        if sel.sum() >= 2:
            centers.append(float(np.median(a[sel])))
            rates.append(float(np.median(s[sel])))
    centers_a, rates_a = np.array(centers), np.array(rates)
    crossings = np.nonzero((rates_a[:-1] > 0) & (rates_a[1:] <= 0))[0]
    if crossings.size:
        j = int(crossings[-1])
        a0, a1 = centers_a[j], centers_a[j + 1]
        s0, s1 = rates_a[j], rates_a[j + 1]
        amp = a0 + (a1 - a0) * s0 / (s0 - s1)
        return OrbitAmplitude('cycle', float(amp), env)
    if np.all(rates_a <= 0) and not env.touched.any():
        return OrbitAmplitude('decays', None, env)
    return OrbitAmplitude('contact', None, env)


def growth_curvature(env: EnvelopeGrowth, upto: float = 3e-3) -> tuple[float, float]:
    """
    Fit ``sigma(a) = alpha + beta*a^2`` to the growth samples with ``a <= upto`` (m).

    Returns ``(alpha, beta)`` (1/s, 1/(s m^2)). ``beta < 0``: the growth falls with the amplitude,
    a supercritical bifurcation; ``beta > 0``: subcritical. In the normal form ``beta =
    Re(c1)/(2*|q_Z|*delta0)^2`` (scaled coordinates of :func:`hopf_normal_form`).
    """
    sel = env.amplitude <= upto
    if sel.sum() < 3:
        raise ValueError(f'too few growth samples below {upto * 1e3:g} mm to fit the curvature')
    a2 = env.amplitude[sel] ** 2
    beta, alpha = np.polyfit(a2, env.growth_rate[sel], 1)
    return float(alpha), float(beta)


def amplitude_coefficient_fit(speeds_ratio: Sequence[float], amplitudes: Sequence[float]) -> float:
    """
    Least-squares ``c`` of ``a = c*sqrt(v/v_A - 1)`` over the given points (m).

    Parameters
    ----------
    speeds_ratio : sequence of float
        ``v/v_A`` of each point (> 1).
    amplitudes : sequence of float, m
        Cycle amplitudes at those speeds.

    """
    x = np.sqrt(np.asarray(speeds_ratio, dtype=float) - 1.0)
    y = np.asarray(amplitudes, dtype=float)
    return float(np.dot(x, y) / np.dot(x, x))


def touch_speed(
    p: MaglevParams,
    critical_speed: float,
    *,
    control_rate: float | None = None,
    delay_steps: int = 0,
    low: float = 1.0025,
    high: float = 1.06,
    iterations: int = 5,
    progress=None,
    **options,
) -> tuple[float | None, float | None]:
    """
    Bracket the speed (m/s) above which the oscillation reaches rail contact or the stop.

    Bisection on ``v/v_A`` between ``low`` and ``high``: a speed counts as touching when
    :func:`orbit_amplitude` finds no stable cycle below the contact distance. Returns the bracket
    ``(last bounded, first touching)`` (m/s); ``(None, None)`` when ``low`` already touches,
    ``(high * v_A, None)`` when ``high`` does not.
    """
    limits = options.get('limits') or PlantLimits()
    reach = float(p.nominal_gap) - limits.contact_gap

    def touches(ratio: float) -> bool:
        orbit = orbit_amplitude(
            p, ratio * critical_speed, control_rate=control_rate, delay_steps=delay_steps,
            **options,
        )
        if progress is not None:
            progress(ratio, orbit)
        return not (orbit.kind == 'cycle' and orbit.amplitude < reach)

    if touches(low):
        return None, None
    if not touches(high):
        return high * critical_speed, None
    lo, hi = low, high
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if touches(mid):
            hi = mid
        else:
            lo = mid
    return lo * critical_speed, hi * critical_speed


def linear_growth_rate(
    p: MaglevParams, speed, control_rate: float | None = None, delay_steps: int = 0
) -> np.ndarray:
    """
    Growth rate (1/s) of the oscillatory mode of the linearised loop at ``speed`` (m/s).

    Continuous loop: the real part of the complex pair. Sampled loop: ``control_rate * ln|mu|``
    of its largest oscillatory multiplier. Positive past ``v_A``.
    """
    if control_rate is None:
        eig = ph.closed_loop_eigenvalues(p, speed)
        pair = np.abs(eig.imag) > 1e-9
        return np.where(pair, eig.real, -np.inf).max(axis=-1)
    osc, _ = sp.split_multipliers(sp.sampled_eigenvalues(p, speed, control_rate, delay_steps))
    return osc * control_rate
