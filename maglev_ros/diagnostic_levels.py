"""
The diagnostic levels of every status the testbed publishes, as ints (no rclpy import).

The values are those of ``diagnostic_msgs/DiagnosticStatus`` (OK 0, WARN 1, ERROR 2), so the
pure layers (monitor, flags, reports) and the nodes share one definition; the message field is a
byte on Jazzy, and :func:`maglev_ros.ros.nodes._common.diagnostic_level` is the one conversion.
"""

from __future__ import annotations

__all__ = ['OK', 'WARN', 'ERROR', 'LEVEL_NAMES']

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = ('OK', 'WARN', 'ERROR')
"""Name of each level, indexed by the level."""
