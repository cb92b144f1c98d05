"""
Declare node parameters from :data:`maglev_ros.params.SCHEMA` and validate changes.

Every node calls :func:`declare` with the schema keys it uses. Each parameter gets a
``ParameterDescriptor`` with the schema's description and unit, an integer or floating-point
range from the schema's ``low``/``high`` (open bounds are declared closed: ROS ranges are
inclusive; the schema check in the set-parameters callback still rejects the open end), and
``read_only`` for the parameters that are unsafe to change during a run (loop rate, clock mode,
the plant model, seeds, file paths). :func:`read` returns the validated values as a plain dict;
the callback installed by :func:`declare` rejects an invalid change with the schema's one-line
``ConfigError`` text.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Iterable

from maglev_ros import params
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)

__all__ = ['READ_ONLY', 'descriptor', 'declare', 'read', 'validate_change']

READ_ONLY = frozenset(
    {
        'control_rate',
        'control_delay_steps',
        'clock_mode',
        'duration',
        'plant_substeps',
        'seed',
        'sensor_mode',
        'sensor_latency',
        'speed_profile',
        'speed_csv',
        'gusts',
        'summary_path',
        'state_log_path',
        'wait_for_nodes',
        'initial_gap_offset',
        'mass',
        'gravity',
        'turns',
        'pole_area',
        'resistance',
        'nominal_gap',
        'vacuum_permeability',
        'bias_mode',
        # the recorder reads these once, when it opens the file (drain_* are read at the end)
        'output_path',
        'params_file',
        'scenario',
        'run_info',
        'compression',
        'chunk_duration',
        'discovery_period',
        'executor',
        'report_period',
    }
)
"""Parameters that cannot change mid-run: the loop's timing, the model, random streams, files."""

_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


def descriptor(name: str) -> ParameterDescriptor:
    """``ParameterDescriptor`` of a schema parameter (description with unit, range, read-only)."""
    p = params.SCHEMA[name]
    unit = f' [{p.unit}]' if p.unit else ''
    extra = f' ({p.allowed()})' if p.choices else ''
    d = ParameterDescriptor(
        name=name,
        type=_TYPES[p.kind],
        description=p.description + unit + extra,
        additional_constraints=p.allowed(),
        read_only=name in READ_ONLY,
    )
    if p.kind is float and (p.low is not None or p.high is not None):
        d.floating_point_range = [
            FloatingPointRange(
                from_value=float(p.low) if p.low is not None else -math.inf,
                to_value=float(p.high) if p.high is not None else math.inf,
                step=0.0,
            )
        ]
    elif p.kind is int and (p.low is not None or p.high is not None):
        d.integer_range = [
            IntegerRange(
                from_value=int(p.low) if p.low is not None else -(2**63),
                to_value=int(p.high) if p.high is not None else 2**63 - 1,
                step=1,
            )
        ]
    return d


def validate_change(parameters: Iterable[Any], keys: Iterable[str]) -> SetParametersResult:
    """
    Validate ``rclpy.parameter.Parameter`` changes against the schema.

    Returns ``SetParametersResult(successful=False, reason=<ConfigError text>)`` on the first bad
    value; parameters outside ``keys`` (``use_sim_time`` ...) are left to rclpy.
    """
    keys = set(keys)
    for prm in parameters:
        if prm.name not in keys:
            continue
        try:
            params.validate_value(prm.name, prm.value)
        except params.ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
    return SetParametersResult(successful=True)


def declare(
    node: Any, keys: Iterable[str], on_change: Callable[[dict[str, Any]], None] | None = None
) -> dict[str, Any]:
    """
    Declare ``keys`` on ``node`` with schema defaults and descriptors; return the validated values.

    Parameters
    ----------
    node : rclpy.node.Node
        The node to declare the parameters on.
    keys : iterable of str
        Schema names.
    on_change : callable, optional
        Called with ``{name: value}`` of an accepted change (after validation).

    Raises
    ------
    ConfigError
        A value given on the command line or in the params file is invalid.

    """
    keys = list(keys)
    for k in keys:
        p = params.SCHEMA[k]
        default = float(p.default) if p.kind is float else p.default
        d = descriptor(k)
        if p.kind is float:
            d.dynamic_typing = (
                True  # accept ``mass: 21000`` (an integer in YAML); read() coerces and checks
            )
        try:
            node.declare_parameter(k, default, d)
        except Exception as exc:  # rclpy's ParameterException family: wrong type or out of range
            raise params.ConfigError(f"parameter '{k}': {exc}; allowed: {p.allowed()}") from None

    def callback(parameters):
        result = validate_change(parameters, keys)
        if result.successful and on_change is not None:
            on_change(
                {
                    prm.name: params.validate_value(prm.name, prm.value)
                    for prm in parameters
                    if prm.name in keys
                }
            )
        return result

    values = read(node, keys)
    node.add_on_set_parameters_callback(callback)
    return values


def read(node: Any, keys: Iterable[str]) -> dict[str, Any]:
    """Return the current values of ``keys`` on ``node``, validated (``ConfigError`` if bad)."""
    out = {}
    for k in keys:
        value = node.get_parameter(k).value
        if (
            params.SCHEMA[k].kind is float
            and isinstance(value, int)
            and not isinstance(value, bool)
        ):
            value = float(value)
        out[k] = params.validate_value(k, value)
    return out
