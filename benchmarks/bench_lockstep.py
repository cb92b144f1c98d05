#!/usr/bin/env python3
"""
Lockstep steps/s of the testbed graph vs a raw rclpy 3-hop chain; realtime jitter at 1 kHz.

Measured in the same run, on the same machine, every process with FASTDDS_BUILTIN_TRANSPORTS=SHM
and a ROS_DOMAIN_ID claimed for this run (``_ros_env.py``: an flock shared with the tests):

1. the baseline: a raw rclpy 3-process chain plant -> sensor -> controller -> plant
   (``std_msgs/Float64``, the testbed's RELIABLE ``qos.LOCKSTEP``, plain callbacks dispatched by
   ``rclpy.spin``, i.e. the stock SingleThreadedExecutor); the 'plant' publishes step k+1 only
   when the answer to step k is back -- steps/s, warm-up excluded. It has the three hops of a
   lockstep step's critical path and nothing else;
2. ``maglev run`` lockstep at 1 kHz, ideal sensors, per graph variant (``--graph``; default: the
   default graph -- loop + monitor + recorder, what ``maglev run`` starts when not told
   otherwise -- and the loop alone): steps/s while stepping (the plant's own count, start-up
   excluded); ratio = graph steps/s / chain steps/s of the same round;
3. the older baseline, kept for comparison with earlier figures: a raw rclpy ping-pong between two
   processes (JointState of 4 doubles), dispatched by ``rclpy`` and by the testbed's
   :class:`maglev_ros.ros.nodes._common.LeanLoop` -- round trips/s;
4. ``maglev run --mode realtime`` at 1 kHz, loop alone, once: deadline misses, tick jitter
   p50/p99, end-to-end delay sample -> command applied, and the critical speed sampled.py
   predicts for that delay.

Rounds are interleaved (chain, each graph variant, ping-pongs; then the next round), so that a
change of the machine's load hits every measurement of a round alike. Prints the figures and
rewrites the '## Lockstep and realtime loop' section of docs/benchmarks.md.

Usage: ``python benchmarks/bench_lockstep.py [--repeat N] [--duration S] [--set NAME=VALUE ...]
[--graph VARIANT ...] [--no-doc]``, where VARIANT is ``default`` or ``loop``, optionally with its
own settings: ``--graph loop --graph loop:process_layout=composed``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import tempfile
import time

# benchmarks/ is on sys.path when run as a script
from _doc_section import update_section
from _ros_env import ros_env

REPO = Path(__file__).resolve().parent.parent
SECTION = '## Lockstep and realtime loop'

PINGPONG = r"""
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
    while ((pub.get_subscription_count() == 0 or node.count_publishers('bench_pong') == 0)
           and time.time() < end):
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
""".replace('import sys, time, rclpy', 'import sys, time, json, rclpy')

CHAIN = r'''
import json, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Float64
from maglev_ros.ros import qos

# role: (subscribed, published); each process answers every message with one message
HOPS = {'plant': ('chain_cmd', 'chain_state'), 'sensor': ('chain_state', 'chain_meas'),
        'controller': ('chain_meas', 'chain_cmd')}
WARM = 300


class Done(Exception):
    """Leaves rclpy.spin from a callback."""


role, n = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('chain_' + role)
sub_topic, pub_topic = HOPS[role]
pub = node.create_publisher(Float64, pub_topic, qos.LOCKSTEP)
out = Float64()
st = {'k': 0, 't0': None, 'rate': None, 'last': time.monotonic()}
kick = None


def watchdog():
    # a peer that died leaves the others waiting forever: give up after 20 s of silence
    if time.monotonic() - st['last'] > 20.0:
        raise Done
node.create_timer(1.0, watchdog)

if role == 'plant':
    def on_answer(m):
        st['last'] = time.monotonic()
        if m.data != st['k']:        # step 0 sent twice at start-up, answered twice
            return
        k = st['k'] = st['k'] + 1
        if not kick.is_canceled():
            kick.cancel()
        if k == WARM:
            st['t0'] = time.perf_counter()
        if k == n:
            st['rate'] = (n - WARM) / (time.perf_counter() - st['t0'])
            out.data = -1.0
            pub.publish(out)
            raise Done
        out.data = float(k)
        pub.publish(out)

    def on_kick():
        # step 0 again until its answer is back: a reliable VOLATILE writer drops what it
        # sends before the reader has matched, and 'both ends seen' here does not mean
        # 'matched' further down the chain
        if pub.get_subscription_count() and node.count_publishers(sub_topic):
            out.data = 0.0
            pub.publish(out)
    kick = node.create_timer(0.5, on_kick)
    node.create_subscription(Float64, sub_topic, on_answer, qos.LOCKSTEP)
else:
    def forward(m):
        st['last'] = time.monotonic()
        out.data = m.data
        pub.publish(out)
        if m.data < 0:
            raise Done
    node.create_subscription(Float64, sub_topic, forward, qos.LOCKSTEP)

try:
    rclpy.spin(node)
except (Done, KeyboardInterrupt, ExternalShutdownException):
    pass
time.sleep(0.3)   # let the last message reach the next hop before its writer goes away
if role == 'plant':
    print(json.dumps({'steps_per_s': st['rate']}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def chain(n: int, env: dict[str, str]) -> float:
    """Steps/s of the raw 3-process chain over ``n`` steps (the first 300 are warm-up)."""
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / 'chain.py'
        script.write_text(CHAIN)
        procs = [
            subprocess.Popen(
                [sys.executable, str(script), role, '0'],
                env=env,
                stdout=subprocess.DEVNULL,
                start_new_session=True,
            )
            for role in ('sensor', 'controller')
        ]
        try:
            out = subprocess.run(
                [sys.executable, str(script), 'plant', str(n)],
                env=env,
                capture_output=True,
                text=True,
                timeout=180,
            )
        finally:
            for proc in procs:
                _stop(proc)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith('{')]
    if out.returncode or not lines or json.loads(lines[-1])['steps_per_s'] is None:
        raise RuntimeError(f'chain failed (exit {out.returncode}): {out.stderr[-1500:]}')
    return float(json.loads(lines[-1])['steps_per_s'])


NOTES = """The chain is a lockstep step's critical path and nothing else: three hops, one process
each, an 8-byte payload, plain callbacks of the stock executor. A testbed step has those three
hops plus the clock -> aero hop beside them, `/clock` to every `use_sim_time` node, `JointState`
payloads and the physics; the testbed's nodes dispatch with `LeanLoop` (see below), the chain with
`rclpy.spin`. Before the chain, the baseline was the ping-pong (one step >= 1.5 round trips, so
0.5 was the goal there); the history below gives ratios to the ping-pong.

The last three changes (2026-12-17; before them: default graph 2,370 steps/s = 1.75x the chain,
per node 0.81x), found with `perf record -g` on the composed loop process during stepping:

* the writers' NACK suppression at 10 ms instead of 0 (`msg_config/fastdds_profiles.xml`): at 0,
  every sample to a reader in another process (monitor, recorder) restarted a timer that fired at
  once, waking Fast DDS's event thread: 13.8 % of the loop process's samples were in that thread,
  2.5 % after;
* `physics.rk4_step` with the right-hand side written out (same expressions in the same order,
  bit-identical): 17.5 -> 10.8 us per 1 ms step;
* both together, default graph, composed, 10 s runs alternately with the code before (load
  0.6-1.6): stepping 3.65 / 3.52 / 4.03 / 3.68 s -> 3.21 / 3.54 / 3.30 / 3.30 s (-10 % mean);
* `loop_cpus` now also in lockstep (affinity only: the loop process on the last CPU, the observers
  on the other): real-time factor 3.01 / 2.91 / 3.23 unpinned -> 3.44 / 3.25 / 3.56 pinned in 3
  pairs (+10 to +14 %).

Per node, the loop at `SCHED_FIFO` in lockstep too (2026-12-18; before: 0.89x the chain). The six
processes share 2 cores and the step's work is mostly the middleware's: 17 deliveries to another
process per step (`/clock` alone to five: aero, sensor, controller, monitor, recorder), each waking
a thread there. A system-wide `perf` profile of 5 s of stepping showed both CPUs 39 % idle, so the
loop was not short of CPU but of latency: the observers' middleware threads, woken 9 times per
step, preempted the loop process whose message was on the critical path (the normal scheduler
lets a freshly woken thread run first). With the loop's processes at `SCHED_FIFO` 50
(`realtime_priority`, which lockstep now applies to an unpinned loop) they run first and the
observers take what is left; the plant still holds a step for the monitor when it falls behind
(`observer_max_lag`; 0 steps held in these runs, recordings complete). Rows above: 1.17x
(1.14-1.29) with the priority, 0.74x (0.59-0.85) without, same rounds. A pinned loop (composed, the
default) is not given it: there it cost speed, 2.02x (1.62-2.30) with against 2.31x (2.12-2.48)
without in 3 other interleaved rounds the same hour. Tried and not kept earlier: sensor and
controller without `use_sim_time` (they never read their clock; two deliveries fewer per step):
+5 to +11 % in 3 pairs, but a node of a simulated-time graph whose clock is the wall's is a trap
for whoever extends it.

One lockstep step is three message hops on the critical path (plant -> sensor -> controller ->
plant) plus the clock -> aero hop beside it, i.e. at least 1.5 ping-pong round trips, and every
node with `use_sim_time` also receives each `/clock` message. `LeanLoop` (one `rcl` wait set,
direct callbacks) replaces `SingleThreadedExecutor.spin_once`, which costs ~150 us of Python per
dispatched message here. In realtime mode the plant's wall timer cannot apply a command before the
tick after its sample (d >= 1 by construction), and on this shared machine late ticks (other
processes holding both cores) show up as catch-up steps and long delays.

What changed the figures, each measured A/B alternately (pairs of 6 s lockstep runs, loop nodes
only, the other tree's code via `PYTHONPATH`), because the machine's load (other work on the same 2
cores, load average 2-7 during these measurements) moves single runs by +-30 %:

* earlier: the plant publishes its state *before* `/clock`, and `LeanLoop` polls the `TimeSource`'s
  `/clock` (newest sample, serialized, decoded from the CDR) instead of waking up for it: 870 ->
  977 steps/s (4 pairs, idle machine), ratio 0.29 -> 0.41 (1,133 / 2,788 in one run).
* raw CDR (`maglev_ros/io/cdr.py`): the loop nodes publish `JointState` and `/clock` as bytes
  packed into a precomputed template (`JointStateLayout.encode`, ~1 us instead of ~8 us of rclpy
  serialization) and take them with `raw=True` (`JointStateReader.read`: the layout check, two
  `bytes.startswith`, and one `struct.unpack_from`, ~1 us instead of ~17 us of conversion to a
  Python `JointState`). A message of any other layout (another publisher's names, order, frame id,
  velocity; big endian) is decoded in full and its layout learned, so it is read correctly;
  malformed bytes raise `CdrError` (a `ValueError`, as a missing channel did before). The wire
  bytes are unchanged: every recorded loop topic byte-identical to the previous code's. 4 pairs:
  722 -> 898 steps/s mean (every pair in favour, +18 to +34 %), -15 % CPU per run.
* lazy subscriptions in `LeanLoop`: the plant and the controller take the aero state (one step
  ahead) when the command / measurement wakes them, and wait on it only while it is missing: two
  wake-ups fewer per step, results identical. Steps/s: within the noise (5 pairs, load 5-7: 739 vs
  716 mean); CPU per step of the four loop nodes during stepping (from /proc, 4 pairs): lower in
  every pair, ~1.3 ms -> ~1.0 ms (noisy: +-20 % with the load).
* both together against the code before the raw CDR path, 4 pairs, load 3-4: 614 -> 749 steps/s
  mean (per pair x1.19, x1.49, x1.31, x0.97), CPU per run -22 %.

Where the time goes now (py-spy, 8 s of a 25 s run, wall-clock samples, load ~2): the Python of the
nodes is small -- cdr encode/decode ~1-2 %, `rk4_step` ~10 % of the plant, `physics.equilibrium`
(called by `GapController.command` for the feed-forward bias, every step, in `control.py`) ~10 % of
the controller -- and ~50 % of every loop node's samples are inside `Publisher.publish`
(rmw_fastrtps' synchronous publish, which with two busy cores includes being preempted by the
reader it wakes), ~25-35 % waiting. CPU per step of the four nodes, ~1.0 ms, is mostly the
middleware's: every delivery wakes the receiving process's Fast DDS listener thread, and a step has
10 of them (state 1, `/clock` 5 -- the aero node and the four `TimeSource`s --, aero state 2,
measurement 1, command 1). Tried and not kept: starting the loop nodes without `use_sim_time` (3
fewer `/clock` deliveries per step): -10 % CPU, steps/s within the noise (3 pairs), and it would
change what the nodes' clocks say. Not done: a cheaper feed-forward bias in `control.py` (not the
testbed's code).

How the ratio moves with the load: the ping-pong needs two runnable processes, the lockstep graph
four (five with the runner), on two cores shared with other work, so the ratio drops when the
machine is busy: single runs of this script gave 0.42 at load 2.5 with the code before the raw CDR
path and 0.23 at load 6 with it. Three runs after both changes (2026-12-14 19:34-19:52 UTC, load
1.7-3.5; 3, 3 and 5 rounds): median ratios 0.40, 0.48, 0.42, single rounds 0.30-0.63, lockstep
749-1,153 steps/s, the raw ping-pong itself 1,213-3,093 round trips/s. The goal of 0.5 is reached
in some rounds, not as a median."""


def pingpong(kind: str, n: int, env: dict[str, str]) -> float:
    """Round trips/s of the 2-process ping-pong, dispatched by ``kind``: 'executor' or 'lean'."""
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / 'pingpong.py'
        script.write_text(PINGPONG)
        pong = subprocess.Popen([sys.executable, str(script), 'pong', kind, '0'], env=env)
        try:
            out = subprocess.run(
                [sys.executable, str(script), 'ping', kind, str(n)],
                env=env,
                capture_output=True,
                text=True,
                timeout=180,
            )
        finally:
            _stop(pong)
    return float(json.loads(out.stdout.strip().splitlines()[-1])['round_trips_per_s'])


GRAPHS = {
    'default': [],  # what `maglev run` starts: + monitor + recorder
    'loop': ['--no-monitor', '--no-record'],  # plant, aero, sensor, controller only
}
GRAPH_TEXT = {
    'default': 'default graph (loop + monitor + recorder)',
    'loop': 'loop alone (plant, aero, sensor, controller)',
}


def parse_graph(spec: str) -> tuple[str, list[str]]:
    """``'loop'`` or ``'default:process_layout=composed,NAME=VALUE'`` -> (kind, ['N=V', ...])."""
    kind, _, sets = spec.partition(':')
    if kind not in GRAPHS:
        raise argparse.ArgumentTypeError(
            f'graph variant {spec!r}: the part before ":" must ' f'be one of {", ".join(GRAPHS)}'
        )
    sets_ = [s for s in sets.split(',') if s]
    bad = [s for s in sets_ if '=' not in s]
    if bad:
        raise argparse.ArgumentTypeError(f'graph variant {spec!r}: {bad[0]!r} is not NAME=VALUE')
    return kind, sets_


def graph_name(kind: str, sets: list[str]) -> str:
    return GRAPH_TEXT[kind] + (f", {', '.join(sets)}" if sets else '')


def maglev_run(
    mode: str,
    duration: float,
    env: dict[str, str],
    kind: str = 'loop',
    sets: list[str] = (),
    wrap=lambda cmd: cmd,
) -> dict:
    """
    One `maglev run` of graph ``kind``; its summary (the plant's, with the runner's).

    ``wrap`` turns the command into the one to start, e.g. ``_ros_env.loopback_netns``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 's.json'
        extra = list(GRAPHS[kind])
        if kind == 'default':  # recorded as by default, but into the temporary directory
            extra += ['--record', str(Path(tmp) / 'r.mcap')]
        cmd = [
            sys.executable,
            '-m',
            'maglev_ros.cli',
            'run',
            '--mode',
            mode,
            '--duration',
            str(duration),
            '--quiet',
            *extra,
            '--summary-json',
            str(path),
            '--set',
            'speed_kmh=300',
        ]
        for s in sets:
            cmd += ['--set', s]
        proc = subprocess.run(
            wrap(cmd), env=env, capture_output=True, text=True, timeout=600, cwd=tmp
        )
        if proc.returncode or not path.exists():
            raise RuntimeError(
                f'maglev run ({kind} {" ".join(sets)}) exited {proc.returncode}: '
                f'{proc.stderr[-1500:]}'
            )
        return json.loads(path.read_text())


def _spread(values: list[float], fmt: str = '{:,.0f}') -> str:
    """'median (min-max)' of repeated measurements."""
    v = sorted(values)
    med = statistics.median(v)
    if len(v) == 1:
        return fmt.format(med)
    return f'{fmt.format(med)} ({fmt.format(v[0])}-{fmt.format(v[-1])})'


def load_avg() -> str:
    """/proc/loadavg's three figures, e.g. '2.10 1.80 1.20'."""
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument(
        '--duration',
        type=float,
        default=5.0,
        help='simulated s of each lockstep graph run (default 5)',
    )
    ap.add_argument('--realtime-duration', type=float, default=5.0)
    ap.add_argument(
        '--chain-steps',
        type=int,
        default=5000,
        help='steps of the raw chain, the first 300 warm-up (default 5000)',
    )
    ap.add_argument('--round-trips', type=int, default=3000)
    ap.add_argument(
        '--repeat',
        type=int,
        default=3,
        help='rounds of (chain, graph variants, ping-pongs), interleaved (default 3)',
    )
    ap.add_argument(
        '--graph',
        dest='graphs',
        action='append',
        type=parse_graph,
        default=None,
        metavar='VARIANT',
        help='graph variant to measure each round, repeatable: default or loop, '
        'optionally :NAME=VALUE[,NAME=VALUE] (default: default, loop)',
    )
    ap.add_argument(
        '--set',
        dest='sets',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='passed as --set to every graph run (repeatable), e.g. ' 'process_layout=composed',
    )
    ap.add_argument('--no-pingpong', action='store_true', help='skip the ping-pong baseline')
    ap.add_argument('--no-realtime', action='store_true', help='skip the realtime run')
    ap.add_argument('--no-doc', action='store_true')
    ap.add_argument(
        '--domain',
        type=int,
        default=None,
        help='ROS_DOMAIN_ID of every process (default: one claimed with an flock)',
    )
    args = ap.parse_args(argv)
    graphs = args.graphs or [('default', []), ('loop', [])]
    graphs = [(kind, args.sets + sets) for kind, sets in graphs]
    names = [graph_name(k, s) for k, s in graphs]
    from maglev_ros.params import ConfigError, load_config

    for kind, sets in graphs:  # a bad --set fails here, not after the first round's chain
        try:
            load_config(None, None, sets)
        except ConfigError as exc:
            ap.error(f'graph variant {kind} {" ".join(sets)}: {str(exc)[:300]}')
    env = ros_env(args.domain)
    n = max(1, args.repeat)
    chains: list[float] = []
    sps: list[list[float]] = [[] for _ in graphs]
    rtf: list[list[float]] = [[] for _ in graphs]
    raws: list[float] = []
    leans: list[float] = []
    loads: list[str] = []
    t_start = time.monotonic()
    for i in range(n):
        chains.append(chain(args.chain_steps, env))
        line = [f'round {i + 1}: chain {chains[-1]:,.0f} steps/s']
        for j, (kind, sets) in enumerate(graphs):
            s = maglev_run('lockstep', args.duration, env, kind, sets)
            sps[j].append(s['steps_per_second'])
            rtf[j].append(s['real_time_factor'])
            line.append(
                f'{kind}{"+" + ",".join(sets) if sets else ""} {sps[j][-1]:,.0f} '
                f'({sps[j][-1] / chains[-1]:.2f})'
            )
        if not args.no_pingpong:
            raws.append(pingpong('executor', args.round_trips, env))
            leans.append(pingpong('lean', args.round_trips, env))
            line.append(f'ping-pong {raws[-1]:,.0f} / LeanLoop {leans[-1]:,.0f} round trips/s')
        loads.append(load_avg())
        print('; '.join(line) + f' (load {loads[-1]})', flush=True)
    rt = (
        None
        if args.no_realtime
        else maglev_run('realtime', args.realtime_duration, env, 'loop', args.sets)
    )
    rt_load = load_avg()
    elapsed = time.monotonic() - t_start
    ratios = [[s_ / c_ for s_, c_ in zip(v, chains)] for v in sps]

    rows = [
        (
            'raw rclpy 3-process chain plant -> sensor -> controller -> plant, `Float64`, '
            f'`rclpy.spin`, {args.chain_steps - 300} steps after 300 warm-up',
            f'{_spread(chains)} steps/s',
        )
    ]
    for name, v, r_, q in zip(names, sps, rtf, ratios):
        rows.append(
            (
                f'lockstep 1 kHz, {args.duration:g} s simulated: {name}',
                f'{_spread(v)} steps/s (real-time factor {_spread(r_, "{:.2f}")})',
            )
        )
        rows.append(
            (
                f'... ratio to the chain, same round: {name}',
                f'**{_spread(q, "{:.2f}")}**; rounds: '
                + '; '.join(f'{s_:,.0f} / {c_:,.0f} = {x:.2f}' for s_, c_, x in zip(v, chains, q)),
            )
        )
    if raws:
        loop_j = next((j for j, (k, s) in enumerate(graphs) if k == 'loop'), 0)
        pp = [s_ / r_ for s_, r_ in zip(sps[loop_j], raws)]
        rows += [
            (
                'raw rclpy ping-pong, 2 processes, `JointState`, `rclpy` executor',
                f'{_spread(raws)} round trips/s',
            ),
            ('same ping-pong, testbed `LeanLoop` dispatch', f'{_spread(leans)} round trips/s'),
            (
                f'ratio {graphs[loop_j][0]} steps/s : raw ping-pong round trips/s, same round '
                '(the earlier baseline; goal >= 0.5)',
                _spread(pp, '{:.2f}'),
            ),
        ]
    if rt is not None:
        r = rt['realtime']
        hist = ', '.join(
            f'{k}: {v}'
            for k, v in sorted(
                r.get('delay_steps_histogram', {}).items(), key=lambda kv: int(kv[0])
            )
        )
        va = r.get('critical_speed_A_kmh')  # the loop that ran: its mean measured delay
        rows += [
            (
                f'realtime 1 kHz, loop alone, {args.realtime_duration:g} s, once (load '
                f'{rt_load}): deadline misses (steps caught up late)',
                f"{r['deadline_misses']} of {r['ticks']} ticks",
            ),
            (
                'realtime tick jitter abs(interval - 1 ms) p50 / p99',
                f"{r['jitter_p50_s'] * 1e6:.0f} us / {r['jitter_p99_s'] * 1e6:.0f} us",
            ),
            (
                'realtime end-to-end delay, sample published -> its command applied, p50 / p99',
                f"{r['end_to_end_delay_p50_s'] * 1e6:.0f} us / "
                f"{r['end_to_end_delay_p99_s'] * 1e6:.0f} us",
            ),
            (
                'realtime delay in steps: histogram (steps: count), mean -> v_A of the loop '
                'that ran',
                f"{hist}; {r['delay_steps_mean']:.3f} -> "
                + (f'{va:.1f} km/h' if va is not None else 'never')
                + ' (d = 0: 668.7 km/h)',
            ),
        ]
    width = max(len(a) for a, _ in rows)
    print(
        f'{n} round(s) in {elapsed:.0f} s, median (min-max); load per round: ' + ' | '.join(loads)
    )
    for a, b in rows:
        print(f'{a.replace("`", ""):<{width}}  {b.replace("*", "")}')
    if not args.no_doc:
        stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
        table = '\n'.join(f'| {a} | {b} |' for a, b in rows)
        sets_txt = (
            (
                ' Extra settings of every graph run: '
                + ', '.join(f'`--set {s}`' for s in args.sets)
                + '.'
            )
            if args.sets
            else ''
        )
        text = (
            f'{SECTION}\n\n`benchmarks/bench_lockstep.py`, all in one run: {stamp}, '
            f'{platform.machine()}, {os.cpu_count()} CPU(s) shared with other work, Python '
            f'{platform.python_version()}, SHM transport, {elapsed:.0f} s. The chain, the '
            f"graph runs{' and the ping-pongs' if raws else ''} are repeated {n} times, "
            'interleaved; figures are median (min-max) over the rounds, each ratio taken '
            'within its round. Load average (`/proc/loadavg`, 1/5/15 min) after each round: '
            f"{'; '.join(loads)}.{sets_txt}\n\n"
            f'| measurement | figure |\n|---|---|\n{table}\n\n{NOTES}\n'
        )
        update_section(SECTION, text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
