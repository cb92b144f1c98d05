#!/usr/bin/env python3
"""Lockstep steps/s of the full graph vs a raw rclpy ping-pong; realtime-mode jitter at 1 kHz.

Measured in the same run, on the same machine, every process with FASTDDS_BUILTIN_TRANSPORTS=SHM
and a private ROS_DOMAIN_ID:

1. raw rclpy ping-pong between two processes (JointState of 4 doubles, RELIABLE, the testbed's
   QoS), dispatched by ``rclpy.spin`` (SingleThreadedExecutor) -- round trips/s;
2. the same ping-pong dispatched by the testbed's :class:`maglev_ros.ros.nodes._common.LeanLoop`;
3. ``maglev run`` lockstep at 1 kHz, ideal sensors, 10 s simulated: steps/s while stepping (the
   plant's own count, start-up excluded). One step is 3 hops on the critical path
   (plant -> sensor -> controller -> plant) plus the clock -> aero hop beside it, so one step
   costs at least 1.5 ping-pong round trips: a ratio of 0.5 means the graph adds little beyond
   its message hops;
4. ``maglev run --mode realtime`` at 1 kHz, 5 s: deadline misses, tick jitter p50/p99, end-to-end
   delay sample -> command applied, and the critical speed sampled.py predicts for that delay.

Prints the figures and rewrites the '## Lockstep and realtime loop' section of docs/benchmarks.md.
Usage: ``python benchmarks/bench_lockstep.py [--duration S] [--domain ID] [--no-doc]``
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _doc_section import update_section  # benchmarks/ is on sys.path when run as a script

REPO = Path(__file__).resolve().parent.parent
SECTION = '## Lockstep and realtime loop'

PINGPONG = r'''
import sys, time, rclpy
from sensor_msgs.msg import JointState
from maglev_ros.ros import qos
from maglev_ros.ros.nodes._common import LeanLoop
role, loop_kind, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
rclpy.init()
node = rclpy.create_node('bench_' + role)
ex = rclpy.executors.SingleThreadedExecutor(); ex.add_node(node)
msg = JointState(); msg.name = ['a', 'b', 'c', 'd']; msg.position = [0.0] * 4
st = {'k': 0, 't0': None, 'done': False, 'rate': None}
WARM = 300
if role == 'pong':
    pub = node.create_publisher(JointState, 'bench_pong', qos.LOCKSTEP)
    def cb(m):
        msg.header.stamp = m.header.stamp; msg.position = m.position; pub.publish(msg)
        if m.position[0] < 0: st['done'] = True
    node.create_subscription(JointState, 'bench_ping', cb, qos.LOCKSTEP)
else:
    pub = node.create_publisher(JointState, 'bench_ping', qos.LOCKSTEP)
    def cb(m):
        k = st['k'] = st['k'] + 1
        if k == WARM: st['t0'] = time.perf_counter()
        if k == n:
            st['rate'] = (n - WARM) / (time.perf_counter() - st['t0'])
            msg.position = [-1.0, 0.0, 0.0, 0.0]; pub.publish(msg); st['done'] = True; return
        msg.position = [float(k), 1.0, 2.0, 3.0]; pub.publish(msg)
    node.create_subscription(JointState, 'bench_pong', cb, qos.LOCKSTEP)
loop = LeanLoop(node, ex) if loop_kind == 'lean' else None
def once(t):
    if loop is None: ex.spin_once(timeout_sec=t)
    else: loop.spin_once(t)
if role == 'ping':
    end = time.time() + 30
    while (pub.get_subscription_count() == 0 or node.count_publishers('bench_pong') == 0) and time.time() < end:
        once(0.05)
    time.sleep(0.5); msg.position = [0.0, 1.0, 2.0, 3.0]; pub.publish(msg)
end = time.time() + 120
while not st['done'] and time.time() < end:
    if loop is None:
        ex.spin_once(timeout_sec=0.1)
    else:
        loop.spin_once(0.1)
if role == 'ping': print(json.dumps({'round_trips_per_s': st['rate']}) if st['rate'] else '{}')
node.destroy_node(); rclpy.try_shutdown()
'''.replace('import sys, time, rclpy', 'import sys, time, json, rclpy')


def env_for(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault('FASTDDS_BUILTIN_TRANSPORTS', 'SHM')
    env['ROS_DOMAIN_ID'] = str(domain)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    return env


def pingpong(kind: str, n: int, domain: int) -> float:
    env = env_for(domain)
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / 'pingpong.py'
        script.write_text(PINGPONG)
        pong = subprocess.Popen([sys.executable, str(script), 'pong', kind, '0'], env=env)
        try:
            out = subprocess.run([sys.executable, str(script), 'ping', kind, str(n)], env=env, capture_output=True,
                                 text=True, timeout=180)
        finally:
            try:
                pong.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pong.kill()
                pong.wait()
    return float(json.loads(out.stdout.strip().splitlines()[-1])['round_trips_per_s'])


def maglev_run(mode: str, duration: float, domain: int, full_graph: bool = False) -> dict:
    """One `maglev run`: the loop alone, or (``full_graph``) with the monitor and the recorder too."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 's.json'
        extra = ['--record', str(Path(tmp) / 'r.mcap')] if full_graph else ['--no-monitor', '--no-record']
        subprocess.run([sys.executable, '-m', 'maglev_ros.cli', 'run', '--mode', mode, '--duration', str(duration),
                        '--quiet', *extra, '--summary-json', str(path), '--set', 'speed_kmh=300'],
                       env=env_for(domain), capture_output=True, text=True, timeout=600)
        return json.loads(path.read_text())





NOTES = """One lockstep step is three message hops on the critical path (plant -> sensor -> controller -> plant) plus
the clock -> aero hop beside it, i.e. at least 1.5 ping-pong round trips, and every node with `use_sim_time`
also receives each `/clock` message. `LeanLoop` (one `rcl` wait set, direct callbacks) replaces
`SingleThreadedExecutor.spin_once`, which costs ~150 us of Python per dispatched message here. In realtime mode
the plant's wall timer cannot apply a command before the tick after its sample (d >= 1 by construction), and on
this shared machine late ticks (other processes holding both cores) show up as catch-up steps and long delays.

What changed the figures, each measured A/B alternately (pairs of 6 s lockstep runs, loop nodes only, the
other tree's code via `PYTHONPATH`), because the machine's load (other work on the same 2 cores, load average
2-7 during these measurements) moves single runs by +-30 %:

* earlier: the plant publishes its state *before* `/clock`, and `LeanLoop` polls the `TimeSource`'s `/clock`
  (newest sample, serialized, decoded from the CDR) instead of waking up for it: 870 -> 977 steps/s (4 pairs, idle
  machine), ratio 0.29 -> 0.41 (1,133 / 2,788 in one run).
* raw CDR (`maglev_ros/io/cdr.py`): the loop nodes publish `JointState` and `/clock` as bytes packed into a
  precomputed template (`JointStateLayout.encode`, ~1 us instead of ~8 us of rclpy serialization) and take them
  with `raw=True` (`JointStateReader.read`: the layout check, two `bytes.startswith`, and one `struct.unpack_from`,
  ~1 us instead of ~17 us of conversion to a Python `JointState`). A message of any other layout (another
  publisher's names, order, frame id, velocity; big endian) is decoded in full and its layout learned, so it is
  read correctly; malformed bytes raise `CdrError` (a `ValueError`, as a missing channel did before). The wire
  bytes are unchanged: every recorded loop topic byte-identical to the previous code's. 4 pairs: 722 -> 898
  steps/s mean (every pair in favour, +18 to +34 %), -15 % CPU per run.
* lazy subscriptions in `LeanLoop`: the plant and the controller take the aero state (one step ahead) when the
  command / measurement wakes them, and wait on it only while it is missing: two wake-ups fewer per step, results
  identical. Steps/s: within the noise (5 pairs, load 5-7: 739 vs 716 mean); CPU per step of the four loop nodes
  during stepping (from /proc, 4 pairs): lower in every pair, ~1.3 ms -> ~1.0 ms (noisy: +-20 % with the load).
* both together against the code before the raw CDR path, 4 pairs, load 3-4: 614 -> 749 steps/s mean (per pair
  x1.19, x1.49, x1.31, x0.97), CPU per run -22 %.

Where the time goes now (py-spy, 8 s of a 25 s run, wall-clock samples, load ~2): the Python of the nodes is
small -- cdr encode/decode ~1-2 %, `rk4_step` ~10 % of the plant, `physics.equilibrium` (called by
`GapController.command` for the feed-forward bias, every step, in `control.py`) ~10 % of the controller -- and
~50 % of every loop node's samples are inside `Publisher.publish` (rmw_fastrtps' synchronous publish, which with
two busy cores includes being preempted by the reader it wakes), ~25-35 % waiting. CPU per step of the four
nodes, ~1.0 ms, is mostly the middleware's: every delivery wakes the receiving process's Fast DDS listener thread,
and a step has 10 of them (state 1, `/clock` 5 -- the aero node and the four `TimeSource`s --, aero state 2,
measurement 1, command 1). Tried and not kept: starting the loop nodes without `use_sim_time` (3 fewer `/clock`
deliveries per step): -10 % CPU, steps/s within the noise (3 pairs), and it would change what the nodes' clocks
say. Not done: a cheaper feed-forward bias in `control.py` (not the testbed's code).

How the ratio moves with the load: the ping-pong needs two runnable processes, the lockstep graph four (five
with the runner), on two cores shared with other work, so the ratio drops when the machine is busy: single runs
of this script gave 0.42 at load 2.5 with the code before the raw CDR path and 0.23 at load 6 with it. Three runs
after both changes (2026-12-14 19:34-19:52 UTC, load 1.7-3.5; 3, 3 and 5 rounds): median ratios 0.40, 0.48, 0.42,
single rounds 0.30-0.63, lockstep 749-1,153 steps/s, the raw ping-pong itself 1,213-3,093 round trips/s. The
goal of 0.5 is reached in some rounds, not as a median."""


def _spread(values: list[float], fmt: str = '{:,.0f}') -> str:
    """'median (min-max)' of repeated measurements."""
    v = sorted(values)
    med = statistics.median(v)
    return fmt.format(med) if len(v) == 1 else f'{fmt.format(med)} ({fmt.format(v[0])}-{fmt.format(v[-1])})'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, help='simulated s of the lockstep run')
    ap.add_argument('--realtime-duration', type=float, default=5.0)
    ap.add_argument('--round-trips', type=int, default=5000)
    ap.add_argument('--repeat', type=int, default=5,
                    help='rounds of (ping-pong, LeanLoop ping-pong, lockstep), interleaved (default 5)')
    ap.add_argument('--no-doc', action='store_true')
    ap.add_argument('--domain', type=int, default=None,
                    help='ROS_DOMAIN_ID of every process (default: 40 + pid %% 8)')
    args = ap.parse_args(argv)
    base = args.domain if args.domain is not None else 40 + os.getpid() % 8
    raws, leans, locks = [], [], []
    for i in range(max(1, args.repeat)):
        raws.append(pingpong('executor', args.round_trips, base))
        leans.append(pingpong('lean', args.round_trips, base))
        locks.append(maglev_run('lockstep', args.duration, base))
        sps = locks[-1]['steps_per_second']
        print(f'round {i + 1}: ping-pong {raws[-1]:,.0f}, LeanLoop ping-pong {leans[-1]:,.0f} round trips/s; '
              f'lockstep {sps:,.0f} steps/s; ratio {sps / raws[-1]:.2f} (load {os.getloadavg()[0]:.1f})', flush=True)
    full = maglev_run('lockstep', args.duration, base, full_graph=True)
    rt = maglev_run('realtime', args.realtime_duration, base)
    sps_all = [lk['steps_per_second'] for lk in locks]
    ratios = [s_ / r_ for s_, r_ in zip(sps_all, raws)]
    lean_ratios = [s_ / r_ for s_, r_ in zip(sps_all, leans)]
    rtf = [lk['real_time_factor'] for lk in locks]
    full_sps = full['steps_per_second']
    r = rt['realtime']
    load = os.getloadavg()[0]
    n = len(locks)
    print(f'{n} round(s), median (min-max):')
    print(f'raw rclpy ping-pong (rclpy executor): {_spread(raws)} round trips/s')
    print(f'ping-pong with LeanLoop dispatch:     {_spread(leans)} round trips/s')
    print(f'lockstep graph, 1 kHz:                {_spread(sps_all)} steps/s (real-time factor {_spread(rtf, "{:.2f}")})')
    print(f'ratio lockstep : raw ping-pong, same round: {_spread(ratios, "{:.2f}")} (goal >= 0.5); '
          f': LeanLoop ping-pong {_spread(lean_ratios, "{:.2f}")}')
    print(f'lockstep, + monitor + recorder:       {full_sps:,.0f} steps/s (real-time factor '
          f'{full["real_time_factor"]:.2f})')
    print(f'realtime 1 kHz, {args.realtime_duration:g} s: {r["deadline_misses"]} deadline misses of '
          f'{rt["steps"]} steps; jitter p50 {r["jitter_p50_s"] * 1e6:.0f} us, p99 {r["jitter_p99_s"] * 1e6:.0f} us; '
          f'end-to-end delay p50 {r["end_to_end_delay_p50_s"] * 1e6:.0f} us, p99 {r["end_to_end_delay_p99_s"] * 1e6:.0f} us; '
          f'median delay {r["delay_steps_median"]} step(s) -> predicted v_A {r["predicted_critical_speed_A_kmh"]:.1f} km/h')
    print(f'load average at the end: {load:.2f}')
    if not args.no_doc:
        stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
        va = r['predicted_critical_speed_A_kmh']
        per_round = '; '.join(f'{s_:,.0f} / {r_:,.0f} = {q:.2f}' for s_, r_, q in zip(sps_all, raws, ratios))
        text = f"""{SECTION}

`benchmarks/bench_lockstep.py`, all in one run: {stamp}, {platform.machine()}, {os.cpu_count()} CPU(s) shared with other work (load average {load:.1f} at the end), Python {platform.python_version()}, SHM transport. The ping-pongs and the lockstep run are repeated {n} times, interleaved; figures are median (min-max) over the rounds, each ratio taken within its round.

| measurement | figure |
|---|---|
| raw rclpy ping-pong, 2 processes, `rclpy` executor | {_spread(raws)} round trips/s |
| same ping-pong, testbed `LeanLoop` dispatch | {_spread(leans)} round trips/s |
| lockstep graph (plant, aero, sensor, controller), 1 kHz, {args.duration:g} s simulated | {_spread(sps_all)} steps/s (real-time factor {_spread(rtf, '{:.2f}')}) |
| ratio lockstep steps/s : raw ping-pong round trips/s, same round | **{_spread(ratios, '{:.2f}')}** (goal >= 0.5) |
| ... per round (steps/s / round trips/s) | {per_round} |
| ratio lockstep steps/s : LeanLoop ping-pong round trips/s | {_spread(lean_ratios, '{:.2f}')} |
| the default `maglev run` graph (+ monitor + recorder), lockstep 1 kHz, once | {full_sps:,.0f} steps/s (real-time factor {full['real_time_factor']:.2f}) |
| realtime 1 kHz, {args.realtime_duration:g} s: deadline misses (steps caught up late) | {r['deadline_misses']} of {rt['steps']} |
| realtime tick jitter abs(interval - 1 ms) p50 / p99 | {r['jitter_p50_s'] * 1e6:.0f} us / {r['jitter_p99_s'] * 1e6:.0f} us |
| realtime end-to-end delay, sample published -> its command applied, p50 / p99 | {r['end_to_end_delay_p50_s'] * 1e6:.0f} us / {r['end_to_end_delay_p99_s'] * 1e6:.0f} us |
| realtime delay in steps (median) and the v_A sampled.py predicts for it | {r['delay_steps_median']} step(s): {va:.1f} km/h (d = 0: 668.7 km/h) |

{NOTES}

Goal: the median ratio of this run, {statistics.median(ratios):.2f}, {'meets' if statistics.median(ratios) >= 0.5 else 'does not meet'} the goal of 0.5 x the raw ping-pong (rounds: {', '.join(f'{q:.2f}' for q in ratios)}; load average {load:.1f} at the end).
"""
        update_section(SECTION, text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
