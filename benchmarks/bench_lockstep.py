#!/usr/bin/env python3
"""Lockstep steps/s of the full graph vs a raw rclpy ping-pong; realtime-mode jitter at 1 kHz.

Measured in the same run, on the same machine, every process with FASTDDS_BUILTIN_TRANSPORTS=SHM
and a private ROS_DOMAIN_ID:

1. raw rclpy ping-pong between two processes (JointState of 4 doubles, RELIABLE, the testbed's
   QoS), dispatched by ``rclpy.spin`` (SingleThreadedExecutor) -- round trips/s;
2. the same ping-pong dispatched by the testbed's :class:`maglev_ros.nodes._common.LeanLoop`;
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
from maglev_ros import qos
from maglev_ros.nodes._common import LeanLoop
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





def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, help='simulated s of the lockstep run')
    ap.add_argument('--realtime-duration', type=float, default=5.0)
    ap.add_argument('--round-trips', type=int, default=5000)
    ap.add_argument('--no-doc', action='store_true')
    ap.add_argument('--domain', type=int, default=None,
                    help='ROS_DOMAIN_ID of every process (default: 40 + pid %% 8)')
    args = ap.parse_args(argv)
    base = args.domain if args.domain is not None else 40 + os.getpid() % 8
    raw = pingpong('executor', args.round_trips, base)
    lean = pingpong('lean', args.round_trips, base)
    lock = maglev_run('lockstep', args.duration, base)
    full = maglev_run('lockstep', args.duration, base, full_graph=True)
    rt = maglev_run('realtime', args.realtime_duration, base)
    sps = lock['steps_per_second']
    full_sps = full['steps_per_second']
    ratio = sps / raw
    r = rt['realtime']
    load = os.getloadavg()[0]
    print(f'raw rclpy ping-pong (rclpy executor): {raw:,.0f} round trips/s')
    print(f'ping-pong with LeanLoop dispatch:     {lean:,.0f} round trips/s')
    print(f'lockstep graph, 1 kHz:                {sps:,.0f} steps/s (real-time factor {lock["real_time_factor"]:.2f}); '
          f'ratio to raw ping-pong {ratio:.2f} (goal >= 0.5), to LeanLoop ping-pong {sps / lean:.2f}')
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
        text = f"""{SECTION}

`benchmarks/bench_lockstep.py`, all in one run: {stamp}, {platform.machine()}, {os.cpu_count()} CPU(s) shared with other work (load average {load:.1f} at the end), Python {platform.python_version()}, SHM transport.

| measurement | figure |
|---|---|
| raw rclpy ping-pong, 2 processes, `rclpy` executor | {raw:,.0f} round trips/s |
| same ping-pong, testbed `LeanLoop` dispatch | {lean:,.0f} round trips/s |
| lockstep graph (plant, aero, sensor, controller), 1 kHz, {args.duration:g} s simulated | {sps:,.0f} steps/s (real-time factor {lock['real_time_factor']:.2f}) |
| the default `maglev run` graph (+ monitor + recorder), lockstep 1 kHz | {full_sps:,.0f} steps/s (real-time factor {full['real_time_factor']:.2f}) |
| ratio lockstep steps/s : raw ping-pong round trips/s | **{ratio:.2f}** (goal >= 0.5) |
| ratio lockstep steps/s : LeanLoop ping-pong round trips/s | {sps / lean:.2f} |
| realtime 1 kHz, {args.realtime_duration:g} s: deadline misses (steps caught up late) | {r['deadline_misses']} of {rt['steps']} |
| realtime tick jitter abs(interval - 1 ms) p50 / p99 | {r['jitter_p50_s'] * 1e6:.0f} us / {r['jitter_p99_s'] * 1e6:.0f} us |
| realtime end-to-end delay, sample published -> its command applied, p50 / p99 | {r['end_to_end_delay_p50_s'] * 1e6:.0f} us / {r['end_to_end_delay_p99_s'] * 1e6:.0f} us |
| realtime delay in steps (median) and the v_A sampled.py predicts for it | {r['delay_steps_median']} step(s): {va:.1f} km/h (d = 0: 668.7 km/h) |

One lockstep step is three message hops on the critical path (plant -> sensor -> controller -> plant) plus
the clock -> aero hop beside it, i.e. at least 1.5 ping-pong round trips, and every node with `use_sim_time`
also takes each `/clock` message. `LeanLoop` (one `rcl` wait set, direct callbacks) replaces
`SingleThreadedExecutor.spin_once`, which costs ~150 us of Python per dispatched message here. In realtime mode
the plant's wall timer cannot apply a command before the tick after its sample (d >= 1 by construction), and on
this shared machine late ticks (other processes holding both cores) show up as catch-up steps and long delays.

Where a lockstep step's time goes (idle machine, 15 s run, CPU time per process / 15,000 steps, before the
two changes below): plant ~0.37 ms, controller ~0.3 ms, sensor and aero ~0.17 ms each; the critical path
plant -> sensor -> controller is ~0.85 ms of Python per step, against ~0.4 ms for three bare hops. py-spy (samples,
not CPU): a quarter of the plant's is in publishing `/clock` (one writer, 5 readers: aero + every node's `TimeSource`), a
sixth of the sensor's in taking `/clock` and building `Clock`/`Time` objects for the `TimeSource`, another sixth
converting `JointState` to Python. Two changes, measured A/B alternately (4 pairs of 6 s runs, every pair in
favour): the plant publishes its state *before* `/clock` (the clock publish is then off the critical path), and
`LeanLoop` polls the `TimeSource`'s `/clock` subscription (newest sample, taken serialized, `sec`/`nanosec`
decoded from the CDR, ROS time override set directly) before each dispatch instead of waking up for it;
`use_sim_time` stays on in every node: together 870 -> 977 steps/s mean, -7 % CPU per run; lockstep results
bit-identical. Polling alone, or the fast decode alone, did not show beyond the run-to-run noise (+-10 %). Not
done: raw CDR `JointState` subscriptions/publishing (`JointState` -> Python costs ~17 us per message, publishing
~8 us of serialization); py-spy puts much of the rest in the middleware's publish path (not measured further). The goal of 0.5 x the
ping-pong is not met; the ping-pong itself varies between runs (2,063-3,150 round trips/s on this machine),
and so does the ratio (two runs after the change: 865 and 1,133 steps/s, ratio 0.42 and 0.41; before: 0.29).
"""
        update_section(SECTION, text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
