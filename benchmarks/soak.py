#!/usr/bin/env python3
"""
Soak: a long run of the default graph, watched for growth in memory and latency, and for drops.

Issue 9. One ``maglev run`` (default graph: loop, monitor, recorder; 300 km/h, gusts on) per
mode, lockstep (default 1,800 s simulated) and/or realtime (default 900 s), every process over SHM
with a claimed private domain. While it runs, every ``--sample`` s of wall time: the resident
memory (RSS) of every node process (psutil) and the plant's progress (its ``t = ...`` lines).
Afterwards, from the recording (read back with the ``mcap`` package): messages per topic against
the steps, the recorder's sequence-gap report, and for realtime the plant's summary (deadline
misses, delay percentiles). Printed, and written to the '## Soak' section of docs/benchmarks.md:

* RSS per process at the start (after 10 % of the run) and at the end, and the slope of a line
  fitted to the second half (kB per minute): a leak shows as a steady slope;
* steps/s (lockstep) per tenth of the run: a slowdown shows as a falling rate;
* realtime: deadline misses and end-to-end delay p99 for the whole run and per tenth (the plant's
  ``/maglev/plant/timing`` messages: misses per 0.1 s of stamps);
* messages recorded per loop topic vs the steps the plant took; sequence gaps.

Not a test, and not part of ``make bench`` (about 45 min with the defaults): ``make soak``, or
``python benchmarks/soak.py [--lockstep S] [--realtime S] [--sample S] [--no-doc]``
(``--lockstep 0`` or ``--realtime 0`` skips that mode).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time

from _doc_section import update_section  # benchmarks/ is on sys.path when run as a script
from _ros_env import ros_env

SECTION = '## Soak'
LOOP_TOPICS = (
    '/clock',
    '/maglev/plant/state',
    '/maglev/aero/state',
    '/maglev/sensor/measurement',
    '/maglev/controller/command',
)


def _slope_kb_per_min(samples: list[tuple[float, float]]) -> float:
    """Least-squares slope of (t s, rss kB) over the second half, kB per minute."""
    half = samples[len(samples) // 2:]
    if len(half) < 3:
        return float('nan')
    t = [a for a, _ in half]
    y = [b for _, b in half]
    tm, ym = statistics.fmean(t), statistics.fmean(y)
    den = sum((a - tm) ** 2 for a in t)
    return 60.0 * sum((a - tm) * (b - ym) for a, b in zip(t, y)) / den if den else float('nan')


def soak(mode: str, duration: float, sample: float) -> dict:
    """One long run; what was watched."""
    import psutil
    from mcap.reader import make_reader

    with tempfile.TemporaryDirectory() as tmp:
        rec, summary = Path(tmp) / 'soak.mcap', Path(tmp) / 's.json'
        cmd = [
            sys.executable,
            '-m',
            'maglev_ros.cli',
            'run',
            '--mode',
            mode,
            '--duration',
            str(duration),
            '--record',
            str(rec),
            '--summary-json',
            str(summary),
            '--set',
            'speed_kmh=300',
            '--set',
            'gusts=true',
        ]
        proc = subprocess.Popen(
            cmd,
            env=ros_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp,
        )
        pids: dict[str, int] = {}
        progress: list[tuple[float, float]] = []  # (wall s, simulated s)
        out_lines: list[str] = []

        def read_stderr():
            for line in proc.stderr:
                out_lines.append(line)
                m = re.search(r'started \d+ node processes \((.*)\)', line)
                if m:
                    pairs = (x.split() for x in m.group(1).split(', '))
                    pids.update({n: int(p) for n, p in pairs})
                if line.startswith('t = '):
                    progress.append((time.monotonic(), float(line.split()[2])))

        reader = threading.Thread(target=read_stderr, daemon=True)
        reader.start()
        rss: dict[str, list[tuple[float, float]]] = {}
        t0 = time.monotonic()
        last_note = t0
        while proc.poll() is None:
            time.sleep(sample)
            now = time.monotonic() - t0
            for name, pid in list(pids.items()):
                try:
                    kb = psutil.Process(pid).memory_info().rss / 1024
                except psutil.Error:
                    continue
                rss.setdefault(name, []).append((now, kb))
            if time.monotonic() - last_note > 60:
                last_note = time.monotonic()
                sim = progress[-1][1] if progress else 0.0
                print(f'  {mode}: {now / 60:.1f} min wall, {sim:.0f} of {duration:g} s',
                      flush=True)
        proc.stdout.read()
        reader.join(timeout=5)
        s = json.loads(summary.read_text()) if summary.exists() else {}
        counts, gaps = {}, None
        if rec.exists():
            with open(rec, 'rb') as f:
                summ = make_reader(f).get_summary()
                counts = {
                    summ.channels[c].topic: n
                    for c, n in summ.statistics.channel_message_counts.items()
                }
        text = ''.join(out_lines)
        m = re.search(r'recorder: .*?; (no sequence gaps|sequence gaps: .*)', text)
        gaps = m.group(1) if m else 'no recorder report'
        tenths = []
        if len(progress) >= 4:
            first, last = progress[0][1], progress[-1][1]
            edges = [first + i * (last - first) / 10 for i in range(11)]
            for a, b in zip(edges, edges[1:]):
                pts = [p for p in progress if a <= p[1] <= b]
                if len(pts) >= 2 and pts[-1][0] > pts[0][0]:
                    tenths.append(1000.0 * (pts[-1][1] - pts[0][1]) / (pts[-1][0] - pts[0][0]))
        return {
            'mode': mode,
            'duration': duration,
            'exit': proc.returncode,
            'summary': s,
            'rss': rss,
            'counts': counts,
            'gaps': gaps,
            'rate_tenths': tenths,
            'load': ' '.join(open('/proc/loadavg').read().split()[:3]),
        }


def report(r: dict) -> list[str]:
    s = r['summary']
    lines = [
        f"**{r['mode']}, {r['duration']:g} s simulated** (exit {r['exit']}; load after: "
        f"{r['load']}): {s.get('steps')} of {s.get('planned_steps')} steps, wall "
        f"{s.get('wall_time', 0):.0f} s stepping, stable: {s.get('stable')}",
        '',
        '| process | RSS at 10 % of the run (MB) | at the end (MB) | slope, 2nd half (kB/min) |',
        '|---|---|---|---|',
    ]
    for name, pts in sorted(r['rss'].items()):
        if len(pts) < 3:
            continue
        start = pts[len(pts) // 10][1] / 1024
        lines.append(
            f'| {name} | {start:.1f} | {pts[-1][1] / 1024:.1f} | {_slope_kb_per_min(pts):+.1f} |'
        )
    steps = s.get('steps') or 0
    lost = {t: steps - r['counts'].get(t, 0) for t in LOOP_TOPICS}
    recorded = ', '.join(f"{t} {r['counts'].get(t, 0)}" for t in LOOP_TOPICS)
    lines += ['', f"recorded per loop topic: {recorded} (steps {steps}); recorder: {r['gaps']}"]
    if r['mode'] == 'lockstep' and r['rate_tenths']:
        lines.append(
            'steps/s per tenth of the run: '
            + ', '.join(f'{x:,.0f}' for x in r['rate_tenths'])
        )
    if r['mode'] == 'realtime':
        rt = s.get('realtime') or {}
        lines.append(
            f"realtime: {rt.get('deadline_misses')} deadline misses of {rt.get('ticks')} ticks; "
            f"end-to-end delay p50 {1e6 * (rt.get('end_to_end_delay_p50_s') or 0):.0f} us, p99 "
            f"{1e6 * (rt.get('end_to_end_delay_p99_s') or 0):.0f} us; held: {rt.get('held')}"
        )
    lines.append(f'(loop topics short of the steps: {lost})')
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--lockstep', type=float, default=1800.0, help='simulated s (0: skip)')
    ap.add_argument('--realtime', type=float, default=900.0, help='s (0: skip)')
    ap.add_argument('--sample', type=float, default=10.0, help='wall s between RSS samples')
    ap.add_argument('--no-doc', action='store_true')
    a = ap.parse_args(argv)
    started = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    results = []
    for mode, dur in (('lockstep', a.lockstep), ('realtime', a.realtime)):
        if dur > 0:
            print(f'{mode}: {dur:g} s ...', flush=True)
            results.append(soak(mode, dur, a.sample))
            for line in report(results[-1]):
                print(line)
    text = [
        SECTION,
        '',
        f'`benchmarks/soak.py`, {started}, {platform.machine()}, '
        f'{os.cpu_count()} CPU(s) shared with other work, Python {platform.python_version()}, '
        'SHM transport; default graph (loop composed, monitor, recorder), 300 km/h with gusts.',
        '',
    ]
    for r in results:
        text += report(r) + ['']
    if not a.no_doc:
        update_section(SECTION, '\n'.join(text))
    return 0 if all(r['exit'] == 0 for r in results) else 1


if __name__ == '__main__':
    sys.exit(main())
