"""
Named QoS profiles of the testbed (the one place where QoS is chosen).

* :data:`LOCKSTEP` -- every topic of the per-step handshake (plant state, aero state, sensor
  measurement, controller command): RELIABLE, KEEP_LAST, depth 5000 (5 s at 1 kHz), VOLATILE.
  Reliable so that lockstep never loses a step; deep so that a slow subscriber (recorder,
  monitor, a user's tool) that falls behind by seconds still gets every message. The publisher
  keeps the same depth, so reliable retransmission can reach a lagging reader.
* :data:`CLOCK` -- ``/clock``. rosgraph convention: KEEP_LAST, VOLATILE; published RELIABLE so
  that both the handshake subscriber (aero node, :data:`CLOCK_HANDSHAKE`) and the standard
  best-effort depth-1 ``TimeSource`` subscription of every ``use_sim_time`` node match it.
* :data:`DIAGNOSTICS` -- ``/diagnostics``: RELIABLE, depth 100, VOLATILE (as diagnostic_updater).
* :data:`LATCHED` -- one-off information topics: RELIABLE, TRANSIENT_LOCAL, depth 1.

This module imports rclpy's QoS types only (no node), so the recorder and tools can use
:func:`qos_for_topic` to subscribe with the profile each topic is published with.
"""

from __future__ import annotations

from maglev_ros.io import topics as T
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    'LOCKSTEP_DEPTH',
    'LOCKSTEP',
    'CLOCK',
    'CLOCK_HANDSHAKE',
    'DIAGNOSTICS',
    'LATCHED',
    'MONITOR',
    'TOPIC_QOS',
    'qos_for_topic',
    'recorder_qos',
    'describe',
]

LOCKSTEP_DEPTH = 5000
"""Messages kept per lockstep topic (5 s at 1 kHz)."""

LOCKSTEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOCKSTEP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Per-step handshake topics: nothing may be lost, at any subscriber."""

CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOCKSTEP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""``/clock`` as published by the plant (matches reliable and best-effort subscribers)."""

CLOCK_HANDSHAKE = CLOCK
"""``/clock`` as subscribed by a node that answers every tick (aero): every tick counts."""

DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""``/diagnostics``."""

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Latched information topics (last value delivered to late joiners)."""

MONITOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Monitor outputs (eigenvalues, margins) at ~10 Hz."""

TOPIC_QOS: dict[str, QoSProfile] = {
    T.CLOCK: CLOCK,
    T.PLANT_STATE: LOCKSTEP,
    T.AERO_STATE: LOCKSTEP,
    T.SENSOR_MEASUREMENT: LOCKSTEP,
    T.CONTROLLER_COMMAND: LOCKSTEP,
    T.DIAGNOSTICS: DIAGNOSTICS,
    T.MONITOR_EIGENVALUES: MONITOR,
    T.MONITOR_MARGINS: MONITOR,
    T.PLANT_TIMING: MONITOR,
}
"""The profile every testbed topic is published with."""


def qos_for_topic(topic: str) -> QoSProfile:
    """
    Profile a topic of :data:`maglev_ros.io.topics.TOPIC_TYPES` is published with.

    Raises
    ------
    KeyError
        Not a testbed topic.

    """
    return TOPIC_QOS[topic]


def recorder_qos(topic: str) -> QoSProfile:
    """Profile a recorder subscribes with: the publisher's, so no message is dropped."""
    return TOPIC_QOS.get(topic, LOCKSTEP)


def describe(profile: QoSProfile) -> str:
    """Short text such as ``RELIABLE/VOLATILE/KEEP_LAST(5000)`` for docs and diagnostics."""
    return (
        f'{profile.reliability.name}/{profile.durability.name}/'
        f'{profile.history.name}({profile.depth})'
    )
