"""
ROS 2 MCAP recording and reading, without rclpy.

Files written here follow the MCAP ``ros2`` profile exactly as rosbag2's MCAP storage plugin
(Jazzy) writes them, so ``ros2 bag play`` / ``ros2 bag info``, Foxglove, ``mcap`` and ``rosbags``
read them:

* profile ``ros2``; schemas with encoding ``ros2msg`` and name ``pkg/msg/Type`` holding the full
  ``.msg`` text followed, for every dependency (recursively, sorted, each once), by a line of 80
  ``=``, ``MSG: pkg/Type`` and that type's text (rosbag2's ``message_definition_cache`` layout);
* channels with message encoding ``cdr`` and the ``offered_qos_profiles`` metadata entry in the
  YAML layout rosbag2 (metadata version 9) uses;
* a ``rosbag2`` metadata record with ``serialized_metadata`` (so rosbag2 parses the QoS strings
  as version 9), written at the start and again, with counts, at
  :meth:`McapRecordingWriter.finish`;
* a ``maglev_run`` metadata record with the run's parameters, scenario, seed, package version;
* chunked, zstd (or lz4) compressed, with chunk CRCs, message indexes and a summary section.

Crash safety: a chunk is closed and handed to the operating system as soon as it holds
``chunk_duration`` seconds of data (receive time or header stamps) or ``chunk_size`` bytes,
so after ``SIGKILL`` at most one open chunk is lost. :func:`recover` (``maglev replay --recover``)
rewrites the readable part of a truncated or damaged file as a finished MCAP file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import io
import os
from pathlib import Path
import re
import struct
import sys
import time
from typing import Any, Callable, IO, Iterable, Iterator, Mapping, NamedTuple, Sequence

__all__ = [
    'McapError',
    'QosSpec',
    'DEFAULT_QOS',
    'SEPARATOR',
    'message_definition',
    'msg_search_paths',
    'qos_profiles_yaml',
    'parse_qos_profiles_yaml',
    'stamp_reader',
    'McapRecordingWriter',
    'RecordedMessage',
    'ReadReport',
    'McapRecordingReader',
    'read_messages',
    'read_metadata',
    'recover',
    'RUN_METADATA_NAME',
]

SEPARATOR = '=' * 80
RUN_METADATA_NAME = 'maglev_run'
ROSBAG2_METADATA_NAME = 'rosbag2'
ROSBAG2_METADATA_VERSION = 9  # Jazzy

_PRIMITIVES = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
        'wstring',
    }
)
_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')
# rmw's "infinite" duration (RMW_DURATION_INFINITE) as rosbag2 records it
_INFINITE = (9223372036, 854775807)


class McapError(Exception):
    """An MCAP file cannot be written or read (missing schema, not MCAP, damaged, ...)."""


# --------------------------------------------------------------------------------------------
# message definitions


def msg_search_paths() -> list[Path]:
    """
    Share directories searched for ``<pkg>/msg/<Type>.msg``, most specific first.

    ``AMENT_PREFIX_PATH`` entries (a sourced ROS install), the ament index of the running Python,
    and ``sys.prefix/share`` (the PyPI wheels put the ``.msg`` files into the venv there).
    """
    paths: list[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            paths.append(Path(prefix) / 'share')
    paths.append(Path(sys.prefix) / 'share')
    paths.append(Path(sys.base_prefix) / 'share')
    seen: set[Path] = set()
    out = []
    for p in paths:
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


def _find_msg_file(package: str, kind: str, name: str, search: Sequence[Path]) -> Path:
    for share in search:
        candidate = share / package / kind / f'{name}.msg'
        if candidate.is_file():
            return candidate
    try:  # a ROS install whose prefix is not on AMENT_PREFIX_PATH
        from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

        try:
            candidate = Path(get_package_share_directory(package)) / kind / f'{name}.msg'
        except (PackageNotFoundError, OSError, ValueError):  # OSError: AMENT_PREFIX_PATH unset
            candidate = None
        if candidate is not None and candidate.is_file():
            return candidate
    except ImportError:
        pass
    raise McapError(
        f'no .msg definition for {package}/{kind}/{name} '
        f'(searched {", ".join(str(s) for s in search)})'
    )


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, as written (``pkg/Type``), sorted, unique."""
    deps: set[str] = set()
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            continue
        ftype = re.sub(r'\[.*?\]$', '', parts[0])  # arrays: T[], T[3], T[<=3]
        ftype = re.sub(r'<=\d+$', '', ftype)  # bounded strings: string<=10
        if '=' in parts[0] or ftype in _PRIMITIVES:
            continue
        if '=' in line.split(None, 1)[1].split()[0]:  # constant NAME=VALUE of a primitive
            continue
        if ftype == 'Header':
            deps.add('std_msgs/Header')
        elif '/' in ftype:
            deps.add(ftype)
        else:
            deps.add(f'{package}/{ftype}')
    return sorted(deps)


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise McapError(f"message type name '{type_name}' is not of the form pkg/msg/Type")
    return match.group(1), match.group(2) or 'msg', match.group(3)


def message_definition(type_name: str, search: Sequence[Path] | None = None) -> str:
    r"""
    Full ``ros2msg`` schema text of ``type_name`` with every dependency (rosbag2 layout).

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` (or ``pkg/Type``).
    search : sequence of Path, optional
        Share directories to search; default :func:`msg_search_paths`.

    Returns
    -------
    str
        The main ``.msg`` text, then for every dependency (depth first, each once, in sorted
        order per type) ``\n`` + 80 ``=`` + ``\nMSG: pkg/Type\n`` + its text.

    Raises
    ------
    McapError
        A definition (the type or a dependency) is not found.

    """
    search = list(search) if search is not None else msg_search_paths()
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth > 50:
            raise McapError(f'recursion too deep resolving {type_name}')
        package, kind, short = _split_type_name(name)
        text = _find_msg_file(package, kind, short, search).read_text(encoding='utf-8')
        out = text
        for dep in _msg_dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += f'\n{SEPARATOR}\nMSG: {dep}\n' + text_of(dep, depth + 1)
        return out

    return text_of(type_name, 0)


def stamp_reader(
    type_name: str, search: Sequence[Path] | None = None
) -> Callable[[bytes], int | None] | None:
    """
    Return a function reading the stamp (integer ns) from a CDR message of ``type_name``, or None.

    Types whose first field is ``std_msgs/Header`` (``header.stamp``) or
    ``builtin_interfaces/Time``
    (``rosgraph_msgs/Clock.clock``) start their CDR payload with ``int32 sec, uint32 nanosec``
    right after the 4-byte encapsulation header; no deserialisation needed.
    """
    try:
        package, kind, short = _split_type_name(type_name)
        text = _find_msg_file(
            package, kind, short, list(search) if search is not None else msg_search_paths()
        ).read_text(encoding='utf-8')
    except McapError:
        return None
    first = None
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if line:
            parts = line.split()
            if len(parts) >= 2 and '=' not in line:
                first = parts[0]
                break
    if first not in ('std_msgs/Header', 'Header', 'builtin_interfaces/Time'):
        return None
    le, be = struct.Struct('<iI'), struct.Struct('>iI')

    def read(data: bytes) -> int | None:
        if len(data) < 12:
            return None
        sec, nsec = (le if data[1] & 1 else be).unpack_from(data, 4)
        return sec * 1_000_000_000 + nsec

    return read


# --------------------------------------------------------------------------------------------
# QoS metadata


@dataclass(frozen=True)
class QosSpec:
    """
    One offered QoS profile as rosbag2 records it (policy names as rmw spells them).

    Durations are ``(sec, nsec)``; :data:`_INFINITE` is rmw's infinite duration.
    """

    history: str = 'keep_last'  # keep_last | keep_all | system_default | unknown
    depth: int = 1000
    reliability: str = 'reliable'  # reliable | best_effort | system_default | best_available
    durability: str = 'volatile'  # volatile | transient_local | system_default
    deadline: tuple[int, int] = _INFINITE
    lifespan: tuple[int, int] = _INFINITE
    liveliness: str = 'automatic'  # automatic | manual_by_topic | system_default
    liveliness_lease_duration: tuple[int, int] = _INFINITE
    avoid_ros_namespace_conventions: bool = False


DEFAULT_QOS = QosSpec()


def qos_profiles_yaml(profiles: Iterable[QosSpec]) -> str:
    """Return ``offered_qos_profiles`` text: a YAML sequence as yaml-cpp dumps rosbag2's v9 QoS."""
    lines: list[str] = []
    for p in profiles:
        lines.append(f'- history: {p.history}')
        lines.append(f'  depth: {int(p.depth)}')
        lines.append(f'  reliability: {p.reliability}')
        lines.append(f'  durability: {p.durability}')
        for key in ('deadline', 'lifespan'):
            sec, nsec = getattr(p, key)
            lines += [f'  {key}:', f'    sec: {int(sec)}', f'    nsec: {int(nsec)}']
        lines.append(f'  liveliness: {p.liveliness}')
        sec, nsec = p.liveliness_lease_duration
        lines += ['  liveliness_lease_duration:', f'    sec: {int(sec)}', f'    nsec: {int(nsec)}']
        lines.append(
            '  avoid_ros_namespace_conventions: '
            f'{"true" if p.avoid_ros_namespace_conventions else "false"}'
        )
    return '\n'.join(lines)


def parse_qos_profiles_yaml(text: str) -> list[QosSpec]:
    """
    Inverse of :func:`qos_profiles_yaml` (also accepts rosbag2 v8 integer policies).

    Raises
    ------
    McapError
        The text is not a list of QoS profiles (damaged metadata).

    """
    import yaml

    try:
        return _parse_qos_profiles(yaml.safe_load(text) or [])
    except (yaml.YAMLError, ValueError, TypeError, KeyError, AttributeError) as exc:
        raise McapError(f'unreadable QoS profiles ({type(exc).__name__})') from None


def _parse_qos_profiles(items) -> list[QosSpec]:
    v8 = {
        'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
        'reliability': {
            0: 'system_default',
            1: 'reliable',
            2: 'best_effort',
            3: 'unknown',
            4: 'best_available',
        },
        'durability': {
            0: 'system_default',
            1: 'transient_local',
            2: 'volatile',
            3: 'unknown',
            4: 'best_available',
        },
        'liveliness': {
            0: 'system_default',
            1: 'automatic',
            3: 'manual_by_topic',
            4: 'unknown',
            5: 'best_available',
        },
    }
    out = []
    for item in items:
        kw: dict[str, Any] = {}
        for key, table in v8.items():
            value = item[key]
            kw[key] = table.get(value, 'unknown') if isinstance(value, int) else str(value)
        for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            kw[key] = (int(item[key]['sec']), int(item[key]['nsec']))
        out.append(
            QosSpec(
                depth=int(item['depth']),
                avoid_ros_namespace_conventions=bool(item['avoid_ros_namespace_conventions']),
                **kw,
            )
        )
    return out


def _rosbag2_serialized_metadata(
    *,
    message_count: int,
    start_ns: int,
    duration_ns: int,
    file_name: str,
    custom: Mapping[str, str],
    ros_distro: str,
) -> str:
    """
    ``serialized_metadata`` of the ``rosbag2`` metadata record (BagMetadata, version 9).

    Same keys as rosbag2's ``YAML::convert<BagMetadata>`` writes for version 9. The topic list is
    left empty on purpose: rosbag2's MCAP reader rebuilds it from the channel records (names,
    types, ``offered_qos_profiles``) and the statistics record, and how a topic's QoS is spelled
    inside this YAML (a string, or a list of maps) differs between rosbag2 releases, so an empty
    list decodes with every one of them. Per-topic counts are in the ``maglev_recorder`` record.
    """
    import yaml

    meta = {
        'version': ROSBAG2_METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(duration_ns)},
        'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
        'message_count': int(message_count),
        'topics_with_message_count': [],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [
            {
                'path': file_name,
                'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
                'duration': {'nanoseconds': int(duration_ns)},
                'message_count': int(message_count),
            }
        ],
        'custom_data': {str(k): str(v) for k, v in custom.items()},
        'ros_distro': ros_distro,
    }
    return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False).strip()


# --------------------------------------------------------------------------------------------
# writer


class _DirectStream:
    """Unbuffered binary sink: every write goes to the OS at once (survives SIGKILL)."""

    def __init__(self, raw: IO[bytes], close: bool):
        self._raw = raw
        self._close = close
        self._pos = raw.tell() if raw.seekable() else 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = self._raw.write(view)
            if n is None:  # non-blocking raw stream: retry
                continue
            view = view[n:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self._raw.flush()

    def close(self) -> None:
        if self._close:
            self._raw.close()


class McapRecordingWriter:
    """
    Typed, crash-safe ROS 2 MCAP writer for serialized (CDR) messages.

    Parameters
    ----------
    output : str, Path or binary stream
        File to create, or a writable binary stream (``BytesIO``); a stream is not closed.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Upper bound of a chunk's uncompressed size, bytes.
    chunk_duration : float
        Upper bound, seconds, of the log-time span and of the publish-time span of one chunk; a
        chunk is closed and written out when the next message would exceed it. This bounds what
        a crash (``SIGKILL``) can lose.
    run_metadata : mapping of str to str, optional
        Stored as the ``maglev_run`` metadata record (parameters, scenario, seed, version ...).
    ros_distro : str
        ``ros_distro`` of the ``rosbag2`` metadata record.

    Notes
    -----
    Times are integer nanoseconds. ``finish()`` may be called more than once and is called by
    ``__exit__``; after it, ``write`` raises :class:`McapError`.

    """

    def __init__(
        self,
        output: str | os.PathLike | IO[bytes],
        *,
        compression: str = 'zstd',
        chunk_size: int = 1 << 20,
        chunk_duration: float = 0.5,
        run_metadata: Mapping[str, str] | None = None,
        ros_distro: str = 'jazzy',
        library: str | None = None,
    ):
        from maglev_ros import __version__
        from mcap.writer import CompressionType, Writer

        comp = {
            'zstd': CompressionType.ZSTD,
            'lz4': CompressionType.LZ4,
            'none': CompressionType.NONE,
        }
        if compression not in comp:
            raise McapError(f"compression '{compression}' not supported (zstd, lz4, none)")
        if chunk_duration <= 0 or chunk_size <= 0:
            raise McapError('chunk_duration and chunk_size must be > 0')
        if isinstance(output, (str, os.PathLike)):
            self._path: Path | None = Path(output)
            try:
                raw = open(self._path, 'wb', buffering=0)
            except OSError as exc:
                raise McapError(f'cannot create {self._path}: {exc.strerror}') from None
            self._stream = _DirectStream(raw, close=True)
        else:
            self._path = None
            self._stream = _DirectStream(output, close=False)
        self._compression = compression
        self._chunk_duration_ns = int(round(chunk_duration * 1e9))
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=comp[compression],
            enable_crcs=True,
            use_chunking=True,
        )
        self._writer.start(
            profile='ros2', library=library or f'maglev_ros/{__version__} mcap-python'
        )
        self._ros_distro = ros_distro
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topic_info: dict[str, tuple[str, str, tuple[QosSpec, ...]]] = (
            {}
        )  # topic -> (type, qos yaml, qos)
        self._counts: dict[str, int] = {}
        self._bytes = 0
        self._first_log: int | None = None
        self._last_log: int | None = None
        self._chunk_log0: int | None = None
        self._chunk_pub: dict[int, list[int]] = (
            {}
        )  # channel -> [min, max] publish time in the open chunk
        self._chunks = 0
        self._finished = False
        self._run_metadata = {str(k): str(v) for k, v in (run_metadata or {}).items()}
        # written first, so that a crashed and recovered file still has them
        self._writer.add_metadata(
            ROSBAG2_METADATA_NAME, {'serialized_metadata': self._rosbag2_metadata()}
        )
        if self._run_metadata:
            self._writer.add_metadata(RUN_METADATA_NAME, self._run_metadata)
        self._stream.flush()

    # -- properties
    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._counts)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    @property
    def bytes_written(self) -> int:
        """Return the serialized message payload written so far, bytes."""
        return self._bytes

    @property
    def chunks_closed(self) -> int:
        return self._chunks

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def topics(self) -> dict[str, str]:
        """Return the registered topics and their types."""
        return {t: info[0] for t, info in self._topic_info.items()}

    def has_topic(self, topic: str) -> bool:
        """Tell whether ``topic`` is registered (cheap: called for every message recorded)."""
        return topic in self._channels

    # -- writing
    def _check_open(self) -> None:
        if self._finished:
            raise McapError('writer already finished')

    def add_channel(
        self,
        topic: str,
        type_name: str,
        qos: Sequence[QosSpec] = (DEFAULT_QOS,),
        definition: str | None = None,
    ) -> int:
        """
        Register ``topic`` of ``type_name`` (``pkg/msg/Type``); returns the channel id.

        The schema text is resolved with :func:`message_definition` unless given. Registering the
        same topic again with the same type returns the existing id.
        """
        self._check_open()
        if topic in self._channels:
            if self._topic_info[topic][0] != type_name:
                raise McapError(
                    f'topic {topic} already registered with type {self._topic_info[topic][0]}'
                )
            return self._channels[topic]
        if type_name not in self._schemas:
            text = definition if definition is not None else message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                type_name, 'ros2msg', text.encode()
            )
        qos_yaml = qos_profiles_yaml(qos)
        cid = self._writer.register_channel(
            topic,
            'cdr',
            self._schemas[type_name],
            {'offered_qos_profiles': qos_yaml, 'topic_type_hash': ''},
        )
        self._channels[topic] = cid
        self._topic_info[topic] = (type_name, qos_yaml, tuple(qos))
        self._counts[topic] = 0
        return cid

    def write(
        self,
        topic: str,
        data: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int = 0,
    ) -> None:
        """
        Append one serialized message (CDR bytes) on a registered ``topic``.

        ``log_time`` is the receive time, ``publish_time`` the header stamp (or send time);
        both integer ns. Defaults: ``publish_time = log_time``.
        """
        self._check_open()
        try:
            cid = self._channels[topic]
        except KeyError:
            raise McapError(f'topic {topic} not registered (add_channel first)') from None
        log_time = int(log_time)
        publish_time = log_time if publish_time is None else int(publish_time)
        span = self._chunk_pub.get(cid)
        if self._chunk_log0 is not None and (
            log_time - self._chunk_log0 >= self._chunk_duration_ns
            or (
                span is not None
                and max(publish_time, span[1]) - min(publish_time, span[0])
                >= self._chunk_duration_ns
            )
        ):
            self.flush()
            span = None
        if self._chunk_log0 is None:
            self._chunk_log0 = log_time
        if span is None:
            self._chunk_pub[cid] = [publish_time, publish_time]
        elif publish_time < span[0]:
            span[0] = publish_time
        elif publish_time > span[1]:
            span[1] = publish_time
        self._writer.add_message(cid, log_time, data, publish_time, sequence)
        self._counts[topic] += 1
        self._bytes += len(data)
        if self._first_log is None:
            self._first_log = log_time
        self._last_log = log_time

    def flush(self) -> None:
        """Close the open chunk (if any) and hand everything written so far to the OS."""
        self._check_open()
        if self._chunk_log0 is not None:
            self._chunks += 1
        self._writer.flush()
        self._chunk_log0 = None
        self._chunk_pub.clear()

    def flush_if_older(self, now_ns: int) -> bool:
        """
        Close the open chunk if its first message is ``chunk_duration`` or more before ``now_ns``.

        Call it from a periodic timer so that a quiet topic does not keep data in memory.
        """
        if (
            not self._finished
            and self._chunk_log0 is not None
            and now_ns - self._chunk_log0 >= self._chunk_duration_ns
        ):
            self.flush()
            return True
        return False

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (closes the open chunk first)."""
        self._check_open()
        self.flush()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._stream.flush()

    def _rosbag2_metadata(self) -> str:
        start = self._first_log or 0
        dur = (self._last_log - self._first_log) if self._first_log is not None else 0
        return _rosbag2_serialized_metadata(
            message_count=self.message_count,
            start_ns=start,
            duration_ns=dur,
            file_name=self._path.name if self._path else 'stream.mcap',
            custom={
                f'maglev.{k}': v for k, v in self._run_metadata.items() if k != 'parameters_yaml'
            },
            ros_distro=self._ros_distro,
        )

    def finish(self) -> None:
        """
        Close the last chunk, write the final ``rosbag2`` metadata, summary and footer.

        Idempotent.
        """
        if self._finished:
            return
        self.flush()
        self._writer.add_metadata(
            ROSBAG2_METADATA_NAME, {'serialized_metadata': self._rosbag2_metadata()}
        )
        self._writer.finish()
        self._stream.flush()
        if self._path is not None:
            try:
                os.fsync(self._stream._raw.fileno())
            except (OSError, AttributeError, io.UnsupportedOperation):
                pass
        self._stream.close()
        self._finished = True

    def __enter__(self) -> 'McapRecordingWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.finish()


# --------------------------------------------------------------------------------------------
# reader


class RecordedMessage(NamedTuple):
    """One message of a log: topic, ROS type, receive time (ns), header stamp (ns), CDR bytes."""

    topic: str
    type: str  # noqa: A003 (a public field name, the ROS type as in rosbag2)
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ReadReport:
    """What reading a file found: complete or not, how much was readable, what was wrong."""

    path: str
    file_size: int = 0
    complete: bool = False  # footer reached, nothing damaged
    messages: int = 0
    chunks: int = 0
    corrupt_chunks: int = 0
    bytes_readable: int = 0  # offset up to which records could be parsed
    first_log_time: int | None = None
    last_log_time: int | None = None
    counts: dict[str, int] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """Log-time span of the readable messages, s."""
        if self.first_log_time is None or self.last_log_time is None:
            return 0.0
        return (self.last_log_time - self.first_log_time) / 1e9

    def summary(self) -> str:
        state = 'complete' if self.complete else 'DAMAGED'
        text = (
            f'{self.path}: {state}; {self.messages} messages readable over {self.duration:.3f} s '
            f'({self.bytes_readable} of {self.file_size} bytes parsed, {self.chunks} chunks'
            f'{f", {self.corrupt_chunks} corrupt chunks skipped" if self.corrupt_chunks else ""})'
        )
        if self.errors:
            text += '; ' + '; '.join(self.errors)
        return text


class McapRecordingReader:
    """
    Sequential, damage-tolerant reader of ROS 2 MCAP files (no summary section needed).

    Reads records in file order; a chunk whose CRC or compression is broken is skipped (counted),
    a truncated tail ends the iteration. After iteration :attr:`report` says what was readable.
    Schemas, channels and metadata records seen are in :attr:`schemas`, :attr:`channels`,
    :attr:`metadata`.

    Raises
    ------
    McapError
        The source is not an MCAP file (or cannot be opened). With ``strict=True`` also on any
        damage, after the readable messages before it were yielded.

    """

    def __init__(self, source: str | os.PathLike | bytes | IO[bytes], *, strict: bool = False):
        self.strict = strict
        if isinstance(source, (bytes, bytearray, memoryview)):
            self._data = bytes(source)
            self.path = '<bytes>'
        elif isinstance(source, (str, os.PathLike)):
            self.path = str(source)
            try:
                self._data = Path(source).read_bytes()
            except OSError as exc:
                raise McapError(f'cannot read {source}: {exc.strerror}') from None
        else:
            self._data = source.read()
            self.path = getattr(source, 'name', '<stream>')
        self.report = ReadReport(path=self.path, file_size=len(self._data))
        self.schemas: dict[int, tuple[str, str, bytes]] = {}  # id -> (name, encoding, data)
        self.channels: dict[int, tuple[str, int, str, dict[str, str]]] = (
            {}
        )  # id -> (topic, schema, enc, meta)
        self.metadata: dict[str, dict[str, str]] = {}
        self.header_profile: str | None = None
        from mcap.data_stream import ReadDataStream
        from mcap.stream_reader import read_magic

        if len(self._data) < 8:
            raise McapError(f'{self.path}: not an MCAP file (only {len(self._data)} bytes)')
        try:
            read_magic(ReadDataStream(io.BytesIO(self._data[:8])))
        except Exception:
            raise McapError(
                f'{self.path}: not an MCAP file (bad magic {self._data[:8]!r})'
            ) from None

    def _damage(self, message: str) -> None:
        self.report.errors.append(message)
        if self.strict:
            raise McapError(f'{self.path}: {message}')

    def _handle(self, record, topics: frozenset[str] | None) -> Iterator[RecordedMessage]:
        from mcap.records import Channel, Header, Message, Metadata, Schema

        if isinstance(record, Message):
            ch = self.channels.get(record.channel_id)
            if ch is None:
                self._damage(f'message on unknown channel {record.channel_id}')
                return
            topic = ch[0]
            if topics is not None and topic not in topics:
                return
            schema = self.schemas.get(ch[1])
            r = self.report
            r.messages += 1
            r.counts[topic] = r.counts.get(topic, 0) + 1
            if r.first_log_time is None:
                r.first_log_time = record.log_time
            r.last_log_time = (
                record.log_time
                if r.last_log_time is None
                else max(r.last_log_time, record.log_time)
            )
            yield RecordedMessage(
                topic,
                schema[0] if schema else '',
                record.log_time,
                record.publish_time,
                bytes(record.data),
            )
        elif isinstance(record, Schema):
            data = bytes(record.data)
            try:
                data.decode('utf-8')
            except UnicodeDecodeError:
                # a ros2msg definition is text: this one is damaged (seen: a flipped bit); kept
                # empty, so that readers fall back to the type's installed definition
                self._damage(f'schema {record.id} ({record.name}): definition is not UTF-8 text')
                data = b''
            self.schemas[record.id] = (record.name, record.encoding, data)
        elif isinstance(record, Channel):
            self.channels[record.id] = (
                record.topic,
                record.schema_id,
                record.message_encoding,
                dict(record.metadata),
            )
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Header):
            self.header_profile = record.profile

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """Yield every readable message in file order (optionally only ``topics``)."""
        from mcap.records import Chunk, Footer
        from mcap.stream_reader import breakup_chunk, StreamReader

        wanted = frozenset(topics) if topics is not None else None
        stream = io.BytesIO(self._data)
        reader = StreamReader(
            stream,
            emit_chunks=True,
            validate_crcs=False,
            record_size_limit=max(len(self._data), 1024),
        )
        records = reader.records
        saw_footer = False
        while True:
            before = stream.tell()
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # truncated or garbled record stream: the rest is unreadable
                self.report.bytes_readable = before
                kind = (
                    'truncated'
                    if stream.tell() >= len(self._data) or 'EndOfFile' in type(exc).__name__
                    else 'corrupt record'
                )
                if before >= len(self._data):
                    self._damage(
                        f'no footer: the file ends after the record at byte {before} '
                        f'(the writer did not finish: killed?)'
                    )
                elif kind == 'truncated':
                    self._damage(f'truncated: records end at byte {before} of {len(self._data)}')
                else:
                    detail = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
                    self._damage(
                        f'corrupt record at byte {before} of {len(self._data)} ({detail})'
                    )
                break
            self.report.bytes_readable = stream.tell()
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:
                    self.report.corrupt_chunks += 1
                    self._damage(f'corrupt chunk at byte {before} skipped ({type(exc).__name__})')
                    continue
                self.report.chunks += 1
                for rec in inner:
                    yield from self._handle(rec, wanted)
            elif isinstance(record, Footer):
                saw_footer = True
            else:
                yield from self._handle(record, wanted)
        self.report.complete = saw_footer and not self.report.errors
        if not saw_footer and not any(
            e.startswith(('truncated', 'corrupt record', 'no footer')) for e in self.report.errors
        ):
            self._damage('no footer (file not finished)')
        if self.report.messages == 0 and not self.report.complete and wanted is None:
            if not self.schemas and not self.channels:
                raise McapError(
                    f'{self.path}: no readable MCAP data ({"; ".join(self.report.errors)})'
                )

    def __iter__(self) -> Iterator[RecordedMessage]:
        return self.messages()


def read_messages(
    source, topics: Iterable[str] | None = None, *, strict: bool = False
) -> tuple[list[RecordedMessage], ReadReport]:
    """Read every readable message of a file into a list; returns ``(messages, report)``."""
    reader = McapRecordingReader(source, strict=strict)
    msgs = list(reader.messages(topics))
    return msgs, reader.report


def read_metadata(source) -> dict[str, dict[str, str]]:
    """Metadata records of a file (``maglev_run``, ``rosbag2`` ...), by name."""
    reader = McapRecordingReader(source)
    for _ in reader.messages():
        pass
    return reader.metadata


def recover(
    source: str | os.PathLike, output: str | os.PathLike, *, compression: str = 'zstd'
) -> ReadReport:
    """
    Rewrite the readable part of a truncated or damaged MCAP file as a finished file.

    The equivalent of ``mcap recover``; the command line is ``maglev replay --recover PATH``.
    Schemas, channels (with their QoS metadata), metadata records and every message in a
    readable chunk are kept, with their original times. Returns the :class:`ReadReport` of the
    damaged input (how many messages, how much time was readable).
    """
    reader = McapRecordingReader(source)
    msgs = list(reader.messages())
    run_meta = reader.metadata.get(RUN_METADATA_NAME, {})
    if Path(output).resolve() == Path(source).resolve():
        raise McapError('recover: output must differ from the input')
    # written under a temporary name and renamed when finished: a recovery that fails leaves
    # nothing under the output's name
    target = Path(output)
    partial = target.with_name(f'.{target.name}.partial')
    kept: set[str] = set()
    try:
        with McapRecordingWriter(partial, compression=compression, run_metadata=run_meta) as out:
            for _cid, (topic, sid, _enc, meta) in reader.channels.items():
                name, _encoding, data = reader.schemas.get(sid, ('', '', b''))
                qos = [DEFAULT_QOS]
                if meta.get('offered_qos_profiles'):
                    try:
                        qos = parse_qos_profiles_yaml(meta['offered_qos_profiles'])
                    except McapError as exc:
                        reader.report.errors.append(f'{topic}: {exc}; default QoS written')
                try:
                    out.add_channel(topic, name, qos, definition=data.decode() if data else None)
                except McapError as exc:  # no usable schema (a damaged type name, a conflict)
                    reader.report.errors.append(f'{topic}: channel dropped ({exc})')
                    continue
                kept.add(topic)
            for m in msgs:
                if m.topic in kept:
                    out.write(m.topic, m.data, m.log_time, m.publish_time)
            out.add_metadata(
                'recovery',
                {
                    'source': str(source),
                    'source_report': reader.report.summary(),
                    'recovered_at_ns': str(time.time_ns()),
                },
            )
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return reader.report
