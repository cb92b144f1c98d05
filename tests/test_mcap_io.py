"""
Unit tests of maglev_ros.io.mcap_io, read back with independent readers (mcap_ros2, rosbags).

No ROS processes; rclpy is used only to serialize the test messages. Wall time: about 3 s.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
import subprocess
import sys

from maglev_ros.io import mcap_io
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
import yaml

STATE, CLOCK, DIAG = '/maglev/plant/state', '/clock', '/diagnostics'
TYPES = {
    STATE: 'sensor_msgs/msg/JointState',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    DIAG: 'diagnostic_msgs/msg/DiagnosticArray',
}
RATE = 1000.0
LOG0 = 1_700_000_000_000_000_000  # receive times: an epoch-like offset, 1 ms apart
# CDR bytes are made with rosbags' serializer and zero-padded to a multiple of 4 bytes: exactly
# what a Fast DDS subscriber receives (rclpy's serialize_message leaves padding bytes
# uninitialised and adds slack at the end, so it is not used for expected bytes).
TS = get_typestore(Stores.ROS2_JAZZY)
_T = TS.types


def cdr(obj, type_name: str) -> bytes:
    data = bytes(TS.serialize_cdr(obj, type_name))
    return data + b'\x00' * (-len(data) % 4)


def make_messages(n: int) -> list[tuple[str, tuple, int, int, bytes]]:
    """Make (topic, fields, log_time, stamp, cdr) for n steps: state, clock, diagnostics each."""
    out = []
    for k in range(n):
        stamp = int(round(k * 1e9 / RATE))
        sec, nsec = divmod(stamp, 1_000_000_000)
        time_ = _T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
        header = _T['std_msgs/msg/Header'](stamp=time_, frame_id='')
        names = ['gap', 'gap_rate', 'current']
        pos = [0.01 + 1e-4 * math.sin(0.01 * k), 1e-3 * math.cos(0.01 * k), 17.88 + 1e-3 * k]
        js = _T['sensor_msgs/msg/JointState'](
            header=header,
            name=names,
            position=np.array(pos),
            velocity=np.array([], dtype=float),
            effort=np.array([], dtype=float),
        )
        level = 1 if k % 7 == 0 else 0
        status = _T['diagnostic_msgs/msg/DiagnosticStatus'](
            level=level,
            name='maglev: critical_speed',
            message=f'step {k}',
            hardware_id='',
            values=[_T['diagnostic_msgs/msg/KeyValue'](key='k', value=str(k))],
        )
        diag = _T['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[status])
        clock = _T['rosgraph_msgs/msg/Clock'](clock=time_)
        log = LOG0 + k * 1_000_000
        out += [
            (CLOCK, ('clock', sec, nsec), log, stamp, cdr(clock, TYPES[CLOCK])),
            (STATE, ('js', sec, nsec, names, pos), log + 10_000, stamp, cdr(js, TYPES[STATE])),
            (
                DIAG,
                ('diag', sec, nsec, level, 'maglev: critical_speed', f'step {k}', [('k', str(k))]),
                log + 20_000,
                stamp,
                cdr(diag, TYPES[DIAG]),
            ),
        ]
    return out


def write(target, msgs, **kw) -> mcap_io.McapRecordingWriter:
    w = mcap_io.McapRecordingWriter(
        target, run_metadata={'seed': '42', 'scenario': 'ramp_A'}, **kw
    )
    for topic, type_name in TYPES.items():
        w.add_channel(topic, type_name)
    for topic, _exp, log, stamp, data in msgs:
        w.write(topic, data, log, stamp)
    w.finish()
    return w


@pytest.fixture(scope='module')
def msgs():
    return make_messages(1500)


@pytest.fixture(scope='module')
def mcap_file(tmp_path_factory, msgs) -> Path:
    path = tmp_path_factory.mktemp('mcap') / 'run.mcap'
    write(path, msgs)
    return path


def assert_same(expected: tuple, got) -> None:
    """Compare a decoded message (mcap_ros2, rosbags or rclpy) field by field with its source."""
    kind, sec, nsec = expected[:3]
    stamp = got.clock if kind == 'clock' else got.header.stamp
    assert (stamp.sec, stamp.nanosec) == (sec, nsec)
    if kind == 'js':
        assert list(got.name) == expected[3]
        assert list(got.position) == expected[4]  # exact: the same bytes
        assert len(got.velocity) == 0 and len(got.effort) == 0
    elif kind == 'diag':
        (s,) = got.status
        level = s.level if isinstance(s.level, int) else ord(s.level)
        assert (level, s.name, s.message) == expected[3:6]
        assert [(kv.key, kv.value) for kv in s.values] == expected[6]


def test_module_is_rclpy_free():
    code = (
        'import sys, maglev_ros.io.mcap_io, maglev_ros.io.rerun_view; '
        'assert "rclpy" not in sys.modules'
    )
    subprocess.run([sys.executable, '-c', code], check=True)


def test_schema_text_has_every_dependency_in_rosbag2_layout():
    text = mcap_io.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    parts = text.split('\n' + '=' * 80 + '\n')
    share = Path(sys.prefix) / 'share'
    assert parts[0] == (share / 'diagnostic_msgs/msg/DiagnosticArray.msg').read_text()
    names = [p.split('\n', 1)[0] for p in parts[1:]]
    # rosbag2's message_definition_cache: depth first, dependencies of each type sorted, each once
    assert names == [
        'MSG: diagnostic_msgs/DiagnosticStatus',
        'MSG: diagnostic_msgs/KeyValue',
        'MSG: std_msgs/Header',
        'MSG: builtin_interfaces/Time',
    ]
    for part, name in zip(parts[1:], names):
        pkg, typ = name[5:].split('/')
        assert part.split('\n', 1)[1] == (share / pkg / 'msg' / f'{typ}.msg').read_text()
    clock = mcap_io.message_definition('rosgraph_msgs/msg/Clock')
    assert clock.count('MSG: ') == 1 and 'MSG: builtin_interfaces/Time\n' in clock


def test_schema_errors():
    with pytest.raises(mcap_io.McapError, match='no .msg definition'):
        mcap_io.message_definition('nonexistent_msgs/msg/Nothing')
    with pytest.raises(mcap_io.McapError, match='not of the form'):
        mcap_io.message_definition('JointState')


def test_rosbags_parses_the_schema_alone(msgs):
    """An empty rosbags typestore that knows only our schema text decodes our CDR bytes."""
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    for topic, type_name in TYPES.items():
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(mcap_io.message_definition(type_name), type_name))
        exp, data = next((e, d) for t, e, _, _, d in msgs if t == topic)
        assert_same(exp, store.deserialize_cdr(data, type_name))


def test_stamp_reader(msgs):
    for topic, _exp, _log, stamp, data in msgs[:30]:
        assert mcap_io.stamp_reader(TYPES[topic])(data) == stamp
    assert mcap_io.stamp_reader('std_msgs/msg/Float64') is None


def test_read_back_with_mcap_and_mcap_ros2(mcap_file, msgs):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert {s.name: s.encoding for s in summary.schemas.values()} == dict.fromkeys(
            TYPES.values(), 'ros2msg'
        )
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            assert summary.schemas[ch.schema_id].name == TYPES[ch.topic]
            assert summary.schemas[ch.schema_id].data.decode() == mcap_io.message_definition(
                TYPES[ch.topic]
            )
        assert all(c.compression == 'zstd' for c in summary.chunk_indexes)
        got = list(reader.iter_decoded_messages(log_time_order=False))
    assert len(got) == len(msgs)
    for (schema, channel, message, decoded), (topic, exp, log, stamp, data) in zip(got, msgs):
        assert channel.topic == topic and schema.name == TYPES[topic]
        assert message.log_time == log and message.publish_time == stamp and message.data == data
        assert_same(exp, decoded)


def test_read_back_with_rosbags(mcap_file, msgs):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability

    with AnyReader([mcap_file]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == TYPES
        assert {t: c.msgcount for t, c in conns.items()} == {t: len(msgs) // 3 for t in TYPES}
        for c in conns.values():
            (qos,) = c.ext.offered_qos_profiles
            assert (qos.history, qos.depth) == (QosHistory.KEEP_LAST, 1000)
            assert (qos.reliability, qos.durability) == (
                QosReliability.RELIABLE,
                QosDurability.VOLATILE,
            )
        got = list(reader.messages())
        assert len(got) == len(msgs)
        for (conn, timestamp, raw), (topic, exp, log, _stamp, _data) in zip(got, msgs):
            assert conn.topic == topic and timestamp == log
            assert_same(exp, reader.deserialize(raw, conn.msgtype))


def test_rclpy_deserializes_what_was_written(mcap_file, msgs):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    classes = {STATE: JointState, CLOCK: Clock, DIAG: DiagnosticArray}
    got, report = mcap_io.read_messages(mcap_file)
    assert report.complete and len(got) == len(msgs)
    for m, (topic, exp, log, stamp, data) in zip(got[::97], msgs[::97]):
        assert (m.topic, m.type, m.log_time, m.publish_time, m.data) == (
            topic,
            TYPES[topic],
            log,
            stamp,
            data,
        )
        assert_same(exp, deserialize_message(m.data, classes[topic]))


def test_qos_metadata_is_rosbag2_v9_yaml():
    spec = mcap_io.QosSpec(
        history='keep_last',
        depth=1,
        reliability='best_effort',
        durability='transient_local',
        deadline=(1, 500),
        liveliness='manual_by_topic',
    )
    text = mcap_io.qos_profiles_yaml([spec, mcap_io.DEFAULT_QOS])
    items = yaml.safe_load(text)
    assert list(items[0]) == [
        'history',
        'depth',
        'reliability',
        'durability',
        'deadline',
        'lifespan',
        'liveliness',
        'liveliness_lease_duration',
        'avoid_ros_namespace_conventions',
    ]
    assert items[0]['reliability'] == 'best_effort' and items[0]['durability'] == 'transient_local'
    assert items[0]['deadline'] == {'sec': 1, 'nsec': 500}
    assert items[1]['lifespan'] == {'sec': 9223372036, 'nsec': 854775807}  # RMW_DURATION_INFINITE
    assert mcap_io.parse_qos_profiles_yaml(text) == [spec, mcap_io.DEFAULT_QOS]
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2.metadata import parse_qos

    parsed = parse_qos(text)
    assert parsed[0].reliability == QosReliability.BEST_EFFORT
    assert parsed[0].durability == QosDurability.TRANSIENT_LOCAL
    # rosbag2 version 8 (integer) form is read too
    v8 = text.replace('reliability: best_effort', 'reliability: 2').replace(
        'durability: transient_local', 'durability: 1'
    )
    assert mcap_io.parse_qos_profiles_yaml(v8)[0] == spec


def test_metadata_records(mcap_file, msgs):
    meta = mcap_io.read_metadata(mcap_file)
    assert meta['maglev_run'] == {'seed': '42', 'scenario': 'ramp_A'}
    bag = yaml.safe_load(meta['rosbag2']['serialized_metadata'])
    assert (
        bag['version'] == 9
        and bag['storage_identifier'] == 'mcap'
        and bag['ros_distro'] == 'jazzy'
    )
    assert bag['message_count'] == len(msgs)
    assert bag['topics_with_message_count'] == []  # rosbag2 rebuilds it from the channels
    assert set(bag) == {
        'version',
        'storage_identifier',
        'duration',
        'starting_time',
        'message_count',
        'topics_with_message_count',
        'compression_format',
        'compression_mode',
        'relative_file_paths',
        'files',
        'custom_data',
        'ros_distro',
    }
    assert bag['custom_data'] == {'maglev.seed': '42', 'maglev.scenario': 'ramp_A'}
    # the same records through the independent reader
    from mcap.reader import make_reader

    with open(mcap_file, 'rb') as f:
        names = [m.name for m in make_reader(f).iter_metadata()]
    assert (
        names.count('rosbag2') == 2 and names.count('maglev_run') == 1
    )  # start + final, as rosbag2 reads the last


def test_chunks_hold_at_most_chunk_duration(msgs):
    buf = io.BytesIO()
    write(buf, msgs, chunk_duration=0.25)
    from mcap.reader import make_reader

    buf.seek(0)
    chunks = make_reader(buf).get_summary().chunk_indexes
    assert len(chunks) >= 1.5 / 0.25
    assert all(c.message_end_time - c.message_start_time < 0.25e9 for c in chunks)


def test_writer_api_errors(tmp_path):
    w = mcap_io.McapRecordingWriter(tmp_path / 'a.mcap')
    with pytest.raises(mcap_io.McapError, match='not registered'):
        w.write('/nope', b'\x00\x01\x00\x00', 1)
    assert not w.has_topic(STATE)
    w.add_channel(STATE, TYPES[STATE])
    assert w.has_topic(STATE) and not w.has_topic('/nope') and STATE in w.topics
    assert w.add_channel(STATE, TYPES[STATE]) == 1
    with pytest.raises(mcap_io.McapError, match='already registered'):
        w.add_channel(STATE, TYPES[CLOCK])
    w.finish()
    w.finish()  # idempotent
    with pytest.raises(mcap_io.McapError, match='finished'):
        w.write(STATE, b'', 1)
    with pytest.raises(mcap_io.McapError, match='compression'):
        mcap_io.McapRecordingWriter(io.BytesIO(), compression='gzip')
    with pytest.raises(mcap_io.McapError, match='cannot create'):
        mcap_io.McapRecordingWriter(tmp_path / 'missing_dir' / 'x.mcap')
    with mcap_io.McapRecordingWriter(io.BytesIO(), compression='lz4') as w2:
        w2.add_channel(CLOCK, TYPES[CLOCK])
    assert w2.finished


def test_crash_snapshot_recovers_all_but_the_open_chunk(tmp_path, msgs):
    """What the OS had when the process died = the stream contents at that moment."""
    buf = io.BytesIO()
    w = mcap_io.McapRecordingWriter(buf, chunk_duration=0.5)
    for topic, type_name in TYPES.items():
        w.add_channel(topic, type_name)
    kill_at = 3 * 1234  # message index at which the "SIGKILL" happens (t = 1.234 s)
    for topic, _exp, log, stamp, data in msgs[:kill_at]:
        w.write(topic, data, log, stamp)
    crashed = tmp_path / 'crashed.mcap'
    crashed.write_bytes(buf.getvalue())
    got, report = mcap_io.read_messages(crashed)
    assert not report.complete and any('no footer' in e for e in report.errors)
    assert [(m.topic, m.log_time) for m in got] == [
        (t, log) for t, _, log, _, _ in msgs[: len(got)]
    ]
    lost_s = (msgs[kill_at - 1][2] - got[-1].log_time) / 1e9  # data after the last closed chunk
    assert 0 < lost_s <= 0.5
    rep = mcap_io.recover(crashed, tmp_path / 'recovered.mcap')
    assert rep.messages == len(got)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(tmp_path / 'recovered.mcap', 'rb') as f:
        decoded = list(
            make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=False
            )
        )
    assert len(decoded) == len(got)
    for (_schema, channel, message, ros_msg), (topic, exp, log, stamp, _data) in zip(
        decoded, msgs
    ):
        assert channel.topic == topic and message.log_time == log and message.publish_time == stamp
        assert_same(exp, ros_msg)
    assert mcap_io.read_metadata(tmp_path / 'recovered.mcap')['recovery']['source'] == str(crashed)


@pytest.mark.parametrize('fraction', [0.3, 0.77, 0.999])
def test_truncated_file_yields_readable_prefix(tmp_path, mcap_file, msgs, fraction):
    data = mcap_file.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: int(len(data) * fraction)])
    got, report = mcap_io.read_messages(cut)
    assert not report.complete
    assert 'truncated' in report.summary()
    assert 0 < len(got) <= len(msgs)
    assert [m.data for m in got] == [d for _, _, _, _, d in msgs[: len(got)]]
    with pytest.raises(mcap_io.McapError, match='truncated'):
        mcap_io.read_messages(cut, strict=True)
    rep = mcap_io.recover(cut, tmp_path / 'rec.mcap')
    got2, rep2 = mcap_io.read_messages(tmp_path / 'rec.mcap')
    assert rep2.complete and len(got2) == rep.messages == len(got)


def test_corrupt_chunk_is_skipped_and_reported(tmp_path, mcap_file, msgs):
    data = bytearray(mcap_file.read_bytes())
    from mcap.reader import make_reader

    with open(mcap_file, 'rb') as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside the compressed data
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    got, report = mcap_io.read_messages(bad)
    assert (
        report.corrupt_chunks == 1 and not report.complete and 'corrupt chunk' in report.summary()
    )
    assert 0 < len(got) < len(msgs)
    with pytest.raises(mcap_io.McapError, match='corrupt chunk'):
        mcap_io.read_messages(bad, strict=True)


@pytest.mark.parametrize('content', [b'', b'not an mcap file at all', b'\x89MCAP0\r\n'[:5]])
def test_unreadable_file_is_a_clear_error(tmp_path, content):
    p = tmp_path / 'x.mcap'
    p.write_bytes(content)
    with pytest.raises(mcap_io.McapError, match='not an MCAP file'):
        mcap_io.read_messages(p)
    with pytest.raises(mcap_io.McapError, match='cannot read'):
        mcap_io.read_messages(tmp_path / 'missing.mcap')


@pytest.mark.parametrize('name, steps', [('ramp_A', 19000), ('ramp_B', 12000)])
def test_sample_bags_are_complete(name, steps):
    path = Path(__file__).resolve().parent.parent / 'bags' / f'{name}.mcap'
    assert path.stat().st_size < 5e6
    reader = mcap_io.McapRecordingReader(path)
    counts: dict[str, int] = {}
    for m in reader.messages():
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert reader.report.complete, reader.report.summary()
    assert counts['/maglev/plant/state'] == steps and counts['/clock'] == steps
    assert (
        counts['/maglev/sensor/measurement'] == steps
        and counts['/maglev/controller/command'] == steps
    )
    assert counts['/maglev/monitor/eigenvalues'] > 100 and counts['/diagnostics'] > 100
    assert reader.header_profile == 'ros2' and 'maglev_run' in reader.metadata
