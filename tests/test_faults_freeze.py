"""
Fault campaign, freezes: SIGSTOP one node process mid-run, SIGCONT it, and the run stays exact.

Lockstep makes the result a function of the data only: a node that is frozen for less than
``handshake_timeout`` (2 s) only delays the graph. Each case is one ``maglev run`` (default graph:
monitor and recorder, per-node processes; and the composed loop process as a whole) of 12 s
simulated, frozen for 1.0 s at the first progress line past 0.5 s of stamps (and before the
last second), against an undisturbed run:

* the plant's state log (every step: gap, rate, current, voltage, lift, speed, command) is
  bit-identical;
* the recording holds every message of the loop topics and the monitor's outputs, byte for byte
  the same as the undisturbed run's (nothing lost while a recorder or a sender was frozen);
* the run ends normally (exit 0) and the plant announces the end of the run.

About 12 s per case.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import time

from _testbed import MAGLEV, private_env, RECORDED_OUTPUTS
from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
import numpy as np
import psutil
import pytest

DURATION = 12.0
FREEZE_S = 1.0
COMPARED = [*RECORDED_OUTPUTS, T.PLANT_TIMING]


@pytest.fixture(scope='module')
def env():
    return private_env()


def _run(env, work: Path, name: str, layout: str, freeze: str | None):
    """
    One run; ``freeze``: the process to SIGSTOP for FREEZE_S once 0.5 s has been stepped.

    Returns ``(exit status, output, s frozen, stamp of the freeze in s)``.
    """
    work.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [
            *MAGLEV,
            'run',
            '--duration',
            str(DURATION),
            '--record',
            str(work / f'{name}.mcap'),
            '--set',
            f'process_layout={layout}',
            '--set',
            f'state_log_path={work / name}.npz',
            '--set',
            'speed_kmh=400',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    frozen_for, frozen_at = 0.0, None
    lines: list[str] = []
    try:
        pids: dict[str, int] = {}
        deadline = time.monotonic() + 120
        for line in proc.stderr:  # progress lines come every 2 s of wall time when not a tty
            lines.append(line)
            m = re.search(r'started \d+ node processes \((.*)\)', line)
            if m:
                pids = {n: int(p) for n, p in (x.split() for x in m.group(1).split(', '))}
                if freeze is None:
                    break
            if freeze and pids and line.startswith('t = ') and float(line.split()[2]) > 0.5:
                frozen_at = float(line.split()[2])
                target = psutil.Process(pids[freeze])
                target.send_signal(signal.SIGSTOP)
                start = time.monotonic()
                time.sleep(FREEZE_S)
                target.send_signal(signal.SIGCONT)
                frozen_for = time.monotonic() - start
                break
            assert time.monotonic() < deadline, ''.join(lines)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, ''.join(lines) + err, frozen_for, frozen_at


def _recorded(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    msgs, report = mcap_io.read_messages(path, COMPARED, strict=True)
    assert report.complete
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in COMPARED}
    for m in msgs:
        out[m.topic].append((m.publish_time, m.data))
    return {t: sorted(v) for t, v in out.items()}


@pytest.fixture(scope='module')
def baseline(env, tmp_path_factory):
    work = tmp_path_factory.mktemp('freeze')
    runs = {}
    for layout in ('per_node', 'composed'):
        rc, text, _, _ = _run(env, work, f'base_{layout}', layout, None)
        assert rc == 0, text[-3000:]
        log = dict(np.load(work / f'base_{layout}.npz'))
        runs[layout] = (log, _recorded(work / f'base_{layout}.mcap'))
    return work, runs


@pytest.mark.parametrize(
    'layout,node',
    [
        ('per_node', 'plant'),
        ('per_node', 'aero'),
        ('per_node', 'sensor'),
        ('per_node', 'controller'),
        ('per_node', 'monitor'),
        ('per_node', 'recorder'),
        ('composed', 'loop'),
    ],
)
def test_a_frozen_node_leaves_the_run_exact(env, baseline, layout, node):
    work, runs = baseline
    name = f'frozen_{layout}_{node}'
    rc, text, frozen_for, frozen_at = _run(env, work, name, layout, node)
    assert frozen_for >= FREEZE_S, f'the run ended before {node} could be frozen'
    # frozen in the middle of the stepping, not after it (progress lines are 2 s of wall apart)
    assert frozen_at is not None and frozen_at < DURATION - 1.0, frozen_at
    assert rc == 0, text[-3000:]
    base_log, base_rec = runs[layout]
    log = dict(np.load(work / f'{name}.npz'))
    assert set(log) == set(base_log)
    for key in base_log:
        assert np.array_equal(log[key], base_log[key]), f'{key} differs after freezing {node}'
    diags, _ = mcap_io.read_messages(work / f'{name}.mcap', [T.DIAGNOSTICS], strict=True)
    assert any(b'run_complete' in m.data for m in diags)  # the plant's end-of-run status
    rec = _recorded(work / f'{name}.mcap')
    for topic in COMPARED:
        assert len(rec[topic]) == len(base_rec[topic]), (topic, len(rec[topic]))
        assert rec[topic] == base_rec[topic], f'{topic} differs after freezing {node}'
