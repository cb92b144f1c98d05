"""Replay a recorded run into a fresh monitor process and compare its critical-speed flags with
the live run's (both in ``bags/ramp_A.mcap``: the live monitor's ``/diagnostics`` are recorded).

Only the inputs of the monitor are replayed (``/clock``, sensor, controller, aero), at twice
the recorded pace (the live lockstep run went at about half real time, so this is about real
time; at 3x the monitor falls behind and flags late), with the run's
own parameters (the ``maglev_run`` metadata record). The monitor ticks on ``/clock`` at 10 Hz,
and which sample is the latest at a tick depends on transport timing, live and in replay alike,
so the stamps of its outputs differ between runs: the flags are compared as a sequence of
levels and by the stamp at which each level is first raised, within 0.5 s of simulated time
(5 km/h on this 10 km/h/s ramp, 0.75 % of v_A). Measured with the committed bag: WARN 7.400 s
live / 7.401 s replayed, ERROR 14.100 s / 14.100 s (with a bag recorded while the machine was
heavily loaded the live monitor lagged: 7.62 s / 14.40 s live against 7.40 s / 14.10 s replayed). Wall time: about 40 s.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from maglev_ros import mcap_io, topics as T

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / 'bags' / 'ramp_A.mcap'
HELPERS = Path(__file__).parent / 'helpers'
INPUTS = [T.CLOCK, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND, T.AERO_STATE]
TS = get_typestore(Stores.ROS2_JAZZY)


def critical_flags(items) -> dict[int, int]:
    """stamp (ns) -> level of the ``critical_speed`` status."""
    out = {}
    for data in items:
        d = TS.deserialize_cdr(data, 'diagnostic_msgs/msg/DiagnosticArray')
        for s in d.status:
            if 'critical_speed' in s.name:
                out[d.header.stamp.sec * 10**9 + d.header.stamp.nanosec] = int(s.level)
    return out


def first_raised(flags: dict[int, int], level: int) -> float | None:
    return min((s / 1e9 for s, lv in flags.items() if lv >= level), default=None)


def levels_in_order(flags: dict[int, int]) -> list[int]:
    seq = []
    for _s, lv in sorted(flags.items()):
        if not seq or seq[-1] != lv:
            seq.append(lv)
    return seq


@pytest.mark.skipif(not BAG.exists(), reason='bags/ramp_A.mcap not present')
def test_replayed_monitor_raises_the_same_flags(ros_env, tmp_path, maglev_cmd):
    msgs, report = mcap_io.read_messages(BAG, [T.DIAGNOSTICS])
    live = critical_flags(m.data for m in msgs)
    assert levels_in_order(live) == [0, 1, 2]  # OK -> WARN -> ERROR in the live run
    params = tmp_path / 'params.yaml'
    params.write_text(mcap_io.read_metadata(BAG)['maglev_run']['parameters_yaml'])
    out = tmp_path / 'flags.json'
    monitor = subprocess.Popen([sys.executable, '-m', 'maglev_ros.nodes.monitor_node', '--ros-args',
                                '--params-file', str(params), '-p', 'use_sim_time:=true'],
                               env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    collector = subprocess.Popen([sys.executable, str(HELPERS / 'collector.py'), str(out), '1e9', '300',
                                  f'{T.DIAGNOSTICS}:{T.TOPIC_TYPES[T.DIAGNOSTICS]}'],
                                 env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert collector.stdout.readline().strip() == 'ready'
        replay = subprocess.run(maglev_cmd + ['replay', str(BAG), '--topics', *INPUTS, '--rate', '2',
                                              '--wait-subscribers', '30', '--start-delay', '1'],
                                env=ros_env, capture_output=True, text=True, timeout=300)
        assert replay.returncode == 0, replay.stderr
        time.sleep(1.5)  # the monitor's last ticks
        collector.send_signal(signal.SIGTERM)
        collector.communicate(timeout=30)
    finally:
        for proc in (collector, monitor):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    replayed = critical_flags(bytes.fromhex(h) for _t, _ns, h in json.loads(out.read_text()))
    assert len(replayed) >= 0.8 * len(live)
    assert levels_in_order(replayed) == [0, 1, 2]
    for level in (1, 2):
        live_t, replay_t = first_raised(live, level), first_raised(replayed, level)
        print(f'level {level}: live {live_t:.3f} s, replay {replay_t:.3f} s')
        assert abs(replay_t - live_t) <= 0.5
