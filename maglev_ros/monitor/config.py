"""
The monitor's configuration (no rclpy import).

:class:`MonitorConfig` holds everything the estimators, the flag logic and the input health need,
in SI units; :meth:`MonitorConfig.from_mapping` builds it from a validated parameter mapping.
:data:`RUNTIME_FIELDS` are the fields a running monitor takes over without restarting its
estimates (:meth:`maglev_ros.monitor.monitor.Monitor.reconfigure`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from maglev_ros.model.physics import MaglevParams

__all__ = ['MonitorConfig', 'RUNTIME_FIELDS']

RUNTIME_FIELDS = ('warn_margin', 'warn_real_part', 'persistence', 'stale_timeout')
"""Thresholds a running monitor can change (the flag logic's, the input health's); no estimate
uses them."""


@dataclass(frozen=True)
class MonitorConfig:
    """
    Everything the monitor needs, SI units.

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
        WARN when the speed margin to the nearest (sampled) critical speed falls below this
        fraction.
    warn_real_part : float, 1/s
        WARN when the data-driven real part of the pair or the real root rises above this.
    identification_window : float, s
    root_identification_window : float, s
        The real root is identified over the window's latest part of this length
        (:class:`~maglev_ros.monitor.identification.DataDrivenEstimator`, ``root_window``).
    current_filter_tau : float, s
    stale_timeout : float, s
        Input age beyond which the inputs status goes to ERROR.
    persistence : int
        Consecutive updates a condition must hold to raise (or clear) a level.
    loop_model : control.LoopModel, optional
        ``monitor_model = loop``: the model-based estimate uses this full loop (sensor latency,
        gap-rate estimator, integral) instead of the sampled loop of rate and delay only.
    realtime : bool
        ``clock_mode = realtime``: a command acts at the earliest in the step after its sample
        (see :attr:`designed_delay_steps`).

    """

    params: MaglevParams = field(default_factory=MaglevParams)
    estimate_lift_coefficient: bool = False
    control_rate: float = 1000.0
    control_delay_steps: int = 0
    monitor_rate: float = 10.0
    warn_margin: float = 0.10
    warn_real_part: float = -0.05
    identification_window: float = 8.0
    root_identification_window: float = 4.0
    current_filter_tau: float = 0.05
    stale_timeout: float = 0.5
    persistence: int = 3
    loop_model: Any = None
    realtime: bool = False

    @property
    def designed_delay_steps(self) -> int:
        """
        Return the loop's delay before one is measured.

        ``control_delay_steps`` (+1 in realtime, where a command acts at the earliest in the step
        after its sample).
        """
        return self.control_delay_steps + (1 if self.realtime else 0)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> 'MonitorConfig':
        """From a validated parameter mapping (``params.load_config``); unrelated keys ignored."""
        p = MaglevParams.from_mapping(values)
        keys = {
            'control_rate',
            'monitor_rate',
            'warn_margin',
            'warn_real_part',
            'identification_window',
            'root_identification_window',
            'current_filter_tau',
        }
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
