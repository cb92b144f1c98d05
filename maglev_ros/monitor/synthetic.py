"""Synthetic closed-loop data for developing and testing the monitor (no rclpy import).

A plain-Python replica of the lockstep testbed loop, used by the monitor's unit tests, its
benchmark and its documentation figures (the ROS graph itself is exercised by the integration
tests): the *nonlinear* plant (:func:`maglev_ros.model.physics.rk4_step`) under the sampled control law
``V_k = V0(F_k) + kp*z_k + kd*dz_k + ka*z''_k`` at ``control_rate`` with zero-order hold and
``control_delay_steps`` extra samples of delay (docs/model.md section 7), lift feed-forward bias,
and seeded first-order Dryden gusts along a speed profile. ``sensor_mode='realistic'`` adds gap
and accelerometer noise, quantisation, a whole-step latency and a filtered-difference gap-rate
estimate (a stand-in for the testbed's realistic sensor and controller).
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from maglev_ros.model.physics import MaglevParams, PlantLimits, equilibrium, gap_acceleration, rk4_step

__all__ = ['SimLog', 'simulate', 'ramp_profile', 'constant_profile']


class SimLog(NamedTuple):
    """Per-step signals of a synthetic run (arrays of length ``n``), SI units.

    The monitor may use ``gap_meas``, ``accel_meas``, ``current_meas``, ``voltage``, ``speed``,
    ``wind_speed`` and ``lift``; ``gap`` and ``current`` are the true plant state (diagnostics).
    """
    t: np.ndarray             # s
    gap: np.ndarray           # m, true gap Z
    current: np.ndarray       # A, true current
    gap_meas: np.ndarray      # m, measured gap
    accel_meas: np.ndarray    # m/s^2, measured gap acceleration
    current_meas: np.ndarray  # A, measured current
    voltage: np.ndarray       # V, commanded voltage (applied over [t_k, t_k+1) after the delay)
    speed: np.ndarray         # m/s
    wind_speed: np.ndarray    # m/s, steady head wind plus gust
    lift: np.ndarray          # N, positive down
    control_rate: float       # Hz


def constant_profile(speed: float) -> Callable[[np.ndarray], np.ndarray]:
    """Speed profile ``v(t) = speed`` (m/s)."""
    return lambda t: np.full_like(np.asarray(t, dtype=float), speed)


def ramp_profile(start: float, rate: float, end: float = math.inf, t0: float = 0.0
                 ) -> Callable[[np.ndarray], np.ndarray]:
    """Speed profile held at ``start`` until ``t0``, then rising at ``rate`` (m/s^2) up to ``end``."""
    return lambda t: np.minimum(start + rate * np.maximum(np.asarray(t, dtype=float) - t0, 0.0), end)


def simulate(p: MaglevParams, duration: float, profile: Callable[[np.ndarray], np.ndarray], *,
             control_rate: float = 1000.0, delay_steps: int = 0, gust_intensity: float = 1.0,
             gust_length_scale: float = 200.0, seed: int = 0, initial_gap_offset: float = 0.0,
             sensor_mode: str = 'ideal', gap_noise_std: float = 2e-6, gap_resolution: float = 1e-6,
             accel_noise_std: float = 0.005, current_noise_std: float = 0.01, latency_steps: int = 1,
             velocity_filter_cutoff: float = 200.0, substeps: int = 2,
             limits: PlantLimits | None = None) -> SimLog:
    """Run the sampled closed loop on the nonlinear plant.

    Parameters
    ----------
    p : MaglevParams
        Scalar parameter set (gains included).
    duration : float, s
    profile : callable
        ``v(t)`` in m/s, vectorised.
    control_rate : float, Hz
    delay_steps : int
        Extra samples of delay ``d`` of the docs/model.md section 7 convention.
    gust_intensity, gust_length_scale : float
        First-order Dryden longitudinal gust (rms m/s, length scale m), exactly discretised per
        step at the current speed; 0 intensity disables gusts.
    seed : int
    initial_gap_offset : float, m
    sensor_mode : {'ideal', 'realistic'}
    gap_noise_std, gap_resolution, accel_noise_std, current_noise_std : float
        Realistic-sensor imperfections (SI units).
    latency_steps : int
        Realistic-sensor latency in whole steps.
    velocity_filter_cutoff : float, Hz
        First-order filter of the realistic gap-rate estimate (difference of measured gaps).
    substeps : int
        RK4 sub-steps per control step.
    limits : PlantLimits, optional

    Returns
    -------
    SimLog
    """
    if sensor_mode not in ('ideal', 'realistic'):
        raise ValueError(f"sensor_mode must be 'ideal' or 'realistic', got {sensor_mode!r}")
    T = 1.0 / control_rate
    n = int(round(duration * control_rate))
    rng = np.random.default_rng(seed)
    t = np.arange(n) * T
    speed = np.asarray(profile(t), dtype=float)
    # Dryden first-order longitudinal gust, exact discretisation at the current speed
    gust = np.zeros(n)
    if gust_intensity > 0:
        a = np.exp(-np.maximum(speed, 0.1) * T / gust_length_scale)
        w = rng.standard_normal(n) * gust_intensity * np.sqrt(1.0 - a * a)
        g = rng.standard_normal() * gust_intensity
        for k in range(n):
            gust[k] = g
            g = a[k] * g + w[k]
    wind = float(p.wind_speed) + gust
    lift = 0.5 * float(p.lift_coefficient) * float(p.air_density) * float(p.reference_area) * np.square(wind + speed)
    bias = np.asarray(equilibrium(p, lift=lift).voltage, dtype=float)
    limits = limits or PlantLimits(voltage_limit=1e6)
    kp, kd, ka = float(p.kp), float(p.kd), float(p.ka)
    d0 = float(p.nominal_gap)
    i_start = float(equilibrium(p, lift=lift[0]).current)
    state = (d0 + initial_gap_offset, 0.0, i_start)
    gap = np.empty(n)
    cur = np.empty(n)
    acc = np.empty(n)
    rate = np.empty(n)
    volt = np.empty(n)
    realistic = sensor_mode == 'realistic'
    if realistic:
        zn = rng.standard_normal(n) * gap_noise_std
        an = rng.standard_normal(n) * accel_noise_std
        cn = rng.standard_normal(n) * current_noise_std
        gm = np.empty(n)
        am = np.empty(n)
        alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_filter_cutoff * T)
        dz_est = 0.0
    pending = [float(bias[0])] * delay_steps  # V_{k-1}, ..., V_{k-d}
    for k in range(n):
        z, r, i = state
        gap[k], rate[k], cur[k] = z, r, i
        acc[k] = gap_acceleration(p, z, i, lift[k])
        if realistic:
            gm[k] = z + zn[k]
            if gap_resolution > 0:
                gm[k] = round(gm[k] / gap_resolution) * gap_resolution
            am[k] = acc[k] + an[k]
            j = max(k - latency_steps, 0)
            zj, aj = gm[j] - d0, am[j]
            if k > 0:
                jp = max(k - 1 - latency_steps, 0)
                dz_est += alpha * ((gm[j] - gm[jp]) * control_rate - dz_est)
            u = kp * zj + kd * dz_est + ka * aj
        else:
            u = kp * (z - d0) + kd * r + ka * acc[k]
        volt[k] = bias[k] + u
        if delay_steps:
            pending.insert(0, volt[k])
            applied = pending.pop()
        else:
            applied = volt[k]
        state, _ = rk4_step(p, limits, state, applied, lift[k], T, substeps)
    if realistic:
        gap_meas, accel_meas = gm, am
        current_meas = cur + cn
    else:
        gap_meas, accel_meas, current_meas = gap.copy(), acc.copy(), cur.copy()
    return SimLog(t, gap, cur, gap_meas, accel_meas, current_meas, volt, speed, wind, lift, control_rate)


def realistic_loop_eigenvalues(p: MaglevParams, speed: float, control_rate: float = 1000.0,
                               latency_steps: int = 1, velocity_filter_cutoff: float = 200.0,
                               delay_steps: int = 0) -> np.ndarray:
    """s-plane eigenvalues of the linearised loop that :func:`simulate` runs in realistic mode.

    The augmented discrete state holds the plant state ``x_k = [z, dz, i]``, its ``L + 1`` past
    values (latency and the difference of measured gaps), the gap-rate filter state and the
    ``d`` delayed commands. Returns the ``ln(mu)*control_rate`` of every multiplier, sorted by
    descending real part (the dominant ones are the suspension pair and the real root).
    """
    from maglev_ros.model.physics import equilibrium as _eq, state_space
    from maglev_ros.model.sampled import discretize, s_plane

    T = 1.0 / control_rate
    L = int(latency_steps)
    a, b, _ = state_space(p, _eq(p, speed).current)
    phi, gamma = discretize(a, b, T)
    i0 = float(_eq(p, speed).current)
    from maglev_ros.model.physics import linearize
    lin = linearize(p, i0)
    m = float(p.mass)
    # measured acceleration z'' = (kc z - ki i)/m as a row on x
    acc_row = np.array([float(lin.gap_stiffness) / m, 0.0, -float(lin.current_gain) / m])
    alpha = 1.0 - math.exp(-2.0 * math.pi * velocity_filter_cutoff * T)
    nh = L + 2                     # x_k, x_{k-1}, ..., x_{k-L-1}
    d = int(delay_steps)
    n = 3 * nh + 1 + d             # + filter state dz_est_{k-1} + delay line
    A = np.zeros((n, n))
    iz = 3 * nh                    # index of the filter state
    # control u_k as a row on the augmented state (uses x_{k-L}, x_{k-L-1}, dz_est_{k-1})
    ez = np.array([1.0, 0.0, 0.0])
    dz_row = np.zeros(n)
    dz_row[iz] = 1.0 - alpha
    dz_row[3 * L:3 * L + 3] += alpha * control_rate * ez
    dz_row[3 * (L + 1):3 * (L + 1) + 3] -= alpha * control_rate * ez
    u_row = np.zeros(n)
    u_row[3 * L:3 * L + 3] += float(p.kp) * ez + float(p.ka) * acc_row
    u_row += float(p.kd) * dz_row
    # plant: x_{k+1} = phi x_k + gamma u_{k-d}
    A[0:3, 0:3] = phi
    if d == 0:
        A[0:3, :] += gamma[:, None] * u_row[None, :]
    else:
        A[0:3, n - 1] = gamma
        A[3 * nh + 1, :] = u_row
        for j in range(1, d):
            A[3 * nh + 1 + j, 3 * nh + j] = 1.0
    for j in range(1, nh):          # shift the history
        A[3 * j:3 * j + 3, 3 * (j - 1):3 * j] = np.eye(3)
    A[iz, :] = dz_row
    mu = np.linalg.eigvals(A)
    s = s_plane(mu[np.abs(mu) > 1e-12], control_rate)
    return s[np.argsort(-s.real)]
