"""
Integration: process handling of `maglev run`: a killed node, realtime mode, bad input, launch.

* Killing the controller (SIGKILL) mid-run: the runner reports the dead node at once, the plant
  reports the missing command on /diagnostics and stderr and stops, `maglev run` exits with status
  3 within a bounded time, and no node process is left (checked with psutil).
* Realtime mode (3 s at 1 kHz): loop jitter, deadline misses and the end-to-end delay (sample ->
  command applied) are measured and reported together with the critical speed sampled.py predicts
  for that delay. Timing is printed, not asserted tightly (shared machine).
* Bad scenario / parameter input: exit status 2 with one line naming the key, before any node
  starts.
* The launch file compiles and starts the same nodes as the runner.

About 40 s wall.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path
import py_compile
import re
import signal
import subprocess
import time

from _testbed import MAGLEV, private_env, run_graph
from maglev_ros import runner
from maglev_ros.model import sampled
from maglev_ros.model.physics import MaglevParams
from maglev_ros.testbed.control import LoopModel
import psutil
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def env():
    return private_env()


def test_killed_controller_is_detected(env, tmp_path):
    summary = tmp_path / 's.json'
    proc = subprocess.Popen(
        [
            *MAGLEV,
            'run',
            '--duration',
            '120',
            '--no-monitor',
            '--no-record',
            '--summary-json',
            str(summary),
            '--set',
            'handshake_timeout=1.0',
            '--set',
            'process_layout=per_node',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        pids, lines = {}, []
        deadline = time.monotonic() + 90
        for line in proc.stderr:  # progress lines come every 2 s (not a tty)
            lines.append(line)
            m = re.search(r'started \d+ node processes \((.*)\)', line)
            if m:
                pids = {n: int(p) for n, p in (x.split() for x in m.group(1).split(', '))}
            if pids and line.startswith('t = ') and float(line.split()[2]) > 0.2:
                break
            assert time.monotonic() < deadline, ''.join(lines)
        assert set(pids) == set(runner.CORE_NODES)
        killed_at = time.monotonic()
        psutil.Process(pids['controller']).send_signal(signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
        elapsed = time.monotonic() - killed_at
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = ''.join(lines) + err
    print(f'killed controller: maglev run exited with {proc.returncode} after {elapsed:.1f} s')
    assert proc.returncode == 3
    assert elapsed < 20.0
    assert "node 'controller'" in text and 'SIGKILL' in text  # the runner
    assert 'plant: stopping the run: no controller command' in text  # the plant
    s = json.loads(summary.read_text())
    assert 'controller' in s['aborted'] and s['completed'] is False
    assert 'ABORTED' in out
    for name, pid in pids.items():
        alive = psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        assert not alive, f'{name} (pid {pid}) is still running'


def test_realtime_mode_reports_delay_and_jitter(env, tmp_path):
    run = run_graph(
        env, tmp_path, 'rt', ['speed_kmh=300', 'sensor_mode=ideal'], 3.0, mode='realtime'
    )
    assert run.rc == 0, run.stderr[-2000:]
    rt = run.summary['realtime']
    print('realtime 1 kHz:', json.dumps(dict(rt.items()), default=float))
    print(run.stdout)
    assert rt['ticks'] > 0 and rt['commands_applied'] > 0
    for key in (
        'jitter_p50_s',
        'jitter_p99_s',
        'end_to_end_delay_p50_s',
        'end_to_end_delay_p99_s',
    ):
        assert rt[key] is not None and rt[key] >= 0
    d = rt['delay_steps_median']
    assert d >= 1  # a command computed from sample k can act at the earliest during step k+1
    # the designed loop: one step (548.14 km/h); the loop that ran: its measured mean delay
    designed = sampled.sampled_critical_speeds(MaglevParams(), 1000.0, 1)
    assert rt['designed_critical_speed_A_kmh'] == pytest.approx(designed.A.speed_kmh)
    assert rt['delay_steps_mean'] >= 1.0
    ran = LoopModel.with_delay(rt['delay_steps_mean'] / 1000.0, 1000.0).critical_speeds(
        MaglevParams()
    )
    assert rt['critical_speed_A_kmh'] == pytest.approx(ran.A.speed_kmh, rel=1e-9)
    assert rt['critical_speed_A_kmh'] <= designed.A.speed_kmh + 0.01 < 668.66  # delay lowers v_A
    assert 'end-to-end delay' in run.stdout
    assert ('real time          held' in run.stdout) != ('REAL TIME NOT HELD' in run.stdout)


BAD = [
    (['--set', 'kp=-5'], 'kp'),
    (['--set', 'speed_kmh=fast'], 'speed_kmh'),
    (['--set', 'no_such_key=1'], 'no_such_key'),
    (['--scenario', 'does_not_exist.yaml'], 'does_not_exist'),
    (['--set', 'speed_profile=csv'], 'speed_csv'),
    (['--record', 'out.txt'], '--record'),
    (['--duration', '-1'], 'duration'),
]


@pytest.mark.parametrize('args,key', BAD)
def test_bad_input_exits_2_before_any_node(env, args, key):
    proc = subprocess.run(
        [*MAGLEV, 'run', *args], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and 'Traceback' not in proc.stderr
    assert 'started' not in proc.stderr


def test_bad_scenario_file(env, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    ramp_rate_kmh_s: 0.0\n')
    proc = subprocess.run(
        [*MAGLEV, 'run', '--scenario', str(bad)],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        proc.returncode == 2 and 'ramp_rate_kmh_s' in proc.stderr and 'started' not in proc.stderr
    )


def test_node_alone_rejects_bad_parameter(env):
    proc = subprocess.run(
        [
            MAGLEV[0].replace('maglev', 'python') if MAGLEV[0].endswith('maglev') else MAGLEV[0],
            '-m',
            'maglev_ros.ros.nodes.plant_node',
            '--ros-args',
            '-p',
            'kp:=-1.0',
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert 'kp' in proc.stderr


def test_launch_file_matches_runner():
    path = REPO / 'launch' / 'testbed.launch.py'
    py_compile.compile(str(path), doraise=True)
    tree = ast.parse(path.read_text())
    nodes = [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == 'NODES' for t in n.targets)
    ]
    assert nodes, 'launch file must define NODES'
    assert tuple(ast.literal_eval(nodes[0].value)) == runner.CORE_NODES
    assert runner.node_names() == list(runner.CORE_NODES)
    text = path.read_text()
    assert "executable='recorder'" in text and 'use_sim_time' in text and 'OnProcessExit' in text
