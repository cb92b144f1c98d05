"""
Log testbed data to rerun (rerun-sdk 0.41), without rclpy.

Entity tree (timeline ``sim_time``, a duration taken from the message stamps; beside it
``wall_time``, when each message was recorded or, live, received):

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
WALL_TIMELINE = 'wall_time'
"""Beside the stamps: when the message was recorded (MCAP log time) or received (live)."""
KMH = 3.6
VIEW_RATE = 100.0
"""Hz: default rate of the viewed 1 kHz series (0: every sample)."""
REFERENCE_PERIOD_NS = 1_000_000_000
"""Constant reference lines (nominal gap, limits, zero) are logged once per second of stamps."""
INTERVAL_SHOWN = 0.2
"""The data prediction's 90 % interval is drawn while narrower than this fraction of it."""
TRAIL_PERIOD_NS = 1_000_000_000
TRAIL_POINTS = 300
"""The s-plane trail: one data estimate per second of stamps, the last 300 (5 min)."""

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
    view_rate : float, Hz
        Rate at which the 1 kHz series are kept (:data:`VIEW_RATE`; 0: every sample). The
        10 Hz monitor series are below it and kept whole.
    nominal_gap, contact_gap, stop_gap : float, m
        Reference lines of the gap view.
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
        view_rate: float = VIEW_RATE,
        nominal_gap: float = 0.01,
        contact_gap: float = 0.002,
        stop_gap: float = 0.03,
    ):
        rr = require_rerun()
        import numpy as np

        from maglev_ros.io import rerun_blueprint

        if not (view_rate >= 0 and math.isfinite(view_rate)):
            raise ValueError(f'view_rate must be >= 0 Hz (0: full rate), got {view_rate!r}')
        self._rr = rr
        self._np = np
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self.sink = sink
        layout = rerun_blueprint.blueprint(TIMELINE)
        try:
            if sink == 'rrd':
                if path is None:
                    raise ValueError("sink 'rrd' needs a path")
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                self.rec.save(str(path), default_blueprint=layout)
            elif sink == 'spawn':
                # the viewer of the pinned rerun-sdk (next to this interpreter), given to this
                # spawn only: the process-wide PATH stays as it was (its children inherit it)
                rr.spawn(
                    recording=self.rec,
                    executable_path=viewer_executable(),
                    default_blueprint=layout,
                )
            elif sink == 'connect':
                self.rec.connect_grpc(url or None, default_blueprint=layout)
            elif sink == 'memory':
                self.memory = self.rec.memory_recording()
                self.rec.send_blueprint(layout)
            else:
                raise ValueError(f"sink '{sink}' not one of rrd, spawn, connect, memory")
        except (RuntimeError, OSError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RerunSinkError(f'rerun {sink}: {first}') from None
        self._flush_samples = int(flush_samples)
        # 1 kHz series are kept at view_rate: the pair oscillates at ~1 Hz, and 100 samples per
        # cycle draw its peaks within 0.05 % (1 - cos(pi/100)); the recording keeps full rate
        self._period_ns = int(round(1e9 / view_rate)) if view_rate > 0 else 0
        self._last_kept: dict[str, int] = {}
        self._refs = {
            'gap/nominal_mm': 1e3 * nominal_gap,
            'gap/rail_contact_mm': 1e3 * contact_gap,
            'gap/lower_stop_mm': 1e3 * stop_gap,
            'real_parts/pair/zero': 0.0,
        }
        self._trail: list[tuple[float, float, float]] = []
        self._last_speed = math.nan
        self._last_plant_stamp: int | None = None
        self._trail_stamp = None
        self._buf: dict[str, tuple[list[int], list[float], list[int]]] = {}
        self._wall_ns: int | None = None
        self._flags: dict[str, tuple[int, str]] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self._decoders: dict[str, object] = {}
        self._style(rerun_blueprint)

    def _style(self, layout) -> None:
        """Log the layout's static styles: legend names, colours, widths; the s-plane axes."""
        rr = self._rr
        for series in layout.SERIES:
            rr.log(
                series.path,
                rr.SeriesLines(
                    colors=[layout.COLOURS[series.colour]],
                    names=[series.name],
                    widths=[series.width],
                ),
                static=True,
                recording=self.rec,
            )
        rr.log(
            f'{layout.S_PLANE}/axes',
            rr.LineStrips2D(
                [[(0.0, -9.0), (0.0, 9.0)], [(-7.0, 0.0), (1.5, 0.0)]],
                colors=[layout.COLOURS['grey']],
                radii=0.015,
                labels=['imaginary axis', 'real axis'],
            ),
            static=True,
            recording=self.rec,
        )
        self._point_style = {
            'model': layout.COLOURS['blue'],
            'continuous': layout.COLOURS['green'],
            'data': layout.COLOURS['orange'],
        }

    # -- scalars
    def scalar(
        self, entity: str, stamp_ns: int, value: float, period_ns: int | None = None
    ) -> None:
        """
        Buffer one scalar sample of ``entity`` at ``stamp_ns`` (sim time, ns).

        Samples closer than ``period_ns`` (default: one view-rate period) to the last one kept
        of the same entity are dropped.
        """
        period = self._period_ns if period_ns is None else period_ns
        if period:
            last = self._last_kept.get(entity)
            # half a 1 kHz step of slack: stamps are whole steps, the period may not be
            if last is not None and stamp_ns - last < period - 500_000:
                return
            self._last_kept[entity] = stamp_ns
        times, values, walls = self._buf.setdefault(entity, ([], [], []))
        times.append(int(stamp_ns))
        values.append(float(value))
        walls.append(-1 if self._wall_ns is None else self._wall_ns)
        self.counts[entity] = self.counts.get(entity, 0) + 1
        if len(times) >= self._flush_samples:
            self._send(entity)

    def at_wall_time(self, wall_ns: int | None) -> None:
        """Wall-clock time (ns since the epoch) of the samples that follow (``wall_time``)."""
        self._wall_ns = None if wall_ns is None else int(wall_ns)

    def _send(self, entity: str) -> None:
        times, values, walls = self._buf.get(entity, ([], [], []))
        if not times:
            return
        rr, np = self._rr, self._np
        indexes = [rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype='timedelta64[ns]'))]
        if min(walls) >= 0:  # every sample has its wall time
            indexes.append(
                rr.TimeColumn(WALL_TIMELINE, timestamp=np.asarray(walls, dtype='datetime64[ns]'))
            )
        rr.send_columns(
            entity,
            indexes=indexes,
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
            recording=self.rec,
        )
        self._buf[entity] = ([], [], [])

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
        self._story(topic, stamp_ns, values)
        if topic == T.MONITOR_EIGENVALUES:
            self._eigenvalues(stamp_ns, values)
            damping = values.get('data_pair_damping')
            if damping is not None and math.isfinite(damping) and values.get('data_valid', 1.0):
                self.scalar('monitor/damping_ratio', stamp_ns, damping)
        elif topic == T.MONITOR_MARGINS:
            frac = values.get('speed_margin_fraction')
            if frac is not None and math.isfinite(frac):
                self.scalar('monitor/margin', stamp_ns, 100.0 * frac)

    def _story(self, topic: str, stamp_ns: int, values: Mapping[str, float]) -> None:
        """Log the layout's series (display units) from one message's channels."""
        out: list[tuple[str, float | None]] = []
        get = values.get
        if topic == T.PLANT_STATE:
            self._last_plant_stamp = stamp_ns
            gap, current = get('gap'), get('current')
            out += [('gap/gap_mm', None if gap is None else 1e3 * gap)]
            out += [('electrical/current_A', current)]
            for ref, value in self._refs.items():
                if ref.startswith('gap/'):
                    self.scalar(ref, stamp_ns, value, period_ns=REFERENCE_PERIOD_NS)
        elif topic == T.CONTROLLER_COMMAND:
            out += [('electrical/voltage_V', get('voltage'))]
        elif topic == T.AERO_STATE:
            speed = get('speed')
            if speed is not None and math.isfinite(speed):
                self._last_speed = speed
            out += [('speed/speed_kmh', None if speed is None else KMH * speed)]
        elif topic == T.MONITOR_MARGINS:
            for key, path in (
                ('critical_speed_A', 'critical_A_sampled'),
                ('continuous_critical_speed_A', 'critical_A_continuous'),
                ('critical_speed_B', 'critical_B_sampled'),
                ('continuous_critical_speed_B', 'critical_B_continuous'),
                ('data_critical_speed', 'data_prediction'),
                ('data_critical_speed_low', 'data_prediction_low'),
                ('data_critical_speed_high', 'data_prediction_high'),
            ):
                v = get(key)
                out.append((f'speed/{path}_kmh', None if v is None else KMH * v))
            low, high, mid = (
                get('data_critical_speed_low'), get('data_critical_speed_high'),
                get('data_critical_speed'),
            )
            if None not in (low, high, mid) and not (high - low) <= INTERVAL_SHOWN * mid:
                # an interval wider than that says nothing and squashes the speed axis
                out = [o for o in out if not o[0].endswith(('_low_kmh', '_high_kmh'))]
            out.append(('status/level', get('level')))
        elif topic == T.MONITOR_EIGENVALUES:
            out += [
                ('real_parts/pair/sampled_model', get('model_pair_real')),
                ('real_parts/pair/continuous_model', get('model_continuous_pair_real')),
                ('real_parts/root/sampled_model', get('model_real_root')),
            ]
            self.scalar('real_parts/pair/zero', stamp_ns, 0.0, period_ns=REFERENCE_PERIOD_NS)
            if get('data_valid', 1.0):
                re_, sd = get('data_pair_real'), get('data_pair_real_std')
                out += [
                    ('real_parts/pair/data', re_),
                    ('real_parts/root/data', get('data_real_root')),
                ]
                if re_ is not None and sd is not None:
                    out += [
                        ('real_parts/pair/data_plus_2sigma', re_ + 2.0 * sd),
                        ('real_parts/pair/data_minus_2sigma', re_ - 2.0 * sd),
                    ]
        for path, value in out:
            if value is not None and math.isfinite(value):
                self.scalar(path, stamp_ns, float(value))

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
                self._set_times(stamp_ns)
                rr.log(
                    f'monitor/eigenvalues/{label}',
                    rr.Points2D(points, radii=0.12, colors=[self._point_style[label]]),
                    recording=self.rec,
                )
                entity = f'monitor/eigenvalues/{label}'
                self.counts[entity] = self.counts.get(entity, 0) + 1
                if label == 'data':
                    self._data_extras(stamp_ns, values, re_, im)

    def _set_times(self, stamp_ns: int) -> None:
        self.rec.set_time(TIMELINE, duration=self._np.timedelta64(int(stamp_ns), 'ns'))
        if self._wall_ns is not None:
            self.rec.set_time(
                WALL_TIMELINE, timestamp=self._np.datetime64(int(self._wall_ns), 'ns')
            )

    def _data_extras(self, stamp_ns: int, values: Mapping[str, float], re_, im) -> None:
        """Log the data pair's +-2 sigma box and the trail of past estimates (colour: speed)."""
        rr, np = self._rr, self._np
        if re_ is None or im is None or not (math.isfinite(re_) and math.isfinite(im)):
            return
        sd_re = values.get('data_pair_real_std')
        sd_im = values.get('data_pair_imag_std')
        if sd_re is not None and sd_im is not None and math.isfinite(sd_re + sd_im):
            half = (max(2.0 * sd_re, 1e-3), max(2.0 * sd_im, 1e-3))
            rr.log(
                'monitor/eigenvalues/data_2sigma',
                rr.Boxes2D(
                    centers=[(re_, im), (re_, -im)],
                    half_sizes=[half, half],
                    colors=[self._point_style['data']],
                ),
                recording=self.rec,
            )
        # one trail point per TRAIL_PERIOD of stamps, the last TRAIL_POINTS of them, re-sent as
        # one batch: the trail shows where the estimate came from without a growing log
        if self._trail_stamp is not None and stamp_ns - self._trail_stamp < TRAIL_PERIOD_NS:
            return
        self._trail_stamp = stamp_ns
        self._trail.append((re_, im, float(self._last_speed)))
        del self._trail[:-TRAIL_POINTS]
        speeds = np.array([t[2] for t in self._trail])
        lo, hi = float(np.nanmin(speeds)), float(np.nanmax(speeds))
        frac = (speeds - lo) / (hi - lo) if hi > lo else np.zeros_like(speeds)
        colours = [(int(40 + 200 * f), int(60 + 60 * (1 - f)), int(220 - 180 * f)) for f in frac]
        rr.log(
            'monitor/eigenvalues/trail',
            rr.Points2D(
                [(t[0], t[1]) for t in self._trail], radii=0.06, colors=colours
            ),
            recording=self.rec,
        )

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
            self._set_times(stamp_ns)
            rr.log(
                'monitor/flags',
                rr.TextLog(f'{name}: {message}', level=levels.get(level, 'INFO')),
                recording=self.rec,
            )
            self.counts['monitor/flags'] = self.counts.get('monitor/flags', 0) + 1

    # -- serialized input (offline)
    def cdr(
        self,
        topic: str,
        type_name: str,
        schema_text: str,
        data: bytes,
        log_time_ns: int | None = None,
    ) -> None:
        """One recorded message (CDR bytes) with its ``ros2msg`` schema text and log time."""
        if log_time_ns is not None:
            self.at_wall_time(log_time_ns)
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
            if self._last_plant_stamp is not None:  # the reference lines reach the last sample
                for ref, value in self._refs.items():
                    self.scalar(ref, self._last_plant_stamp, value, period_ns=0)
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
    mcap_path: str | Path,
    rrd_path: str | Path,
    *,
    topics: Iterable[str] | None = None,
    view_rate: float = VIEW_RATE,
):
    """
    Convert an MCAP log to an ``.rrd`` file; returns ``(entity counts, read report)``.

    A damaged log is converted as far as it is readable (see the report).
    """
    from maglev_ros.io import mcap_io

    reader = mcap_io.McapRecordingReader(mcap_path)
    # whole-run column batches: a file is loaded, not watched (fewer, larger chunks)
    with RerunView('rrd', path=rrd_path, view_rate=view_rate, flush_samples=20000) as view:
        schema_by_topic: dict[str, str] = {}
        for m in reader.messages(topics):
            text = schema_by_topic.get(m.topic)
            if text is None:
                for topic, sid, _enc, _meta in reader.channels.values():
                    if topic == m.topic:
                        text = reader.schemas[sid][2].decode()
                schema_by_topic[m.topic] = text or ''
            view.cdr(m.topic, m.type, text, m.data, m.log_time)
    return dict(view.counts), reader.report
