"""
Integration over real node processes: process_layout and the real-time process policy.

* (a) Lockstep, gusts on, realistic sensors, seed 7, 2 s simulated at 1 kHz: one process per
  node (``per_node``) and the four loop nodes in one process (``composed``) give bit-identical
  plant logs (t, gap, gap_rate, current, voltage, lift, speed, command; ``np.array_equal``), and
  each run really used its layout (the runner's process table and its 'started' line).
* (b) ``process_layout=bogus``, ``realtime_priority=200`` (and -1, ``loop_cpus=7-9``): exit
  status 2, one line on stderr naming the key, the value and the allowed range, no process
  started.
* (c) Realtime, 2 s, composed, priority 10 (not the default 50: another engineer measures real
  time on this machine; the value only has to reach the kernel): the summary's 'realtime' block
  has held / delay_histogram / critical_speed_A_kmh / process_policy (as root: fifo at priority
  10 on every thread, pinned to the 'auto' CPU, memory locked), and the printed summary says
  first whether real time was held (before 'mode' and 'stable'). Held or not is the machine's
  business and not asserted; the line must agree with the JSON.
* (d) Realtime with a priority the OS refuses (uid 65534 through setpriv, or else root without
  any capability and RLIMIT_RTPRIO 0): the run goes on, a WARN line names SCHED_FIFO, exit 0.
  The same refusal in lockstep per node (where an unpinned loop gets the priority for speed):
  one INFO line per loop process, no WARN, the run complete, the loop at the normal scheduler.

Every ROS process gets FASTDDS_BUILTIN_TRANSPORTS=SHM and a private ROS_DOMAIN_ID (ros_env).
Five runs, 10 s simulated; about 35 s wall on the shared 2-core machine.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
import re
import resource
import shutil
import subprocess
import sys
import tempfile

from _testbed import LOG_KEYS, MAGLEV, run_graph, SCENARIO
from maglev_ros import runner
import numpy as np
import pytest

SHM = 'FASTDDS_BUILTIN_TRANSPORTS'


# --- (a) the same loop in one process or four ----------------------------------------------------


def test_lockstep_per_node_and_composed_are_bit_identical(ros_env, tmp_path):
    assert ros_env[SHM] == 'SHM'
    runs = {
        layout: run_graph(ros_env, tmp_path, layout, SCENARIO + [f'process_layout={layout}'], 2.0)
        for layout in ('per_node', 'composed')
    }
    for layout, r in runs.items():
        assert r.rc == 0, f'{layout}: {r.stderr[-2000:]}'
        assert r.summary['steps'] == 2000 and r.summary['completed'] is True
        assert r.summary['runner']['process_layout'] == layout
        assert f'layout {layout}' in r.stderr
    per, comp = runs['per_node'], runs['composed']
    assert per.summary['runner']['processes'] == {n: [n] for n in runner.CORE_NODES}
    assert comp.summary['runner']['processes'] == {'loop': list(runner.CORE_NODES)}
    assert re.search(r'started 4 node processes', per.stderr)
    assert re.search(r'started 1 node processes \(loop \d+\)', comp.stderr)
    # the comparison has something to compare: gusts move the lift, the ramp the speed
    assert np.ptp(per.log['lift']) > 0 and np.ptp(per.log['speed']) > 0
    for key in LOG_KEYS:
        a, b = per.log[key], comp.log[key]
        # one row per step: the state at t_k and the command acting during step k
        assert a.shape == b.shape == (2000,), (key, a.shape, b.shape)
        assert np.array_equal(a, b, equal_nan=True), (
            f'{key} differs: first at step {int(np.argmax(a != b))}, max |diff| '
            f'{np.nanmax(np.abs(a - b)):.3g}'
        )


# --- (b) bad input: nothing starts ---------------------------------------------------------------


@pytest.mark.parametrize(
    'setting,allowed',
    [
        ('process_layout=bogus', ['per_node', 'composed']),
        ('realtime_priority=200', ['0', '98']),
        ('realtime_priority=-1', ['0', '98']),
        ('loop_cpus=7-9', ['auto', str(sorted(os.sched_getaffinity(0)))]),
    ],
)
def test_bad_realtime_setting_exits_2_before_any_process(ros_env, tmp_path, setting, allowed):
    key, value = setting.split('=')
    summary = tmp_path / 's.json'
    proc = subprocess.run(
        [
            *MAGLEV,
            'run',
            '--no-record',
            '--no-monitor',
            '--summary-json',
            str(summary),
            '--set',
            setting,
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert f"'{key}'" in line and repr(value) in line and 'Traceback' not in proc.stderr
    for word in allowed:
        assert word in line.split('allowed')[-1], (word, line)
    assert 'started' not in proc.stderr and proc.stdout == ''
    assert not summary.exists()


# --- (c) realtime, composed: what the summary says first --------------------------------------


def realtime_keepers() -> list[int]:
    """Pids of CPU keep-awake processes (realtime.KeepAwake) still running."""
    import psutil

    found = []
    for proc in psutil.process_iter(['pid', 'cmdline']):
        cmd = ' '.join(proc.info['cmdline'] or ())
        if 'SCHED_IDLE' in cmd and proc.info['pid'] != os.getpid():
            found.append(proc.info['pid'])
    return found


def summary_lines(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    return lines[lines.index('maglev run summary'):]


def test_realtime_composed_summary(ros_env, tmp_path):
    r = run_graph(
        ros_env,
        tmp_path,
        'rt',
        ['process_layout=composed', 'realtime_priority=10'],
        2.0,
        mode='realtime',
    )
    assert r.rc == 0, r.stderr[-2000:]
    rt = r.summary['realtime']
    print(
        json.dumps(
            {
                k: rt.get(k)
                for k in (
                    'held',
                    'reasons',
                    'delay_histogram',
                    'critical_speed_A_kmh',
                    'process_policy',
                )
            }
        )
    )
    for key in ('held', 'reasons', 'delay_histogram', 'critical_speed_A_kmh', 'process_policy'):
        assert key in rt, key
    assert r.summary['runner']['processes'] == {'loop': list(runner.CORE_NODES)}
    assert isinstance(rt['held'], bool) and (rt['held'] == (rt['reasons'] == []))
    # every step driven by a command counts once in the histogram, at a delay >= 1 step
    hist = {int(d): n for d, n in rt['delay_histogram'].items()}
    assert hist and min(hist) >= 1
    assert 0 < sum(hist.values()) <= r.summary['steps'] == 2000
    assert rt['delay_steps_mean'] == pytest.approx(
        sum(d * n for d, n in hist.items()) / sum(hist.values()), rel=1e-9
    )
    # the loop that ran has at least the designed one-step delay: v_A no higher than designed
    v_a = rt['critical_speed_A_kmh']
    assert math.isfinite(v_a) and 0 < v_a <= rt['designed_critical_speed_A_kmh'] + 1.0
    pol = rt['process_policy']
    # the loop's CPU kept awake (keep_cpu_awake, default on) while the run lasted, and its busy
    # process gone with the run
    if len(os.sched_getaffinity(0)) >= 2:
        assert pol['awake_cpus'] == pol['cpus'] == [max(os.sched_getaffinity(0))], pol
    assert not realtime_keepers(), realtime_keepers()
    if os.geteuid() == 0:
        cpu = max(os.sched_getaffinity(0))
        assert pol['scheduler'] == 'fifo' and pol['priority'] == 10, pol
        # every thread FIFO, the middleware's too (its event thread holds locks the loop needs),
        # but its asynchronous sender (realtime.NORMAL_SCHEDULER_THREADS: it polls without
        # sleeping while samples wait for a starved reader)
        assert pol['threads'] > 1 and pol['threads_fifo'] == pol['threads'] - 1, pol
        assert pol['cpus'] == ([cpu] if len(os.sched_getaffinity(0)) >= 2 else pol['cpus'])
        assert pol['memory_locked'] is True and pol['warnings'] == [], pol
    # the printed summary: the real-time verdict first, agreeing with the JSON
    lines = summary_lines(r.stdout)
    first = lines[1].strip()
    assert first.startswith('real time          held') or first.startswith('REAL TIME NOT HELD')
    assert first.startswith('real time          held') == rt['held']
    if not rt['held']:
        assert rt['reasons'][0] in first
    where = {
        name: next(i for i, ln in enumerate(lines) if ln.strip().startswith(name))
        for name in ('mode', 'stable')
    }
    assert 1 < where['mode'] < where['stable']


# --- (d) the OS refuses the priority: the run goes on --------------------------------------------


def _rtprio_zero() -> None:
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))


# Under the prefix: the interpreter must start a child interpreter (the runner's node
# processes), and SCHED_FIFO must be refused.
PROBE = """
import os, subprocess, sys
subprocess.run([sys.executable, '-c', 'pass'], check=True)
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
except OSError:
    print('refused')
else:
    print('allowed')
"""


def unprivileged_prefix() -> tuple[list[str], int | None, str]:
    """
    Find a command prefix under which SCHED_FIFO is refused, its uid, how; skip if there is none.

    Root: uid 65534 through setpriv if it can run this interpreter (it cannot when the
    interpreter lives under a private /root), else uid 0 without any capability. Every variant
    also gets RLIMIT_RTPRIO 0 (preexec), and a probe must see SCHED_FIFO refused.
    """
    candidates: list[tuple[list[str], int | None, str]] = []
    if os.geteuid() != 0:
        candidates.append(([], None, f'as uid {os.geteuid()}'))
    elif shutil.which('setpriv'):
        candidates.append(
            (
                ['setpriv', '--reuid=65534', '--regid=65534', '--clear-groups'],
                65534,
                'as uid 65534 (setpriv)',
            )
        )
        candidates.append(
            (
                ['setpriv', '--bounding-set=-all', '--inh-caps=-all'],
                None,
                'as uid 0 without capabilities (setpriv)',
            )
        )
    tried = []
    for prefix, uid, how in candidates:
        probe = subprocess.run(
            [*prefix, sys.executable, '-c', PROBE],
            capture_output=True,
            text=True,
            timeout=30,
            preexec_fn=_rtprio_zero,
            cwd='/',
        )
        if probe.returncode == 0 and probe.stdout.strip() == 'refused':
            return prefix, uid, how
        tried.append(f'{how}: {(probe.stdout + probe.stderr).strip()[-200:]}')
    pytest.skip(
        'no way to run without the right to SCHED_FIFO here '
        f"({'; '.join(tried) or 'not root and no setpriv'})"
    )


@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_realtime_priority_refused_keeps_going(ros_env, mode):
    # realtime: a WARN line (the deadlines need it); lockstep per node (an unpinned loop, given
    # the priority for speed): one INFO line, no WARN, the same run
    work = Path(tempfile.mkdtemp(prefix='maglev_rt_refused_'))  # not under pytest's 0700 dirs
    try:
        prefix, uid, how = unprivileged_prefix()
        if uid is not None:
            os.chown(work, uid, uid)
        print('running', how)
        env = dict(
            ros_env,
            HOME=str(work),
            ROS_HOME=str(work / 'ros'),
            ROS_LOG_DIR=str(work / 'log'),
            TMPDIR=str(work),
            PYTHONDONTWRITEBYTECODE='1',
        )
        assert env[SHM] == 'SHM'
        summary = work / 's.json'
        proc = subprocess.run(
            [
                *prefix,
                *MAGLEV,
                'run',
                '--mode',
                mode,
                '--duration',
                '2',
                '--quiet',
                '--no-monitor',
                '--no-record',
                '--summary-json',
                str(summary),
                '--set',
                'realtime_priority=10',
                *(['--set', 'process_layout=per_node'] if mode == 'lockstep' else []),
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_rtprio_zero,
            cwd=work,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        text = proc.stdout + proc.stderr
        warn = [ln for ln in text.splitlines() if 'WARN' in ln and 'SCHED_FIFO' in ln]
        s = json.loads(summary.read_text())
        assert s['completed'] is True and s['steps'] == 2000
        if mode == 'lockstep':
            assert not warn, warn
            info = [
                ln for ln in text.splitlines() if 'INFO' in ln and 'SCHED_FIFO priority 10' in ln
            ]
            assert len(info) == 4, text[-3000:]  # one per loop process
            assert all('lockstep: the same results' in ln for ln in info)
            print(info[0])
            pols = s['runner']['process_policies']
            assert all(pols[n]['scheduler'] == 'other' for n in ('plant', 'sensor')), pols
            return
        assert warn, text[-3000:]
        print(warn[0])
        pol = s['realtime']['process_policy']
        assert pol['scheduler'] == 'other' and pol['threads_fifo'] == 0, pol
        assert any('SCHED_FIFO' in w for w in pol['warnings']), pol
        assert any(
            ln.strip().startswith('WARN') and 'SCHED_FIFO' in ln
            for ln in summary_lines(proc.stdout)
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
