"""
Lockstep over UDPv4 gives the same run as over shared memory, bit for bit.

The same short scenario (constant 500 km/h, gusts and realistic sensors on, fixed seed, so every
random stream is exercised) runs once over SHM and once over UDPv4 on loopback, and the plant's
per-step log (states, lift, speed, the command applied) must be identical: lockstep results may
depend on no transport timing, and UDP (what a two-machine set-up uses) reorders, batches and
fragments differently from shared memory.

UDP never leaves this machine: the UDP run is started in a fresh network namespace that holds
nothing but loopback (``unshare -n``, as root), and the transport is switched to UDPv4 only
inside it, after checking that lo is the only link; discovery is localhost-only. Without root
or ``unshare`` the test is skipped. About 20 s wall (two 2 s runs plus start-up).
"""

from __future__ import annotations

import json
import subprocess

from _ros_env import loopback_netns, netns_available
from _testbed import MAGLEV
import numpy as np
import pytest

SETS = [
    'speed_profile=constant',
    'speed_kmh=500',
    'gusts=true',
    'sensor_mode=realistic',
    'seed=11',
]
DURATION = 2.0
KEYS = ('t', 'gap', 'gap_rate', 'current', 'voltage', 'lift', 'speed', 'command')


def run(env, tmp_path, name, wrap=lambda cmd: cmd):
    log, summary = tmp_path / f'{name}.npz', tmp_path / f'{name}.json'
    cmd = [
        *MAGLEV,
        'run',
        '--duration',
        str(DURATION),
        '--quiet',
        '--no-monitor',
        '--no-record',
        '--summary-json',
        str(summary),
        '--set',
        f'state_log_path={log}',
    ]
    for s in SETS:
        cmd += ['--set', s]
    proc = subprocess.run(
        wrap(cmd), env=env, capture_output=True, text=True, timeout=240, cwd=tmp_path
    )
    assert proc.returncode == 0, f'{name}: exit {proc.returncode}\n{proc.stderr[-2000:]}'
    return proc.stderr, json.loads(summary.read_text()), dict(np.load(log))


def test_lockstep_udp_loopback_bit_identical_to_shm(ros_env, tmp_path):
    why = netns_available()
    if why:
        pytest.skip(f'UDP-on-loopback test: {why}')
    err_shm, s_shm, shm = run(ros_env, tmp_path, 'shm')
    err_udp, s_udp, udp = run(ros_env, tmp_path, 'udp', loopback_netns)
    # the runner names the transport its nodes got: the two runs really differ in it
    assert 'transport SHM' in err_shm, err_shm[-1000:]
    assert 'transport UDPv4' in err_udp, err_udp[-1000:]
    steps = round(DURATION * 1000)
    for s in (s_shm, s_udp):
        assert s['steps'] == steps and s['completed'] is True
    for key in KEYS:
        assert shm[key].shape == udp[key].shape, key
        assert shm[key].tobytes() == udp[key].tobytes(), f'{key} differs between SHM and UDPv4'
    # gusts and sensor noise were on: the comparison could have failed
    assert np.ptp(shm['lift']) > 0 and np.ptp(shm['command']) > 0
    print(
        f'SHM {s_shm["steps_per_second"]:.0f} steps/s, UDPv4 {s_udp["steps_per_second"]:.0f} '
        f'steps/s; {len(shm["t"])} logged steps bit-identical ({", ".join(KEYS)})'
    )
