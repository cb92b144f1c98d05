"""
maglev run: start the testbed graph (every node its own OS process) and report the run.

Examples::

    maglev run --scenario scenario_constant.yaml --duration 10  # records to runs/run-<time>.mcap
    maglev run --scenario scenario_ramp_A.yaml --view runs/ramp_A.rrd  # and a rerun recording
    maglev run --no-record --view  # live view in a spawned viewer
    maglev run --scenario scenario_ramp_A.yaml --record runs/A.mcap --summary-json runs/A.json
    maglev run --set speed_kmh=650 --set initial_gap_offset=0.0002 --mode lockstep
    FASTDDS_BUILTIN_TRANSPORTS=UDPv4 maglev run --domain-id 42   # let other machines see the graph

Everything is validated before any node starts (bad input: one line, exit status 2). Exit status
0: the run completed; 3: a node died or went stale (the plant and the runner say which); 130:
interrupted (Ctrl-C / SIGTERM). The transport is shared memory only unless
``FASTDDS_BUILTIN_TRANSPORTS`` is set in the environment.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

from maglev_ros import runner


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='maglev run',
        description=__doc__.strip().splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.strip().splitlines()[2:]),
    )
    p.add_argument(
        '--config', metavar='FILE', help='parameter file (default: msg_config/params.yaml)'
    )
    p.add_argument(
        '--scenario',
        metavar='FILE',
        help='scenario file or name in msg_config/ (applied after --config)',
    )
    p.add_argument(
        '--set',
        dest='sets',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='override one parameter (SI units; repeatable)',
    )
    p.add_argument('--duration', type=float, metavar='S', help='simulated duration (s)')
    p.add_argument(
        '--mode', choices=('lockstep', 'realtime'), help='clock mode (default: lockstep)'
    )
    rec = p.add_mutually_exclusive_group()
    rec.add_argument(
        '--record',
        metavar='PATH.mcap',
        help='record every topic to this MCAP file (default: runs/run-<UTC time>.mcap)',
    )
    rec.add_argument('--no-record', action='store_true', help='do not record')
    p.add_argument(
        '--view',
        nargs='?',
        const='spawn',
        metavar='TARGET',
        help='live rerun view: spawn a viewer (no TARGET), "connect" / a rerun+http:// URL '
        '(a running viewer), or OUT.rrd (save for later)',
    )
    p.add_argument('--summary-json', metavar='PATH', help='also write the summary as JSON')
    p.add_argument(
        '--domain-id',
        type=int,
        metavar='N',
        help='ROS_DOMAIN_ID of the run (default: the environment)',
    )
    mon = p.add_mutually_exclusive_group()
    mon.add_argument(
        '--monitor',
        dest='monitor',
        action='store_true',
        default=None,
        help='start the monitor node (default: when it is installed)',
    )
    mon.add_argument('--no-monitor', dest='monitor', action='store_false')
    p.add_argument('--quiet', action='store_true', help='no progress display')
    p.add_argument(
        '--json', action='store_true', help='print the summary as JSON on stdout instead of text'
    )
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    record = args.record
    if record is None and not args.no_record:
        # recorded by default, into a git-ignored folder of the working directory (never bags/)
        runs = Path('runs')
        runs.mkdir(exist_ok=True)
        record = str(runs / time.strftime('run-%Y%m%d-%H%M%S.mcap', time.gmtime()))
    plan = runner.plan(
        args.config,
        args.scenario,
        args.sets,
        args.duration,
        args.mode,
        record,
        args.summary_json,
        args.domain_id,
        args.monitor,
        view=args.view,
    )
    r = runner.Runner(plan, progress=not args.quiet)
    status = r.run()
    if args.json:
        print(json.dumps(r.summary, indent=2, default=float))
    else:
        print(runner.format_summary(r.summary))
    sys.stdout.flush()
    return status
