"""
maglev replay into a subscriber process over SHM.

Same bytes, same order, recorded spacing; --clock; damaged input (clear error, readable part still
played); --recover.

Timing is checked only where it cannot depend on machine load: playback never runs ahead of
the recorded schedule (sleep-based), and the upper bound is generous. Wall time: about 15 s.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from maglev_ros.io import mcap_io
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_mcap_io import CLOCK, DIAG, make_messages, STATE, TYPES  # noqa: E402

HELPERS = Path(__file__).parent / 'helpers'
STEPS = 1200  # 1.2 s at 1 kHz, three topics


@pytest.fixture(scope='module')
def log(tmp_path_factory) -> tuple[Path, list]:
    msgs = make_messages(STEPS)
    path = tmp_path_factory.mktemp('replay') / 'log.mcap'
    with mcap_io.McapRecordingWriter(path) as w:
        for topic, type_name in TYPES.items():
            w.add_channel(topic, type_name)
        for topic, _exp, log_time, stamp, data in msgs:
            w.write(topic, data, log_time, stamp)
    return path, msgs


def collect(env, tmp_path, topics, replay_args, maglev_cmd, idle=2.0):
    """Start a collector, run ``maglev replay``; returns (collected, replay result)."""
    out = tmp_path / 'collected.json'
    specs = [f'{t}:{ty}' for t, ty in topics.items()]
    col = subprocess.Popen(
        [sys.executable, str(HELPERS / 'collector.py'), str(out), str(idle), '90'] + specs,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert col.stdout.readline().strip() == 'ready'
        replay = subprocess.run(
            maglev_cmd + ['replay'] + replay_args + ['--wait-subscribers', '30'],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        col.communicate(timeout=60)
    finally:
        if col.poll() is None:
            col.kill()
    got = (
        [(t, ns, bytes.fromhex(h)) for t, ns, h in json.loads(out.read_text())]
        if out.exists()
        else []
    )
    return got, replay


def test_replay_same_messages_order_and_spacing(ros_env, tmp_path, log, maglev_cmd):
    path, msgs = log
    got, replay = collect(ros_env, tmp_path, TYPES, [str(path)], maglev_cmd)
    assert replay.returncode == 0, replay.stderr
    assert f'played {len(msgs)} messages' in replay.stdout
    for topic in TYPES:
        sent = [d for t, _e, _l, _s, d in msgs if t == topic]
        received = [d for t, _ns, d in got if t == topic]
        assert (
            received == sent
        ), f'{topic}: {len(received)} of {len(sent)} received, or out of order'
    # spacing: playback follows the recorded receive times; it can be late under load, never early
    state = [ns for t, ns, _ in got if t == STATE]
    recorded = [lt for t, _e, lt, _s, _d in msgs if t == STATE]
    span_played, span_recorded = (state[-1] - state[0]) / 1e9, (recorded[-1] - recorded[0]) / 1e9
    assert span_played >= 0.95 * span_recorded
    assert span_played <= span_recorded + 3.0
    half = len(state) // 2  # the middle message arrives about half-way through
    assert (state[half] - state[0]) / 1e9 >= 0.95 * (recorded[half] - recorded[0]) / 1e9


def test_replay_rate_topics_and_clock(ros_env, tmp_path, log, maglev_cmd):
    path, msgs = log
    topics = {STATE: TYPES[STATE], CLOCK: TYPES[CLOCK]}
    got, replay = collect(
        ros_env,
        tmp_path,
        topics,
        [str(path), '--rate', '4', '--topics', STATE, '--clock'],
        maglev_cmd,
    )
    assert replay.returncode == 0, replay.stderr
    stamps = [s for t, _e, _l, s, _d in msgs if t == STATE]
    assert [d for t, _ns, d in got if t == STATE] == [d for t, _e, _l, _s, d in msgs if t == STATE]
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    clock = [ts.deserialize_cdr(d, TYPES[CLOCK]).clock for t, _ns, d in got if t == CLOCK]
    assert [
        c.sec * 10**9 + c.nanosec for c in clock
    ] == stamps  # /clock from the stamps, one per new stamp
    state = [ns for t, ns, _ in got if t == STATE]
    assert (state[-1] - state[0]) / 1e9 >= 0.95 * (stamps[-1] - stamps[0]) / 1e9 / 4


def test_truncated_log_plays_readable_part_with_clear_error(ros_env, tmp_path, log, maglev_cmd):
    path, msgs = log
    cut = tmp_path / 'cut.mcap'
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    readable, report = mcap_io.read_messages(cut)
    assert 0 < len(readable) < len(msgs)
    got, replay = collect(
        ros_env, tmp_path, TYPES, [str(cut), '--rate', '2'], maglev_cmd, idle=1.5
    )
    assert replay.returncode == 1
    err = replay.stderr.strip().splitlines()
    assert len(err) == 1 and 'Traceback' not in replay.stderr
    assert (
        'is damaged (truncated' in err[0]
        and f'playing the readable part: {len(readable)} messages' in err[0]
    )
    assert 'maglev replay --recover' in err[0]
    assert sorted(d for _t, _ns, d in got) == sorted(m.data for m in readable)


@pytest.mark.parametrize('content', [b'', b'garbage, not an MCAP file'])
def test_unreadable_log_is_exit_2_one_line(tmp_path, content, maglev_cmd):
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(content)
    r = subprocess.run(
        maglev_cmd + ['replay', str(bad)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2
    assert (
        r.stderr.count('\n') == 1
        and 'not an MCAP file' in r.stderr
        and 'Traceback' not in r.stderr
    )
    r = subprocess.run(
        maglev_cmd + ['replay', str(tmp_path / 'missing.mcap')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and 'no such file' in r.stderr
    r = subprocess.run(
        maglev_cmd + ['replay', str(bad), '--rate', '-1'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and '--rate' in r.stderr


def test_recover_command(tmp_path, log, maglev_cmd):
    path, msgs = log
    cut = tmp_path / 'cut.mcap'
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.8)])
    r = subprocess.run(
        maglev_cmd + ['replay', '--recover', str(cut)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    fixed = tmp_path / 'cut.recovered.mcap'
    got, report = mcap_io.read_messages(fixed)
    assert report.complete and 0 < len(got) < len(msgs)
    assert f'recovered {len(got)} messages' in r.stdout
    assert [m.data for m in got] == [d for _t, _e, _l, _s, d in msgs[: len(got)]]
    assert DIAG in report.counts
