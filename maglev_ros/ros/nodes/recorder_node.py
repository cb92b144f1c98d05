"""
recorder: write every testbed topic to a ROS 2 MCAP file (serialized, no re-encoding).

Subscribes (raw, serialized) to every topic of :data:`maglev_ros.io.topics.TOPIC_TYPES` at start
and to any other ``/maglev/*`` topic discovered later, and writes them with
:class:`maglev_ros.io.mcap_io.McapRecordingWriter`: log time = receive time (wall clock, ns),
publish time = the message's header stamp (``/clock``: its ``clock`` field), or the publisher's
send time for types without a stamp. The offered QoS of the publishers goes into the channel
metadata, as rosbag2 does.

Parameters: the ``recorder`` group of :data:`maglev_ros.params.SCHEMA` and ``seed``:
``output_path`` (required), ``params_file`` (the run's parameter YAML, embedded in the
``maglev_run`` metadata record), ``scenario``, ``seed``, ``run_info`` (JSON object of extra
strings for the metadata record), ``compression`` (zstd|lz4|none), ``chunk_duration`` (s),
``discovery_period`` (s), ``executor``, ``drain_idle`` / ``drain_timeout`` (s),
``report_period`` (s). A bad value stops the node with the schema's one-line error (exit 2).

SIGINT / SIGTERM / normal shutdown finish the file (summary, footer), after taking what DDS
still delivers (until ``drain_idle`` s without a message, at most ``drain_timeout`` s; a second
signal stops at once); after SIGKILL everything
up to the last closed chunk (at most ``chunk_duration`` of data) is recoverable with
``maglev replay --recover PATH``.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
import signal
import sys
import time

from maglev_ros import __version__, params
from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
from maglev_ros.ros import qos as named_qos
from maglev_ros.ros import ros_params
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile

from ._common import apply_process_policy, make_dispatch_loop, spin_batched

DISCOVER_PREFIX = '/maglev/'
PARAMETERS = (*params.names('recorder'), 'seed')
"""Schema keys of the recorder: its own group and the run's seed (for the metadata record)."""

SEQUENCE_CHECKED = frozenset(T.TOPIC_TYPES) - {T.DIAGNOSTICS}
"""Topics with one publisher each, whose publication sequence numbers show a lost message.

Not ``/diagnostics`` (every node publishes there, each with its own numbering), nor topics
found at run time (their publishers are unknown)."""


def _message_class(type_name: str):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _duration_pair(duration) -> tuple[int, int]:
    ns = int(duration.nanoseconds)
    if ns <= 0 and ns != 0:
        return mcap_io.QosSpec().deadline
    sec, nsec = divmod(ns, 1_000_000_000)
    if sec >= 0x7FFFFFFF:  # DDS / rmw "infinite"
        return mcap_io.QosSpec().deadline
    return sec, nsec


def qos_spec(profile: QoSProfile) -> mcap_io.QosSpec:
    """Convert an rclpy QoS profile to :class:`mcap_io.QosSpec` (the form rosbag2 records)."""

    def name(policy) -> str:
        return policy.name.lower() if hasattr(policy, 'name') else 'unknown'

    return mcap_io.QosSpec(
        history=name(profile.history),
        depth=int(profile.depth),
        reliability=name(profile.reliability),
        durability=name(profile.durability),
        deadline=_duration_pair(profile.deadline),
        lifespan=_duration_pair(profile.lifespan),
        liveliness=name(profile.liveliness),
        liveliness_lease_duration=_duration_pair(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(topic: str) -> QoSProfile:
    """
    Return the QoS the recorder subscribes with.

    :func:`maglev_ros.ros.qos.recorder_qos` (the publisher's reliability and durability), with a
    history at least ``LOCKSTEP_DEPTH`` deep so that a short stall of the recorder (start-up,
    discovery, a chunk write) drops nothing.
    """
    base = named_qos.recorder_qos(topic)
    return QoSProfile(
        history=base.history,
        reliability=base.reliability,
        durability=base.durability,
        depth=max(base.depth, named_qos.LOCKSTEP_DEPTH),
    )


class RecorderNode(Node):
    """Thin rclpy wrapper: raw subscriptions -> :class:`mcap_io.McapRecordingWriter`."""

    def __init__(self):
        super().__init__('recorder')
        settings = ros_params.declare(self, PARAMETERS)
        out = settings['output_path']
        if not out:
            raise params.ConfigError(
                "parameter 'output_path' is required (e.g. -p output_path:=runs/run.mcap)"
            )
        self.output_path = Path(out)
        self.output_path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            'package': 'maglev_ros',
            'package_version': __version__,
            'scenario': settings['scenario'],
            'seed': str(settings['seed']),
            'start_time_ns': str(time.time_ns()),
            'node': self.get_fully_qualified_name(),
        }
        params_file = settings['params_file']
        if params_file:
            meta['params_file'] = params_file
            try:
                meta['parameters_yaml'] = Path(params_file).read_text(encoding='utf-8')
            except OSError as exc:
                self.get_logger().warning(f'cannot read params_file {params_file}: {exc.strerror}')
        try:
            extra = json.loads(settings['run_info'] or '{}')
            meta.update(
                {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in extra.items()}
            )
        except (json.JSONDecodeError, AttributeError):
            self.get_logger().warning('run_info is not a JSON object; ignored')
        self.writer = mcap_io.McapRecordingWriter(
            self.output_path,
            compression=settings['compression'],
            chunk_duration=settings['chunk_duration'],
            run_metadata=meta,
        )
        self.executor_kind = settings['executor']
        self._with_info = self.executor_kind != 'events' or not _has_events_executor()
        self._subs: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self._stamp: dict[str, object] = {}
        self._last_seq: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.last_message = time.monotonic()
        self._t0 = time.monotonic()
        for topic, type_name in T.TOPIC_TYPES.items():
            self._subscribe(topic, type_name)
        # wall-clock timers: with use_sim_time the node clock stands still until /clock runs
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(settings['discovery_period'], self._discover, clock=steady)
        self.create_timer(
            min(0.1, settings['chunk_duration'] / 2), self._flush_stale, clock=steady
        )
        if settings['report_period'] > 0:
            self.create_timer(settings['report_period'], self._report, clock=steady)
        self.get_logger().info(f'recording {len(self._subs)} topics to {self.output_path}')

    # -- subscriptions
    def _subscribe(self, topic: str, type_name: str) -> None:
        if topic in self._subs:
            return
        try:
            cls = _message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warning(f'cannot record {topic}: type {type_name} not importable')
            self._subs[topic] = None
            return
        self._types[topic] = type_name
        self._stamp[topic] = mcap_io.stamp_reader(type_name)

        if self._with_info:

            def callback(data: bytes, info: dict, topic=topic) -> None:
                self._on_message(topic, data, info)

        else:  # the EventsExecutor cannot call message-info callbacks

            def callback(data: bytes, topic=topic) -> None:
                self._on_message(topic, data, None)

        self._subs[topic] = self.create_subscription(
            cls, topic, callback, subscription_qos(topic), raw=True
        )

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._subs and topic.startswith(DISCOVER_PREFIX) and types:
                self.get_logger().info(f'discovered {topic} [{types[0]}]')
                self._subscribe(topic, types[0])

    def _offered_qos(self, topic: str) -> list[mcap_io.QosSpec]:
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - graph queries can fail during shutdown
            infos = []
        return [qos_spec(i.qos_profile) for i in infos] or [qos_spec(subscription_qos(topic))]

    def _on_message(self, topic: str, data: bytes, info: dict | None) -> None:
        # log time: when the recorder takes the message (in batches: up to observer_period after
        # it arrived), so that log times never decrease in file order, as readers expect
        log_time = time.time_ns()
        self.last_message = time.monotonic()
        w = self.writer
        if w.finished:
            return
        if not w.has_topic(topic):  # not `topics`: that builds a dict, per message
            w.add_channel(topic, self._types[topic], self._offered_qos(topic))
        reader = self._stamp[topic]
        stamp = reader(data) if reader is not None else None
        if stamp is None:
            stamp = (
                int(info.get('source_timestamp', log_time)) if isinstance(info, dict) else log_time
            )
        seq = 0
        if info is not None and topic in SEQUENCE_CHECKED:
            seq = int(info.get('publication_sequence_number', 0))
            last = self._last_seq.get(topic)
            if last is not None and seq > last + 1:
                self.gaps[topic] = self.gaps.get(topic, 0) + (seq - last - 1)
            self._last_seq[topic] = seq
        w.write(topic, data, log_time, stamp, seq & 0xFFFFFFFF)

    def _flush_stale(self) -> None:
        self.writer.flush_if_older(time.time_ns())

    def summary(self) -> str:
        counts = self.writer.counts
        total = sum(counts.values())
        parts = ', '.join(f'{t}: {n}' for t, n in sorted(counts.items()))
        if not self._with_info:
            gaps = ''
        else:
            gaps = f'; sequence gaps: {self.gaps}' if self.gaps else '; no sequence gaps'
        return f'recorder: {total} messages to {self.output_path} ({parts}){gaps}'

    def _report(self) -> None:
        self.get_logger().info(self.summary())

    def finish(self) -> None:
        """Write counts as metadata and finish the file (idempotent)."""
        if self.writer.finished:
            return
        self.writer.add_metadata(
            'maglev_recorder',
            {
                'counts': json.dumps(self.writer.counts),
                'sequence_gaps': json.dumps(self.gaps),
                'stop_time_ns': str(time.time_ns()),
            },
        )
        self.writer.finish()


def _has_events_executor() -> bool:
    try:
        from rclpy.experimental.events_executor import EventsExecutor  # noqa: F401
    except ImportError:
        return False
    return True


def make_executor(kind: str):
    """
    Make the executor: ``events``, or ``single`` (also the service executor of ``lean``).

    ``events``: rclpy's EventsExecutor (C++ event queue; one wake-up per message);
    ``single``: the SingleThreadedExecutor. Falls back to ``single`` where events is missing.
    ``lean`` (the default) dispatches with the testbed's loop (:func:`make_dispatch_loop`) in
    batches of ``observer_period``, and the SingleThreadedExecutor serves the parameters.
    """
    if kind == 'events':
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except ImportError:
            pass
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def main(args=None) -> int:
    # Own signal handling: on SIGINT/SIGTERM keep taking messages until the graph has been quiet
    # for drain_idle s (at most drain_timeout s), so that what DDS still holds for the recorder
    # (e.g. reliable repairs of a lagging reader) lands in the file; a second signal stops at once.
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signals: list[int] = []

    def on_signal(signum, _frame) -> None:
        signals.append(signum)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        node = RecorderNode()
        executor = make_executor(node.executor_kind)
        executor.add_node(node)
        # an observer: on the observers' CPUs in realtime, messages taken in batches
        node.process_policy = apply_process_policy([node])
        lean = node.executor_kind == 'lean'
        loop = make_dispatch_loop(node, executor) if lean else executor
        period = node.process_policy.dispatch_period if lean else 0.0
        spin_batched(loop, node, period, until=lambda: bool(signals))
        # read now, not at start: drain_idle and drain_timeout may be changed during a run
        drain = ros_params.read(node, ('drain_idle', 'drain_timeout'))
        idle, timeout = drain['drain_idle'], drain['drain_timeout']
        end = time.monotonic() + timeout
        while (
            rclpy.ok()
            and len(signals) < 2
            and time.monotonic() < end
            and time.monotonic() - node.last_message < idle
        ):
            loop.spin_once(0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, mcap_io.McapError) as exc:
        print(f'recorder: error: {exc}', file=sys.stderr)
        return 2
    finally:
        # a further signal must not interrupt writing the summary and footer
        for sig in previous:
            signal.signal(sig, signal.SIG_IGN)
        if node is not None:
            node.finish()
            print(node.summary(), flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
