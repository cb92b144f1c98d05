"""
Input health: counts and ages of the monitor's inputs, and their status (no rclpy import).

:meth:`InputHealth.status` only reads: any number of callers (the monitor's update, the node's
watchdog, a test) may ask for it. The "invalid since the last report" count is cleared by
:meth:`InputHealth.mark_reported`, which the monitor calls once per update
(:meth:`InputHealth.report` is the two together).
"""

from __future__ import annotations

import math

from maglev_ros.diagnostic_levels import ERROR, OK
from maglev_ros.monitor.fields import INPUTS_STATUS
from maglev_ros.monitor.flags import Status

__all__ = ['InputHealth', 'SENSOR', 'COMMAND', 'AERO']

SENSOR, COMMAND, AERO = 'sensor', 'command', 'aero'
"""The monitor's input names (sensor measurement, controller command, aero state)."""


class InputHealth:
    """
    Counts and ages of the monitor's inputs; ERROR when one is stale, missing or invalid.

    Parameters
    ----------
    topics : iterable of str
        Required input names.
    stale_timeout : float, s

    """

    def __init__(self, topics, stale_timeout: float = 0.5):
        self.stale_timeout = stale_timeout
        self.last = dict.fromkeys(topics)
        self.received = dict.fromkeys(topics, 0)
        self.invalid = dict.fromkeys(topics, 0)
        self._invalid_since_report = dict.fromkeys(topics, 0)

    def seen(self, topic: str, now: float, valid: bool = True) -> None:
        """Record a message (``now``: s of the node clock); invalid ones are counted, not aged."""
        self.received[topic] = self.received.get(topic, 0) + 1
        if valid:
            self.last[topic] = now
        else:
            self.invalid[topic] = self.invalid.get(topic, 0) + 1
            self._invalid_since_report[topic] = self._invalid_since_report.get(topic, 0) + 1

    def seen_many(self, topic: str, now: float, received: int, invalid: int) -> None:
        """
        Record ``received`` messages of ``topic`` at once, ``invalid`` of them invalid.

        As many :meth:`seen` calls; the input's age restarts at ``now`` when any was valid.
        """
        self.received[topic] = self.received.get(topic, 0) + int(received)
        self.invalid[topic] = self.invalid.get(topic, 0) + int(invalid)
        self._invalid_since_report[topic] = self._invalid_since_report.get(topic, 0) + int(invalid)
        if received > invalid:
            self.last[topic] = now

    @property
    def invalid_since_report(self) -> dict[str, int]:
        """Invalid messages per input since the last :meth:`mark_reported` (a copy)."""
        return dict(self._invalid_since_report)

    def status(self, now: float) -> Status:
        """
        Status at ``now`` (reads only).

        ERROR if any input is missing, stale or had invalid values since the last report.
        """
        problems = []
        values = {}
        for t, last in self.last.items():
            age = math.inf if last is None else now - last
            values[f'{t} received'] = str(self.received[t])
            values[f'{t} invalid'] = str(self.invalid[t])
            values[f'{t} age_s'] = 'never' if last is None else f'{age:.3f}'
            if last is None:
                problems.append(f'no valid data on {t}')
            elif age > self.stale_timeout:
                problems.append(f'{t} stale ({age:.2f} s)')
            if self._invalid_since_report[t]:
                n_invalid = self._invalid_since_report[t]
                problems.append(f'{n_invalid} invalid (NaN/inf) messages on {t}')
        level = ERROR if problems else OK
        message = '; '.join(problems) if problems else 'all inputs fresh and valid'
        return Status(INPUTS_STATUS, level, message, values)

    def mark_reported(self) -> None:
        """Mark the status reported: invalid messages from now on count for the next one."""
        for t in self._invalid_since_report:
            self._invalid_since_report[t] = 0

    def report(self, now: float) -> Status:
        """Return the report status at ``now``, then :meth:`mark_reported` (once per update)."""
        status = self.status(now)
        self.mark_reported()
        return status
