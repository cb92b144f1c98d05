"""
The recorder node as a real process over SHM, fed by a publisher process at 1 kHz.

Checks every topic, counts = published (no drops), monotonic times, stamps and values equal
to what was published, the embedded run metadata, finishing on SIGINT and SIGTERM, and
recovery after SIGKILL (loss <= 1 s). Wall time: about 15 s (three recordings of 2-3 s each
plus process start-up).
"""

from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys
import time

HELPERS = Path(__file__).parent / 'helpers'
sys.path.insert(0, str(HELPERS))
import fake_publisher as fp  # noqa: E402
from maglev_ros.io import mcap_io  # noqa: E402
import pytest  # noqa: E402

TOPICS = {
    fp.STATE: 'sensor_msgs/msg/JointState',
    fp.CLOCK: 'rosgraph_msgs/msg/Clock',
    fp.DIAG: 'diagnostic_msgs/msg/DiagnosticArray',
    fp.EXTRA: 'sensor_msgs/msg/JointState',
}
RATE = 1000.0


def start_recorder(
    env,
    out: Path,
    params_file: Path | None = None,
    chunk_duration: float = 0.5,
    executor: str = 'events',
    extra: tuple[str, ...] = (),
):
    cmd = [
        sys.executable,
        '-m',
        'maglev_ros.ros.nodes.recorder_node',
        '--ros-args',
        '-p',
        f'output_path:={out}',
        '-p',
        f'executor:={executor}',
        '-p',
        'seed:=7',
        '-p',
        'scenario:=unit_test',
        '-p',
        f'chunk_duration:={chunk_duration}',
        '-p',
        'run_info:=\'{"mode": "test"}\'',
    ]
    if params_file is not None:
        cmd += ['-p', f'params_file:={params_file}']
    for setting in extra:
        cmd += ['-p', setting]
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def publish(env, count: int, extra: bool = True) -> subprocess.Popen:
    cmd = [sys.executable, str(HELPERS / 'fake_publisher.py'), str(count), str(RATE)] + (
        ['extra'] if extra else []
    )
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def stop(proc: subprocess.Popen, sig) -> str:
    proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'process did not stop on {sig!r}:\n{out}')
    return out


def check_recording(path: Path, count: int) -> None:
    """Independent readers: mcap + mcap_ros2 (decoded values) and rosbags (counts, QoS)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, 'file not finished (no summary)'
        counts = {
            summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()
        }
        assert counts == {t: count for t in TOPICS}, 'a topic is missing or messages were dropped'
        last_log = 0
        last_stamp = {t: -1 for t in TOPICS}
        per_topic = dict.fromkeys(TOPICS, 0)
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            t = channel.topic
            assert schema.name == TOPICS[t]
            assert message.log_time >= last_log  # receive times in file order
            last_log = message.log_time
            k = per_topic[t]
            assert message.publish_time == fp.stamp_ns(
                k, RATE
            )  # header stamp, in order, none missing
            assert message.publish_time > last_stamp[t]
            last_stamp[t] = message.publish_time
            if t in (fp.STATE, fp.EXTRA):
                assert list(msg.name) == ['gap', 'gap_rate', 'current']
                assert list(msg.position) == fp.values(k)
            elif t == fp.DIAG:
                assert msg.status[0].message == f'k={k}' and msg.status[0].values[0].value == str(
                    k
                )
            per_topic[t] += 1
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosReliability

    with AnyReader([path]) as bag:
        assert {c.topic: c.msgcount for c in bag.connections} == {t: count for t in TOPICS}
        for c in bag.connections:
            assert c.ext.offered_qos_profiles[0].reliability == QosReliability.RELIABLE


BATCH_PERIOD = 0.05  # s: observer_period of the lean recorder below


@pytest.mark.parametrize(
    'sig, executor',
    [(signal.SIGINT, 'events'), (signal.SIGTERM, 'single'), (signal.SIGTERM, 'lean')],
    ids=['SIGINT-events', 'SIGTERM-single', 'SIGTERM-lean'],
)
def test_records_every_message_and_finishes_on_signal(ros_env, tmp_path, sig, executor):
    out = tmp_path / 'run.mcap'
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    kp: 20000.0\n    seed: 7\n')
    count = 2000
    extra = (f'observer_period:={BATCH_PERIOD}',) if executor == 'lean' else ()
    rec = start_recorder(ros_env, out, params, executor=executor, extra=extra)
    try:
        pub = publish(ros_env, count)
        pub_out, pub_err = pub.communicate(timeout=90)
        assert pub.returncode == 0, pub_err
        sent = json.loads(pub_out.strip().splitlines()[-1])['sent']
        assert sent == {t: count for t in TOPICS}
        log = stop(rec, sig)
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, log
    assert f'recorder: {4 * count} messages' in log, log
    if executor != 'events':  # message info (publication sequence numbers): not with events
        assert 'no sequence gaps' in log, log
    got, report = mcap_io.read_messages(out)
    assert report.complete, report.summary()
    check_recording(out, count)
    # taken in batches (lean): the 2 s of 1 kHz messages arrive in about 2 / 0.05 = 40 takes
    # (span / period), seen as pauses of about a period between log times; per message (events,
    # single), the pauses are the publisher's 1 ms
    log_times = sorted(m.log_time for m in got)
    pauses = sum(1 for a, b in zip(log_times, log_times[1:]) if b - a > 0.4 * BATCH_PERIOD * 1e9)
    batches = (log_times[-1] - log_times[0]) / 1e9 / BATCH_PERIOD  # what the span allows
    if executor == 'lean':
        assert 0.5 * batches <= pauses <= 1.2 * batches + 2, (pauses, batches)
    else:  # far fewer than in batches (a stall of the recorder makes a pause too)
        assert pauses < 0.25 * batches, (pauses, batches)
    meta = mcap_io.read_metadata(out)
    run = meta['maglev_run']
    assert run['seed'] == '7' and run['scenario'] == 'unit_test' and run['mode'] == 'test'
    assert run['parameters_yaml'] == params.read_text() and run['package_version']
    assert json.loads(meta['maglev_recorder']['counts']) == {t: count for t in TOPICS}


def test_sigkill_loses_at_most_the_open_chunk(ros_env, tmp_path):
    out = tmp_path / 'killed.mcap'
    rec = start_recorder(ros_env, out)
    pub = publish(ros_env, 4000, extra=False)
    try:
        # wait until the recorder has closed a few chunks (file grows at each chunk), then kill
        # 1.25 s = 2.5 chunk durations later: mid-chunk, so the open chunk holds about 0.25 s
        end = time.monotonic() + 60
        while time.monotonic() < end and (not out.exists() or out.stat().st_size < 60_000):
            time.sleep(0.02)
        time.sleep(1.25)
        kill_ns = time.time_ns()
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        if rec.poll() is None:
            rec.kill()
        pub.kill()
        pub.communicate()
    got, report = mcap_io.read_messages(out)
    assert not report.complete and report.messages > 1000
    lost_s = (kill_ns - report.last_log_time) / 1e9
    print(
        f'SIGKILL: {report.messages} messages recovered, last {lost_s:.3f} s before the kill lost'
    )
    assert lost_s <= 1.0
    fixed = tmp_path / 'fixed.mcap'
    result = subprocess.run(
        [
            sys.executable,
            '-m',
            'maglev_ros.cli',
            'replay',
            '--recover',
            str(out),
            '-o',
            str(fixed),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert f'recovered {report.messages} messages' in result.stdout
    from mcap.reader import make_reader

    with open(fixed, 'rb') as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == report.messages
        stamps = {}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            stamps.setdefault(channel.topic, []).append(message.publish_time)
    for topic, values in stamps.items():  # a prefix of what was published, nothing missing inside
        assert values == [fp.stamp_ns(k, RATE) for k in range(len(values))], topic
