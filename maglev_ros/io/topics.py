"""
Topic names, message types and field layouts of the testbed (no rclpy import).

This is the interface contract between nodes: any node may be replaced by real hardware or
another implementation that publishes and subscribes the same topics. Every message is a
standard ROS 2 type, stamped, in SI units. ``JointState`` messages carry named scalar channels:
``name[i]`` labels ``position[i]`` (``velocity`` and ``effort`` are left empty).

Lockstep protocol (``clock_mode = lockstep``), one control step ``k`` at ``t_k = k*T``:

1. once it has the lift for ``t_k``, the plant publishes ``PLANT_STATE`` stamped ``t_k``, then
   ``/clock`` = ``t_k`` (the clock has many readers, so it goes out after the state that the
   critical path waits for; at the start ``/clock`` = ``t_0`` goes first, to get the first lift);
2. the aero node answers every clock tick with its state for ``t_{k+1}`` (and, at the first
   tick, for ``t_0`` as well), so lift is never on the critical path;
3. the sensor answers each plant state with exactly one ``SENSOR_MEASUREMENT`` stamped ``t_k``
   (with latency L steps its values are those sampled at ``t_{k-L}``);
4. the controller answers each measurement with exactly one ``CONTROLLER_COMMAND`` carrying
   the measurement's stamp;
5. the plant takes step k only when the command stamped ``t_k`` has arrived, applies
   ``u_{k-d}`` (``d = control_delay_steps``; before ``k = d`` the bias ``V0``) over
   ``[t_k, t_{k+1})`` and goes to step k+1.

The controller's lift feed-forward uses the ``AERO_STATE`` of the measurement's stamp; a
measurement whose aero state has not arrived yet waits for it, so no result depends on the order
in which messages arrive. Realtime mode (``clock_mode = realtime``) uses the same topics and stamps
(``stamp_of_step``): the plant ticks on a wall timer, publishes ``/clock`` and its state every
tick and applies the newest command it has (from a sample at least one step old). QoS profiles
are named in :mod:`maglev_ros.ros.qos`.
"""

from __future__ import annotations

__all__ = [
    'CLOCK',
    'PLANT_STATE',
    'AERO_STATE',
    'SENSOR_MEASUREMENT',
    'CONTROLLER_COMMAND',
    'DIAGNOSTICS',
    'MONITOR_EIGENVALUES',
    'MONITOR_MARGINS',
    'PLANT_TIMING',
    'PLANT_TIMING_FIELDS',
    'TIMING_PERIOD',
    'TOPIC_TYPES',
    'PLANT_STATE_FIELDS',
    'AERO_STATE_FIELDS',
    'SENSOR_FIELDS_IDEAL',
    'SENSOR_FIELDS_REALISTIC',
    'COMMAND_FIELDS',
    'LOCKSTEP_SUBSCRIBERS',
    'OBSERVER_SUBSCRIPTIONS',
    'required_subscribers',
    'stamp_of_step',
    'channels',
]

CLOCK = '/clock'
PLANT_STATE = '/maglev/plant/state'
AERO_STATE = '/maglev/aero/state'
SENSOR_MEASUREMENT = '/maglev/sensor/measurement'
CONTROLLER_COMMAND = '/maglev/controller/command'
DIAGNOSTICS = '/diagnostics'
MONITOR_EIGENVALUES = '/maglev/monitor/eigenvalues'
MONITOR_MARGINS = '/maglev/monitor/margins'
PLANT_TIMING = '/maglev/plant/timing'

TOPIC_TYPES: dict[str, str] = {
    CLOCK: 'rosgraph_msgs/msg/Clock',
    PLANT_STATE: 'sensor_msgs/msg/JointState',
    AERO_STATE: 'sensor_msgs/msg/JointState',
    SENSOR_MEASUREMENT: 'sensor_msgs/msg/JointState',
    CONTROLLER_COMMAND: 'sensor_msgs/msg/JointState',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    MONITOR_EIGENVALUES: 'sensor_msgs/msg/JointState',
    MONITOR_MARGINS: 'sensor_msgs/msg/JointState',
    PLANT_TIMING: 'sensor_msgs/msg/JointState',
}
"""Every testbed topic and its ROS 2 type name."""

# gap (m), gap_rate (m/s), current (A), gap_acceleration (m/s^2, at t_k with the lift of t_k),
# voltage (V, applied over the step that ended at t_k), lift (N, positive down, at t_k)
PLANT_STATE_FIELDS = ('gap', 'gap_rate', 'current', 'gap_acceleration', 'voltage', 'lift')
# speed (m/s), wind_speed (m/s, steady head wind plus gust), lift (N, positive down)
AERO_STATE_FIELDS = ('speed', 'wind_speed', 'lift')
# ideal mode: the exact sampled values, gap rate included
SENSOR_FIELDS_IDEAL = ('gap', 'gap_acceleration', 'current', 'gap_rate')
# realistic mode: no gap rate; the controller estimates it
SENSOR_FIELDS_REALISTIC = ('gap', 'gap_acceleration', 'current')
# voltage (V, commanded total V0 + u after saturation), bias_voltage (V, V0)
COMMAND_FIELDS = ('voltage', 'bias_voltage')
# The loop as it ran, over the TIMING_PERIOD of steps that ends at the stamp (published by the
# plant, which knows which command it applies in every step): command_delay_steps = mean of
# d_j = j - (sample of the command acting during step j), the sampled-data delay of the loop
# (lockstep: control_delay_steps exactly; realtime: >= 1); command_delay_max_steps its maximum;
# deadline_misses = steps integrated without their own tick; tick_lateness_max (s) = the latest
# wake-up after a deadline (realtime; 0 in lockstep)
PLANT_TIMING_FIELDS = (
    'command_delay_steps',
    'command_delay_max_steps',
    'deadline_misses',
    'tick_lateness_max',
)
TIMING_PERIOD = 0.1
"""s of stamps per ``PLANT_TIMING`` message."""


# Which nodes subscribe to each lockstep topic: a publisher's first message waits until all of
# them (those present in the run) are matched -- the topics are VOLATILE, and a lost first
# message stalls the loop. Observers (recorder, monitor, rerun bridge) are waited for only when
# the run has them; counting subscribers is not enough, because an observer can make up the
# count while a loop node is still being discovered.
LOCKSTEP_SUBSCRIBERS: dict[str, tuple[str, ...]] = {
    CLOCK: ('aero',),
    PLANT_STATE: ('sensor',),
    AERO_STATE: ('plant', 'controller'),
    SENSOR_MEASUREMENT: ('controller',),
    CONTROLLER_COMMAND: ('plant',),
}
OBSERVER_SUBSCRIPTIONS: dict[str, tuple[str, ...]] = {
    'recorder': (CLOCK, PLANT_STATE, AERO_STATE, SENSOR_MEASUREMENT, CONTROLLER_COMMAND),
    'monitor': (
        AERO_STATE,
        SENSOR_MEASUREMENT,
        CONTROLLER_COMMAND,
    ),  # + PLANT_TIMING, not waited for
    'rerun_bridge': (PLANT_STATE, AERO_STATE, SENSOR_MEASUREMENT, CONTROLLER_COMMAND),
}


def required_subscribers(topic: str, run_nodes) -> frozenset[str]:
    """
    Nodes that must be matched on ``topic`` before its first lockstep message.

    ``run_nodes``: the run's node names (the ``wait_for_nodes`` parameter, comma-separated, or
    an iterable).
    """
    if isinstance(run_nodes, str):
        run_nodes = [n.strip() for n in run_nodes.split(',')]
    present = {n for n in run_nodes if n}
    observers = {
        n
        for n, subscribed in OBSERVER_SUBSCRIPTIONS.items()
        if n in present and topic in subscribed
    }
    return frozenset(LOCKSTEP_SUBSCRIBERS.get(topic, ())) | observers


def stamp_of_step(step: int, control_rate: float) -> int:
    """
    Stamp (integer ns) of control step ``k``: ``round(k * 1e9 / control_rate)``.

    All nodes use this one function, so stamps can be compared exactly in the handshake.
    """
    return int(round(step * 1e9 / control_rate))


def channels(names, values) -> dict[str, float]:
    """``{name: value}`` of a JointState's ``name``/``position`` pair."""
    return dict(zip(names, values))
