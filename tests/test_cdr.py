"""
Unit tests of maglev_ros.io.cdr against rclpy's serializer and rosbags (no ROS graph; ~1 s).

Every byte string this module writes must be what rclpy (rmw_fastrtps) would read, what
rosbags reads and writes (an independent CDR implementation), and, for the testbed's layouts,
exactly what a Fast DDS subscriber (the recorder) receives from a regular rclpy publisher.
"""

from __future__ import annotations

import math
import struct

from maglev_ros.io import cdr
from maglev_ros.io import topics as T
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
LAYOUTS = {
    'plant': T.PLANT_STATE_FIELDS,
    'aero': T.AERO_STATE_FIELDS,
    'sensor_ideal': T.SENSOR_FIELDS_IDEAL,
    'sensor_realistic': T.SENSOR_FIELDS_REALISTIC,
    'command': T.COMMAND_FIELDS,
}
SPECIAL = [
    0.0,
    -0.0,
    1.0,
    -1.5e-300,
    5e-324,
    1.7976931348623157e308,
    math.inf,
    -math.inf,
    math.nan,
]
STAMPS = [
    0,
    1,
    999_999_999,
    1_000_000_000,
    123_456_789_012_345,
    (2**31 - 1) * 1_000_000_000 + 999_999_999,
]


def bits(values) -> bytes:
    """Exact bit patterns (NaN-safe comparison)."""
    return struct.pack(f'<{len(values)}d', *values)


def values_for(n: int, seed: int = 0) -> list[float]:
    rng = np.random.default_rng(seed)
    vals = [float(v) for v in rng.normal(size=n) * 10.0 ** rng.integers(-12, 12, size=n)]
    for i in range(n):  # mix in the special values
        if (i + seed) % 3 == 0:
            vals[i] = SPECIAL[(i + seed) % len(SPECIAL)]
    return vals


def rclpy_msg(stamp_ns, name, position, velocity=(), effort=(), frame_id=''):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id = frame_id
    m.name = list(name)
    m.position = list(position)
    m.velocity = list(velocity)
    m.effort = list(effort)
    return m


def rosbags_bytes(
    stamp_ns, name, position, velocity=(), effort=(), frame_id='', little_endian=True
) -> bytes:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    t = TS.types
    msg = t[JS](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame_id
        ),
        name=list(name),
        position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array(effort, dtype=np.float64),
    )
    return bytes(TS.serialize_cdr(msg, JS, little_endian=little_endian))


def assert_rclpy_equal(m, stamp_ns, name, position, velocity=(), effort=(), frame_id=''):
    assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == stamp_ns
    assert m.header.frame_id == frame_id
    assert list(m.name) == list(name)
    assert bits(m.position) == bits(position)
    assert bits(m.velocity) == bits(velocity)
    assert bits(m.effort) == bits(effort)


# -- the testbed's layouts ------------------------------------------------------------------------


@pytest.mark.parametrize('topic', sorted(LAYOUTS))
@pytest.mark.parametrize('stamp', STAMPS)
def test_layout_encode_is_the_wire_format(topic, stamp):
    """Layout bytes == rosbags' serializer (zero padding, as recorded); rclpy reads them."""
    names = LAYOUTS[topic]
    lay = cdr.JointStateLayout(names)
    vals = values_for(len(names), seed=stamp % 7)
    data = lay.encode(stamp, vals)
    assert isinstance(data, bytes)
    assert data == rosbags_bytes(stamp, names, vals)
    assert len(data) == lay.size and len(data) % 4 == 0
    assert lay.position_offset % 8 == 4  # 8-aligned counted after the 4-byte encapsulation header
    assert_rclpy_equal(deserialize_message(data, JointState), stamp, names, vals)
    rb = TS.deserialize_cdr(data, JS)
    assert list(rb.name) == list(names) and bits(rb.position) == bits(vals)
    assert len(rb.velocity) == 0 and len(rb.effort) == 0


@pytest.mark.parametrize('topic', sorted(LAYOUTS))
def test_layout_reads_what_rclpy_writes(topic):
    """Padding left uninitialised by rclpy's serialize_message, and slack: still the fast path."""
    names = LAYOUTS[topic]
    lay = cdr.JointStateLayout(names)
    reader = cdr.JointStateReader()
    for i, stamp in enumerate(STAMPS):
        vals = values_for(len(names), seed=i)
        data = serialize_message(rclpy_msg(stamp, names, vals))
        assert lay.matches(data)
        assert lay.stamp_ns(data) == stamp and bits(lay.position(data)) == bits(vals)
        full = lay.decode(data)
        assert (
            full.name == tuple(names)
            and full.frame_id == ''
            and full.velocity == ()
            and full.effort == ()
        )
        ns, got_names, got = reader.read(data)
        assert ns == stamp and got_names == tuple(names) and bits(got) == bits(vals)
    assert reader.decoded == 1  # the layout was checked once, then matched byte for byte
    assert len(reader.layouts) == 1


@pytest.mark.parametrize('topic', sorted(LAYOUTS))
def test_layout_match_is_exactly_the_same_message_structure(topic):
    """
    Any single byte changed: matches() iff rosbags still reads the same frame id, names, lengths.

    So padding (and the encapsulation options) may hold anything, everything else is checked.
    """
    names = LAYOUTS[topic]
    lay = cdr.JointStateLayout(names)
    data = lay.encode(123_456_789, values_for(len(names)))
    for i in range(len(data)):
        for flip in (0x01, 0xFF):
            changed = bytearray(data)
            changed[i] ^= flip
            try:
                rb = TS.deserialize_cdr(bytes(changed), JS)
                same = (
                    rb.header.frame_id == ''
                    and list(rb.name) == list(names)
                    and len(rb.position) == len(names)
                    and len(rb.velocity) == 0
                    and len(rb.effort) == 0
                )
            except Exception:  # rosbags rejects it (counts past the end, bad UTF-8, ...)
                same = False
            assert lay.matches(bytes(changed)) == same, (i, flip)


def _same_message(data: bytes, ref) -> bool:
    try:
        rb = TS.deserialize_cdr(data, JS)
    except Exception:
        return False
    return (
        rb.header == ref.header
        and list(rb.name) == list(ref.name)
        and rb.position.tobytes() == ref.position.tobytes()
        and len(rb.velocity) == len(ref.velocity)
        and len(rb.effort) == len(ref.effort)
    )


def test_reader_fast_path_with_non_zero_padding():
    # padding: 3 bytes after frame_id, 3 after 'gap_acceleration', 4 before the doubles
    names = T.SENSOR_FIELDS_REALISTIC
    lay = cdr.JointStateLayout(names)
    clean = lay.encode(5, (1.0, 2.0, 3.0))
    ref = TS.deserialize_cdr(clean, JS)
    data = bytearray(clean)
    padding = []
    for i in range(12, len(data)):
        probe = bytearray(data)
        probe[i] = 0xAA
        if _same_message(bytes(probe), ref):
            padding.append(i)
            data[i] = 0xAA
    assert len(padding) == 10
    assert _same_message(bytes(data), ref)
    reader = cdr.JointStateReader()
    for _ in range(3):
        assert reader.read(bytes(data)) == (5, names, (1.0, 2.0, 3.0))
        assert reader.read(clean) == (5, names, (1.0, 2.0, 3.0))
    assert reader.decoded == 1


def test_layout_encode_reuses_nothing_between_calls():
    lay = cdr.JointStateLayout(T.COMMAND_FIELDS)
    a = lay.encode(1, (1.0, 2.0))
    b = lay.encode(2, (3.0, 4.0))
    assert (
        cdr.decode_joint_state(a).position == (1.0, 2.0)
        and cdr.decode_joint_state(a).stamp_ns == 1
    )
    assert cdr.decode_joint_state(b).position == (3.0, 4.0)


def test_reader_fields_select_and_order():
    plant = cdr.JointStateLayout(T.PLANT_STATE_FIELDS).encode(
        5_000_000, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    )
    reader = cdr.JointStateReader(('gap', 'gap_rate', 'current', 'gap_acceleration'))
    assert reader.read(plant) == (
        5_000_000,
        ('gap', 'gap_rate', 'current', 'gap_acceleration'),
        (1.0, 2.0, 3.0, 4.0),
    )
    one = cdr.JointStateReader(('voltage',))
    assert one.read(plant)[2] == (5.0,)
    assert one.read(plant)[2] == (5.0,)
    assert one.decoded == 1


# -- foreign layouts: checked, decoded, learned ---------------------------------------------------


def test_reader_foreign_layouts_are_read_by_name():
    """Another publisher (other order, frame id, extra channel, velocity) is read correctly."""
    reader = cdr.JointStateReader(T.AERO_STATE_FIELDS)
    ours = cdr.JointStateLayout(T.AERO_STATE_FIELDS).encode(7, (100.0, 10.0, -4000.0))
    reordered = serialize_message(
        rclpy_msg(
            8,
            ('lift', 'speed', 'extra', 'wind_speed'),
            (-4100.0, 101.0, 9.0, 11.0),
            velocity=(1.0, 2.0, 3.0, 4.0),
            frame_id='base_link',
        )
    )
    same_length_other_name = cdr.encode_joint_state(
        9, ('speed', 'wind_speed', 'lifT'), (1.0, 2.0, 3.0)
    )
    for _ in range(3):
        assert reader.read(ours) == (7, T.AERO_STATE_FIELDS, (100.0, 10.0, -4000.0))
        assert reader.read(reordered) == (8, T.AERO_STATE_FIELDS, (101.0, 11.0, -4100.0))
    assert reader.decoded == 2 and len(reader.layouts) == 2
    with pytest.raises(cdr.CdrError, match='without the channel.*lift'):
        reader.read(same_length_other_name)
    assert not cdr.JointStateLayout(T.AERO_STATE_FIELDS).matches(same_length_other_name)


@pytest.mark.parametrize(
    'other',
    [
        {'name': ('speed', 'wind_speed', 'lift'), 'frame_id': 'x'},
        {'name': ('speed', 'wind_speed', 'lift'), 'velocity': (0.0, 0.0, 0.0)},
        {'name': ('speed', 'wind_speed', 'lift'), 'effort': (1.0,)},
        {'name': ('speed', 'wind_speed')},
        {'name': ('speed', 'wind_speed', 'lift', 'x')},
        {'name': ('wind_speed', 'speed', 'lift')},
        {'name': ('speed', 'wind_speeD', 'lift')},
    ],
)
def test_layout_rejects_every_other_layout(other):
    lay = cdr.JointStateLayout(T.AERO_STATE_FIELDS)
    n = len(other['name'])
    data = cdr.encode_joint_state(
        3,
        other['name'],
        [1.0] * n,
        other.get('velocity', ()),
        other.get('effort', ()),
        other.get('frame_id', ''),
    )
    assert not lay.matches(data)
    assert not lay.matches(
        serialize_message(
            rclpy_msg(
                3,
                other['name'],
                [1.0] * n,
                other.get('velocity', ()),
                other.get('effort', ()),
                other.get('frame_id', ''),
            )
        )
    )


def test_reader_big_endian_is_decoded_every_time():
    data = rosbags_bytes(42, T.COMMAND_FIELDS, (1.25, -2.5), little_endian=False)
    assert data[:2] == b'\x00\x00'
    reader = cdr.JointStateReader(('voltage',))
    assert reader.read(data) == (42, ('voltage',), (1.25,))
    assert reader.read(data) == (42, ('voltage',), (1.25,))
    assert reader.decoded == 2 and not reader.layouts
    assert not cdr.JointStateLayout(T.COMMAND_FIELDS).matches(data)


def test_reader_remembers_a_bounded_number_of_layouts():
    reader = cdr.JointStateReader(max_layouts=2)
    msgs = [cdr.encode_joint_state(i, (f'c{i}',), (float(i),)) for i in range(4)]
    for _ in range(2):
        for i, m in enumerate(msgs):
            assert reader.read(m) == (i, (f'c{i}',), (float(i),))
    assert len(reader.layouts) == 2 and reader.decoded == 2 + 2 * 2


def test_names_without_values_are_malformed():
    data = serialize_message(rclpy_msg(1, ('voltage', 'bias_voltage'), ()))
    with pytest.raises(cdr.CdrError, match='2 name.*0 position'):
        cdr.JointStateReader().read(data)


# -- the generic codec: alignment edge cases, empty arrays, both directions -----------------------


def _cases():
    cases = []
    # frame ids and names of every length mod 4 (padding after strings 0..3 bytes), position
    # counts that land the float64 array on either 4-phase before alignment, empty arrays
    for frame_len in range(5):
        for name_len in range(1, 6):
            for n in (0, 1, 2, 3):
                names = tuple(('abcdefgh' * 2)[:name_len] + str(i) * (i % 3) for i in range(n))
                cases.append(('f' * frame_len, names, n, 0, 0))
    cases += [
        ('', ('a', 'bb', 'ccc'), 3, 3, 3),
        ('', ('a',), 1, 0, 2),
        ('odd', ('x', 'yy'), 2, 1, 0),
        ('', (), 0, 2, 1),
        ('utf8 \u00e9\u4e2d', ('\u00fc', 'ok'), 2, 0, 0),
        ('', ('',), 1, 0, 0),
    ]
    return cases


@pytest.mark.parametrize('frame_id,names,n_pos,n_vel,n_eff', _cases())
def test_generic_round_trips(frame_id, names, n_pos, n_vel, n_eff):
    stamp = 1_700_000_000_123_456_789
    pos, vel, eff = values_for(n_pos, 1), values_for(n_vel, 2), values_for(n_eff, 3)
    ours = cdr.encode_joint_state(stamp, names, pos, vel, eff, frame_id)
    assert ours == rosbags_bytes(stamp, names, pos, vel, eff, frame_id)
    assert_rclpy_equal(
        deserialize_message(ours, JointState), stamp, names, pos, vel, eff, frame_id
    )
    for data in (
        ours,
        serialize_message(rclpy_msg(stamp, names, pos, vel, eff, frame_id)),
        rosbags_bytes(stamp, names, pos, vel, eff, frame_id, little_endian=False),
    ):
        got = cdr.decode_joint_state(data)
        assert got.stamp_ns == stamp and got.frame_id == frame_id and got.name == names
        assert (
            bits(got.position) == bits(pos)
            and bits(got.velocity) == bits(vel)
            and bits(got.effort) == bits(eff)
        )
    lay = cdr.JointStateLayout(names, frame_id, n_vel, n_eff)
    assert lay.matches(ours) and lay.matches(
        serialize_message(rclpy_msg(stamp, names, pos, vel, eff, frame_id))
    )
    full = lay.decode(ours)
    assert (
        full.name == names
        and bits(full.position) == bits(pos)
        and bits(full.velocity) == bits(vel)
    )
    assert bits(full.effort) == bits(eff) and full.stamp_ns == stamp
    if n_vel == n_eff == 0:
        assert lay.encode(stamp, pos) == ours


def test_empty_string_with_length_zero_is_read():
    """Some writers send an empty string as length 0 without the NUL."""
    data = cdr.ENCAPSULATION_LE + struct.pack('<iIIIIII', 1, 2, 0, 0, 0, 0, 0)
    assert cdr.decode_joint_state(data) == cdr.JointStateData(1_000_000_002, '', (), (), (), ())


# -- malformed bytes ------------------------------------------------------------------------------


def test_every_truncation_raises_cdr_error():
    data = cdr.encode_joint_state(5, ('gap', 'gap_rate'), (1.0, 2.0), (3.0,), (), 'frame')
    for cut in range(len(data)):
        with pytest.raises(cdr.CdrError):
            cdr.decode_joint_state(data[:cut])
        with pytest.raises(cdr.CdrError):
            cdr.JointStateReader().read(data[:cut])
    assert cdr.decode_joint_state(data + b'\x00' * 8).position == (1.0, 2.0)  # slack is ignored


@pytest.mark.parametrize(
    'patch,match',
    [
        ((0, b'\x00\x02'), 'encapsulation'),  # XCDR2 / unknown representation
        ((1, b'\x05'), 'encapsulation'),
        ((12, struct.pack('<I', 0xFFFF_FFF0)), 'past the message|truncated'),  # frame_id length
        ((20, struct.pack('<I', 10_000_000)), 'past the message'),  # name count
        ((16, b'\x01'), 'NUL'),  # frame_id ('' = 1 byte) not terminated
    ],
)
def test_malformed_bytes_raise_cdr_error(patch, match):
    data = bytearray(cdr.encode_joint_state(5, ('gap', 'gap_rate'), (1.0, 2.0)))
    off, new = patch
    data[off:off + len(new)] = new
    with pytest.raises(cdr.CdrError, match=match):
        cdr.decode_joint_state(bytes(data))
    assert issubclass(cdr.CdrError, ValueError)


def test_bad_utf8_and_nul_in_strings():
    data = bytearray(cdr.encode_joint_state(0, ('abc',), (1.0,)))
    i = data.index(b'abc')
    data[i] = 0xFF
    with pytest.raises(cdr.CdrError, match='UTF-8'):
        cdr.decode_joint_state(bytes(data))
    with pytest.raises(cdr.CdrError, match='NUL'):
        cdr.encode_joint_state(0, ('a\x00b',), (1.0,))


@pytest.mark.parametrize('stamp', [-(2**31) * 1_000_000_000 - 1, 2**31 * 1_000_000_000])
def test_stamp_out_of_range(stamp):
    with pytest.raises(cdr.CdrError, match='int32'):
        cdr.encode_joint_state(stamp, ('a',), (1.0,))
    with pytest.raises(cdr.CdrError, match='int32'):
        cdr.JointStateLayout(('a',)).encode(stamp, (1.0,))
    with pytest.raises(cdr.CdrError, match='int32'):
        cdr.encode_clock(stamp)


def test_negative_seconds_are_valid_cdr():
    """builtin_interfaces/Time.sec is an int32: a stamp before the epoch is representable."""
    data = cdr.encode_joint_state(-1_500_000_000, ('a',), (1.0,))
    assert struct.unpack_from('<iI', data, 4) == (-2, 500_000_000)
    assert cdr.decode_joint_state(data).stamp_ns == -1_500_000_000
    assert deserialize_message(data, JointState).header.stamp.sec == -2


@pytest.mark.parametrize('values', [(1.0,), (1.0, 2.0, 3.0), ('x', 2.0), (None, 1.0)])
def test_layout_encode_wrong_values(values):
    with pytest.raises(cdr.CdrError, match='2 float64 values'):
        cdr.JointStateLayout(T.COMMAND_FIELDS).encode(0, values)


def test_layout_encode_accepts_numpy_and_int_values():
    lay = cdr.JointStateLayout(T.COMMAND_FIELDS)
    assert lay.encode(0, (np.float64(1.5), 2)) == lay.encode(0, (1.5, 2.0))
    assert lay.encode(0, np.array([1.5, 2.0])) == lay.encode(0, (1.5, 2.0))


# -- rosgraph_msgs/Clock --------------------------------------------------------------------------


@pytest.mark.parametrize('stamp', STAMPS)
def test_clock_round_trips(stamp):
    data = cdr.encode_clock(stamp)
    c = Clock()
    c.clock.sec, c.clock.nanosec = divmod(stamp, 1_000_000_000)
    assert data == serialize_message(c)  # 12 bytes, no padding: rclpy's bytes are exact here
    clock = 'rosgraph_msgs/msg/Clock'
    assert data == bytes(TS.serialize_cdr(TS.deserialize_cdr(data, clock), clock))
    back = deserialize_message(data, Clock)
    assert back.clock.sec * 1_000_000_000 + back.clock.nanosec == stamp
    assert cdr.decode_clock(data) == stamp
    be = TS.serialize_cdr(TS.deserialize_cdr(data, clock), clock, little_endian=False)
    assert cdr.decode_clock(bytes(be)) == stamp


@pytest.mark.parametrize(
    'data',
    [
        b'',
        b'\x00\x01\x00\x00\x01\x00\x00\x00',
        b'\x01\x01\x00\x00' + bytes(8),
        b'\x00\x07\x00\x00' + bytes(8),
    ],
)
def test_clock_malformed(data):
    with pytest.raises(cdr.CdrError, match='Clock'):
        cdr.decode_clock(data)
