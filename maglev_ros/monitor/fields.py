"""
Channel names of the monitor's JointState topics (no imports beyond the standard library).

``MONITOR_EIGENVALUES`` and ``MONITOR_MARGINS`` (see :mod:`maglev_ros.io.topics`) are
``sensor_msgs/JointState`` messages whose ``name[i]`` labels ``position[i]``. Values are SI
(1/s, m/s, A); NaN means "not available" (no estimate yet, or a critical speed never reached).
"""

from __future__ import annotations

__all__ = [
    'MONITOR_EIGENVALUE_FIELDS',
    'MONITOR_MARGIN_FIELDS',
    'CRITICAL_SPEED_STATUS',
    'INPUTS_STATUS',
    'KIND_CODES',
]

MONITOR_EIGENVALUE_FIELDS = (
    # model-based, the sampled loop that runs (s-plane equivalents ln(mu)*control_rate), 1/s
    'model_pair_real',
    'model_pair_imag',
    'model_real_root',
    'model_spectral_radius',
    # model-based, continuous loop of the study (reference), 1/s
    'model_continuous_pair_real',
    'model_continuous_pair_imag',
    'model_continuous_real_root',
    # operating current used by the model (filtered measured current), A
    'model_current',
    # data-driven (ARMAX on the measured gap with the measured lift as input), 1/s; damping ratio
    'data_pair_real',
    'data_pair_real_std',
    'data_pair_imag',
    'data_pair_imag_std',
    'data_pair_damping',
    'data_real_root',
    'data_real_root_std',
    # 1 when the data-driven estimate is valid, else 0
    'data_valid',
)
"""Channels of ``/maglev/monitor/eigenvalues``."""

MONITOR_MARGIN_FIELDS = (
    'speed',  # m/s, measured vehicle speed
    'critical_speed_A',
    'critical_speed_B',  # m/s, sampled loop (rate + delay), NaN if never reached
    'continuous_critical_speed_A',
    'continuous_critical_speed_B',  # m/s, the study's closed form
    'speed_margin',
    'speed_margin_fraction',  # m/s and fraction, to the nearest sampled critical speed
    'continuous_speed_margin',
    'continuous_speed_margin_fraction',
    'hopf_margin',
    'static_margin',  # Routh-Hurwitz a1*a2 - a3 (1/s^3) and a3, continuous
    'lift_coefficient',  # used by the model (given, or least-squares estimate)
    'data_critical_speed',
    'data_critical_speed_low',
    'data_critical_speed_high',  # m/s, from data
    'data_critical_kind',  # KIND_CODES
    'level',  # 0 OK, 1 WARN, 2 ERROR (the critical_speed status)
    'loop_delay_steps',  # sample -> command delay of the modelled loop, steps
    # (measured by the plant: /maglev/plant/timing)
)
"""Channels of ``/maglev/monitor/margins``."""

CRITICAL_SPEED_STATUS = 'maglev monitor: critical_speed'
"""``DiagnosticStatus.name`` of the critical-speed flag."""

INPUTS_STATUS = 'maglev monitor: inputs'
"""``DiagnosticStatus.name`` of the input-health flag (stale / invalid inputs)."""

KIND_CODES = {None: 0.0, 'A': 1.0, 'B': 2.0}
"""Numeric code of a critical-state kind in ``data_critical_kind``."""
