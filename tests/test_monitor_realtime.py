"""
The monitor models the loop that runs, over real node processes (SHM, composed default layout).

In realtime mode a command acts at the earliest one step after its sample, so the loop's v_A
is 548.1 km/h (C_L = -0.03, ka = 50, 1 kHz), not the lockstep loop's 668.7: the monitor takes
the plant's measured delay (``/maglev/plant/timing``) and must publish that loop's critical
speed, flag 600 km/h as past it, and agree with ``maglev analyze log`` on the recording. In
lockstep the measured delay is ``control_delay_steps`` exactly and nothing changes. Everything
is read back from the MCAP recording. Wall time ~30 s on 2 shared cores (4 s realtime, 2 x 2 s
lockstep, one offline analysis).
"""

from __future__ import annotations

import json
import subprocess

from maglev_ros import params
from maglev_ros.commands.analyze_log import read_mcap
from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.monitor import DELAY_WINDOW, ERROR
from maglev_ros.testbed.control import LoopModel
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

KMH = 3.6
V_A_LOCKSTEP = 668.66  # km/h, 1 kHz, d = 0 (README)
V_A_ONE_STEP = 548.14  # km/h, 1 kHz, d = 1
TIMEOUT = 240
S = 1_000_000_000


def _run(maglev_cmd, env, tmp_path, name, mode, duration, sets):
    mcap, summary = tmp_path / f'{name}.mcap', tmp_path / f'{name}.json'
    cmd = maglev_cmd + [
        'run',
        '--mode',
        mode,
        '--duration',
        str(duration),
        '--record',
        str(mcap),
        '--summary-json',
        str(summary),
        '--quiet',
    ]
    for s in sets:
        cmd += ['--set', s]
    assert env['FASTDDS_BUILTIN_TRANSPORTS'] == 'SHM'
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return mcap, json.loads(summary.read_text())


def _joint_states(mcap, topic):
    """``[(stamp ns, {name: position})]`` of one JointState topic, in stamp order."""
    msgs, _ = mcap_io.read_messages(mcap, [topic])
    out = []
    for m in msgs:
        js = deserialize_message(m.data, JointState)
        stamp = js.header.stamp.sec * S + js.header.stamp.nanosec
        out.append((stamp, dict(zip(js.name, js.position))))
    return sorted(out, key=lambda x: x[0])


def _values(mcap):
    arrays, log_values, live, _ = read_mcap(str(mcap))
    values = params.defaults()
    values.update(log_values)
    return values, live, arrays


def test_realtime_monitor_models_the_measured_delay(maglev_cmd, ros_env, tmp_path):
    duration = 4.0
    mcap, summary = _run(
        maglev_cmd, ros_env, tmp_path, 'rt', 'realtime', duration, ['speed_kmh=600']
    )
    values, live, arrays = _values(mcap)
    assert values['clock_mode'] == 'realtime' and values['monitor_model'] == 'loop'
    # the loop starts only when the observers' subscriptions exist: before, the aero node's
    # first tick waited for the monitor's for 2.0 s in 5 of 20 runs (2,000 deadlines missed)
    worst = summary['realtime']['tick_lateness_max_s']
    assert worst < 0.5, f'a tick {worst:.3f} s late'
    p, rate = MaglevParams.from_mapping(values), float(values['control_rate'])
    timing = _joint_states(mcap, T.PLANT_TIMING)
    margins = _joint_states(mcap, T.MONITOR_MARGINS)
    assert len(timing) == int(round(duration / T.TIMING_PERIOD)), len(timing)
    # the monitor's last update is due at the last multiple of 0.1 s of the measurement stamps
    last_update_ns = int(round(arrays['t'][-1] * S)) // (S // 10) * (S // 10)
    assert margins and margins[-1][0] == last_update_ns, (margins[-1][0], last_update_ns)
    # recorded from the first update on (before the monitor awaited the recorder, 2 of 9 runs
    # lacked the first 2.1 s, or all, of the monitor's outputs); every update the monitor made
    # is in the recording: as many as `maglev analyze log` computes from the recorded inputs
    # (checked below), which after a stall of the realtime loop (no states published while it
    # catches up) is one per gap, not one per missed period
    assert margins[0][0] == S // 10, f'first update recorded at {margins[0][0] / S} s'
    t_ns = np.array([s for s, _ in timing], dtype=np.int64)
    t_d = np.array([d['command_delay_steps'] for _, d in timing])
    assert np.all(t_d >= 1.0), (
        f'realtime: a command acts one step after its sample at the '
        f'earliest, the plant says {t_d.min()}'
    )
    # every update models a loop with at least one step of delay: the designed one (1) before
    # the first timing message, then the mean of those stamped in the second before it
    assert all(m['loop_delay_steps'] >= 1.0 for _, m in margins)
    window = int(round(DELAY_WINDOW * S))
    for stamp, m in margins:
        sel = (t_ns >= stamp - window) & (t_ns < stamp)
        want = float(t_d[sel].mean()) if sel.any() else 1.0
        assert abs(m['loop_delay_steps'] - want) <= 0.0051, (stamp / S, m, want)
    last = [(s, m) for s, m in margins if s > (duration - 1.0) * S]
    assert len(last) >= 8
    cache: dict[float, float] = {}
    rows = []
    for stamp, m in last:
        sel = (t_ns >= stamp - window) & (t_ns < stamp)
        assert np.count_nonzero(sel) == 10  # one timing message per 0.1 s of stamps
        mean = float(t_d[sel].mean())
        if mean not in cache:
            cache[mean] = LoopModel.with_delay(mean / rate, rate).critical_speeds(p).A.speed
        ref = cache[mean]
        rows.append(
            (stamp / S, mean, m['loop_delay_steps'], m['critical_speed_A'] * KMH, ref * KMH)
        )
        assert m['critical_speed_A'] == pytest.approx(ref, rel=0.01), rows[-1]
        assert m['critical_speed_A'] * KMH < 0.9 * 668.7  # not the lockstep model
    print(
        '\n[realtime] stamp s, measured delay, monitor delay, monitor v_A, LoopModel v_A:\n  '
        + '\n  '.join(f'{a:.1f} {b:.4f} {c:.2f} {d:.2f} {e:.2f}' for a, b, c, d, e in rows)
        + f'\n  timing messages {t_d.min():.3f}..{t_d.max():.3f} steps; run summary: mean '
        f"{summary['realtime']['delay_steps_mean']:.3f} steps, v_A "
        f"{summary['realtime']['critical_speed_A_kmh']:.1f} km/h"
    )
    # /diagnostics: past 548 km/h at 600 -> ERROR
    assert live and max(level for _, level, _, _ in live) == ERROR, live[-3:]
    assert next(msg for _, level, msg, _ in live if level == ERROR).startswith(
        'past critical speed A'
    )
    # maglev analyze log on the recording: the live monitor's last update
    proc = subprocess.run(
        maglev_cmd + ['analyze', 'log', str(mcap), '--json', '--no-plot'],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rep = json.loads(proc.stdout)
    final = margins[-1][1]
    assert rep['updates'] == len(margins)
    assert rep['final_level'] == 'ERROR'
    assert rep['critical_speed_A_kmh'] == pytest.approx(final['critical_speed_A'] * KMH, rel=1e-6)
    assert rep['loop_delay_steps'] == pytest.approx(final['loop_delay_steps'], rel=1e-6)


@pytest.mark.parametrize('cds, v_a', [(0, V_A_LOCKSTEP), (1, V_A_ONE_STEP)], ids=['d0', 'd1'])
def test_lockstep_monitor_keeps_the_configured_loop(maglev_cmd, ros_env, tmp_path, cds, v_a):
    sets = ['speed_kmh=300'] + ([f'control_delay_steps={cds}'] if cds else [])
    mcap, _ = _run(maglev_cmd, ros_env, tmp_path, f'ls{cds}', 'lockstep', 2.0, sets)
    values, live, _ = _values(mcap)
    assert values['clock_mode'] == 'lockstep' and values['control_delay_steps'] == cds
    timing = _joint_states(mcap, T.PLANT_TIMING)
    margins = _joint_states(mcap, T.MONITOR_MARGINS)
    assert len(timing) >= 19 and len(margins) >= 19, (len(timing), len(margins))
    assert {d['command_delay_steps'] for _, d in timing} == {float(cds)}
    for stamp, m in margins:
        assert m['loop_delay_steps'] == cds, stamp
        assert m['critical_speed_A'] * KMH == pytest.approx(v_a, abs=0.05), stamp
    assert live and all(level == 0 for _, level, _, _ in live)  # 300 km/h: far from v_A
