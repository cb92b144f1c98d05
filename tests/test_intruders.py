"""
Intruders: a foreign publisher on the loop's topics (issue 9, docs/faults.md "Intruders").

A foreign rclpy node named ``intruder`` (a separate process, same SHM domain) is started before a
lockstep run (default graph, composed, 500 km/h -- where issue 9 measured a zero-voltage
intruder put the magnet on the rail at step 881). It answers each sensor measurement:

* ``zero``: with a zero-voltage command carrying the measurement's stamp (issue 9's case). With
  the default ``foreign_publisher_action = stop`` the plant refuses to start: no step is taken,
  an ERROR on ``/diagnostics`` names ``'/intruder' on /maglev/controller/command``, exit 3.
* ``garbage``: with a NaN-voltage command with the right stamp, a truncated command, bytes that
  are no CDR at all, and a malformed measurement, each time. With ``foreign_publisher_action =
  report`` the run goes on: what comes while it runs is refused and counted (plant and
  controller), the intruder is named, and the plant's state log is bit-identical to an
  undisturbed run of the same seed.
* ``zero``, started in the middle of the run: the plant names it and stops within the graph
  check (0.25 s per topic round) plus discovery, exit 3.

Wall time: about 60 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from _testbed import LOG_KEYS, MAGLEV, private_env, run_graph, SCENARIO
import numpy as np
import pytest

INTRUDER = r"""
import math, sys
import rclpy
from sensor_msgs.msg import JointState
from maglev_ros.io import cdr, topics as T
from maglev_ros.ros import qos
mode = sys.argv[1]
rclpy.init()
node = rclpy.create_node('intruder')
cmd = node.create_publisher(JointState, T.CONTROLLER_COMMAND, qos.LOCKSTEP)
if mode == 'garbage':
    meas_pub = node.create_publisher(JointState, T.SENSOR_MEASUREMENT, qos.LOCKSTEP)
out = cdr.JointStateLayout(T.COMMAND_FIELDS)
reader = cdr.JointStateReader()
sent = [0]
def on_meas(data):
    try:
        ns = reader.read(data)[0]
    except cdr.CdrError:
        return  # its own garbage
    if mode == 'zero':
        cmd.publish(out.encode(ns, (0.0, 0.0)))
    else:
        good = out.encode(ns, (math.nan, 0.0))
        cmd.publish(good)                      # NaN voltage, the right stamp
        cmd.publish(good[:len(good) // 2])     # truncated CDR
        cmd.publish(b'\x00\x01\x00\x00' + b'\xff' * 13)  # not a JointState
        meas_pub.publish(b'\x00\x01\x00\x00\x07')          # malformed measurement
    sent[0] += 1
node.create_subscription(JointState, T.SENSOR_MEASUREMENT, on_meas, qos.LOCKSTEP, raw=True)
print('ready', flush=True)
try:
    rclpy.spin(node)
except Exception:
    pass
finally:
    print(f'sent {sent[0]}', flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
"""


@pytest.fixture(scope='module')
def env():
    return private_env()


def _start_intruder(env, mode: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, '-c', INTRUDER, mode],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
    time.sleep(1.0)  # discovered by the time the graph starts
    return proc


def _stop(proc: subprocess.Popen) -> str:
    proc.terminate()
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


def test_zero_voltage_intruder_stops_the_run_before_step_0(env, tmp_path):
    intruder = _start_intruder(env, 'zero')
    try:
        run = run_graph(env, tmp_path, 'zero', ['speed_kmh=500'], 3.0)
    finally:
        _stop(intruder)
    print('\n[intruder zero]', run.summary.get('aborted'))
    assert run.rc == 3, run.stderr[-2000:]
    s = run.summary
    assert s['completed'] is False and s['steps'] == 0  # nothing was steered
    assert "'/intruder' on /maglev/controller/command" in s['aborted']
    assert {'topic': '/maglev/controller/command', 'node': '/intruder'} in s['foreign_publishers']
    assert 'foreign publisher' in run.stderr
    assert run.log is None or len(run.log['t']) <= 1


def test_garbage_is_refused_and_changes_nothing(env, tmp_path):
    # composed (the default): per node, the loop runs at SCHED_FIFO and starves an intruder at the
    # normal scheduler, which then matches late (seen in CI: 35 measurements of 2,000)
    sets = SCENARIO + ['foreign_publisher_action=report']
    clean = run_graph(env, tmp_path, 'clean', sets, 3.0)
    assert clean.rc == 0, clean.stderr[-2000:]
    intruder = _start_intruder(env, 'garbage')
    try:
        hit = run_graph(env, tmp_path, 'hit', sets, 3.0)
    finally:
        sent = _stop(intruder)
    print(
        f'\n[intruder garbage] {sent.strip()}; refused by the plant: '
        f"{hit.summary.get('refused_inputs')}; foreign: {hit.summary.get('foreign_publishers')}"
    )
    assert hit.rc == 0, hit.stderr[-3000:]
    s = hit.summary
    assert s['foreign_publishers'], hit.stderr[-3000:]
    assert s['completed'] is True
    # named: the intruder publishes commands and measurements
    named = {(f['topic'], f['node']) for f in s['foreign_publishers']}
    assert ('/maglev/controller/command', '/intruder') in named
    assert ('/maglev/sensor/measurement', '/intruder') in named
    # counted: the bad commands that came while the run lasted (the intruder, a plain rclpy
    # node sending four messages per measurement, keeps up with a fraction of the loop's pace:
    # measured 183-1,134 refused in 2,000 steps)
    assert s['refused_inputs'].get('/maglev/controller/command', 0) >= 30
    for key in LOG_KEYS:  # and nothing changed
        assert np.array_equal(clean.log[key], hit.log[key], equal_nan=True), key


def test_intruder_mid_run_is_named_and_stops_the_run(env, tmp_path):
    summary = tmp_path / 's.json'
    run = subprocess.Popen(
        [
            *MAGLEV,
            'run',
            '--duration',
            '60',
            '--quiet',
            '--no-record',
            '--summary-json',
            str(summary),
            '--set',
            'speed_kmh=500',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(8.0)  # stepping by now
        assert run.poll() is None, run.stderr.read()
        started = time.monotonic()
        intruder = _start_intruder(env, 'zero')
        try:
            run.communicate(timeout=60)
            stopped = time.monotonic() - started
        finally:
            _stop(intruder)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    s = json.loads(summary.read_text())
    print(f"\n[intruder mid-run] stopped {stopped:.1f} s after its start: {s.get('aborted')}")
    assert run.returncode == 3
    assert "'/intruder' on /maglev/controller/command" in (s.get('aborted') or '')
    assert 0 < s['steps'] < 60_000
    assert stopped < 10.0
