"""
One parameter schema for the whole testbed (no rclpy import).

Every tunable of the physics core, the nodes, the scenarios and the CLI is declared once here,
with its SI unit, allowed range and default. The same table feeds

* ROS-format YAML files in ``msg_config/`` (``/**: ros__parameters: {...}``),
* node parameter declarations (see :mod:`maglev_ros.ros.ros_params`),
* ``--set NAME=VALUE`` on the command line, and
* the tests.

Defaults of the physical parameters are those of docs/model.md section 5 (the study's Table 1).
Speeds appear in km/h only in scenario keys that say so in their name (``speed_kmh`` ...): they
are user-facing and converted to m/s before any computation.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
from pathlib import Path
import sys
from typing import Any, Iterable, Mapping

import yaml

__all__ = [
    'ConfigError',
    'Param',
    'SCHEMA',
    'PHYSICS_KEYS',
    'names',
    'defaults',
    'validate_value',
    'validate',
    'parse_assignment',
    'load_yaml',
    'load_config',
    'config_dir',
    'dump_ros_yaml',
    'KMH',
    'kmh_to_ms',
    'ms_to_kmh',
    'DISPATCH_ENV',
    'DISPATCH_MODES',
    'dispatch_mode',
]

KMH = 3.6
"""km/h per m/s: ``speed_ms * KMH`` is km/h (reports and messages give speeds in km/h)."""


def kmh_to_ms(speed_kmh: float) -> float:
    """Convert km/h (user-facing) to m/s (internal)."""
    return speed_kmh / KMH


def ms_to_kmh(speed_ms: float) -> float:
    """Convert m/s (internal) to km/h (user-facing)."""
    return speed_ms * KMH


class ConfigError(ValueError):
    """
    A user error in a parameter, a scenario or a config file.

    The message is one line that names the key, the offending value and what is allowed; the
    CLI prints it without a traceback and exits with status 2.
    """


@dataclass(frozen=True)
class Param:
    """
    Declaration of one parameter.

    Attributes
    ----------
    name : str
        Flat name used everywhere (YAML key, ROS parameter, ``--set`` name).
    default : bool, int, float or str
        Default value; its Python type is the parameter's type.
    unit : str
        SI unit (or ``''`` for dimensionless, ``'km/h'`` for user-facing speeds).
    description : str
        One line for ``--help``, parameter descriptors and docs.
    low, high : float, optional
        Allowed range. ``low_open``/``high_open`` make a bound exclusive.
    choices : tuple of str, optional
        Allowed values of a string parameter.
    group : str
        ``physics``, ``controller``, ``loop``, ``realtime``, ``plant``, ``scenario``, ``sensor``,
        ``monitor``, ``recorder``.

    """

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    group: str = 'physics'

    @property
    def kind(self) -> type:
        return type(self.default)

    def allowed(self) -> str:
        """Human-readable description of the allowed values."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.kind is bool:
            return 'true or false'
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        what = 'an integer' if self.kind is int else 'a number'
        return (
            what
            + (' ' + ' and '.join(parts) if parts else '')
            + (f' ({self.unit})' if self.unit else '')
        )


def _p(
    name,
    default,
    unit,
    description,
    low=None,
    high=None,
    *,
    low_open=False,
    high_open=False,
    choices=(),
    group='physics',
) -> Param:
    return Param(
        name, default, unit, description, low, high, low_open, high_open, tuple(choices), group
    )


_PARAMS: tuple[Param, ...] = (
    # --- magnet, rail and vehicle (docs/model.md section 5) --------------------------------------
    _p('mass', 2.1e4, 'kg', 'suspended mass carried by the magnet', 0.0, None, low_open=True),
    _p(
        'gravity',
        9.8,
        'm/s^2',
        'gravitational acceleration (the study uses 9.8)',
        0.0,
        None,
        low_open=True,
    ),
    _p('turns', 320, '', 'number of coil turns N', 1, None),
    _p('pole_area', 2.0, 'm^2', 'magnet pole-face area A', 0.0, None, low_open=True),
    _p('resistance', 10.0, 'ohm', 'coil resistance R', 0.0, None, low_open=True),
    _p('nominal_gap', 0.01, 'm', 'operating (nominal) air gap delta0', 0.0, 0.1, low_open=True),
    _p(
        'vacuum_permeability',
        4e-7 * math.pi,
        'N/A^2',
        'magnetic constant mu0',
        0.0,
        None,
        low_open=True,
    ),
    _p('air_density', 1.225, 'kg/m^3', 'air density rho', 0.0, None),
    _p('reference_area', 10.0, 'm^2', 'aerodynamic reference area A_v', 0.0, None),
    _p(
        'wind_speed',
        10.7,
        'm/s',
        'steady head-wind speed U (added to vehicle speed)',
        -100.0,
        100.0,
    ),
    _p(
        'lift_coefficient',
        -0.03,
        '',
        'lift coefficient C_L; > 0 pushes the magnet down, < 0 is upward lift',
        -1.0,
        1.0,
    ),
    # --- controller gains (docs/model.md section 3) ----------------------------------------------
    _p('kp', 2.0e4, 'V/m', 'gap feedback gain', 0.0, None, group='controller'),
    _p('kd', 500.0, 'V s/m', 'gap-rate feedback gain', 0.0, None, group='controller'),
    _p('ka', 50.0, 'V s^2/m', 'gap-acceleration feedback gain', 0.0, None, group='controller'),
    # --- the sampled, distributed loop (docs/model.md section 7) ---------------------------------
    _p(
        'control_rate',
        1000.0,
        'Hz',
        'controller sampling rate (1/T); also the lockstep step rate',
        1.0,
        1.0e6,
        group='loop',
    ),
    _p(
        'control_delay_steps',
        0,
        'samples',
        'extra whole samples between sample k and the command acting',
        0,
        100,
        group='loop',
    ),
    _p(
        'clock_mode',
        'lockstep',
        '',
        'lockstep: simulated /clock, step k waits for command k; realtime: wall-clock timers',
        choices=('lockstep', 'realtime'),
        group='loop',
    ),
    _p(
        'duration',
        10.0,
        's',
        'simulated duration of a run',
        0.0,
        1.0e6,
        low_open=True,
        group='loop',
    ),
    _p(
        'handshake_timeout',
        2.0,
        's',
        'wall time a node waits for a peer before declaring it stale',
        0.01,
        600.0,
        group='loop',
    ),
    _p(
        'summary_path',
        '',
        '',
        'plant: write the run summary (JSON) to this file at the end (empty: none)',
        group='loop',
    ),
    _p(
        'state_log_path',
        '',
        '',
        'plant: dump every step (t, gap, gap rate, current, voltage, lift) to this .npz '
        '(empty: none)',
        group='loop',
    ),
    _p(
        'wait_for_nodes',
        'aero,sensor,controller',
        '',
        'plant: comma-separated node names that must be up ' 'before step 0',
        group='loop',
    ),
    _p(
        'command_publishers',
        'controller',
        '',
        'plant: node names allowed to publish /maglev/controller/command (comma-separated; '
        'your own controller: its name)',
        group='loop',
    ),
    _p(
        'aero_publishers',
        'aero',
        '',
        'plant: node names allowed to publish /maglev/aero/state',
        group='loop',
    ),
    _p(
        'measurement_publishers',
        'sensor',
        '',
        'plant: node names allowed to publish /maglev/sensor/measurement',
        group='loop',
    ),
    _p(
        'foreign_publisher_action',
        'stop',
        '',
        'plant, on a publisher of a loop topic that is not one of the graph (its messages cannot '
        'be told from those of the loop): stop the run (before step 0 if it is there at the '
        'start) or report it and go on',
        choices=('stop', 'report'),
        group='loop',
    ),
    _p(
        'observer_max_lag',
        2.0,
        's',
        'lockstep: the plant holds a step while the monitor is further behind '
        'than this (stamps; its inputs queue 5 s deep); 0: never wait',
        0.0,
        4.5,
        group='loop',
    ),
    # --- processes and real time (docs/testbed.md, "Real time") ----------------------------------
    _p(
        'process_layout',
        'composed',
        '',
        'per_node: each loop node its own process (swap one for hardware); composed: plant, aero, '
        'sensor and controller as separate nodes in one process on one dispatch loop',
        choices=('per_node', 'composed'),
        group='realtime',
    ),
    _p(
        'realtime_priority',
        50,
        '',
        'SCHED_FIFO priority of the loop processes (every thread): in realtime (deadlines) and, '
        'for an unpinned loop, in lockstep (steps/s); 0: normal scheduler',
        0,
        98,
        group='realtime',
    ),
    _p(
        'loop_cpus',
        'auto',
        '',
        "both modes: CPUs of the loop processes ('auto': composed, the last CPU when there are "
        "two or more; per_node, no pinning; '': no pinning; or a list such as '1' or '2-3'); "
        'observers get the other CPUs',
        group='realtime',
    ),
    _p(
        'lock_memory',
        True,
        '',
        'realtime mode: mlockall the loop processes (no page faults in the tick)',
        group='realtime',
    ),
    _p(
        'observer_nice',
        0,
        '',
        'realtime mode: niceness added to the observer processes (monitor, recorder, '
        'rerun bridge)',
        0,
        19,
        group='realtime',
    ),
    _p(
        'keep_cpu_awake',
        True,
        '',
        'realtime mode, loop pinned to its CPUs: a SCHED_IDLE busy process on each, so that it '
        'never idles (an idle virtual CPU woke up to 11 ms late for a tick here); it pauses while '
        'the other CPUs are more than 75 % busy',
        group='realtime',
    ),
    _p(
        'observer_period',
        0.02,
        's',
        'monitor and recorder: take what arrived in batches this often (both clock modes; '
        '0: wake up for every message)',
        0.0,
        0.5,
        group='realtime',
    ),
    _p(
        'spin_ahead',
        0.0002,
        's',
        'realtime plant: wake this long before each deadline, then poll until it',
        0.0,
        0.01,
        group='realtime',
    ),
    # --- plant limits and start (docs/model.md section 1) ----------------------------------------
    _p(
        'initial_gap_offset',
        0.0005,
        'm',
        'initial gap minus nominal gap (the excitation of a run)',
        -0.009,
        0.009,
        group='plant',
    ),
    _p('plant_substeps', 10, '', 'RK4 sub-steps per control step', 1, 10000, group='plant'),
    _p(
        'contact_gap',
        0.002,
        'm',
        'gap at which the magnet touches the rail (skids); gap is clamped here',
        0.0,
        0.1,
        low_open=True,
        group='plant',
    ),
    _p(
        'stop_gap',
        0.03,
        'm',
        'gap of the lower mechanical stop; gap is clamped here',
        0.0,
        1.0,
        low_open=True,
        group='plant',
    ),
    _p(
        'voltage_limit',
        1000.0,
        'V',
        'amplifier saturation: |V| <= voltage_limit',
        0.0,
        1.0e5,
        low_open=True,
        group='plant',
    ),
    _p(
        'unipolar_current',
        True,
        '',
        'coil current cannot reverse (unipolar chopper)',
        group='plant',
    ),
    # --- scenario: speed profile and wind (aero node) -------------------------------------------
    _p(
        'speed_profile',
        'constant',
        '',
        'vehicle speed profile',
        choices=('constant', 'ramp', 'steps', 'csv'),
        group='scenario',
    ),
    _p(
        'speed_kmh',
        300.0,
        'km/h',
        'vehicle speed of the constant profile',
        0.0,
        10000.0,
        group='scenario',
    ),
    _p(
        'ramp_start_kmh',
        0.0,
        'km/h',
        'first speed of the ramp and steps profiles',
        0.0,
        10000.0,
        group='scenario',
    ),
    _p(
        'ramp_end_kmh',
        800.0,
        'km/h',
        'last speed of the ramp and steps profiles',
        0.0,
        10000.0,
        group='scenario',
    ),
    _p(
        'ramp_rate_kmh_s',
        10.0,
        'km/h/s',
        'acceleration of the ramp profile',
        0.0,
        10000.0,
        low_open=True,
        group='scenario',
    ),
    _p(
        'ramp_start_time',
        0.0,
        's',
        'time the ramp (or the first step) starts; speed held before',
        0.0,
        1.0e6,
        group='scenario',
    ),
    _p(
        'step_kmh',
        50.0,
        'km/h',
        'speed increment of the steps profile',
        0.0,
        10000.0,
        low_open=True,
        group='scenario',
    ),
    _p(
        'step_hold',
        10.0,
        's',
        'time each speed of the steps profile is held',
        0.0,
        1.0e6,
        low_open=True,
        group='scenario',
    ),
    _p(
        'speed_csv',
        '',
        '',
        'CSV file of time_s,speed_kmh rows for the csv profile (linear interpolation)',
        group='scenario',
    ),
    _p('gusts', False, '', 'add seeded Dryden turbulence to the head wind', group='scenario'),
    _p(
        'gust_intensity',
        1.0,
        'm/s',
        'rms longitudinal gust speed sigma_u',
        0.0,
        50.0,
        group='scenario',
    ),
    _p(
        'gust_length_scale',
        200.0,
        'm',
        'Dryden turbulence length scale L_u',
        1.0,
        1.0e5,
        group='scenario',
    ),
    _p(
        'seed',
        0,
        '',
        'seed of every random source of a run (gusts, sensor noise)',
        0,
        2**31 - 1,
        group='scenario',
    ),
    # --- sensor ---------------------------------------------------------------------------------
    _p(
        'sensor_mode',
        'ideal',
        '',
        'ideal: exact sampled values incl. gap rate, no latency; '
        'realistic: noise, bias, quantisation, latency, no gap rate',
        choices=('ideal', 'realistic'),
        group='sensor',
    ),
    _p(
        'sensor_latency',
        0.001,
        's',
        'measurement latency in realistic mode (whole steps in lockstep)',
        0.0,
        1.0,
        group='sensor',
    ),
    _p(
        'gap_noise_std',
        2.0e-6,
        'm',
        'gap sensor white-noise standard deviation',
        0.0,
        0.01,
        group='sensor',
    ),
    _p('gap_bias', 0.0, 'm', 'gap sensor bias', -0.01, 0.01, group='sensor'),
    _p(
        'gap_resolution',
        1.0e-6,
        'm',
        'gap sensor quantisation step (0: none)',
        0.0,
        0.01,
        group='sensor',
    ),
    _p(
        'accel_noise_std',
        0.005,
        'm/s^2',
        'accelerometer white-noise standard deviation',
        0.0,
        100.0,
        group='sensor',
    ),
    _p(
        'accel_resolution',
        0.001,
        'm/s^2',
        'accelerometer quantisation step (0: none)',
        0.0,
        10.0,
        group='sensor',
    ),
    _p(
        'current_noise_std',
        0.01,
        'A',
        'current sensor white-noise standard deviation',
        0.0,
        100.0,
        group='sensor',
    ),
    _p(
        'current_resolution',
        0.01,
        'A',
        'current sensor quantisation step (0: none)',
        0.0,
        10.0,
        group='sensor',
    ),
    # --- controller -----------------------------------------------------------------------------
    _p(
        'bias_mode',
        'feedforward',
        '',
        'how V0 is found: lift feed-forward V0 = R*I0(F_lift), or a slow '
        'integral on the gap error',
        choices=('feedforward', 'integral'),
        group='controller',
    ),
    _p(
        'integral_gain',
        100.0,
        'V/(m s)',
        'gain of the slow gap-error integral (bias_mode=integral)',
        0.0,
        1.0e7,
        group='controller',
    ),
    _p(
        'velocity_filter_cutoff',
        200.0,
        'Hz',
        'bandwidth of the gap-rate estimator used when the sensor ' 'gives no gap rate',
        0.1,
        1.0e5,
        group='controller',
    ),
    _p(
        'stale_timeout',
        0.05,
        's',
        'input age after which the controller holds its safe output',
        0.0,
        60.0,
        low_open=True,
        group='controller',
    ),
    _p(
        'latency_compensation',
        False,
        '',
        'realistic mode: predict gap, gap rate and acceleration over the '
        'sensor latency from the accelerometer (docs/logic.md)',
        group='controller',
    ),
    # --- monitor --------------------------------------------------------------------------------
    _p(
        'monitor_rate',
        10.0,
        'Hz',
        'rate of monitor estimates and diagnostics (at the multiples of 1/rate of the message '
        'stamps)',
        0.1,
        1000.0,
        group='monitor',
    ),
    _p(
        'warn_margin',
        0.10,
        '',
        'WARN when the speed margin to critical falls below this fraction',
        0.0,
        1.0,
        group='monitor',
    ),
    _p(
        'warn_real_part',
        -0.05,
        '1/s',
        'WARN when an estimated eigenvalue real part rises above this',
        -100.0,
        0.0,
        group='monitor',
    ),
    _p(
        'identification_window',
        8.0,
        's',
        'sliding window of the data-driven eigenvalue estimate',
        0.1,
        600.0,
        group='monitor',
    ),
    _p(
        'root_identification_window',
        4.0,
        's',
        'latest part of the window the data-driven real root (critical state B) is identified '
        'over (at most identification_window)',
        0.1,
        600.0,
        group='monitor',
    ),
    _p(
        'current_filter_tau',
        0.05,
        's',
        'time constant of the measured-current filter of the model-based ' 'estimate',
        0.0,
        60.0,
        group='monitor',
    ),
    _p(
        'monitor_estimate_lift',
        False,
        '',
        'monitor: estimate the lift coefficient from measured lift vs '
        '(U+v)^2 instead of using lift_coefficient',
        group='monitor',
    ),
    _p(
        'monitor_stale_timeout',
        0.5,
        's',
        'monitor: input age (wall clock) after which the inputs status is ERROR',
        0.0,
        600.0,
        low_open=True,
        group='monitor',
    ),
    _p(
        'monitor_persistence',
        3,
        '',
        'monitor: consecutive updates a flag condition must hold to raise or ' 'clear a level',
        1,
        1000,
        group='monitor',
    ),
    _p(
        'monitor_model',
        'loop',
        '',
        "monitor's model of the loop: loop = the loop that runs (control rate, command delay, "
        'sensor latency, gap-rate estimator, integral; control.LoopModel); sampled = only rate '
        'and command delay (docs/model.md section 7), as for hardware whose extra lags are '
        'unknown',
        choices=('sampled', 'loop'),
        group='monitor',
    ),
    # --- recorder (docs/recording.md); it records the run's 'seed' too ---------------------------
    _p(
        'output_path',
        '',
        '',
        'recorder: MCAP file to write (parent folders are created); required',
        group='recorder',
    ),
    _p(
        'params_file',
        '',
        '',
        "recorder: the run's parameter YAML, embedded in the maglev_run metadata record",
        group='recorder',
    ),
    _p('scenario', '', '', 'recorder: scenario name or file of the run', group='recorder'),
    _p(
        'run_info',
        '{}',
        '',
        'recorder: JSON object of extra strings for the maglev_run metadata record',
        group='recorder',
    ),
    _p(
        'compression',
        'zstd',
        '',
        'recorder: chunk compression',
        choices=('zstd', 'lz4', 'none'),
        group='recorder',
    ),
    _p(
        'chunk_duration',
        0.5,
        's',
        'recorder: max time of data in one chunk (bounds the loss on SIGKILL)',
        0.01,
        1.0,
        group='recorder',
    ),
    _p(
        'discovery_period',
        0.5,
        's',
        'recorder: time between looks for new /maglev/* topics',
        0.05,
        60.0,
        group='recorder',
    ),
    _p(
        'executor',
        'lean',
        '',
        'recorder: lean (the testbed dispatch loop, in batches of observer_period, with '
        'message info), events (rclpy EventsExecutor) or single (SingleThreadedExecutor)',
        choices=('lean', 'events', 'single'),
        group='recorder',
    ),
    _p(
        'drain_idle',
        0.3,
        's',
        'recorder: on SIGINT/SIGTERM, keep recording until no message came for this long',
        0.0,
        10.0,
        group='recorder',
    ),
    _p(
        'drain_timeout',
        3.0,
        's',
        'recorder: on SIGINT/SIGTERM, stop draining after this long in any case',
        0.0,
        60.0,
        group='recorder',
    ),
    _p(
        'report_period',
        0.0,
        's',
        'recorder: time between progress lines (0: only the final one)',
        0.0,
        3600.0,
        group='recorder',
    ),
)

SCHEMA: dict[str, Param] = {p.name: p for p in _PARAMS}
"""All parameters, by name, in declaration order."""

PHYSICS_KEYS: tuple[str, ...] = (
    'mass',
    'gravity',
    'turns',
    'pole_area',
    'resistance',
    'nominal_gap',
    'vacuum_permeability',
    'air_density',
    'reference_area',
    'wind_speed',
    'lift_coefficient',
    'kp',
    'kd',
    'ka',
    'control_rate',
    'control_delay_steps',
)
"""Keys the analysis core needs (model, gains, loop rate and delay)."""


def names(group: str | None = None) -> list[str]:
    """Parameter names, optionally only those of one group."""
    return [n for n, p in SCHEMA.items() if group is None or p.group == group]


def defaults(keys: Iterable[str] | None = None) -> dict[str, Any]:
    """Return the default values (of ``keys``, or of every parameter)."""
    keys = SCHEMA.keys() if keys is None else keys
    return {k: SCHEMA[k].default for k in keys}


def _unknown(key: str) -> ConfigError:
    import difflib

    close = difflib.get_close_matches(key, SCHEMA.keys(), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ''
    return ConfigError(f"unknown parameter '{key}'{hint}; known parameters: {', '.join(SCHEMA)}")


def validate_value(key: str, value: Any) -> Any:
    """
    Check and coerce one value against the schema.

    Parameters
    ----------
    key : str
        Parameter name.
    value : Any
        Value as given (YAML scalar, string from the command line, ROS parameter value).

    Returns
    -------
    bool, int, float or str
        The value converted to the parameter's type.

    Raises
    ------
    ConfigError
        Unknown key, wrong type, not finite, or out of range; the message names key, value and
        the allowed range.

    """
    p = SCHEMA.get(key)
    if p is None:
        raise _unknown(key)
    bad = ConfigError(f"invalid value for '{key}': {value!r}; allowed: {p.allowed()}")
    if p.kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in (
            'true',
            'false',
            '1',
            '0',
            'yes',
            'no',
            'on',
            'off',
        ):
            return value.strip().lower() in ('true', '1', 'yes', 'on')
        raise bad
    if p.kind is str:
        if not isinstance(value, str) or (p.choices and value not in p.choices):
            raise bad
        if key == 'loop_cpus':
            from maglev_ros.testbed.realtime import parse_cpus

            try:
                parse_cpus(value)
            except ValueError as exc:
                cpus = sorted(os.sched_getaffinity(0))
                raise ConfigError(
                    f"invalid value for 'loop_cpus': {value!r} ({exc}); allowed: '' (no pinning), "
                    f"'auto', or a list of this machine's CPUs {cpus} such as '1' or '0-1'"
                ) from None
        return value
    # numbers: accept ints, floats, numpy scalars and numeric strings, never bools
    if isinstance(value, bool):
        raise bad
    try:
        number = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise bad from None
    if not math.isfinite(number):
        raise bad
    if p.kind is int:
        if number != int(number):
            raise bad
        number = int(number)
    if p.low is not None and (number < p.low or (p.low_open and number == p.low)):
        raise bad
    if p.high is not None and (number > p.high or (p.high_open and number == p.high)):
        raise bad
    return number


def validate(values: Mapping[str, Any]) -> dict[str, Any]:
    """Validate every entry of ``values`` (see :func:`validate_value`)."""
    return {k: validate_value(k, v) for k, v in values.items()}


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse one ``NAME=VALUE`` command-line override and validate it."""
    key, sep, value = text.partition('=')
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"invalid --set '{text}': expected NAME=VALUE, e.g. kp=20000")
    return key, validate_value(key, value.strip())


def load_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """
    Read a ROS-format parameter file and return its validated flat parameters.

    Accepts ``/**:`` or ``/<node_name>:`` sections with ``ros__parameters``; the sections are
    merged in file order (the testbed uses one flat namespace of parameter names).

    Raises
    ------
    ConfigError
        Missing file, YAML syntax error, wrong layout, unknown key or invalid value.

    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file '{path}' not found") from None
    except OSError as exc:
        raise ConfigError(f"config file '{path}' cannot be read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file '{path}' is not a text (UTF-8) file") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ConfigError(
            f"config file '{path}' is not valid YAML{where}: {getattr(exc, 'problem', exc)}"
        ) from None
    layout = (
        f"config file '{path}' must be a ROS parameter file: "
        "'/**:' (or '/node_name:') then 'ros__parameters:' then NAME: VALUE entries"
    )
    if not isinstance(doc, dict) or not doc:
        raise ConfigError(layout)
    merged: dict[str, Any] = {}
    for section, body in doc.items():
        if (
            not isinstance(body, dict)
            or set(body) != {'ros__parameters'}
            or not isinstance(body['ros__parameters'], dict)
        ):
            raise ConfigError(layout + f" (section '{section}' is not)")
        for key, value in body['ros__parameters'].items():
            if key == 'use_sim_time':  # standard ROS parameter, handled by rclpy itself
                continue
            try:
                merged[str(key)] = validate_value(str(key), value)
            except ConfigError as exc:
                raise ConfigError(f'{path}: {exc}') from None
    return merged


def config_dir() -> Path:
    """
    Directory holding the shipped ``msg_config`` YAML files.

    Looks in ``$MAGLEV_CONFIG_DIR``, the source checkout (editable install), the ament share
    directory (colcon install) and ``<prefix>/share/maglev_ros`` (pip install), in that order.
    """
    env = os.environ.get('MAGLEV_CONFIG_DIR')
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parent.parent / 'msg_config')
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory('maglev_ros')) / 'msg_config')
    except Exception:  # not an ament environment, or the package is not indexed
        pass
    candidates.append(Path(sys.prefix) / 'share' / 'maglev_ros' / 'msg_config')
    for c in candidates:
        if (c / 'params.yaml').is_file():
            return c
    raise ConfigError('cannot find the msg_config directory (set MAGLEV_CONFIG_DIR)')


def resolve_config_path(name: str | os.PathLike) -> Path:
    """Return a path as given, or else a file of that name in :func:`config_dir`."""
    path = Path(name)
    if path.exists() or path.is_absolute() or len(path.parts) > 1:
        return path
    shipped = config_dir() / path
    if shipped.exists():
        return shipped
    if shipped.with_suffix('.yaml').exists():
        return shipped.with_suffix('.yaml')
    return path


def load_config(
    config: str | os.PathLike | None = None,
    scenario: str | os.PathLike | None = None,
    overrides: Iterable[str] | Mapping[str, Any] = (),
    keys: Iterable[str] | None = None,
) -> dict[str, Any]:
    """
    Layer defaults, the shipped ``params.yaml`` (or ``config``), a scenario and overrides.

    Parameters
    ----------
    config : path, optional
        Parameter file; default ``msg_config/params.yaml``.
    scenario : path or name, optional
        Scenario file (a name is looked up in ``msg_config/``).
    overrides : iterable of ``'NAME=VALUE'`` or mapping
        Command-line style overrides, applied last.
    keys : iterable of str, optional
        Restrict the result to these keys.

    Returns
    -------
    dict
        Validated parameters, every schema key present.

    """
    values = defaults()
    values.update(
        load_yaml(resolve_config_path(config) if config else config_dir() / 'params.yaml')
    )
    if scenario:
        values.update(load_yaml(resolve_config_path(scenario)))
    if isinstance(overrides, Mapping):
        values.update(validate(overrides))
    else:
        for text in overrides:
            k, v = parse_assignment(text)
            values[k] = v
    if keys is not None:
        return {k: values[k] for k in keys}
    return values


def dump_ros_yaml(values: Mapping[str, Any], node: str = '/**') -> str:
    """Render parameters as a ROS parameter file (for ``--params-file``)."""
    return yaml.safe_dump({node: {'ros__parameters': dict(values)}}, sort_keys=False)


DISPATCH_ENV = 'MAGLEV_DISPATCH'
"""Environment variable of the node processes' dispatch loop (``_common.make_dispatch_loop``):
``auto`` (or unset: LeanLoop where the installed rclpy has what it needs, else the standard
executor) or ``executor`` (the standard executor, always). Not a parameter: it is the same for
every node process of a run, which inherit it from ``maglev run``."""

DISPATCH_MODES = ('auto', 'executor')


def dispatch_mode(environ: Mapping[str, str] | None = None) -> str:
    """``MAGLEV_DISPATCH`` of this process (``auto`` when unset); ConfigError for another value."""
    raw = (os.environ if environ is None else environ).get(DISPATCH_ENV, '')
    mode = raw.strip().lower() or 'auto'
    if mode not in DISPATCH_MODES:
        raise ConfigError(
            f'invalid value for {DISPATCH_ENV!r} (environment): {raw!r}; '
            f"allowed: {', '.join(DISPATCH_MODES)}"
        )
    return mode
