"""
4. Flags: OK/WARN/ERROR of the critical-speed status and its one-line message (no rclpy import).

:class:`FlagLogic` raises a level only after ``persistence`` consecutive updates ask for it and
lowers it only after as many updates no longer do, with a hysteresis band;
:func:`critical_message` is the status's human one-liner. :class:`Status` is shared with the
input health (:mod:`maglev_ros.monitor.health`); the levels are those of
:mod:`maglev_ros.diagnostic_levels`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from maglev_ros.diagnostic_levels import ERROR, OK, WARN
from maglev_ros.monitor.identification import DataEstimate
from maglev_ros.monitor.model_estimate import ModelEstimate
from maglev_ros.monitor.prediction import Prediction
from maglev_ros.params import KMH

__all__ = ['Status', 'FlagLogic', 'critical_message']


class Status(NamedTuple):
    """A diagnostic status: level (OK/WARN/ERROR), one-line message, key/values (strings)."""

    name: str
    level: int
    message: str
    values: dict


class FlagLogic:
    """
    OK/WARN/ERROR of the critical-speed status, robust to noise.

    Conditions (each update):

    - ERROR asked when the measured speed is at or past the nearest sampled critical speed
      (margin <= 0), or a data-driven real part (pair or real root) is in the right half plane
      with confidence: ``Re - 2*std > 0``.
    - WARN asked when the margin is below ``warn_margin``, or a data-driven real part exceeds
      ``warn_real_part``: the latest window's with confidence (``Re - 2*std``), or the trend fit
      over the recent windows evaluated at the present speed (:class:`Prediction.real_now`, with
      ``std < max_std``; it pools windows, which a single noisy window estimate cannot).

    A level is raised after ``persistence`` consecutive updates ask for it (or more), and lowered
    only after ``persistence`` consecutive updates ask for less with a hysteresis band: margin
    above ``warn_margin + hysteresis_margin`` and real parts below
    ``warn_real_part - hysteresis_real``.
    """

    def __init__(
        self,
        warn_margin: float = 0.10,
        warn_real_part: float = -0.05,
        persistence: int = 3,
        hysteresis_margin: float = 0.01,
        hysteresis_real: float = 0.01,
        max_std: float = 0.1,
    ):
        self.set_thresholds(warn_margin, warn_real_part, persistence)
        self.hm, self.hr, self.max_std = hysteresis_margin, hysteresis_real, max_std
        self.level = OK
        self._up = 0
        self._down = 0
        self.first = {WARN: None, ERROR: None}  # (stamp, speed) when first raised
        self.reasons: list[str] = []

    def set_thresholds(self, warn_margin: float, warn_real_part: float, persistence: int) -> None:
        """
        Change the WARN thresholds and the persistence; the present level and counts stay.

        Parameters
        ----------
        warn_margin : float
            Speed-margin fraction below which WARN is asked.
        warn_real_part : float, 1/s
            Data-driven real part above which WARN is asked.
        persistence : int
            Consecutive updates needed to raise or lower a level (at least 1).

        """
        self.warn_margin, self.warn_real_part = warn_margin, warn_real_part
        self.persistence = max(1, int(persistence))

    def _asked(
        self,
        model: ModelEstimate | None,
        data: DataEstimate | None,
        relaxed: bool,
        pred: Prediction | None = None,
    ) -> tuple[int, list[str]]:
        wm = self.warn_margin + (self.hm if relaxed else 0.0)
        wr = self.warn_real_part - (self.hr if relaxed else 0.0)
        level, why = OK, []
        if model is not None and model.nearest_kind is not None:
            if model.speed_margin <= 0.0:
                level = ERROR
                why.append(f'past critical speed {model.nearest_kind} (model)')
            elif model.speed_margin_fraction < wm:
                level = max(level, WARN)
                why.append(
                    f'margin to critical speed {model.nearest_kind} below '
                    f'{100 * self.warn_margin:g} % (model)'
                )
        if data is not None and data.valid:
            for label, re, sd in (
                ('pair', data.pair.real, data.pair_real_std),
                ('real root', data.real_root, data.real_root_std),
            ):
                if not (math.isfinite(re) and math.isfinite(sd)):
                    continue
                if re - 2.0 * sd > 0.0:
                    level = ERROR
                    why.append(f'identified {label} in the right half plane (Re {re:+.3f} 1/s)')
                elif re - 2.0 * sd > wr:
                    level = max(level, WARN)
                    why.append(
                        f'identified {label} real part {re:+.3f} 1/s above '
                        f'{self.warn_real_part:g}'
                    )
        if (
            pred is not None
            and math.isfinite(pred.real_now)
            and pred.real_now_std < self.max_std
            and pred.real_now > wr
        ):
            level = max(level, WARN)
            why.append(
                f'trend of identified real part {pred.real_now:+.3f} 1/s at this speed '
                f'above {self.warn_real_part:g}'
            )
        return level, why

    def update(
        self,
        model: ModelEstimate | None,
        data: DataEstimate | None,
        stamp: float = math.nan,
        speed: float = math.nan,
        pred: Prediction | None = None,
    ) -> int:
        """Feed one update; returns the (persistent) level."""
        asked, why = self._asked(model, data, False, pred)
        if asked > self.level:
            self._up += 1
            self._down = 0
            if self._up >= self.persistence:
                self.level = asked
                self._up = 0
        else:
            self._up = 0
            relaxed, _ = self._asked(model, data, True, pred)
            if relaxed < self.level:
                self._down += 1
                if self._down >= self.persistence:
                    self.level = relaxed
                    self._down = 0
            else:
                self._down = 0
        for lv in (WARN, ERROR):
            if self.level >= lv and self.first[lv] is None:
                self.first[lv] = (stamp, speed)
        self.reasons = why
        return self.level


def critical_message(
    level: int,
    speed: float,
    model: ModelEstimate | None,
    pred: Prediction,
    reasons: list[str],
    loop_delay_steps: float | None = None,
) -> str:
    """
    Human one-liner for the flag.

    E.g. ``approaching critical speed A: 38 km/h (5.2 %) to go (loop delay 1.00 steps)``; the delay
    (measured, sample to command acting) is that of the modelled loop.
    """
    data_driven = bool(reasons) and all('identified' in r for r in reasons)
    if model is not None and model.nearest_kind is not None:
        k = model.nearest_kind
        vc = model.critical_speeds[k]
        if model.speed_margin <= 0:
            head = (
                f'past critical speed {k} ({vc * KMH:.1f} km/h) by '
                f'{-model.speed_margin * KMH:.1f} km/h'
            )
        elif level >= WARN and data_driven:
            # the data see the loop closer to instability than the model does (unmodelled lag?)
            head = (
                f'approaching instability (data-driven); model: critical speed {k} '
                f'{model.speed_margin * KMH:.0f} km/h '
                f'({100 * model.speed_margin_fraction:.1f} %) to go'
            )
        else:
            verb = 'approaching' if level >= WARN else 'OK,'
            head = (
                f'{verb} critical speed {k}: {model.speed_margin * KMH:.0f} km/h '
                f'({100 * model.speed_margin_fraction:.1f} %) to go'
            )
    elif model is not None:
        head = 'no critical speed ahead (model)'
    else:
        head = 'no model estimate yet'
    if loop_delay_steps is not None and model is not None:
        head += f' (loop delay {loop_delay_steps:.2f} steps)'
    if pred.kind is not None:
        head += f'; data predict {pred.kind} at {pred.speed * KMH:.0f} km/h'
    if level >= WARN and reasons:
        head += ' [' + '; '.join(reasons) + ']'
    return head
