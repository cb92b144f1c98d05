"""
Log testbed data to rerun (rerun-sdk 0.41), without rclpy.

Entity tree (one timeline, ``sim_time``, a duration taken from the message stamps):

* ``plant/<field>``, ``aero/<field>``, ``sensor/<field>``, ``controller/<field>`` — scalars of the
  JointState topics (``plant/gap`` m, ``plant/current`` A, ``controller/voltage`` V,
  ``aero/speed`` m/s, ``aero/lift`` N, ...), every field of :mod:`maglev_ros.io.topics`;
* ``monitor/eigenvalues/model``, ``monitor/eigenvalues/data``, ``monitor/eigenvalues/continuous``
  — the closed-loop eigenvalues as points in the complex plane (x = real part, y = imaginary
  part, 1/s), one set per monitor message;
* ``monitor/damping_ratio`` (data-driven pair), ``monitor/margin`` (speed margin to the nearest
  sampled critical speed, %), and every other monitor channel as ``monitor/eig/<field>`` /
  ``monitor/margins/<field>`` scalars;
* ``monitor/flags`` — ``/diagnostics`` statuses as text events (each change of level, and every
  WARN/ERROR message).

Scalars are buffered and sent in columns (``rr.send_columns``), so 1 kHz topics cost little.
:class:`RerunView` takes plain values (live bridge) or CDR bytes with the schema (offline
conversion of an MCAP log, :func:`convert_mcap`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from maglev_ros.io import topics as T

__all__ = [
    'RerunMissing',
    'RerunSinkError',
    'RerunView',
    'entity_prefix',
    'convert_mcap',
    'require_rerun',
    'viewer_executable',
    'INSTALL_HINT',
]

INSTALL_HINT = 'rerun-sdk is not installed; install it with: pip install rerun-sdk==0.41.0'
TIMELINE = 'sim_time'

_PREFIX = {
    T.PLANT_STATE: 'plant',
    T.AERO_STATE: 'aero',
    T.SENSOR_MEASUREMENT: 'sensor',
    T.CONTROLLER_COMMAND: 'controller',
    T.MONITOR_EIGENVALUES: 'monitor/eig',
    T.MONITOR_MARGINS: 'monitor/margins',
}
_EIG_SETS = {'model': 'model', 'data': 'data', 'continuous': 'model_continuous'}


class RerunMissing(RuntimeError):
    """rerun-sdk cannot be imported."""


def viewer_executable() -> str | None:
    """
    Return the ``rerun`` viewer installed with this interpreter's rerun-sdk, if there is one.

    ``None`` lets rerun search ``PATH`` as usual (a viewer installed some other way).
    """
    import shutil
    import sys

    return shutil.which('rerun', path=str(Path(sys.executable).parent))


class RerunSinkError(RuntimeError):
    """The viewer cannot be spawned or reached, or the .rrd file cannot be written."""


def require_rerun():
    """Import and return ``rerun``, or raise :class:`RerunMissing` with the install hint."""
    try:
        import rerun as rr
    except ImportError:
        raise RerunMissing(INSTALL_HINT) from None
    return rr


def entity_prefix(topic: str) -> str:
    """Entity path prefix of a JointState topic: ``/maglev/plant/state`` -> ``plant``."""
    if topic in _PREFIX:
        return _PREFIX[topic]
    parts = [p for p in topic.split('/') if p and p != 'maglev']
    return '/'.join(parts) or 'root'


class RerunView:
    """
    Feeds rerun from testbed messages.

    Parameters
    ----------
    sink : {'rrd', 'spawn', 'connect', 'memory'}
        Where the data goes: an ``.rrd`` file (``path``), a newly spawned viewer, a running
        viewer (``url``, default rerun's local gRPC address), or an in-memory buffer.
    path : str or Path, optional
        ``.rrd`` output for ``sink='rrd'``.
    url : str, optional
        Viewer address for ``sink='connect'``.
    flush_samples : int
        Buffered samples per entity before they are sent as one column batch.
    application_id : str
        rerun application id.

    Raises
    ------
    RerunMissing
        rerun-sdk is not installed.

    """

    def __init__(
        self,
        sink: str = 'rrd',
        *,
        path: str | Path | None = None,
        url: str | None = None,
        flush_samples: int = 2000,
        application_id: str = 'maglev_ros',
        recording_id: str | None = None,
    ):
        rr = require_rerun()
        import numpy as np

        self._rr = rr
        self._np = np
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.sink = sink
        try:
            if sink == 'rrd':
                if path is None:
                    raise ValueError("sink 'rrd' needs a path")
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                self.rec.save(str(path))
            elif sink == 'spawn':
                # the viewer of the pinned rerun-sdk (next to this interpreter), given to this
                # spawn only: the process-wide PATH stays as it was (its children inherit it)
                rr.spawn(recording=self.rec, executable_path=viewer_executable())
            elif sink == 'connect':
                if url:
                    self.rec.connect_grpc(url)
                else:
                    self.rec.connect_grpc()
            elif sink == 'memory':
                self.memory = self.rec.memory_recording()
            else:
                raise ValueError(f"sink '{sink}' not one of rrd, spawn, connect, memory")
        except (RuntimeError, OSError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RerunSinkError(f'rerun {sink}: {first}') from None
        self._flush_samples = int(flush_samples)
        self._buf: dict[str, tuple[list[int], list[float]]] = {}
        self._flags: dict[str, tuple[int, str]] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self._decoders: dict[str, object] = {}

    # -- scalars
    def scalar(self, entity: str, stamp_ns: int, value: float) -> None:
        """Buffer one scalar sample of ``entity`` at ``stamp_ns`` (sim time, ns)."""
        times, values = self._buf.setdefault(entity, ([], []))
        times.append(int(stamp_ns))
        values.append(float(value))
        self.counts[entity] = self.counts.get(entity, 0) + 1
        if len(times) >= self._flush_samples:
            self._send(entity)

    def _send(self, entity: str) -> None:
        times, values = self._buf.get(entity, ([], []))
        if not times:
            return
        rr, np = self._rr, self._np
        rr.send_columns(
            entity,
            indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype='timedelta64[ns]'))],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
            recording=self.rec,
        )
        self._buf[entity] = ([], [])

    def flush(self) -> None:
        """Send every buffered sample."""
        for entity in list(self._buf):
            self._send(entity)

    # -- typed inputs
    def joint_state(
        self, topic: str, stamp_ns: int, names: Sequence[str], positions: Sequence[float]
    ) -> None:
        """One JointState message: each ``name[i]`` becomes the scalar ``<prefix>/<name>``."""
        prefix = entity_prefix(topic)
        values = dict(zip(names, positions))
        for name, value in values.items():
            if value is not None and math.isfinite(value):
                self.scalar(f'{prefix}/{name}', stamp_ns, value)
        if topic == T.MONITOR_EIGENVALUES:
            self._eigenvalues(stamp_ns, values)
            damping = values.get('data_pair_damping')
            if damping is not None and math.isfinite(damping) and values.get('data_valid', 1.0):
                self.scalar('monitor/damping_ratio', stamp_ns, damping)
        elif topic == T.MONITOR_MARGINS:
            frac = values.get('speed_margin_fraction')
            if frac is not None and math.isfinite(frac):
                self.scalar('monitor/margin', stamp_ns, 100.0 * frac)

    def _eigenvalues(self, stamp_ns: int, values: Mapping[str, float]) -> None:
        rr = self._rr
        for label, key in _EIG_SETS.items():
            re_, im = values.get(f'{key}_pair_real'), values.get(f'{key}_pair_imag')
            root = values.get(f'{key}_real_root')
            if label == 'data' and not values.get('data_valid', 1.0):
                continue
            points = []
            if re_ is not None and im is not None and math.isfinite(re_) and math.isfinite(im):
                points += [(re_, im), (re_, -im)]
            if root is not None and math.isfinite(root):
                points.append((root, 0.0))
            if points:
                self.rec.set_time(TIMELINE, duration=self._np.timedelta64(int(stamp_ns), 'ns'))
                rr.log(
                    f'monitor/eigenvalues/{label}',
                    rr.Points2D(points, radii=0.05),
                    recording=self.rec,
                )
                entity = f'monitor/eigenvalues/{label}'
                self.counts[entity] = self.counts.get(entity, 0) + 1

    def diagnostics(self, stamp_ns: int, statuses: Iterable[tuple[int, str, str]]) -> None:
        """
        ``/diagnostics``: ``(level, name, message)`` per status -> ``monitor/flags`` text events.

        A status is logged when its level changes, and every time while it is WARN or worse
        and its message changes.
        """
        rr = self._rr
        levels = {0: 'INFO', 1: 'WARN', 2: 'ERROR', 3: 'DEBUG'}
        for level, name, message in statuses:
            level = int(level)
            prev = self._flags.get(name)
            if prev is not None and prev[0] == level and (level == 0 or prev[1] == message):
                continue
            self._flags[name] = (level, message)
            self.rec.set_time(TIMELINE, duration=self._np.timedelta64(int(stamp_ns), 'ns'))
            rr.log(
                'monitor/flags',
                rr.TextLog(f'{name}: {message}', level=levels.get(level, 'INFO')),
                recording=self.rec,
            )
            self.counts['monitor/flags'] = self.counts.get('monitor/flags', 0) + 1

    # -- serialized input (offline)
    def cdr(self, topic: str, type_name: str, schema_text: str, data: bytes) -> None:
        """One recorded message (CDR bytes) with its ``ros2msg`` schema text."""
        if type_name not in ('sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray'):
            return
        decode = self._decoders.get(type_name)
        if decode is None:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory

            decode = DecoderFactory().decoder_for(
                'cdr', Schema(id=1, name=type_name, encoding='ros2msg', data=schema_text.encode())
            )
            self._decoders[type_name] = decode
        msg = decode(data)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if type_name == 'sensor_msgs/msg/JointState':
            self.joint_state(topic, stamp, list(msg.name), list(msg.position))
        else:
            self.diagnostics(
                stamp,
                [
                    (s.level if isinstance(s.level, int) else ord(s.level), s.name, s.message)
                    for s in msg.status
                ],
            )

    def close(self) -> None:
        """Send what is buffered and flush the sink (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            self.rec.flush(timeout_sec=10.0)
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RerunSinkError(f'rerun {self.sink}: {first}') from None
        finally:
            try:
                self.rec.disconnect()
            except Exception:  # noqa: BLE001 - some sinks have nothing to disconnect
                pass

    def __enter__(self) -> 'RerunView':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def convert_mcap(
    mcap_path: str | Path, rrd_path: str | Path, *, topics: Iterable[str] | None = None
):
    """
    Convert an MCAP log to an ``.rrd`` file; returns ``(entity counts, read report)``.

    A damaged log is converted as far as it is readable (see the report).
    """
    from maglev_ros.io import mcap_io

    reader = mcap_io.McapRecordingReader(mcap_path)
    with RerunView('rrd', path=rrd_path) as view:
        schema_by_topic: dict[str, str] = {}
        for m in reader.messages(topics):
            text = schema_by_topic.get(m.topic)
            if text is None:
                for topic, sid, _enc, _meta in reader.channels.values():
                    if topic == m.topic:
                        text = reader.schemas[sid][2].decode()
                schema_by_topic[m.topic] = text or ''
            view.cdr(m.topic, m.type, text, m.data)
    return dict(view.counts), reader.report
