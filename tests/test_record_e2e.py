"""
End to end: ``maglev run --record``, then the MCAP read back and checked.

``maglev run --record`` (real node processes over SHM, lockstep 1 kHz), then the MCAP read back
with the independent readers (mcap + mcap_ros2, rosbags) and the recorded plant, sensor, controller
and aero values checked against each other and the run's summary.

Wall time: about 15 s (a 2 s simulated run without the monitor, plus start-up and shutdown).
"""

from __future__ import annotations

from collections import defaultdict
import json
import subprocess

from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
import pytest
import yaml

DURATION = 2.0
RATE = 1000.0


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    import sys

    from _ros_env import ros_env

    maglev_cmd = [sys.executable, '-m', 'maglev_ros.cli']
    tmp = tmp_path_factory.mktemp('e2e')
    env = ros_env()  # a private domain held until exit: the fixture is module-scoped
    rec, summary = tmp / 'run.mcap', tmp / 'summary.json'
    r = subprocess.run(
        maglev_cmd
        + [
            'run',
            '--scenario',
            'scenario_constant.yaml',
            '--duration',
            str(DURATION),
            '--no-monitor',
            '--record',
            str(rec),
            '--summary-json',
            str(summary),
            '--quiet',
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return rec, json.loads(summary.read_text())


def decode(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = defaultdict(list)
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        for _schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == T.CLOCK:
                out[T.CLOCK].append(msg.clock.sec * 10**9 + msg.clock.nanosec)
            elif T.TOPIC_TYPES.get(channel.topic) == 'sensor_msgs/msg/JointState':
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                assert message.publish_time == stamp
                out[channel.topic].append((stamp, dict(zip(msg.name, msg.position))))
            else:
                out[channel.topic].append(message.publish_time)
    return out, stats


def test_every_topic_every_step(run):
    path, summary = run
    data, stats = decode(path)
    steps = summary['steps']
    assert steps == int(DURATION * RATE)
    want = [T.stamp_of_step(k, RATE) for k in range(steps)]
    for topic in (T.PLANT_STATE, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND):
        assert [
            s for s, _ in data[topic]
        ] == want, f'{topic}: a step is missing, repeated or out of order'
    assert data[T.CLOCK] == want
    aero = [s for s, _ in data[T.AERO_STATE]]
    assert aero == want + [T.stamp_of_step(steps, RATE)]  # aero answers each tick with t_{k+1}
    assert len(data[T.DIAGNOSTICS]) >= 1
    meta = mcap_io.read_metadata(path)
    assert json.loads(meta['maglev_recorder']['counts']) == {t: len(v) for t, v in data.items()}
    assert stats.message_count == sum(len(v) for v in data.values())
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as bag:
        assert {c.topic: c.msgcount for c in bag.connections} == {
            t: len(v) for t, v in data.items()
        }
        assert {c.topic: c.msgtype for c in bag.connections} == {t: T.TOPIC_TYPES[t] for t in data}


def test_recorded_values_are_consistent(run):
    path, summary = run
    data, _ = decode(path)
    run_meta = mcap_io.read_metadata(path)['maglev_run']
    params = yaml.safe_load(run_meta['parameters_yaml'])['/**']['ros__parameters']
    assert run_meta['seed'] == str(params['seed'])
    assert 'scenario_constant' in run_meta['scenario']
    plant = [v for _, v in data[T.PLANT_STATE]]
    sensor = [v for _, v in data[T.SENSOR_MEASUREMENT]]
    command = [v for _, v in data[T.CONTROLLER_COMMAND]]
    aero = dict(data[T.AERO_STATE])
    delta0 = params['nominal_gap']
    # initial state: equilibrium gap plus the configured offset
    assert plant[0]['gap'] == pytest.approx(delta0 + params['initial_gap_offset'], abs=1e-15)
    assert plant[-1]['gap'] == summary['final_gap']
    assert max(abs(p['gap'] - delta0) for p in plant) == pytest.approx(
        summary['max_gap_deviation'], rel=1e-12
    )
    for k, (p, s, c) in enumerate(zip(plant, sensor, command)):
        stamp = T.stamp_of_step(k, RATE)
        # ideal sensor: the exact sampled plant values
        for field in T.SENSOR_FIELDS_IDEAL:
            assert s[field] == p[field], (k, field)
        # lift of t_k from the aero node is the lift the plant used at t_k
        assert p['lift'] == aero[stamp]['lift']
        # controller law on the measurement: V = V0 + kp z + kd z' + ka z''
        v = (
            c['bias_voltage']
            + params['kp'] * (s['gap'] - delta0)
            + params['kd'] * s['gap_rate']
            + params['ka'] * s['gap_acceleration']
        )
        assert c['voltage'] == pytest.approx(v, abs=1e-9), k
        # lockstep, no delay: the command of step k is the voltage applied over [t_k, t_k+1)
        if k + 1 < len(plant):
            assert plant[k + 1]['voltage'] == pytest.approx(c['voltage'], abs=1e-12), k


def test_the_end_of_the_run_is_announced_and_nothing_raises_error(run):
    # the plant announces the end on /diagnostics before its summary work; the controller takes
    # the silence that follows for the end of the run, not for stale inputs (issue 9: an ERROR at
    # the end of every healthy recording)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rec, _ = run
    statuses = []
    with open(rec, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, msg in reader.iter_decoded_messages(topics=[T.DIAGNOSTICS]):
            for st in msg.status:
                level = st.level if isinstance(st.level, int) else ord(st.level)
                values = {kv.key: kv.value for kv in st.values}
                statuses.append((st.name, level, st.message, values))
    assert [s for s in statuses if s[1] >= 2] == []
    plant = [s for s in statuses if s[0] == 'maglev/plant']
    assert plant[-1][3].get('run_complete') == 'true'
    assert plant[-1][2] == f'run complete: {int(DURATION * RATE)} steps'
    assert sum(s[3].get('run_complete') == 'true' for s in plant) == 1
    controller = [s for s in statuses if s[0] == 'maglev/controller']
    assert controller[-1][2].startswith('run complete:') and controller[-1][1] == 0
