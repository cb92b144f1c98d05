"""
CDR bytes of the testbed's ``sensor_msgs/JointState`` and ``rosgraph_msgs/Clock``, without rclpy.

The lockstep nodes publish and take these two types serialized (``publisher.publish(bytes)``,
``create_subscription(..., raw=True)``): converting a ``JointState`` to and from its rclpy
Python object costs ~8 us (serialization) and ~17 us (deserialization) per message, and a
lockstep step moves several of them on its critical path. On a testbed topic the ``name`` list
is fixed (:mod:`maglev_ros.io.topics`) and only the stamp and the ``position`` values change, so a
:class:`JointStateLayout` precomputes the message's bytes once and then only packs or unpacks
the stamp and the doubles at fixed offsets.

The bytes are standard XCDR1 (plain CDR) as ROS 2 (rmw_fastrtps) puts them on the wire and
rosbag2 / the recorder store them: a 4-byte encapsulation header (``00 01 00 00``: little
endian), then the fields in order, every primitive aligned to its size counted from the end of
the header, strings as ``uint32`` length (NUL included), bytes, NUL, sequences as ``uint32``
count then elements, padding bytes zero, no slack at the end.

Reading checks the layout: :class:`JointStateReader` takes the fast path only for a message
whose every byte outside the stamp, the values and the padding equals the layout's (encoding,
frame id, names, counts), and decodes any other message completely (:func:`decode_joint_state`,
both byte orders), learning its layout for the next ones. So a foreign publisher (a user's node, a
bag of another program: other names, order, frame id, non-empty velocity) is read correctly,
and malformed bytes raise :class:`CdrError`.
"""

from __future__ import annotations

from operator import itemgetter
import struct
from typing import Callable, NamedTuple, Sequence

__all__ = [
    'CdrError',
    'ENCAPSULATION_LE',
    'JointStateData',
    'encode_joint_state',
    'decode_joint_state',
    'JointStateLayout',
    'JointStateReader',
    'encode_clock',
    'decode_clock',
]

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
"""CDR encapsulation header of little-endian plain CDR (the only one written here)."""

_BE, _LE = b'\x00\x00', b'\x00\x01'
_HEADER = 4  # the encapsulation header; alignment counts from its end
_NS = 1_000_000_000
_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time: sec int32, nanosec uint32
_CLOCK = struct.Struct('<4siI')
_U32 = struct.Struct('<I')


class CdrError(ValueError):
    """Bytes that are not a valid CDR message of the expected type (truncated, bad header, ...)."""


class JointStateData(NamedTuple):
    """A decoded ``sensor_msgs/JointState`` (stamp as integer nanoseconds)."""

    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    sec, nanosec = divmod(int(stamp_ns), _NS)
    if not -(2**31) <= sec < 2**31:
        raise CdrError(
            f'stamp {stamp_ns} ns out of the int32 seconds range of builtin_interfaces/Time'
        )
    return sec, nanosec


# --------------------------------------------------------------------------------------------
# generic encoding / decoding


class _Writer:
    """
    Little-endian CDR writer with zero padding (alignment counted after the header).

    Records where padding and float64 values went (``gaps``: ``(start, stop)`` byte ranges), so
    a layout knows which bytes are fixed.
    """

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION_LE)
        self.gaps: list[tuple[int, int]] = []
        self.arrays: list[int] = (
            []
        )  # offset of each float64[]'s first value (or where it would be)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - _HEADER) % n
        if pad:
            self.gaps.append((len(self.buf), len(self.buf) + pad))
            self.buf += b'\x00' * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def string(self, s: str) -> None:
        data = s.encode('utf-8')
        if b'\x00' in data:
            raise CdrError(f'string {s!r} contains a NUL character')
        self.u32(len(data) + 1)
        self.buf += data + b'\x00'

    def doubles(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.align(8)
        self.arrays.append(len(self.buf))
        if values:
            try:
                self.buf += struct.pack(f'<{len(values)}d', *values)
            except struct.error as exc:
                raise CdrError(f'not a sequence of float64: {exc}') from None
            self.gaps.append((self.arrays[-1], len(self.buf)))


def _write_joint_state(stamp_ns, name, position, velocity, effort, frame_id) -> _Writer:
    sec, nanosec = _split_stamp(stamp_ns)
    w = _Writer()
    w.buf += _STAMP.pack(sec, nanosec)
    w.gaps += [(2, 4), (4, 12)]  # the encapsulation options (ignored by readers), the stamp
    w.string(frame_id)
    w.u32(len(name))
    for n in name:
        w.string(n)
    w.doubles(position)
    w.doubles(velocity)
    w.doubles(effort)
    return w


def encode_joint_state(
    stamp_ns: int,
    name: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = '',
) -> bytes:
    """
    Serialize a ``sensor_msgs/JointState`` to little-endian CDR.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` in integer nanoseconds (``sec`` must fit an int32).
    name : sequence of str
        ``name``.
    position, velocity, effort : sequence of float
        The three ``float64[]`` fields (any length, each may be empty).
    frame_id : str, optional
        ``header.frame_id``.

    Returns
    -------
    bytes
        The message as ROS 2 puts it on the wire (zero padding, no slack).

    Raises
    ------
    CdrError
        A stamp out of range, a string containing NUL, a value that is not a number.

    """
    return bytes(_write_joint_state(stamp_ns, name, position, velocity, effort, frame_id).buf)


class _Reader:
    """Bounds-checked CDR reader of one byte order."""

    def __init__(self, buf: bytes) -> None:
        if len(buf) < _HEADER or buf[:2] not in (_BE, _LE):
            raise CdrError(
                'not a plain CDR message (the encapsulation header is not 00 00 or 00 01)'
            )
        self.buf = buf
        self.end = '<' if buf[1] == 1 else '>'
        self.pos = _HEADER

    def align(self, n: int) -> None:
        self.pos += -(self.pos - _HEADER) % n

    def take(self, fmt: str, size: int, align: int) -> tuple:
        self.align(align)
        if self.pos + size > len(self.buf):
            raise CdrError(f'message truncated at byte {self.pos} ({len(self.buf)} bytes)')
        out = struct.unpack_from(self.end + fmt, self.buf, self.pos)
        self.pos += size
        return out

    def u32(self) -> int:
        return self.take('I', 4, 4)[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:  # some writers send an empty string as length 0, without the NUL
            return ''
        start, stop = self.pos, self.pos + n
        if stop > len(self.buf) or self.buf[stop - 1] != 0:
            raise CdrError(
                f'string at byte {start - 4} runs past the message or is not NUL-terminated'
            )
        self.pos = stop
        try:
            return self.buf[start:stop - 1].decode('utf-8')
        except UnicodeDecodeError as exc:
            raise CdrError(f'string at byte {start - 4} is not UTF-8: {exc}') from None

    def doubles(self) -> tuple[float, ...]:
        n = self.u32()
        if not n:
            return ()
        if 8 * n > len(self.buf) - self.pos:
            raise CdrError(
                f'float64[{n}] at byte {self.pos} runs past the message ({len(self.buf)} bytes)'
            )
        return self.take(f'{n}d', 8 * n, 8)


def decode_joint_state(buf: bytes) -> JointStateData:
    """
    Deserialize a CDR ``sensor_msgs/JointState`` of either byte order.

    Parameters
    ----------
    buf : bytes
        The serialized message, encapsulation header included. Bytes after the message (slack,
        as rclpy's ``serialize_message`` leaves) are ignored, as the ROS 2 deserializers do.

    Returns
    -------
    JointStateData

    Raises
    ------
    CdrError
        Not CDR, truncated, a count or string length past the end, a string not NUL-terminated
        or not UTF-8.

    """
    r = _Reader(bytes(buf))
    sec, nanosec = r.take('iI', 8, 4)
    frame_id = r.string()
    n = r.u32()
    if 8 * n > len(r.buf) - r.pos:  # every name takes at least 4 + 1 bytes
        raise CdrError(
            f'string[{n}] at byte {r.pos - 4} runs past the message ({len(r.buf)} bytes)'
        )
    names = tuple(r.string() for _ in range(n))
    position = r.doubles()
    velocity = r.doubles()
    effort = r.doubles()
    return JointStateData(sec * _NS + nanosec, frame_id, names, position, velocity, effort)


# --------------------------------------------------------------------------------------------
# fixed layouts


class JointStateLayout:
    """
    A ``JointState`` with fixed ``frame_id``, ``name`` and array lengths: bytes at fixed offsets.

    Parameters
    ----------
    name : sequence of str
        The message's ``name`` list.
    frame_id : str, optional
        ``header.frame_id``.
    n_velocity, n_effort : int, optional
        Lengths of ``velocity`` and ``effort`` (the testbed leaves both empty).

    Notes
    -----
    The ``position`` values, ``len(name)`` of them, start at :attr:`position_offset`; the stamp
    (``sec`` int32, ``nanosec`` uint32) at byte 4. :meth:`encode` packs both into the
    precomputed template; :meth:`matches` compares every other byte of a message with it.

    """

    def __init__(
        self, name: Sequence[str], frame_id: str = '', n_velocity: int = 0, n_effort: int = 0
    ) -> None:
        self._names = tuple(str(n) for n in name)
        self._frame_id = str(frame_id)
        n = len(self._names)
        if n_velocity < 0 or n_effort < 0:
            raise CdrError(f'negative array length: velocity {n_velocity}, effort {n_effort}')
        w = _write_joint_state(
            0, self._names, [0.0] * n, [0.0] * n_velocity, [0.0] * n_effort, self._frame_id
        )
        template = bytes(w.buf)
        self._template = bytearray(template)
        self._size = len(template)
        self._pos_off, vel_off, eff_off = w.arrays
        self._values = struct.Struct(f'<{n}d')
        self._vel = (vel_off, struct.Struct(f'<{n_velocity}d'))
        self._eff = (eff_off, struct.Struct(f'<{n_effort}d'))
        # fast check: every byte from frame_id to the position count, and everything after the
        # position values, as this module writes them (zero padding; for the testbed's messages
        # the tail is the two zero counts)
        self._tail_off = self._pos_off + 8 * n
        self._head = template[12:self._pos_off]
        self._tail = template[self._tail_off:]
        # full check for writers that leave padding non-zero: the runs of bytes outside padding,
        # stamp and values
        runs, pos = [], 0
        for a, b in sorted(w.gaps):
            if a > pos:
                runs.append((pos, template[pos:a]))
            pos = max(pos, b)
        if pos < len(template):
            runs.append((pos, template[pos:]))
        self._runs = tuple(runs)

    def __repr__(self) -> str:
        return (
            f'JointStateLayout({list(self._names)!r}, frame_id={self._frame_id!r}, '
            f'{self._size} bytes)'
        )

    @property
    def names(self) -> tuple[str, ...]:
        """Return the ``name`` list (the same tuple object on every call)."""
        return self._names

    @property
    def frame_id(self) -> str:
        """``header.frame_id``."""
        return self._frame_id

    @property
    def size(self) -> int:
        """Bytes of a message of this layout, header included."""
        return self._size

    @property
    def position_offset(self) -> int:
        """Byte offset of ``position[0]`` in the message (8-aligned counted after the header)."""
        return self._pos_off

    def encode(self, stamp_ns: int, position: Sequence[float]) -> bytes:
        """
        Return the bytes for ``stamp_ns`` and ``position`` (``velocity``/``effort`` zeros).

        Parameters
        ----------
        stamp_ns : int
            ``header.stamp`` in integer nanoseconds.
        position : sequence of float
            Exactly ``len(names)`` values.

        Returns
        -------
        bytes

        Raises
        ------
        CdrError
            A wrong number of values, a value that is not a number, a stamp out of range.

        """
        t = self._template
        try:
            _STAMP.pack_into(t, 4, *divmod(stamp_ns, _NS))
            self._values.pack_into(t, self._pos_off, *position)
        except struct.error as exc:
            raise CdrError(
                f'{len(self._names)} float64 values and a stamp with int32 seconds expected for '
                f'{list(self._names)}: {exc}'
            ) from None
        return bytes(t)

    def matches(self, buf: bytes) -> bool:
        """
        Whether ``buf`` is a little-endian message of exactly this layout.

        Every byte except the stamp, the float64 values and the padding must equal the layout's;
        bytes after the message (slack) are allowed.
        """
        if len(buf) < self._size or buf[0] != 0 or buf[1] != 1:
            return False
        if buf.startswith(self._head, 12) and buf.startswith(self._tail, self._tail_off):
            return True
        return all(buf.startswith(run, off) for off, run in self._runs)

    def stamp_ns(self, buf: bytes) -> int:
        """``header.stamp`` (integer ns) of a message that :meth:`matches`."""
        sec, nanosec = _STAMP.unpack_from(buf, 4)
        return sec * _NS + nanosec

    def position(self, buf: bytes) -> tuple[float, ...]:
        """``position`` of a message that :meth:`matches`."""
        return self._values.unpack_from(buf, self._pos_off)

    def decode(self, buf: bytes) -> JointStateData:
        """All fields of a message that :meth:`matches`."""
        (vo, vs), (eo, es) = self._vel, self._eff
        return JointStateData(
            self.stamp_ns(buf),
            self._frame_id,
            self._names,
            self.position(buf),
            vs.unpack_from(buf, vo),
            es.unpack_from(buf, eo),
        )


class JointStateReader:
    """
    Reads serialized ``JointState`` messages of one topic: fast for known layouts, checked.

    Parameters
    ----------
    fields : sequence of str, optional
        Names whose ``position`` values :meth:`read` returns, in this order. ``None``: every
        value, in the message's order.
    max_layouts : int, optional
        Layouts remembered (a topic normally has one; more come from other publishers).

    Notes
    -----
    A message that matches no known layout is decoded completely (:func:`decode_joint_state`),
    and its layout (frame id, names, array lengths) is remembered if a :class:`JointStateLayout`
    built from the decoded fields matches the message's bytes (little endian). So names and
    lengths are checked once per new layout, and every later message is compared with its layout
    byte for byte outside stamp, values and padding (two ``bytes.startswith`` when the padding is
    zero, as rmw_fastrtps and this module write it).

    """

    def __init__(self, fields: Sequence[str] | None = None, max_layouts: int = 8) -> None:
        self._fields = None if fields is None else tuple(fields)
        self._max = int(max_layouts)
        self._known: list[tuple[JointStateLayout, Callable | None]] = []
        self.decoded = 0
        """Messages that took the complete decode (a new or foreign layout)."""

    @property
    def layouts(self) -> tuple[JointStateLayout, ...]:
        return tuple(lay for lay, _ in self._known)

    def _picker(self, names: tuple[str, ...]) -> Callable | None:
        if self._fields is None or self._fields == names:
            return None
        missing = [f for f in self._fields if f not in names]
        if missing:
            raise CdrError(
                f"JointState without the channel(s) {', '.join(missing)} (names: "
                f"{', '.join(names)})"
            )
        idx = [names.index(f) for f in self._fields]
        if len(idx) == 1:
            i = idx[0]
            return lambda values: (values[i],)
        return itemgetter(*idx)

    def read(self, buf: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...]]:
        """
        ``(stamp_ns, names, values)`` of one serialized message.

        ``names`` are ``fields`` (if given) or the message's ``name`` list; ``values`` the
        ``position`` values in that order.

        Raises
        ------
        CdrError
            Malformed bytes, or a message without one of ``fields``.

        """
        for lay, pick in self._known:
            if lay.matches(buf):
                values = lay.position(buf)
                stamp = lay.stamp_ns(buf)
                if pick is None:
                    return stamp, (self._fields or lay.names), values
                return stamp, self._fields, pick(values)
        return self._read_new(buf)

    def _read_new(self, buf) -> tuple[int, tuple[str, ...], tuple[float, ...]]:
        self.decoded += 1
        msg = decode_joint_state(buf)
        if len(msg.position) != len(msg.name):
            raise CdrError(
                f'JointState with {len(msg.name)} name(s) but {len(msg.position)} position '
                'value(s)'
            )
        pick = self._picker(msg.name)
        if len(self._known) < self._max:
            lay = JointStateLayout(msg.name, msg.frame_id, len(msg.velocity), len(msg.effort))
            if lay.matches(buf):  # little endian (a big-endian message is decoded each time)
                self._known.append((lay, pick))
        values = msg.position if pick is None else pick(msg.position)
        return msg.stamp_ns, (self._fields or msg.name), values


# --------------------------------------------------------------------------------------------
# rosgraph_msgs/Clock


def encode_clock(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` with ``clock`` = ``stamp_ns`` (integer ns), little-endian CDR."""
    sec, nanosec = _split_stamp(stamp_ns)
    return _CLOCK.pack(ENCAPSULATION_LE, sec, nanosec)


def decode_clock(buf: bytes) -> int:
    """
    ``clock`` (integer ns) of a serialized ``rosgraph_msgs/Clock`` of either byte order.

    Raises
    ------
    CdrError
        Not CDR or shorter than the 12 bytes of the message.

    """
    if len(buf) < 12 or buf[0] != 0 or buf[1] not in (0, 1):
        raise CdrError(f'not a serialized rosgraph_msgs/Clock ({len(buf)} bytes)')
    sec, nanosec = struct.unpack_from('<iI' if buf[1] else '>iI', buf, 4)
    return sec * _NS + nanosec
