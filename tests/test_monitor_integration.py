"""
Integration tests of the monitor node over real node processes (lockstep, SHM).

``maglev run`` starts the whole graph with the monitor and records it; the monitor's live
``/diagnostics`` are read back from the MCAP file, and every ramp run also checks that the live
monitor gave exactly what ``maglev analyze log`` computes offline from the same recording (same
stamp, level and message for every update: the monitor's outputs depend on the data, not on the
transport). Wall time ~3-4 min on 2 shared cores (three
runs of ~18-20 s simulated at a real-time factor of ~0.5, plus short node tests).
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import time

from maglev_ros import params
from maglev_ros.commands.analyze_log import analyze, read_mcap
import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
V_A_EFF = 668.66  # km/h, 1 kHz sampled loop, d = 0 (docs/model.md section 7)
V_B = 1868.44  # km/h
TIMEOUT = 240


def _run(maglev_cmd, ros_env, tmp_path, name, sets, duration, scenario):
    mcap = tmp_path / f'{name}.mcap'
    cmd = maglev_cmd + [
        'run',
        '--scenario',
        scenario,
        '--duration',
        str(duration),
        '--record',
        str(mcap),
        '--monitor',
        '--quiet',
        '--summary-json',
        str(tmp_path / f'{name}.json'),
    ]
    for s in sets:
        cmd += ['--set', s]
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    arrays, log_values, live, _ = read_mcap(str(mcap))
    assert live, 'no critical_speed diagnostics recorded'
    _assert_live_equals_offline(arrays, log_values, live)
    return arrays, live, json.loads((tmp_path / f'{name}.json').read_text())


def _assert_live_equals_offline(arrays, log_values, live):
    values = params.defaults()
    values.update(log_values)
    reps, _ = analyze(arrays, values)
    offline = {round(r.stamp * 1e9): (r.critical.level, r.critical.message) for r in reps}
    recorded = {round(stamp * 1e9): (level, message) for stamp, level, message, _speed in live}
    assert set(recorded) <= set(offline) and len(offline) - len(recorded) <= 1
    differ = [
        (ns / 1e9, recorded[ns], offline[ns])
        for ns in sorted(recorded)
        if recorded[ns] != offline[ns]
    ]
    assert (
        not differ
    ), f'{len(differ)} of {len(recorded)} live updates differ from offline, first: {differ[0]}'


def _first(live, level):
    hit = next((x for x in live if x[1] >= level), None)
    return None if hit is None else float(hit[3])


def test_ramp_through_a_warn_then_error(maglev_cmd, ros_env, tmp_path):
    """C_L = -0.03, ka = 50, lockstep 1 kHz, gusts on, ideal sensors; ramp 0.75 -> 1.05 v_A,eff."""
    arrays, live, _ = _run(
        maglev_cmd,
        ros_env,
        tmp_path,
        'ramp_a',
        ['gusts=true', 'ramp_start_kmh=501.5', 'ramp_end_kmh=702', 'ramp_start_time=0'],
        20.0,
        'scenario_ramp_A.yaml',
    )
    warn, err = _first(live, 1), _first(live, 2)
    print(
        f'\n[integration A] WARN at {warn:.1f} km/h ({warn / V_A_EFF:.3f} v_A,eff), '
        f'ERROR at {err:.1f} km/h ({err / V_A_EFF:.3f} v_A,eff)'
    )
    assert 0.80 * V_A_EFF <= warn <= 0.95 * V_A_EFF
    assert 0.99 * V_A_EFF <= err <= 1.03 * V_A_EFF
    assert next(x for x in live if x[1] >= 1)[2].startswith('approaching ')


def test_ramp_through_b_warn_then_error(maglev_cmd, ros_env, tmp_path):
    """C_L = +0.03, gusts on, ideal sensors; ramp 0.78 -> 1.04 v_B at 25 km/h/s."""
    arrays, live, _ = _run(
        maglev_cmd,
        ros_env,
        tmp_path,
        'ramp_b',
        [
            'gusts=true',
            'ramp_start_kmh=1457',
            'ramp_end_kmh=1945',
            'ramp_rate_kmh_s=25',
            'ramp_start_time=0',
        ],
        19.5,
        'scenario_ramp_B.yaml',
    )
    warn, err = _first(live, 1), _first(live, 2)
    print(
        f'\n[integration B] WARN at {warn:.1f} km/h ({warn / V_B:.3f} v_B), ERROR at {err:.1f} '
        f'km/h ({err / V_B:.3f} v_B)'
    )
    assert 0.80 * V_B <= warn <= 0.95 * V_B
    assert 0.99 * V_B <= err <= 1.03 * V_B


def test_realistic_sensors_warn_before_the_recorded_instability(maglev_cmd, ros_env, tmp_path):
    """
    Realistic sensors, sampled monitor model: WARN before the gap shows the instability.

    Realistic sensors (noise, 1 ms latency, estimated gap rate): the loop's v_A drops to 548 km/h
    (controller loop model). The monitor is given only the sampled model (monitor_model=sampled,
    668.7 km/h), as for hardware whose extra lags are not known: the data-driven estimate must
    raise WARN before the recorded gap shows the instability.
    """
    from maglev_ros import params
    from maglev_ros.testbed import control

    cfg = params.load_config(scenario='scenario_ramp_A.yaml', overrides=['sensor_mode=realistic'])
    v_loop = control.realistic_critical_speeds(cfg).A.speed * 3.6
    assert 540 < v_loop < 556
    arrays, live, summary = _run(
        maglev_cmd,
        ros_env,
        tmp_path,
        'ramp_real',
        [
            'gusts=true',
            'sensor_mode=realistic',
            'monitor_model=sampled',
            'initial_gap_offset=0',
            'ramp_start_kmh=400',
            'ramp_end_kmh=640',
            'ramp_start_time=6',
        ],
        31.0,
        'scenario_ramp_A.yaml',
    )
    warn = _first(live, 1)
    # where the recorded gap shows the instability: the gust-driven oscillation (peak-to-peak/2
    # per 1 s) rises above 2.5x its level during the hold at 400 km/h (0.73 v_loop) and stays there
    t, z, v = arrays['t'], arrays['gap'], arrays['speed'] * 3.6
    starts = np.arange(0.0, t[-1] - 1.0, 1.0)
    env = np.array([np.ptp(z[(t >= a) & (t < a + 1.0)]) / 2 for a in starts])
    ref = float(np.median(env[2:6]))
    above = env > 2.5 * ref
    k = len(env)
    while k > 0 and above[k - 1]:
        k -= 1
    onset = float(np.interp(starts[k], t, v)) if k < len(env) else None
    print(
        f'\n[integration realistic] WARN at {warn:.1f} km/h; loop v_A {v_loop:.1f} km/h (monitor '
        f'model: 668.7); recorded gap oscillation above 2.5x its 400 km/h level from {onset} km/h '
        f'(final {env[-1] / ref:.1f}x); run summary: stable {summary.get("stable")}, envelope '
        f'growth {summary.get("envelope_growth")}'
    )
    assert warn is not None
    assert warn < v_loop
    assert onset is not None and warn < onset
    assert env[-1] > 2.5 * ref  # the run did go unstable


def test_model_based_eigenvalues_settled_constant_speed(maglev_cmd, ros_env, tmp_path):
    """
    Constant 300 km/h from equilibrium, no gusts, ideal sensors: the sampled eigenvalues.

    The monitor's model-based eigenvalues (published on /maglev/monitor/eigenvalues) equal the
    sampled analysis of the core within 1e-3 relative, and its margin is the sampled one.
    """
    from maglev_ros.io import mcap_io
    from maglev_ros.io import topics as T
    from maglev_ros.model import sampled
    from maglev_ros.model.physics import MaglevParams
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    mcap = tmp_path / 'const.mcap'
    cmd = maglev_cmd + [
        'run',
        '--scenario',
        'scenario_constant.yaml',
        '--duration',
        '6',
        '--record',
        str(mcap),
        '--monitor',
        '--quiet',
        '--set',
        'speed_kmh=300',
        '--set',
        'initial_gap_offset=0',
        '--set',
        'gusts=false',
        '--set',
        'lift_coefficient=-0.03',
        '--set',
        'sensor_mode=ideal',
    ]
    proc = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    msgs, _ = mcap_io.read_messages(mcap, [T.MONITOR_EIGENVALUES, T.MONITOR_MARGINS])
    eig = [
        deserialize_message(m.data, JointState) for m in msgs if m.topic == T.MONITOR_EIGENVALUES
    ]
    mar = [deserialize_message(m.data, JointState) for m in msgs if m.topic == T.MONITOR_MARGINS]
    assert len(eig) >= 40
    last = dict(zip(eig[-1].name, eig[-1].position))
    p = MaglevParams(lift_coefficient=-0.03)
    s = sampled.s_plane(sampled.sampled_eigenvalues(p, 300 / 3.6, 1000.0, 0), 1000.0)
    pair, root = s[np.argmax(s.imag)], s[np.abs(s.imag) < 1e-9].real.max()
    got = complex(last['model_pair_real'], last['model_pair_imag'])
    print(
        f'\n[integration settled] model pair {got:.5f} vs sampled {pair:.5f}: '
        f'{abs(got - pair) / abs(pair):.1e} relative'
    )
    assert abs(got - pair) / abs(pair) < 1e-3
    assert abs(last['model_real_root'] - root) / abs(root) < 1e-3
    m = dict(zip(mar[-1].name, mar[-1].position))
    assert m['critical_speed_A'] * 3.6 == pytest.approx(668.66, abs=0.05)
    assert m['speed_margin'] * 3.6 == pytest.approx(368.66, abs=0.5)


def _feeder(ros_env, tmp_path, *extra, timeout=120):
    out = tmp_path / 'feed.json'
    mon = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'maglev_ros.ros.nodes.monitor_node',
            '--ros-args',
            '-p',
            'use_sim_time:=true',
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        feed = subprocess.run(
            [sys.executable, str(REPO / 'tests' / 'monitor_feeder.py'), str(out), *extra],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        assert feed.returncode == 0, feed.stderr[-2000:]
        assert mon.poll() is None, 'the monitor died'
    finally:
        mon.send_signal(2)
        try:
            mon.wait(timeout=10)
        except subprocess.TimeoutExpired:
            mon.kill()
            mon.wait()
    assert mon.returncode == 0, mon.stdout.read()[-2000:]
    return json.loads(out.read_text())


def _statuses(got, name_part):
    return [
        (d['stamp'], s) for d in got['diagnostics'] for s in d['status'] if name_part in s['name']
    ]


def test_bad_inputs_nan_and_missing_topic_flagged_no_crash(ros_env, tmp_path):
    """
    Invalid and then missing measurements: inputs ERROR, the monitor keeps running.

    NaN on every 100th measurement, then the sensor topic stops: the inputs status goes to ERROR,
    counts them, and the monitor keeps running (critical_speed still published).
    """
    got = _feeder(
        ros_env,
        tmp_path,
        '--duration',
        '6',
        '--bad',
        'nan',
        '--stop-after',
        '4',
        '--steps-per-s',
        '1000',
        '--linger',
        '3',
    )
    inputs = _statuses(got, 'inputs')
    assert inputs
    invalid = max(int(s['values'].get('sensor invalid', 0)) for _, s in inputs)
    assert 30 <= invalid <= 40  # 40 corrupted in the first 4 s
    assert any(s['level'] == 2 and 'invalid (NaN/inf)' in s['message'] for _, s in inputs)
    assert inputs[-1][1]['level'] == 2 and 'stale' in inputs[-1][1]['message']
    assert _statuses(got, 'critical_speed')
    assert got['margins'] and 'speed_margin' in got['margins'][-1]


def test_foreign_and_malformed_layouts(ros_env, tmp_path):
    """
    Measurements in another channel order are read by name; malformed ones are counted.

    Every 100th lacks its current channel: counted as malformed and invalid, the estimates go on
    (the monitor reads CDR itself).
    """
    got = _feeder(
        ros_env,
        tmp_path,
        '--duration',
        '12',
        '--bad',
        'layout',
        '--steps-per-s',
        '2000',
        '--linger',
        '3',
    )
    inputs = _statuses(got, 'inputs')
    last = max((s['values'] for _, s in inputs), key=lambda v: int(v['sensor received']))
    print(
        f"\n[layouts] sensor malformed {last['/maglev/sensor/measurement malformed']}, "
        f"invalid {last['sensor invalid']} of {last['sensor received']}"
    )
    # one in 100 of the measurements received so far (120 in all)
    assert int(last['sensor received']) >= 10_000
    assert int(last['/maglev/sensor/measurement malformed']) == pytest.approx(
        int(last['sensor received']) / 100, abs=1
    )
    assert last['sensor invalid'] == last['/maglev/sensor/measurement malformed']
    crit = _statuses(got, 'critical_speed')
    assert len(crit) >= 100
    assert got['margins'][-1]['speed_margin'] > 0  # the model-based estimate runs
    assert crit[-1][1]['values']['data_pair_real'] != 'nan'  # and the data-driven one


def test_monitor_alone_reports_missing_inputs(ros_env, tmp_path):
    """No graph at all (no /clock, no topics): the wall-clock watchdog still says so."""
    from diagnostic_msgs.msg import DiagnosticArray
    from maglev_ros.io import topics as T
    from maglev_ros.ros import qos
    import rclpy

    mon = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'maglev_ros.ros.nodes.monitor_node',
            '--ros-args',
            '-p',
            'use_sim_time:=true',
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    seen = []
    import os

    old = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'FASTDDS_BUILTIN_TRANSPORTS')}
    os.environ.update({k: ros_env[k] for k in old})
    rclpy.init()
    try:
        node = rclpy.create_node('probe')
        node.create_subscription(
            DiagnosticArray, T.DIAGNOSTICS, lambda m: seen.extend(m.status), qos.DIAGNOSTICS
        )
        end = time.time() + 20
        while time.time() < end and not seen:
            rclpy.spin_once(node, timeout_sec=0.1)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        mon.send_signal(2)
        mon.wait(timeout=10)
    assert seen, 'no diagnostics from a monitor without inputs'
    st = seen[0]
    assert 'inputs' in st.name and st.level == b'\x02'
    assert 'no valid data on sensor' in st.message and 'clock stopped' in st.message


def test_monitor_rejects_bad_parameters(ros_env):
    proc = subprocess.run(
        [
            sys.executable,
            '-m',
            'maglev_ros.ros.nodes.monitor_node',
            '--ros-args',
            '-p',
            'warn_margin:=5.0',
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert 'warn_margin' in proc.stderr and 'Traceback' not in proc.stderr
