#!/usr/bin/env python3
"""
The testbed loop over shared memory vs over UDPv4 on loopback: lockstep steps/s, realtime delay.

What a two-machine set-up changes first is the transport: UDPv4 instead of SHM. Measured here on
one machine, the loop alone (plant, aero, sensor, controller; ``--no-monitor --no-record``):

1. lockstep 1 kHz, ``--duration`` s simulated, in alternating pairs (SHM, UDP; then UDP, SHM;
   ...) so that a drift of the machine's load does not favour one side: steps/s, median (range)
   and the UDP/SHM ratio per pair;
2. realtime 1 kHz, ``--realtime-duration`` s, once each: deadline misses, ticks, end-to-end delay
   sample -> command applied p50/p99 and the histogram of that delay in steps.

UDP never leaves the machine: every UDP run is started in a fresh network namespace holding only
loopback (``_ros_env.loopback_netns``: ``unshare -n``, root needed; lo checked to be the only
link before the transport is switched to UDPv4, discovery localhost-only). The SHM runs use the
same claimed ROS domain id, outside. Without root / ``unshare`` the benchmark says so and exits 0.

Prints the figures and rewrites the '## Transport: SHM vs UDPv4 on loopback' section of
docs/benchmarks.md. Usage: ``python benchmarks/bench_transport.py [--pairs N] [--duration S]
[--realtime-duration S] [--set NAME=VALUE ...] [--no-doc]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

# benchmarks/ is on sys.path when run as a script
from _doc_section import update_section
from _ros_env import loopback_netns, netns_available, ros_env
from bench_lockstep import _spread, load_avg, maglev_run

SECTION = '## Transport: SHM vs UDPv4 on loopback'
TRANSPORTS = {'SHM': lambda cmd: cmd, 'UDPv4': loopback_netns}


def _us(x) -> str:
    return 'n/a' if x is None else f'{x * 1e6:,.0f} us'


def _hist(r: dict) -> str:
    h = sorted(r.get('delay_steps_histogram', {}).items(), key=lambda kv: int(kv[0]))
    total = sum(c for _, c in h) or 1
    return ', '.join(f'{k}: {c} ({c / total:.1%})' for k, c in h)


def _late_share(r: dict) -> float:
    """Share of the applied commands that came at least one tick late (d >= 2)."""
    h = {int(k): c for k, c in r.get('delay_steps_histogram', {}).items()}
    return sum(c for k, c in h.items() if k >= 2) / max(1, sum(h.values()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--pairs', type=int, default=3, help='lockstep SHM/UDP pairs (default 3)')
    ap.add_argument(
        '--duration', type=float, default=5.0, help='simulated s of each lockstep run (default 5)'
    )
    ap.add_argument(
        '--realtime-duration',
        type=float,
        default=10.0,
        help='s of each realtime run (default 10; 0: none)',
    )
    ap.add_argument(
        '--set',
        dest='sets',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='passed as --set to every run (repeatable)',
    )
    ap.add_argument('--no-doc', action='store_true')
    args = ap.parse_args(argv)
    why = netns_available()
    if why:
        print(
            f'bench_transport: skipped, a loopback-only network namespace is needed for UDP: '
            f'{why}'
        )
        return 0
    env = ros_env()
    t_start = time.monotonic()
    sps: dict[str, list[float]] = {'SHM': [], 'UDPv4': []}
    loads: list[str] = []
    for i in range(max(1, args.pairs)):
        order = ('SHM', 'UDPv4') if i % 2 == 0 else ('UDPv4', 'SHM')
        for tr in order:
            s = maglev_run('lockstep', args.duration, env, 'loop', args.sets, TRANSPORTS[tr])
            sps[tr].append(s['steps_per_second'])
        loads.append(load_avg())
        print(
            f'pair {i + 1} ({order[0]} first): SHM {sps["SHM"][-1]:,.0f}, UDPv4 '
            f'{sps["UDPv4"][-1]:,.0f} steps/s, UDP/SHM {sps["UDPv4"][-1] / sps["SHM"][-1]:.2f} '
            f'(load {loads[-1]})',
            flush=True,
        )
    ratios = [u / s for u, s in zip(sps['UDPv4'], sps['SHM'])]
    rt: dict[str, dict] = {}
    rt_load: dict[str, str] = {}
    if args.realtime_duration > 0:
        for tr in ('SHM', 'UDPv4'):
            rt[tr] = maglev_run(
                'realtime', args.realtime_duration, env, 'loop', args.sets, TRANSPORTS[tr]
            )['realtime']
            rt_load[tr] = load_avg()
            r = rt[tr]
            print(
                f'realtime {tr}: {r["deadline_misses"]} misses of {r["ticks"]} ticks, delay p50 '
                f'{_us(r["end_to_end_delay_p50_s"])}, p99 {_us(r["end_to_end_delay_p99_s"])}; '
                f'steps {_hist(r)} (load {rt_load[tr]})',
                flush=True,
            )
    elapsed = time.monotonic() - t_start

    rows = [
        (
            f'lockstep 1 kHz, loop alone, {args.duration:g} s simulated, {tr}',
            f'{_spread(v)} steps/s',
        )
        for tr, v in sps.items()
    ]
    rows.append(
        (
            '... UDPv4 / SHM, per pair',
            f"**{_spread(ratios, '{:.2f}')}**; pairs: "
            + '; '.join(
                f'{u:,.0f} / {s:,.0f} = {q:.2f}'
                for u, s, q in zip(sps['UDPv4'], sps['SHM'], ratios)
            ),
        )
    )
    for tr, r in rt.items():
        name = (
            f'realtime 1 kHz, loop alone, {args.realtime_duration:g} s, {tr} '
            f'(load {rt_load[tr]})'
        )
        rows += [
            (f'{name}: deadline misses', f"{r['deadline_misses']} of {r['ticks']} ticks"),
            (
                f'... {tr}: end-to-end delay sample -> command applied, p50 / p99',
                f"{_us(r['end_to_end_delay_p50_s'])} / {_us(r['end_to_end_delay_p99_s'])}",
            ),
            (
                f'... {tr}: command arrival after its sample, p50 / p99',
                f"{_us(r.get('command_arrival_p50_s'))} / "
                f"{_us(r.get('command_arrival_p99_s'))}",
            ),
            (
                f'... {tr}: delay in steps (steps: count), median',
                f"{_hist(r)}; {r.get('delay_steps_median')}",
            ),
        ]
    width = max(len(a) for a, _ in rows)
    print(f'{len(ratios)} pair(s) in {elapsed:.0f} s; load after each pair: ' + ' | '.join(loads))
    for a, b in rows:
        print(f'{a:<{width}}  {b.replace("*", "")}')
    if not args.no_doc:
        stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
        table = '\n'.join(f'| {a} | {b} |' for a, b in rows)
        late = {tr: _late_share(r) for tr, r in rt.items()}
        late_txt = (
            (
                ' Commands applied with d >= 2 in this run: '
                + ', '.join(f'{tr} {q:.1%}' for tr, q in late.items())
                + ' (one run each; on this shared machine these are mostly late ticks, see '
                'the deadline misses).'
            )
            if late
            else ''
        )
        sets_txt = (
            ' Extra settings: ' + ', '.join(f'`--set {s}`' for s in args.sets) + '.'
            if args.sets
            else ''
        )
        text = f"""{SECTION}

`benchmarks/bench_transport.py`, all in one run: {stamp}, {platform.machine()}, {os.cpu_count()} \
CPU(s) shared with other work, Python {platform.python_version()}, {elapsed:.0f} s. The loop \
alone (`maglev run --no-monitor --no-record --set speed_kmh=300`) over shared memory and over \
UDPv4 on loopback (in a network namespace holding only `lo`, discovery \
`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`); lockstep in {len(ratios)} alternating pairs, median \
(min-max); realtime once each. \
Load average (`/proc/loadavg`, 1/5/15 min) after each pair: {'; '.join(loads)}.{sets_txt}

| measurement | figure |
|---|---|
{table}

Loopback UDP is the lower bound of what a second machine costs: no wire, no switch, no NIC,
but the kernel's UDP stack (system calls and copies per message) instead of a shared-memory
handoff. A lockstep step has about ten deliveries (three on the critical path), so a per-message
cost shows directly in steps/s; the values of a lockstep run do not change with the transport
(`tests/test_transport_udp.py`: bit-identical plant log). In realtime mode the plant applies a
command at the earliest at the tick after its sample (d >= 1 by construction); what a transport
can add is commands that miss that tick (d >= 2).{late_txt} Median UDP/SHM ratio of this run:
{statistics.median(ratios):.2f}.
"""
        update_section(SECTION, text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
