"""
Replay a recorded run into a fresh monitor process and compare with the live run.

Compare its critical-speed flags with the live run's (both in ``bags/ramp_A.mcap``: the live
monitor's ``/diagnostics`` are recorded).

Only the inputs of the monitor are replayed (``/clock``, sensor, controller, aero), at a pace
given in simulated time per wall second (1.4x and 2.8x real time, i.e. 1,400 and 2,800
measurements a second): ``--rate`` is that pace divided by the pace at which the bag was
recorded (its stamps' span over its log times' span), so the load on the monitor does not depend
on how fast the machine that made the bag ran (the bag of 2026-12-15 was recorded at 0.69x real
time, where ``--rate 2`` and ``4`` were these paces; the re-recorded one at 3.4x, where
``--rate 4`` fed 13,600 measurements a second and the monitor's 5 s queues overflowed), with the
run's own parameters (the ``maglev_run`` metadata record). The monitor updates on the multiples of
0.1 s of the message stamps, pairing each measurement with the aero state of its stamp
(:class:`maglev_ros.monitor.monitor.StampedMonitor`), so its reports depend on the data only, not
on the transport or on how far it lags: the replayed flags must equal the live ones at *every*
stamp, level and message (189 updates; WARN first at 7.4 s, ERROR at 14.1 s). The inputs status
of the last update shows the monitor got all 19,000 measurements. (With the earlier timer on
the node clock, a loaded CI machine saw WARN 0.63 s late in replay.) Wall time: ~25 s per rate.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
import pytest
from rosbags.typesys import get_typestore, Stores

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / 'bags' / 'ramp_A.mcap'
HELPERS = Path(__file__).parent / 'helpers'
INPUTS = [T.CLOCK, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND, T.AERO_STATE]
TS = get_typestore(Stores.ROS2_JAZZY)


def first_raised(flags: dict[int, int], level: int) -> float | None:
    return min((s / 1e9 for s, lv in flags.items() if lv >= level), default=None)


def levels_in_order(flags: dict[int, int]) -> list[int]:
    seq = []
    for _s, lv in sorted(flags.items()):
        if not seq or seq[-1] != lv:
            seq.append(lv)
    return seq


def diagnostics_of(items) -> list:
    return [TS.deserialize_cdr(data, 'diagnostic_msgs/msg/DiagnosticArray') for data in items]


def critical_statuses(arrays) -> dict[int, tuple[int, str]]:
    """Map stamp (ns) -> (level, message) of the ``critical_speed`` status."""
    return {
        d.header.stamp.sec * 10**9 + d.header.stamp.nanosec: (int(s.level), s.message)
        for d in arrays
        for s in d.status
        if 'critical_speed' in s.name
    }


@pytest.mark.skipif(not BAG.exists(), reason='bags/ramp_A.mcap not present')
def recorded_pace(path: Path) -> float:
    """Return the simulated seconds per wall second at which ``path`` was recorded."""
    msgs = mcap_io.read_messages(path, [T.SENSOR_MEASUREMENT])[0]
    stamps = [m.publish_time for m in msgs]
    logs = [m.log_time for m in msgs]
    return (max(stamps) - min(stamps)) / (max(logs) - min(logs))


@pytest.mark.parametrize('pace', [1.4, 2.8])
def test_replayed_monitor_raises_the_same_flags_at_the_same_stamps(
    ros_env, tmp_path, maglev_cmd, pace
):
    rate = pace / recorded_pace(BAG)
    msgs, _report = mcap_io.read_messages(BAG, [T.DIAGNOSTICS])
    live = critical_statuses(diagnostics_of(m.data for m in msgs))
    live_levels = {ns: lv for ns, (lv, _m) in live.items()}
    assert levels_in_order(live_levels) == [0, 1, 2]  # OK -> WARN -> ERROR in the live run
    sensor_stamps = [
        m.publish_time for m in mcap_io.read_messages(BAG, [T.SENSOR_MEASUREMENT])[0]
    ]  # header stamps
    params = tmp_path / 'params.yaml'
    params.write_text(mcap_io.read_metadata(BAG)['maglev_run']['parameters_yaml'])
    out = tmp_path / 'flags.json'
    monitor = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'maglev_ros.ros.nodes.monitor_node',
            '--ros-args',
            '--params-file',
            str(params),
            '-p',
            'use_sim_time:=true',
        ],
        env=ros_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    # 'ready' once the monitor's publishers are matched; stop once the margins of every live
    # update have arrived (or after 120 s)
    collector = subprocess.Popen(
        [
            sys.executable,
            str(HELPERS / 'collector.py'),
            str(out),
            '1e9',
            '120',
            f'{T.DIAGNOSTICS}:{T.TOPIC_TYPES[T.DIAGNOSTICS]}:0',
            f'{T.MONITOR_MARGINS}:{T.TOPIC_TYPES[T.MONITOR_MARGINS]}:{len(live)}',
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert collector.stdout.readline().strip() == 'ready'
        replay = subprocess.run(
            maglev_cmd
            + [
                'replay',
                str(BAG),
                '--topics',
                *INPUTS,
                '--rate',
                f'{rate:.6g}',
                '--wait-subscribers',
                '30',
                '--start-delay',
                '1',
            ],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert replay.returncode == 0, replay.stderr
        collector.communicate(timeout=150)
    finally:
        for proc in (collector, monitor):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    got = json.loads(out.read_text())
    arrays = diagnostics_of(bytes.fromhex(h) for topic, _ns, h in got if topic == T.DIAGNOSTICS)
    replayed = critical_statuses(arrays)
    last_inputs = {
        kv.key: kv.value
        for kv in [
            s
            for d in arrays
            for s in d.status
            if s.name.endswith('inputs') and d.status[0].name.endswith('critical_speed')
        ][-1].values
    }
    # the last update (at 18.9 s) is over the measurements
    # stamped up to it: were they all received?
    n_sensor = sum(1 for ns in sensor_stamps if ns <= max(live))
    print(
        f'\npace {pace} (rate {rate:.3g}): {len(replayed)} of {len(live)} updates replayed, '
        'sensor received '
        f"{last_inputs['sensor received']} of {n_sensor} by the last update"
    )
    for level in (1, 2):
        print(
            f'level {level}: live {first_raised(live_levels, level):.3f} s, '
            f'replay {first_raised({ns: lv for ns, (lv, _m) in replayed.items()}, level):.3f} s'
        )
    assert int(last_inputs['sensor received']) == n_sensor
    assert sorted(replayed) == sorted(live)
    mismatch = [
        (ns / 1e9, live[ns], replayed[ns]) for ns in sorted(live) if replayed[ns] != live[ns]
    ]
    assert not mismatch, mismatch[:3]
