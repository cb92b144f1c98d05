"""Helpers of the testbed nodes (rclpy): main() skeleton, stamped JointState, diagnostics."""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from maglev_ros.diagnostic_levels import ERROR, OK, WARN
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.params import ConfigError, DISPATCH_ENV, dispatch_mode
from maglev_ros.ros import ros_params
from maglev_ros.testbed import realtime
import rclpy
from rclpy.clock import ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.time import Time
from sensor_msgs.msg import JointState

try:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
except ImportError:  # moved in another rclpy: make_dispatch_loop falls back to the executor
    _rclpy = None

__all__ = [
    'LeanLoop',
    'ExecutorLoop',
    'make_dispatch_loop',
    'lean_loop_missing',
    'dispatch_mode',
    'DISPATCH_ENV',
    'wait_matched',
    'missing_subscribers',
    'joint_state',
    'set_stamp',
    'stamp_ns',
    'diagnostic',
    'run_main',
    'spin_batched',
    'diagnostic_level',
]

# the message's own constants (bytes on Jazzy), by maglev_ros.diagnostic_levels' int levels
_LEVEL_BYTES = {
    OK: DiagnosticStatus.OK,
    WARN: DiagnosticStatus.WARN,
    ERROR: DiagnosticStatus.ERROR,
}


def joint_state(names: Sequence[str], frame_id: str = '') -> JointState:
    """Return a preallocated JointState with ``name`` set (publishers set stamp and position)."""
    msg = JointState()
    msg.name = list(names)
    msg.position = [0.0] * len(names)
    msg.header.frame_id = frame_id
    return msg


def set_stamp(msg, ns: int) -> None:
    """Set ``msg.header.stamp`` from integer nanoseconds."""
    st = msg.header.stamp
    st.sec, st.nanosec = divmod(ns, 1_000_000_000)


def stamp_ns(stamp) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def diagnostic_level(level: int) -> bytes:
    """``DiagnosticStatus.level`` of a :mod:`maglev_ros.diagnostic_levels` level."""
    return _LEVEL_BYTES[level]


PLANT_STATUS = 'maglev/plant'
"""``DiagnosticStatus.name`` of the plant's status."""
RUN_COMPLETE_KEY = 'run_complete'
"""Key of the plant's status that announces the end of a run (value ``'true'``): published once,
when the last step is done, so that the controller and the monitor know that their inputs end
because the run did, and stop without raising a stale-input ERROR."""


def announces_run_complete(msg) -> bool:
    """Whether a ``DiagnosticArray`` holds the plant's end-of-run announcement."""
    for st in msg.status:
        if st.name == PLANT_STATUS and any(
            kv.key == RUN_COMPLETE_KEY and kv.value == 'true' for kv in st.values
        ):
            return True
    return False


def diagnostic(
    stamp_ns_: int,
    name: str,
    level: int,
    message: str,
    values: dict,
    hardware_id: str = 'maglev',
) -> DiagnosticArray:
    """One-status ``DiagnosticArray`` (``level``: OK, WARN or ERROR of diagnostic_levels)."""
    arr = DiagnosticArray()
    set_stamp(arr, stamp_ns_)
    st = DiagnosticStatus(
        level=diagnostic_level(level), name=name, message=message, hardware_id=hardware_id
    )
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def _keeps_one(sub) -> bool:
    qos = getattr(sub, 'qos_profile', None)
    return qos is not None and qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 1


def _dispatcher(sub) -> Callable[[tuple], None]:
    """Call of a subscription's callback with a taken ``(message, info)``, as rclpy would."""
    cb = sub.callback
    if getattr(sub, '_callback_type', None) is Subscription.CallbackType.WithMessageInfo:
        return lambda taken: cb(taken[0], taken[1])
    return lambda taken: cb(taken[0])


class RefusedInputs:
    """
    Inputs a node refused -- malformed CDR, non-finite values -- counted per topic and reported.

    A loop node takes its inputs as raw CDR (``cdr.JointStateReader``), which raises
    :class:`maglev_ros.io.cdr.CdrError` on bytes that are not the message they claim to be. Such
    a message, or one whose values are NaN or infinite, comes from a broken or foreign publisher
    (rclpy gives no per-message publisher identity): it is dropped, counted, and reported at
    most once a second through ``publish(message, counts)`` (the node's ERROR status) and the
    log. The loop goes on as if it had not come.
    """

    REPORT_PERIOD = 1.0

    def __init__(self, node, publish: Callable[[str, dict], None]):
        self.node = node
        self.publish = publish
        self.counts: dict[str, int] = {}
        self._last_report = -math.inf

    def read(self, reader, data: bytes, topic: str):
        """
        Read one input with ``reader``: ``(stamp ns, names, values)``, or None when refused.

        Refused (counted, reported): malformed CDR, or a value that is NaN or infinite.
        """
        try:
            taken = reader.read(data)
        except cdr.CdrError as exc:
            self.refuse(topic, f'malformed ({exc})')
            return None
        if not finite(taken[2]):
            self.refuse(topic, f'non-finite values {tuple(taken[2])}')
            return None
        return taken

    def refuse(self, topic: str, why: str) -> None:
        """Count one refused message on ``topic`` (``why``: one line) and report if due."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        now = time.monotonic()
        if now - self._last_report >= self.REPORT_PERIOD:
            self._last_report = now
            msg = (
                f'refused {self.counts[topic]} message(s) on {topic} so far: {why} (a broken or '
                'foreign publisher); the loop goes on without them'
            )
            self.node.get_logger().error(msg)
            self.publish(msg, dict(self.counts))


def finite(values) -> bool:
    """Tell whether every value is a finite number."""
    return all(math.isfinite(v) for v in values)


UNNAMED_NODE = '(a node whose name is not discovered yet)'
"""What :func:`foreign_publishers` names a writer DDS knows but whose ROS node is not known yet."""


def foreign_publishers(node, allowed: dict[str, Sequence[str]]) -> list[tuple[str, str]]:
    """
    ``(topic, node)`` for each publisher of a topic in ``allowed`` that is not one of its nodes.

    ``allowed`` maps a topic to the node names that may publish on it, plain (``controller``,
    in the root namespace) or fully qualified (``/ns/controller``). One publisher per allowed
    name: a second endpoint from a node of the same name (ROS 2 does not forbid two nodes of
    one name) is foreign too.
    """
    out = []
    for topic, names in allowed.items():
        ok = {n if n.startswith('/') else '/' + n for n in names}
        seen: set[str] = set()
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name == '_NODE_NAME_UNKNOWN_':  # DDS knows the writer, ROS not its node
                out.append((topic, UNNAMED_NODE))
                continue
            ns = info.node_namespace.rstrip('/')
            fq = f'{ns}/{info.node_name}'
            if fq in ok and fq not in seen:
                seen.add(fq)
                continue
            out.append((topic, fq))
    return out


class LeanLoop:
    """
    A lean single-threaded dispatch loop for one node's subscriptions and timers.

    ``SingleThreadedExecutor.spin_once`` rebuilds its wait set and walks every entity in Python on
    each call: ~150 us of CPU per dispatched message on this machine, which at 1 kHz and ~10
    messages per step across the graph is the whole CPU budget. This loop keeps one
    ``rcl`` wait set, takes every ready message of a subscription in one go, and calls the
    callbacks directly: a two-process ping-pong runs 2-4x faster with it than with ``rclpy.spin``
    on the same machine (``benchmarks/bench_lockstep.py``). Services (parameter get/set) and
    anything else are
    served by the node's regular executor, which :meth:`spin_once` runs without blocking every
    ``service_period`` seconds, so ``ros2 param`` keeps working.

    Lazy subscriptions: a node may list ``(subscription, wanted)`` pairs in an attribute
    ``lazy_subscriptions``. Such a subscription is waited on only while ``wanted()`` is true;
    otherwise whatever it has is taken (and its callback called) after every wake-up, before the
    other subscriptions' messages are dispatched. For an input that a node needs only together
    with another one (the lift that goes with a command), this saves a wake-up per message and
    changes nothing else: the input is handled before the message that needs it, and waited for
    when the node is blocked on it.

    Limitations: subscriptions (callbacks with or without message info) and timers only (what
    the testbed nodes use); entities created later are picked up at the next :meth:`serve` (the
    wait set is rebuilt when the counts changed).

    It relies on rclpy internals (private attributes, the ``rcl`` wait set binding): build it with
    :func:`make_dispatch_loop`, which checks them first (:func:`lean_loop_missing`) and falls back
    to :class:`ExecutorLoop` when an rclpy release has changed any of them.
    """

    MAX_ROUNDS = 256
    """Messages taken per ready subscription in one :meth:`spin_once` at most."""

    def __init__(self, nodes, executor, service_period: float = 0.25):
        # one node, or several nodes of one process (process_layout = composed): one wait set
        # for all of them, so a message from one node of the process to another is dispatched
        # by the same thread without a context switch
        self.nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
        self.node = self.nodes[0]
        self.executor = executor
        self.service_period = service_period
        self._next_service = 0.0
        self._ws = None
        self._counts = None

    @property
    def service_due(self) -> bool:
        """Tell whether :meth:`serve` is due (``service_period`` has passed since the last one)."""
        return time.monotonic() >= self._next_service

    def _entity_counts(self) -> tuple:
        return tuple((len(n._subscriptions), len(n._timers)) for n in self.nodes)

    def _rebuild(self) -> None:
        self._polled, self._lazy, self._subs, self._timers = [], [], [], []
        for node in self.nodes:
            self._add_node(node)
        self._counts = self._entity_counts()
        self._ws = _rclpy.WaitSet(
            len(self._subs) + len(self._lazy),
            0,
            len(self._timers),
            0,
            0,
            0,
            self.node.context.handle,
        )

    def _add_node(self, node) -> None:
        subs = list(node.subscriptions)
        timers = list(node.timers)
        # The TimeSource's /clock subscription (use_sim_time) is polled, not waited on: /clock
        # arrives once per step at every node, and waking up for it costs a context switch and a
        # pass through this loop per step, on the critical path of a lockstep graph. It is taken
        # (the newest message: its QoS keeps one) before every dispatch instead, so the node's ROS
        # time is as current as before whenever a callback runs; a wait times out after at most
        # ``timeout_sec``, so an idle node still follows the clock. Not when the node has a timer
        # on the ROS clock (such a timer needs the clock's update to become ready).
        ts = getattr(node, '_time_source', None)
        clock_sub = getattr(ts, '_clock_sub', None)
        ros_timer = any(t.clock.clock_type == ClockType.ROS_TIME for t in timers)
        polled = [s for s in subs if s is clock_sub and not ros_timer and len(subs) > 1]
        # a queue of one (the TimeSource's own QoS) is emptied by one take: no second take that
        # finds nothing, per node and step
        self._polled += [(s.handle, s.msg_type, _keeps_one(s), s.callback, ts) for s in polled]
        wanted = {id(s): w for s, w in (getattr(node, 'lazy_subscriptions', None) or ())}
        lazy = [s for s in subs if id(s) in wanted and s not in polled]
        self._lazy += [(s.handle, s.msg_type, s.raw, s.callback, wanted[id(s)]) for s in lazy]
        subs = [s for s in subs if s not in polled and s not in lazy]
        self._subs += [
            (s.handle, s.handle.pointer, s.msg_type, s.raw, _dispatcher(s)) for s in subs
        ]
        self._timers += [(t.handle, t.handle.pointer, t.callback) for t in timers]

    def _take_lazy(self) -> None:
        for h, msg_type, raw, cb, _ in self._lazy:
            while True:
                info = h.take_message(msg_type, raw)
                if info is None:
                    break
                cb(info[0])

    def _poll(self) -> None:
        for h, msg_type, keeps_one, cb, ts in self._polled:
            last = None
            while True:
                info = h.take_message(
                    msg_type, True
                )  # serialized: the newest one only is converted
                if info is None:
                    break
                last = info[0]
                if keeps_one:
                    break
            if last is None:
                continue
            try:
                ns = cdr.decode_clock(last)
            except cdr.CdrError:
                cb(deserialize_message(last, msg_type))
                continue
            # what TimeSource.clock_callback does, without building a Clock message
            t = Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME)
            ts._last_time_set = t
            for clock in ts._associated_clocks:
                with clock.handle:
                    clock.handle.set_ros_time_override(t._time_handle)

    def serve(self) -> None:
        """
        Serve services (parameters) and all else of the regular executor, without waiting.

        Also where entities created since the last turn (a subscription made in a callback) are
        taken into the wait set: counting them on every pass cost 4 % of a lockstep step.
        """
        self._next_service = time.monotonic() + self.service_period
        self.executor.spin_once(timeout_sec=0)
        if self._counts is not None and self._counts != self._entity_counts():
            self._rebuild()

    def spin_once(self, timeout_sec: float = 0.1, service: bool = True) -> None:
        """
        Wait up to ``timeout_sec`` and dispatch everything that is ready.

        ``service=False`` skips the regular executor's turn (a realtime tick calls :meth:`serve`
        in its slack instead: the executor rebuilds its wait set, ~0.1-1 ms).
        """
        if service and time.monotonic() >= self._next_service:
            self.serve()
        if self._counts is None:
            self._rebuild()
        ws = self._ws
        ws.clear_entities()
        for h, *_ in self._subs:
            ws.add_subscription(h)
        for h, _, _, _, wanted in self._lazy:
            if wanted():
                ws.add_subscription(h)
        for h, *_ in self._timers:
            ws.add_timer(h)
        ws.wait(int(timeout_sec * 1e9))
        if not self.node.context.ok():
            raise ExternalShutdownException()
        if self._polled:
            self._poll()
        if self._lazy:
            self._take_lazy()
        ready = ws.get_ready_entities('subscription')
        if ready:
            # Round robin, one message per ready subscription per pass, until all are empty: a
            # node that has fallen behind (a monitor or recorder under load, a fast replay) then
            # takes its topics at the same pace. Draining one subscription before the next let a
            # steadily refilled queue starve the others for seconds. At most MAX_ROUNDS passes,
            # so that a node with a backlog still sees shutdown, its timers and the service
            # executor (what is left stays ready for the next wait).
            active = [s for s in self._subs if s[1] in ready]
            for _round in range(self.MAX_ROUNDS):
                if not active:
                    break
                for entry in tuple(active):
                    h, _ptr, msg_type, raw, cb = entry
                    info = h.take_message(msg_type, raw)
                    if info is None:
                        active.remove(entry)
                    else:
                        cb(info)
        if self._timers:
            ready = ws.get_ready_entities('timer')
            for h, ptr, cb in self._timers:
                if ptr in ready and h.is_timer_ready():
                    h.call_timer()
                    cb()


class ExecutorLoop:
    """
    The public-API stand-in for :class:`LeanLoop`: a stock ``SingleThreadedExecutor``.

    The same interface (``spin_once(timeout_sec, service=True)``, :meth:`serve`,
    :attr:`service_due`), used by :func:`make_dispatch_loop` when an rclpy release lacks an
    internal :class:`LeanLoop` needs, or when ``MAGLEV_DISPATCH=executor`` asks for it. The
    executor holds every node and dispatches everything (subscriptions, /clock through the
    TimeSource's own callback, timers, services), one callback per ``executor.spin_once``: none of
    LeanLoop's optimisations (no lazy subscriptions, no polled /clock). Lockstep results are the
    same, only slower (every step costs more wake-ups and wait-set rebuilds).
    """

    def __init__(self, nodes, executor=None, service_period: float = 0.25):
        self.nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
        self.node = self.nodes[0]
        if executor is None:
            executor = SingleThreadedExecutor(context=self.node.context)
        for node in self.nodes:
            executor.add_node(node)  # False (and nothing done) for a node it holds already
        self.executor = executor
        self.service_period = service_period
        self._next_service = 0.0

    @property
    def service_due(self) -> bool:
        """Tell whether :meth:`serve` is due (``service_period`` has passed since the last one)."""
        return time.monotonic() >= self._next_service

    def serve(self) -> None:
        """Run one ready callback without waiting (services and everything else: one executor)."""
        self._next_service = time.monotonic() + self.service_period
        self.executor.spin_once(timeout_sec=0)

    def spin_once(self, timeout_sec: float = 0.1, service: bool = True) -> None:
        """
        Wait up to ``timeout_sec`` and run one ready callback.

        Before it, with ``service`` and :attr:`service_due`, :meth:`serve`, as LeanLoop does: the
        executor has only one queue.
        """
        if service and self.service_due:
            self.serve()
        self.executor.spin_once(timeout_sec=timeout_sec)
        if not self.node.context.ok():
            raise ExternalShutdownException()


_ABSENT = object()

# what LeanLoop reads (attributes) and calls (methods), per object
_NODE_ATTRS = ('_subscriptions', '_timers', 'subscriptions', 'timers', 'context', '_time_source')
_SUB_ATTRS = ('handle', 'msg_type', 'raw', 'callback')
_SUB_HANDLE_METHODS = ('take_message',)
_TIMER_ATTRS = ('handle', 'callback', 'clock')
_TIMER_HANDLE_METHODS = ('call_timer', 'is_timer_ready')
_TIME_SOURCE_ATTRS = ('_clock_sub', '_last_time_set', '_associated_clocks')
_WAITSET_METHODS = (
    'add_subscription',
    'add_timer',
    'clear_entities',
    'wait',
    'get_ready_entities',
)


def lean_loop_missing(nodes) -> list[str]:
    """
    List what of the rclpy internals :class:`LeanLoop` relies on is missing here; ``[]``: none.

    Checked on the nodes as built (every subscription and timer they have, their TimeSource and
    its clocks) and on the ``rcl`` binding (a WaitSet is built and destroyed). Presence is checked
    (attributes, and that methods are callable), not call signatures. The items are named as
    ``Class.attribute`` (``Subscription.handle.take_message()``: a method), each once.
    """
    nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
    missing: list[str] = []

    def need(obj, what: str, attrs=(), methods=()) -> bool:
        ok = True
        for name in attrs:
            if getattr(obj, name, _ABSENT) is _ABSENT:
                ok = False
                if f'{what}.{name}' not in missing:
                    missing.append(f'{what}.{name}')
        for name in methods:
            if not callable(getattr(obj, name, None)):
                ok = False
                if f'{what}.{name}()' not in missing:
                    missing.append(f'{what}.{name}()')
        return ok

    for node in nodes:
        if not need(node, 'Node', _NODE_ATTRS):
            continue
        try:
            len(node._subscriptions), len(node._timers)
            subs, timers = list(node.subscriptions), list(node.timers)
        except TypeError:
            missing.append('Node._subscriptions/_timers as lists')
            continue
        need(node.context, 'Context', ('handle',), ('ok',))
        for sub in subs:
            if need(sub, 'Subscription', _SUB_ATTRS):
                need(sub.handle, 'Subscription.handle', ('pointer',), _SUB_HANDLE_METHODS)
        for timer in timers:
            if need(timer, 'Timer', _TIMER_ATTRS):
                need(timer.handle, 'Timer.handle', ('pointer',), _TIMER_HANDLE_METHODS)
                need(timer.clock, 'Timer.clock', ('clock_type',))
        ts = node._time_source
        if ts is not None and need(ts, 'TimeSource', _TIME_SOURCE_ATTRS):
            for clock in list(ts._associated_clocks):
                if need(clock, 'Clock', ('handle',)):
                    need(
                        clock.handle,
                        'Clock.handle',
                        ('__enter__', '__exit__'),
                        ('set_ros_time_override',),
                    )
    need(Time(nanoseconds=0, clock_type=ClockType.ROS_TIME), 'Time', ('_time_handle',))
    if _rclpy is None:
        missing.append('rclpy.impl.implementation_singleton.rclpy_implementation')
    elif (
        need(_rclpy, 'rclpy_implementation', methods=('WaitSet',))
        and nodes
        and getattr(getattr(nodes[0], 'context', None), 'handle', None) is not None
    ):
        try:
            ws = _rclpy.WaitSet(1, 0, 1, 0, 0, 0, nodes[0].context.handle)
        except Exception as exc:  # another constructor signature: the fallback is used
            missing.append(
                f'rclpy_implementation.WaitSet(1, 0, 1, 0, 0, 0, context) '
                f'({type(exc).__name__}: {exc})'
            )
        else:
            need(ws, 'WaitSet', methods=_WAITSET_METHODS)
            destroy = getattr(ws, 'destroy', None)
            if callable(destroy):
                destroy()
    return missing


def make_dispatch_loop(nodes, executor, service_period: float = 0.25):
    """
    Return the dispatch loop of this process's nodes: :class:`LeanLoop` or :class:`ExecutorLoop`.

    ``nodes``: one node or a list (``process_layout = composed``); ``executor``: the process's
    regular ``SingleThreadedExecutor`` (LeanLoop serves services with it; the fallback adds every
    node to it and dispatches everything with it). The fallback is used when
    :func:`lean_loop_missing` names anything, or when ``MAGLEV_DISPATCH=executor``; then one WARN
    line (on the first node's logger; with the pid and the node names) says why and that the
    slower standard executor is used.
    Call it once per process (each call that falls back logs its line).
    """
    nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
    if dispatch_mode() == 'executor':
        why = f'{DISPATCH_ENV}=executor'
    else:
        missing = lean_loop_missing(nodes)
        if not missing:
            return LeanLoop(nodes, executor, service_period)
        why = f"rclpy internals LeanLoop needs are missing: {', '.join(missing)}"
    names = ', '.join(n.get_name() for n in nodes)
    nodes[0].get_logger().warning(
        f'dispatch (process {os.getpid()}: {names}): {why}; falling back to the slower standard '
        'rclpy SingleThreadedExecutor'
    )
    return ExecutorLoop(nodes, executor, service_period)


def missing_subscribers(node, topic: str, run_nodes, infos=None) -> frozenset[str]:
    """
    Nodes of :func:`topics.required_subscribers` with no subscription on ``topic`` in the graph.

    ``infos``: ``node.get_subscriptions_info_by_topic(topic)`` when the caller has it already.
    """
    if infos is None:
        infos = node.get_subscriptions_info_by_topic(topic)
    return T.required_subscribers(topic, run_nodes) - {i.node_name for i in infos}


def wait_matched(node, publisher, topic: str, run_nodes: str = '', timeout: float = 10.0) -> int:
    """
    Block until ``publisher`` is matched with every subscriber its first message must reach.

    Called once, before a node's first message on a lockstep topic: the topics are VOLATILE, so a
    message published before a subscriber has matched is lost to it, and in lockstep a lost message
    stalls the loop. Waits until every node of :func:`topics.required_subscribers` (``run_nodes``:
    the run's ``wait_for_nodes``) has a subscription on ``topic`` in this node's graph, and the
    matched count reaches the number of subscriptions known, or ``timeout`` s pass (matching
    happens in the middleware's threads, so blocking here is fine). Returns the matched count.
    """
    required = T.required_subscribers(topic, run_nodes)
    end = time.monotonic() + timeout
    while True:
        matched = publisher.get_subscription_count()
        infos = node.get_subscriptions_info_by_topic(topic)
        missing = missing_subscribers(node, topic, run_nodes, infos)
        if not missing and matched >= max(len(required), len(infos)):
            return matched
        if time.monotonic() > end:
            node.get_logger().warning(
                f'{topic}: {matched} subscription(s) matched of {len(infos)} known, '
                f"not yet from {', '.join(sorted(missing)) or '-'} after {timeout:g} s; "
                'publishing anyway'
            )
            return matched
        time.sleep(0.005)


REALTIME_KEYS = (
    'clock_mode',
    'process_layout',
    'realtime_priority',
    'loop_cpus',
    'lock_memory',
    'observer_nice',
    'observer_period',
    'keep_cpu_awake',
)
"""Parameters of the process policy (:mod:`maglev_ros.testbed.realtime`), read by every node."""


_KEEPERS: list[realtime.KeepAwake] = []
"""The CPU keep-awake processes this process started (stopped when it ends)."""


def apply_process_policy(nodes: Sequence[object]) -> realtime.AppliedPolicy:
    """
    Give this process the policy of its nodes' role (loop or observer); WARN what the OS refused.

    Called once the nodes (and so the middleware's threads) exist: the policy is applied to every
    thread, and threads started later inherit it.
    """
    node = nodes[0]
    declared = [k for k in REALTIME_KEYS if not node.has_parameter(k)]
    ros_params.declare(node, declared)
    cfg = ros_params.read(node, REALTIME_KEYS)
    names = {n.get_name() for n in nodes}
    role = realtime.role_of(names)
    policy = realtime.policy_for(role, cfg)
    applied = realtime.apply_policy(policy) if not policy.empty else realtime.read_policy()
    applied.dispatch_period = policy.dispatch_period
    # one set per run (the plant's process starts it), for a loop pinned to its CPUs: an unpinned
    # loop (per node) has no CPU of its own, and keepers on every CPU kept the host short of CPU
    # for all of them (and paused for each other: each sees the others' CPUs busy)
    if policy.keep_awake and policy.cpus and 'plant' in names:
        cpus = policy.cpus
        try:
            keeper = realtime.KeepAwake(cpus)
        except OSError as exc:
            applied.warnings.append(f'keep_cpu_awake: not started ({exc}); CPUs may idle')
        else:
            applied.awake_cpus = keeper.cpus
            _KEEPERS.append(keeper)
    for line in applied.warnings:
        node.get_logger().warning(line)
    for line in applied.notes:
        node.get_logger().info(line)
    if applied.awake_cpus:
        node.get_logger().info(f'CPUs {list(applied.awake_cpus)} kept awake (SCHED_IDLE)')
    if not policy.empty:
        node.get_logger().info(
            f"{role} process ({', '.join(sorted(names))}): scheduler {applied.scheduler} priority "
            f'{applied.priority} on {applied.threads_fifo}/{applied.threads} threads, CPUs '
            f'{list(applied.cpus)}, nice {applied.nice}, memory '
            f"{'locked' if applied.memory_locked else 'not locked'}"
        )
    return applied


def run_main(
    make_node: Callable[[], object],
    args=None,
    spin: Callable[[object, object], int | None] | None = None,
) -> int:
    """
    Jazzy main(): init, build the node(s), set the process policy, spin, shut down.

    ``make_node()`` returns one node or a list of nodes (several nodes in one process:
    ``process_layout = composed``). ``spin(node, executor)`` (the node, or the list) replaces the
    plain dispatch loop (the plant runs its own loop) and may return an exit status. A
    :class:`ConfigError` while building the node prints one line and returns 2.
    """
    rclpy.init(args=args)
    built = None
    nodes: list = []
    status = 0
    try:
        try:
            dispatch_mode()  # a bad MAGLEV_DISPATCH: one line and status 2, before any node
            built = make_node()
            nodes = list(built) if isinstance(built, (list, tuple)) else [built]
            applied = apply_process_policy(nodes)
        except ConfigError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        for node in nodes:
            node.process_policy = applied
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        # everything built so far (modules, nodes, preallocated logs) is out of the collector's
        # reach from now on: a collection in the run walks only what the run allocates
        realtime.freeze_garbage()
        if spin is None:
            spin_batched(make_dispatch_loop(nodes, executor), nodes[0], applied.dispatch_period)
        else:
            status = int(spin(built, executor) or 0)
    except (KeyboardInterrupt, ExternalShutdownException, RuntimeError) as exc:
        # RuntimeError: rclpy race under load, SIGINT shuts the context down while a message is
        # being taken ("Unable to convert call argument"; ros/joint_state_publisher#117). That
        # is the shutdown asked for; with the context still up it is a real error.
        if isinstance(exc, RuntimeError) and (not nodes or nodes[0].context.ok()):
            raise
        for node in nodes:
            closing = getattr(node, 'on_interrupt', None)
            if closing is not None:
                status = max(status, int(closing() or 0))
    finally:
        while _KEEPERS:
            _KEEPERS.pop().stop()
        # the middleware's teardown waits on threads a FIFO one can starve
        realtime.drop_priority()
        for node in nodes[::-1]:
            flush_publishers(node)
        for node in nodes[::-1]:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def spin_batched(loop, node, period: float, until: Callable[[], bool] | None = None) -> None:
    """
    Dispatch with ``loop`` until the context is shut down (or ``until()`` is true).

    ``period > 0`` (observers): after each turn the loop sleeps for the rest of ``period``, so
    that it takes what arrived meanwhile in one batch instead of waking up for each message. The
    middleware keeps receiving into the subscriptions' queues (deep enough for seconds), so
    nothing is lost; what changes is the number of wake-ups, from one per message to one per
    ``period``.
    """
    while node.context.ok() and not (until is not None and until()):
        start = time.monotonic()
        loop.spin_once(0.1)
        if period > 0.0:
            left = period - (time.monotonic() - start)
            if left > 0.0:
                time.sleep(left)


def flush_publishers(node, timeout: float = 2.0) -> None:
    """
    Wait (bounded) until reliable subscribers acknowledged what this node published.

    A node that ends its run by itself (the plant at the end of the duration) would otherwise
    take its last, not yet acknowledged messages with it, and a slower recorder would miss the
    tail of the run. Skipped after a shutdown (Ctrl-C): the middleware is gone by then.
    """
    if not node.context.ok():
        return
    from rclpy.duration import Duration

    end = time.monotonic() + timeout
    for pub in list(node.publishers):
        left = end - time.monotonic()
        if left <= 0:
            break
        try:
            pub.wait_for_all_acked(Duration(seconds=left))
        except (
            Exception
        ):  # best effort: a best-effort publisher or a closed entity has nothing to flush
            pass
