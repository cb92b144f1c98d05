"""
Synthetic closed-loop runs for the monitor's tests, from the testbed's own code (no rclpy).

One loop: what the lockstep graph runs, chained in one process, step by step, as the nodes chain
it -- :class:`~maglev_ros.testbed.aero.AeroModel` (speed profile, head wind, Dryden gusts, lift;
the aero node), :func:`~maglev_ros.model.physics.plant_start`,
:meth:`~maglev_ros.model.physics._PlantConstants.gap_acceleration` and
:func:`~maglev_ros.model.physics.rk4_step` (the plant node),
:class:`~maglev_ros.testbed.sensor_model.SensorModel` (the sensor node) and
:class:`~maglev_ros.testbed.control.GapController` with its
:class:`~maglev_ros.testbed.control.RateEstimator` (the controller node). Every model is built by
its ``from_config`` from the same parameter mapping as the nodes, so a run reproduces a lockstep
graph run of that config and seed bit for bit (the plant's ``state_log_path``;
``tests/test_synthetic_loop.py`` checks it), and :func:`realistic_loop_eigenvalues` is
:class:`~maglev_ros.testbed.control.LoopModel`'s.

Nothing at run time needs this: the monitor's unit tests, ``tests/monitor_feeder.py`` and the
monitor benchmarks (``benchmarks/bench_monitor.py``, ``benchmarks/monitor_figures.py``) import it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, NamedTuple

from maglev_ros import params
from maglev_ros.model import physics, sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.monitor import MonitorConfig, MonitorReport, run_offline
from maglev_ros.testbed.aero import AeroModel, SpeedProfile
from maglev_ros.testbed.control import GapController, LoopModel
from maglev_ros.testbed.sensor_model import SensorModel
import numpy as np

__all__ = [
    'monitor_offline',
    'SimLog',
    'simulate',
    'run_lockstep',
    'loop_config',
    'ramp_profile',
    'constant_profile',
    'realistic_loop_eigenvalues',
]


class SimLog(NamedTuple):
    """
    Per-step signals of a synthetic run (arrays of length ``n``), SI units.

    The monitor may use ``gap_meas``, ``accel_meas``, ``current_meas`` (the sensor's output),
    ``voltage``, ``speed``, ``wind_speed`` and ``lift``; ``gap``, ``gap_rate``, ``current`` and
    ``applied_voltage`` are the true plant state and input (diagnostics; the columns of the
    plant's state log).
    """

    t: np.ndarray  # s
    gap: np.ndarray  # m, true gap Z
    current: np.ndarray  # A, true current
    gap_meas: np.ndarray  # m, measured gap
    accel_meas: np.ndarray  # m/s^2, measured gap acceleration
    current_meas: np.ndarray  # A, measured current
    voltage: np.ndarray  # V, the controller's command for the sample of step k
    speed: np.ndarray  # m/s
    wind_speed: np.ndarray  # m/s, steady head wind plus gust
    lift: np.ndarray  # N, positive down
    control_rate: float  # Hz
    gap_rate: np.ndarray  # m/s, true gap rate
    applied_voltage: np.ndarray  # V, applied over the step that ended at t_k (V0 at k = 0)


def constant_profile(speed: float) -> SpeedProfile:
    """Speed profile ``v(t) = speed`` (m/s)."""
    return SpeedProfile('constant', start=float(speed), end=float(speed))


def ramp_profile(
    start: float, rate: float, end: float = math.inf, t0: float = 0.0
) -> SpeedProfile:
    """Speed profile held at ``start`` until ``t0``, then rising at ``rate`` (m/s^2) to ``end``."""
    return SpeedProfile(
        'ramp', start=float(start), end=float(end), rate=float(rate), start_time=float(t0)
    )


def loop_config(
    p: MaglevParams,
    duration: float,
    *,
    control_rate: float = 1000.0,
    delay_steps: int = 0,
    gust_intensity: float = 1.0,
    gust_length_scale: float = 200.0,
    seed: int = 0,
    initial_gap_offset: float = 0.0,
    sensor_mode: str = 'ideal',
    **settings: Any,
) -> dict[str, Any]:
    """
    Return the full, validated parameter mapping of a run (what ``maglev run`` gives the nodes).

    Parameters
    ----------
    p : MaglevParams
        Physics and gains.
    duration : float, s
        Length of the run.
    control_rate : float, Hz
        Sampling rate of the loop.
    delay_steps : int
        ``control_delay_steps`` (docs/model.md section 7).
    gust_intensity, gust_length_scale : float
        Dryden gust (rms m/s, length scale m); 0 intensity: ``gusts = false``.
    seed : int
        Seed of the random streams.
    initial_gap_offset : float, m
        Start offset from the nominal gap.
    sensor_mode : {'ideal', 'realistic'}
        Sensor model.
    **settings
        Any other parameter of :data:`maglev_ros.params.SCHEMA` (e.g. ``sensor_latency``,
        ``gap_noise_std``, ``plant_substeps``); the rest take the shipped defaults.

    Returns
    -------
    dict

    """
    values = {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}
    values.update(
        duration=duration,
        control_rate=control_rate,
        control_delay_steps=delay_steps,
        gusts=gust_intensity > 0,
        gust_length_scale=gust_length_scale,
        seed=seed,
        initial_gap_offset=initial_gap_offset,
        sensor_mode=sensor_mode,
    )
    if gust_intensity > 0:
        values['gust_intensity'] = gust_intensity
    values.update(settings)
    return params.load_config(overrides=values)


def simulate(p: MaglevParams, duration: float, profile: SpeedProfile, **options: Any) -> SimLog:
    """
    Run the lockstep loop of :func:`loop_config` ``(p, duration, **options)`` along ``profile``.

    Returns
    -------
    SimLog

    """
    return run_lockstep(loop_config(p, duration, **options), profile)


def run_lockstep(config: Mapping[str, Any], profile: SpeedProfile | None = None) -> SimLog:
    """
    Run the loop of the lockstep graph for ``config``, in one process.

    Per step ``k``, in the graph's order: the aero state of ``t_k``; the plant's state at
    ``t_k`` (at ``k = 0`` its start state for the lift of ``t_0``) with its gap acceleration;
    the sensor's measurement of it; the controller's command for that measurement and the lift
    of ``t_k``; the plant integrates ``[t_k, t_{k+1})`` with the command of sample ``k - d``
    (the bias ``V0`` before ``k = d``) and the lift of ``t_k`` held.

    Parameters
    ----------
    config : mapping
        Parameters (missing keys take the schema defaults); ``duration`` sets the length.
    profile : SpeedProfile, optional
        Instead of the config's ``scenario`` profile (the gusts still follow the config).

    Returns
    -------
    SimLog

    """
    cfg = params.defaults()
    cfg.update(config)
    p = MaglevParams.from_mapping(cfg)
    limits = physics.PlantLimits.from_mapping(cfg)
    constants = physics._PlantConstants.of(p)  # the plant node's per-step gap acceleration
    rate = float(cfg['control_rate'])
    dt = 1.0 / rate
    delay = int(cfg['control_delay_steps'])
    substeps = int(cfg['plant_substeps'])
    voltage_limit = limits.voltage_limit
    aero = AeroModel.from_config(cfg)
    if profile is not None:
        aero = AeroModel(aero.physics, profile, aero.control_rate, aero.gust)
    sensor = SensorModel.from_config(cfg)
    controller = GapController.from_config(cfg)
    n = max(1, int(round(float(cfg['duration']) * rate)))
    columns = (
        'gap',
        'gap_rate',
        'current',
        'applied',
        'speed',
        'wind',
        'lift',
        'gap_meas',
        'accel_meas',
        'current_meas',
        'command',
    )
    out = {name: np.empty(n) for name in columns}
    state = None  # the plant starts at the lift of step 0
    v0 = applied = math.nan
    measurement: dict[str, float] = {}  # the controller node keeps the latest of each channel
    for k in range(n):
        speed, wind, lift = aero.state_at_step(k)
        if state is None:
            state, v0, _ = physics.plant_start(p, lift, float(cfg['initial_gap_offset']))
        gap, gap_rate, current = state
        acc = constants.gap_acceleration(gap, current, lift)
        measured = sensor.measure(k, gap, gap_rate, current, acc)
        measurement.update(measured)
        try:
            command, _ = controller.command(measurement, lift, dt)
        except ValueError:
            command, _ = controller.hold_safe()
        row = (
            gap,
            gap_rate,
            current,
            applied if k > 0 else v0,
            speed,
            wind,
            lift,
            measured['gap'],
            measured['gap_acceleration'],
            measured['current'],
            command,
        )
        for name, value in zip(columns, row):
            out[name][k] = value
        voltage = out['command'][k - delay] if k >= delay else v0
        state, _ = physics.rk4_step(p, limits, state, voltage, lift, dt, substeps)
        applied = max(-voltage_limit, min(voltage_limit, voltage))
    return SimLog(
        np.arange(n) * dt,
        out['gap'],
        out['current'],
        out['gap_meas'],
        out['accel_meas'],
        out['current_meas'],
        out['command'],
        out['speed'],
        out['wind'],
        out['lift'],
        rate,
        out['gap_rate'],
        out['applied'],
    )


def realistic_loop_eigenvalues(
    p: MaglevParams,
    speed: float,
    control_rate: float = 1000.0,
    latency_steps: int = 1,
    velocity_filter_cutoff: float = 200.0,
    delay_steps: int = 0,
) -> np.ndarray:
    """
    s-plane eigenvalues (1/s) of the loop a realistic-sensor run has, by descending real part.

    That loop is :class:`~maglev_ros.testbed.control.LoopModel` with the sensor latency and the
    controller's gap-rate estimator (:class:`~maglev_ros.testbed.control.RateEstimator`), as
    ``LoopModel.from_config`` builds it for ``sensor_mode = realistic``; the dominant eigenvalues
    are the suspension pair and the real root. Pure delays (multiplier 0) have no s-plane
    equivalent and are left out.
    """
    loop = LoopModel(
        control_rate=control_rate,
        delay_steps=int(delay_steps),
        latency_steps=int(latency_steps),
        velocity='complementary',
        cutoff_hz=velocity_filter_cutoff,
    )
    mu = loop.multipliers(p, speed)
    s = sampled.s_plane(mu[np.abs(mu) > 1e-12], control_rate)
    return s[np.argsort(-s.real)]


def monitor_offline(config: MonitorConfig, log, **options: Any) -> list[MonitorReport]:
    """
    Run the monitor offline over what a synthetic run's sensors measured.

    ``log``: a :class:`SimLog` (or anything with its ``t``, ``gap_meas``, ``current_meas``,
    ``speed``, ``wind_speed``, ``lift``, ``voltage`` and ``accel_meas``); ``options`` go to
    :func:`maglev_ros.monitor.monitor.run_offline` (``stride``, ``timing``).
    """
    return run_offline(config, log.t, log.gap_meas, log.current_meas, log.speed, log.wind_speed,
                       log.lift, log.voltage, log.accel_meas, **options)
