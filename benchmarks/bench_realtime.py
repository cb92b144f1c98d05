#!/usr/bin/env python3
"""
Realtime 1 kHz with the default graph (monitor + recorder): whether the loop holds real time.

Each variant is one ``maglev run --mode realtime`` of ``--duration`` s (default 60) at 300 km/h,
C_L = -0.03, with the recorder and the monitor (the default graph), every process over SHM with a
claimed private domain:

1. ``composed`` (the default layout), idle machine;
2. the same with one busy-loop process beside it (a SCHED_OTHER ``while True: pass``, unpinned);
3. ``per_node`` (one process per loop node), idle;
4. ``composed`` with Fast DDS's own writer settings (no project profile: 3 s heartbeats), to
   show what the project profile (``msg_config/fastdds_profiles.xml``) is for;
5. the monitor check: constant 600 km/h (past the realtime loop's v_A = 548.1 km/h), 15 s:
   the critical speed A the monitor publishes at the end against the loop's (from its measured
   delay) and the lockstep model's 668.7 km/h, and the level it reaches;
6. ``composed`` with the observers starved: a SCHED_FIFO 60 busy loop on every CPU but the
   loop's, for 8 s from 8 s on (observers must never delay the loop);
7. ``composed`` with the loop's CPU left to idle between ticks (``keep_cpu_awake=false``);

and first, the baseline: 0. the machine's own floor, the plant's deadline rule in a bare process
(no ROS, no work; SCHED_FIFO 50 on the loop's CPU, memory locked) beside a load of 0 %, 40 % (about
the observers' share) and 100 % on the other CPU(s), its own CPU left to idle or kept awake.

Printed and written to the '## Realtime HIL' section of docs/benchmarks.md: deadline misses,
end-to-end delay (state published -> its command applied) p50/p99, the latest tick, whether the
run held real time (``run_summary.realtime_verdict``), the loop's measured delay and its critical
speed, stability and limits, and the load average after each run.
Usage: ``python benchmarks/bench_realtime.py [--duration S] [--only N,...] [--no-doc]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import platform
import subprocess
import sys
import tempfile
import time

from _doc_section import update_section  # benchmarks/ is on sys.path when run as a script
from _ros_env import ros_env

SECTION = '## Realtime HIL'
BUSY = 'while True: pass'
# starves the observers: SCHED_FIFO 60 on every CPU the loop does not use, busy for HOG_S s
HOG = (
    'import os, sys, time\n'
    'cpus = set(os.sched_getaffinity(0)) - {max(os.sched_getaffinity(0))}\n'
    'os.sched_setaffinity(0, cpus or os.sched_getaffinity(0))\n'
    'os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))\n'
    'time.sleep(float(sys.argv[1]))\n'
    'end = time.perf_counter() + float(sys.argv[2])\n'
    'while time.perf_counter() < end:\n'
    '    pass\n'
)
HOG_DELAY_S, HOG_S = 8.0, 8.0
# The machine's own floor: the plant's deadline rule with no ROS and no work -- SCHED_FIFO 50,
# pinned to the loop's CPU, memory locked, garbage frozen, asleep until spin_ahead before each
# deadline, then polling; a deadline passed without its own tick is a miss, counted as the plant
# counts them (maglev_ros.testbed.realtime.next_deadline, the same helper)
FLOOR = (
    'import ctypes, gc, json, os, sys, time\n'
    'from maglev_ros.testbed.realtime import next_deadline\n'
    'duration, dt, ahead = float(sys.argv[1]), 1e-3, 2e-4\n'
    'os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})\n'
    'os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))\n'
    'ctypes.CDLL(None).mlockall(3)\n'
    'gc.collect(); gc.freeze(); gc.disable()\n'
    'pc = time.perf_counter\n'
    't0 = pc(); n = int(duration / dt); k = 0; misses = 0; late = []\n'
    'while k < n:\n'
    '    deadline = t0 + (k + 1) * dt\n'
    '    left = deadline - pc()\n'
    '    if left > ahead:\n'
    '        time.sleep(left - ahead)\n'
    '    while pc() < deadline:\n'
    '        pass\n'
    '    now = pc()\n'
    '    late.append(now - deadline)\n'
    '    target = next_deadline(t0, dt, now)[0] - 1\n'
    '    misses += max(0, min(n, target) - k - 1)\n'
    '    k = max(k + 1, min(n, target))\n'
    'late.sort()\n'
    'print(json.dumps({"deadlines": n, "misses": misses,'
    ' "late_p99_s": late[int(0.99 * len(late))], "late_max_s": late[-1]}))\n'
)
# a duty-cycle load (busy `duty` of every 10 ms) on every CPU but the loop's
DUTY = (
    'import os, sys, time\n'
    'cpus = set(os.sched_getaffinity(0)) - {max(os.sched_getaffinity(0))}\n'
    'os.sched_setaffinity(0, cpus or os.sched_getaffinity(0))\n'
    'duty = float(sys.argv[1])\n'
    'while True:\n'
    '    end = time.perf_counter() + duty * 0.01\n'
    '    while time.perf_counter() < end:\n'
    '        pass\n'
    '    if duty < 1.0:\n'
    '        time.sleep((1.0 - duty) * 0.01)\n'
)
FLOOR_DUTIES = (0.0, 0.4, 1.0)
"""Load on the other CPU for the floor.

None; about the observers' share (monitor 4.0 s + recorder 3.4 s of CPU in a 20 s realtime run:
37 %); all of it (what a busy process beside does).
"""
EMPTY_PROFILE = (
    '<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
    '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'
)


def load_avg() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def run(duration: float, sets: list[str], env: dict[str, str], tmp: Path, name: str) -> dict:
    """One realtime `maglev run` with the default graph; its summary."""
    summary, record = tmp / f'{name}.json', tmp / f'{name}.mcap'
    cmd = [
        sys.executable,
        '-m',
        'maglev_ros.cli',
        'run',
        '--mode',
        'realtime',
        '--duration',
        str(duration),
        '--quiet',
        '--record',
        str(record),
        '--summary-json',
        str(summary),
    ]
    for s in sets:
        cmd += ['--set', s]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=duration + 300)
    if not summary.exists():
        raise RuntimeError(f'{name}: maglev run exited {proc.returncode}: {proc.stderr[-1500:]}')
    s = json.loads(summary.read_text())
    s['_record'] = str(record)
    s['_exit'] = proc.returncode
    return s


def machine_floor(duration: float, duty: float, env: dict[str, str], awake: bool) -> dict:
    """
    Run the bare deadline loop (:data:`FLOOR`) for ``duration`` s beside a ``duty`` load.

    ``awake``: with the loop's CPU kept awake as in a run (``keep_cpu_awake``).
    """
    from maglev_ros.testbed.realtime import KeepAwake

    load = None
    if duty > 0.0:
        load = subprocess.Popen([sys.executable, '-c', DUTY, str(duty)], env=env)
    keeper = KeepAwake([max(os.sched_getaffinity(0))]) if awake else None
    try:
        proc = subprocess.run(
            [sys.executable, '-c', FLOOR, str(duration)],
            env=env,
            capture_output=True,
            text=True,
            timeout=duration + 60,
        )
    finally:
        if keeper is not None:
            keeper.stop()
        if load is not None:
            load.kill()
            load.wait()
    if proc.returncode != 0:
        raise RuntimeError(f'machine floor: exit {proc.returncode}: {proc.stderr[-800:]}')
    return json.loads(proc.stdout.strip().splitlines()[-1])


def monitor_at_end(record: str) -> dict:
    """Last monitor margins and the highest critical_speed level in a recording."""
    from maglev_ros.io import mcap_io
    from maglev_ros.io import topics as T
    from maglev_ros.monitor.fields import CRITICAL_SPEED_STATUS
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    msgs, _ = mcap_io.read_messages(record, [T.MONITOR_MARGINS, T.DIAGNOSTICS])
    last, level, first_error = None, 0, None
    for m in msgs:
        if m.topic == T.MONITOR_MARGINS:
            js = ts.deserialize_cdr(m.data, 'sensor_msgs/msg/JointState')
            last = dict(zip(js.name, js.position))
        else:
            arr = ts.deserialize_cdr(m.data, 'diagnostic_msgs/msg/DiagnosticArray')
            for st in arr.status:
                if st.name == CRITICAL_SPEED_STATUS:
                    level = max(level, int(st.level))
                    if int(st.level) == 2 and first_error is None:
                        first_error = arr.header.stamp.sec + 1e-9 * arr.header.stamp.nanosec
    return {'margins': last or {}, 'max_level': level, 'first_error_s': first_error}


def describe(s: dict) -> tuple[str, str]:
    r = s.get('realtime', {})
    misses, ticks = r.get('deadline_misses', 0), max(1, s.get('steps', 1))
    held = 'held' if r.get('held') else 'NOT held'
    latest = max((t['lateness_s'] for t in r.get('latest_ticks', [])), default=math.nan)
    hits = {k: v for k, v in s.get('limits', {}).items() if v}
    timing = (
        f"{misses} of {s.get('steps')} steps missed ({100 * misses / ticks:.3f} %); "
        f"delay p50 {r.get('end_to_end_delay_p50_s', math.nan) * 1e3:.2f} ms, p99 "
        f"{r.get('end_to_end_delay_p99_s', math.nan) * 1e3:.2f} ms; latest tick "
        f'{latest * 1e3:.1f} ms late'
    )
    loop = (
        f"real time {held}; command delay mean {r.get('delay_steps_mean', math.nan):.3f} "
        f"steps, max {r.get('delay_steps_max')}; loop v_A "
        f"{r.get('critical_speed_A_kmh', math.nan):.1f} km/h; stable "
        f"{'yes' if s.get('stable') else 'NO'}, max deviation "
        f"{s.get('max_gap_deviation', math.nan) * 1e3:.3f} mm, limits "
        f"{', '.join(hits) if hits else 'none'}"
    )
    return timing, loop


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0, help='s per run (default 60)')
    ap.add_argument('--monitor-duration', type=float, default=15.0)
    ap.add_argument(
        '--only', default='', help='comma-separated variant numbers, 0: the floor (default: all)'
    )
    ap.add_argument(
        '--floor-duration', type=float, default=30.0, help='s per floor run (default 30)'
    )
    ap.add_argument('--no-doc', action='store_true')
    args = ap.parse_args(argv)
    only = {int(x) for x in args.only.split(',') if x.strip()} or {0, 1, 2, 3, 4, 5, 6, 7}
    env = ros_env()
    rows, t0 = [], time.monotonic()
    with tempfile.TemporaryDirectory() as tmp_:
        tmp = Path(tmp_)
        empty = tmp / 'fastdds_default.xml'
        empty.write_text(EMPTY_PROFILE)
        variants = [
            (1, 'composed (default layout), idle', ['speed_kmh=300'], env, False),
            (2, 'composed, one busy-loop process beside', ['speed_kmh=300'], env, True),
            (3, 'per_node, idle', ['speed_kmh=300', 'process_layout=per_node'], env, False),
            (
                7,
                'composed, the loop CPU left to idle (keep_cpu_awake=false)',
                ['speed_kmh=300', 'keep_cpu_awake=false'],
                env,
                False,
            ),
            (
                6,
                'composed, observers starved: SCHED_FIFO 60 busy loop on their CPU for '
                f'{HOG_S:g} s',
                ['speed_kmh=300'],
                env,
                'hog',
            ),
            (
                4,
                'composed, Fast DDS default writer settings (3 s heartbeats)',
                ['speed_kmh=300'],
                dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(empty)),
                False,
            ),
        ]
        if 0 in only:
            floor_s = args.floor_duration
            for duty, awake in [(d, a) for d in FLOOR_DUTIES for a in (False, True)]:
                f = machine_floor(floor_s, duty, env, awake)
                load = load_avg()
                text = (
                    f"{f['misses']} of {f['deadlines']} deadlines missed "
                    f"({100 * f['misses'] / f['deadlines']:.3f} %); lateness p99 "
                    f"{f['late_p99_s'] * 1e3:.2f} ms, max {f['late_max_s'] * 1e3:.1f} ms"
                )
                label = (
                    f'0. machine floor: bare deadline loop (no ROS), other CPU(s) '
                    f'{100 * duty:.0f} % busy, its CPU '
                    f"{'kept awake' if awake else 'left to idle'}, {floor_s:g} s"
                )
                print(f'[0] {label} (load {load}): {text}', flush=True)
                rows.append((f'{label} (load after: {load})', text))
        for number, label, sets, env_, busy in variants:
            if number not in only:
                continue
            hog = None
            if busy == 'hog':
                hog = subprocess.Popen(
                    [sys.executable, '-c', HOG, str(HOG_DELAY_S), str(HOG_S)]
                )
            elif busy:
                hog = subprocess.Popen([sys.executable, '-c', BUSY])
            try:
                s = run(args.duration, sets, env_, tmp, f'v{number}')
            finally:
                if hog is not None:
                    hog.kill()
                    hog.wait()
            load = load_avg()
            timing, loop = describe(s)
            print(f'[{number}] {label} (load {load}): {timing}; {loop}', flush=True)
            rows.append(
                (
                    f'{number}. {label}, {args.duration:g} s (load after: {load})',
                    f'{timing}; {loop}',
                )
            )
        if 5 in only:
            s = run(args.monitor_duration, ['speed_kmh=600'], env, tmp, 'v5')
            load = load_avg()
            mon = monitor_at_end(s['_record'])
            r = s.get('realtime', {})
            a_pub = mon['margins'].get('critical_speed_A', math.nan) * 3.6
            a_loop = r.get('critical_speed_A_kmh', math.nan)
            d_mon = mon['margins'].get('loop_delay_steps', math.nan)
            level = {0: 'OK', 1: 'WARN', 2: 'ERROR'}[mon['max_level']]
            text = (
                f'monitor publishes critical speed A {a_pub:.1f} km/h with loop delay '
                f'{d_mon:.2f} steps (the run: delay mean {r.get("delay_steps_mean", math.nan):.3f}'
                f' steps, v_A {a_loop:.1f} km/h; 1 step: 548.1 km/h; lockstep model: 668.7); '
                f'{100 * (a_pub / 548.14 - 1):+.2f} % from 548.1; status reached {level}'
                + (f' at {mon["first_error_s"]:.1f} s' if mon['first_error_s'] is not None else '')
                + f"; real time {'held' if r.get('held') else 'NOT held'}"
            )
            print(f'[5] 600 km/h, C_L = -0.03, ka = 50 (load {load}): {text}', flush=True)
            rows.append(
                (
                    f'5. monitor at 600 km/h, composed, {args.monitor_duration:g} s '
                    f'(load after: {load})',
                    text,
                )
            )
    elapsed = time.monotonic() - t0
    if not args.no_doc and rows:
        stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
        table = '\n'.join(f'| {a} | {b} |' for a, b in rows)
        text = (
            f'{SECTION}\n\n`benchmarks/bench_realtime.py`: {stamp}, {platform.machine()}, '
            f'{os.cpu_count()} CPU(s) shared with other work, Python '
            f'{platform.python_version()}, SHM, {elapsed:.0f} s in all; one run per variant, '
            'realtime 1 kHz, 300 km/h, C_L = -0.03, ka = 50, default graph (monitor + '
            'recorder), SCHED_FIFO 50 for the loop, `loop_cpus=auto`. Held = at most 0.1 % '
            'of the steps missed their tick and at most 1 % ran on a command older than '
            'designed (docs/testbed.md, "Real time").\n\n'
            f'| run | figures |\n|---|---|\n{table}\n'
        )
        update_section(SECTION, text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
