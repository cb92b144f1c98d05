"""
Fault campaign, kills: each node of a running graph killed, SIGKILL and SIGTERM (issue 9).

Lockstep, per node (one process per node, so that each can be killed alone), default graph
(loop, monitor, recorder), 8 s simulated, ``handshake_timeout`` 1 s; and realtime for the
controller and the monitor (SIGKILL). The kill comes at a random moment (seeded per case)
after the first progress line past 1 s of simulated time. What the testbed promises
(docs/faults.md):

* a **loop node** (aero, sensor, controller): the runner names it at once (its ``died during
  the run`` line: measured 0.03-0.2 s after the kill); the plant or the controller puts an
  ERROR on ``/diagnostics`` naming the stale input within the handshake timeout; the run ends,
  exit status 3, within ~5 s of the kill;
* the **plant** (the run itself): the runner names it by its exit status (SIGKILL) or as
  ``stopped by a signal from outside`` (SIGTERM: the plant ends as interrupted) and stops the
  rest at once (no stale-input ERROR: nothing waits long enough), exit status 3;
* an **observer** (monitor, recorder): the runner names it at once, and the loop goes on to
  the run's end (observers never stop the loop: the monitor's outputs can be rebuilt exactly
  from the recording); exit status 3; for SIGTERM the plant's ERROR ``observer 'X' has left
  the graph`` follows within its 1 Hz check (after SIGKILL only after the DDS participant
  lease, 20 s, i.e. after this short run);
* no node process left after ``maglev run`` exits;
* the recording: finished and complete up to the fault when the recorder survives; after the
  recorder's own SIGKILL unfinished, ``maglev replay --recover`` gives what was written before
  it (measured loss: the open chunk, below 1 s of the run); after its SIGTERM finished.

Wall time: about 3 min (14 runs).
"""

from __future__ import annotations

import json
from pathlib import Path
import random
import re
import signal
import subprocess
import time

from _testbed import MAGLEV, private_env
from maglev_ros.io import mcap_io
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import psutil
import pytest

DURATION = 8.0
LOOP = ('plant', 'aero', 'sensor', 'controller')
OBSERVERS = ('monitor', 'recorder')
CASES = [('lockstep', n, s) for n in LOOP + OBSERVERS for s in ('SIGKILL', 'SIGTERM')]
CASES += [('realtime', 'controller', 'SIGKILL'), ('realtime', 'monitor', 'SIGKILL')]


@pytest.fixture(scope='module')
def env():
    return private_env()


def _diagnostics(path: Path) -> list[tuple[float, int, str, str]]:
    """(stamp s, level, name, message) of every status on /diagnostics, independent reader."""
    out = []
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, msg in reader.iter_decoded_messages(topics=['/diagnostics']):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            for st in msg.status:
                level = st.level if isinstance(st.level, int) else st.level[0]
                out.append((t, level, st.name, st.message))
    return out


def _loop_counts(path: Path) -> dict[str, int]:
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = dict(summary.statistics.channel_message_counts)
        return {summary.channels[c].topic: n for c, n in counts.items()}


def _start(env, tmp_path: Path, mode: str = 'lockstep'):
    """
    Start ``maglev run`` (per node, 8 s, handshake 1 s, recorded); return once it steps.

    Returns ``(proc, pids, lines, summary path, record path)``: the runner's process, each
    node's pid, the stderr lines read so far (up to the first progress line past 1 s).
    """
    summary, record = tmp_path / 's.json', tmp_path / 'run.mcap'
    cmd = [
        *MAGLEV,
        'run',
        '--mode',
        mode,
        '--duration',
        str(DURATION),
        '--record',
        str(record),
        '--summary-json',
        str(summary),
        '--set',
        'handshake_timeout=1.0',
        '--set',
        'process_layout=per_node',
    ]
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    pids, lines = {}, []
    deadline = time.monotonic() + 120
    for line in proc.stderr:  # progress lines come every 2 s (not a tty)
        lines.append(line)
        m = re.search(r'started \d+ node processes \((.*)\)', line)
        if m:
            pids = {n: int(p) for n, p in (x.split() for x in m.group(1).split(', '))}
        if pids and line.startswith('t = ') and float(line.split()[2]) >= 1.0:
            break
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(''.join(lines))
    assert set(pids) == set(LOOP + OBSERVERS), pids
    return proc, pids, lines, summary, record


def _none_left(pids: dict[str, int]) -> None:
    for name, pid in pids.items():
        alive = psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        assert not alive, f'{name} (pid {pid}) is still running'


@pytest.mark.parametrize('mode,node,sig', CASES, ids=[f'{m}-{n}-{s}' for m, n, s in CASES])
def test_killed_node(env, tmp_path, mode, node, sig):
    rng = random.Random(f'{mode}-{node}-{sig}')
    proc, pids, lines, summary, record = _start(env, tmp_path, mode)
    try:
        time.sleep(rng.uniform(0.0, 0.5))
        killed_at = time.monotonic()
        psutil.Process(pids[node]).send_signal(getattr(signal, sig))
        seen_at = None
        for line in proc.stderr:
            lines.append(line)
            if seen_at is None and f"node '{node}'" in line and 'died during the run' in line:
                seen_at = time.monotonic()
        out = proc.stdout.read()
        proc.wait(timeout=120)
        ended = time.monotonic() - killed_at
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = ''.join(lines)
    # after the plant's SIGKILL there is no plant summary, only the runner's
    s = json.loads(summary.read_text()) if summary.exists() else {}
    named = None if seen_at is None else seen_at - killed_at
    print(
        f'\n[kill] {mode} {node} {sig}: exit {proc.returncode}, runner named it after '
        f'{named if named is None else round(named, 3)} s, maglev run ended {ended:.1f} s after '
        f"the kill, steps {s.get('steps')} of {int(DURATION * 1000)}"
    )
    if node == 'recorder' and sig == 'SIGTERM':
        # it drains for up to drain_timeout (3 s) and then finishes its file: if the run ended
        # meanwhile, nothing was lost and the run is complete (0); if not, the loop went on
        # without it (3)
        assert proc.returncode in (0, 3), text[-3000:] + out
    else:
        assert proc.returncode == 3, text[-3000:] + out
    # named at once by the runner (the plant: by its exit status)
    if node == 'plant':
        failures = ' '.join(s['runner']['failures']) if s else text
        assert 'plant exited with status' in failures or 'plant stopped by a signal' in failures
        assert 'plant' in text
    elif proc.returncode == 3:
        # the recorder on SIGTERM first drains (drain_timeout, 3 s) and finishes its file
        bound = 6.0 if (node, sig) == ('recorder', 'SIGTERM') else 1.0
        assert named is not None and named < bound, text[-2000:]
    _none_left(pids)
    if node in OBSERVERS:
        # the loop went on to the end of the run
        assert s['completed'] is True and s['steps'] == int(DURATION * 1000), s
        assert proc.returncode == 0 or 'the loop goes on without it' in text
    else:
        assert not s.get('completed') and ended < 15.0, s

    if node == 'recorder' and sig == 'SIGKILL':
        # unfinished: recover what was written
        report = mcap_io.McapRecordingReader(record)
        list(report.messages())
        assert not report.report.complete
        fixed = tmp_path / 'fixed.mcap'
        subprocess.run(
            [*MAGLEV, 'replay', '--recover', str(record), '-o', str(fixed)],
            env=env,
            check=True,
            capture_output=True,
        )
        counts = _loop_counts(fixed)
        print(f'[kill] recovered after the recorder SIGKILL: {counts}')
        assert counts.get('/clock', 0) >= 500  # killed after 1 s of the run: most of it kept
        return
    counts = _loop_counts(record)  # finished (the recorder stopped normally, or on SIGTERM)
    diag = _diagnostics(record)
    errors = [d for d in diag if d[1] >= 2]
    named_errors = sorted({(d[2], d[3][:70]) for d in errors})
    print(f'[kill] recorded: {counts}; ERROR statuses: {named_errors}')
    if node == 'recorder':
        return  # SIGTERM: the file is finished; what came after is not in it, by construction
    assert counts['/clock'] >= 1000
    if node in ('aero', 'sensor', 'controller'):
        # the stale input is named on /diagnostics: by the plant (no command / aero state) or
        # by the controller (no measurement)
        stale = [
            d
            for d in errors
            if d[2] in ('maglev/plant/peers', 'maglev/controller')
            and ('stale' in d[3] or 'no ' in d[3])
        ]
        assert stale, diag[-10:]
    if node == 'monitor' and sig == 'SIGTERM':
        gone = [d for d in errors if "observer 'monitor' has left the graph" in d[3]]
        assert gone, diag[-10:]


def test_frozen_past_the_timeout_is_stale(env, tmp_path):
    """
    SIGSTOP of the controller for longer than the handshake timeout: detected as stale.

    Lockstep, per node, ``handshake_timeout`` 1 s, frozen for 3 s: the plant stops the run with
    an ERROR naming the missing command (a freeze shorter than the timeout changes nothing:
    ``tests/test_faults_freeze.py``); exit status 3, no process left after SIGCONT.
    """
    proc, pids, _lines, summary, record = _start(env, tmp_path)
    try:
        victim = psutil.Process(pids['controller'])
        frozen_at = time.monotonic()
        victim.send_signal(signal.SIGSTOP)
        stopped_line = None
        for line in proc.stderr:
            if stopped_line is None and 'plant: stopping the run' in line:
                stopped_line = (time.monotonic() - frozen_at, line.strip())
                break
        time.sleep(max(0.0, 3.0 - (time.monotonic() - frozen_at)))
        victim.send_signal(signal.SIGCONT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f'\n[freeze 3 s] plant stopped the run after {stopped_line}')
    assert stopped_line is not None and 'no controller command' in stopped_line[1]
    assert 0.9 <= stopped_line[0] < 3.0
    assert proc.returncode == 3
    s = json.loads(summary.read_text())
    assert s['completed'] is False and 'controller' in s['aborted']
    errors = [d for d in _diagnostics(record) if d[1] >= 2 and d[2] == 'maglev/plant/peers']
    assert errors and 'no controller command' in errors[0][3]
    _none_left(pids)
