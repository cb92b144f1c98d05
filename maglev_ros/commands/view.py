"""
maglev view: rerun view of the testbed, live or from an MCAP log.

* ``maglev view PATH.mcap --rrd OUT.rrd`` converts a log for offline viewing (``rerun OUT.rrd``);
* ``maglev view PATH.mcap --spawn`` / ``--connect [URL]`` sends a log to a viewer;
* ``maglev view --spawn | --connect [URL] | --rrd OUT.rrd [--duration S]`` (no PATH) streams the
  live graph until Ctrl-C.

Timeline ``sim_time`` from the message stamps; entity tree in :mod:`maglev_ros.io.rerun_view`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from maglev_ros.params import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='maglev view', description=__doc__.strip().splitlines()[0])
    p.add_argument('path', nargs='?', help='MCAP log to convert/show (omit for the live graph)')
    sink = p.add_mutually_exclusive_group(required=True)
    sink.add_argument('--rrd', metavar='OUT.rrd', help='save to an .rrd file')
    sink.add_argument('--spawn', action='store_true', help='spawn a rerun viewer')
    sink.add_argument(
        '--connect',
        nargs='?',
        const='',
        metavar='URL',
        help="connect to a running viewer (default: rerun's local address)",
    )
    p.add_argument(
        '--topics', nargs='+', metavar='TOPIC', help='only these topics (log conversion)'
    )
    p.add_argument('--duration', type=float, help='live mode: stop after S seconds')
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    from maglev_ros.io import rerun_view

    try:
        rerun_view.require_rerun()
    except rerun_view.RerunMissing as exc:
        print(f'maglev view: error: {exc}', file=sys.stderr)
        return 2
    sink = 'rrd' if args.rrd else 'spawn' if args.spawn else 'connect'
    if args.path is None:
        from maglev_ros.ros.nodes.rerun_bridge_node import run

        return run(
            {'sink': sink, 'rrd_path': args.rrd, 'url': args.connect or None},
            duration=args.duration,
        )
    path = Path(args.path)
    if not path.is_file():
        raise ConfigError(f'{path}: no such file')
    from maglev_ros.io import mcap_io

    try:
        if sink == 'rrd':
            counts, report = rerun_view.convert_mcap(path, args.rrd, topics=args.topics)
        else:
            counts, report = _show(path, sink, args.connect, args.topics)
    except (mcap_io.McapError, rerun_view.RerunSinkError) as exc:
        print(f'maglev view: error: {exc}', file=sys.stderr)
        return 2
    if not report.complete:
        print(
            f'maglev view: error: {path} is damaged ({"; ".join(report.errors)}); converted the '
            f'readable part: {report.messages} messages, {report.duration:.3f} s',
            file=sys.stderr,
        )
    where = args.rrd if sink == 'rrd' else 'the viewer'
    print(f'maglev view: {sum(counts.values())} samples in {len(counts)} entities to {where}')
    return 0 if report.complete else 1


def _show(path: Path, sink: str, url: str | None, topics):
    from maglev_ros.io import mcap_io, rerun_view

    reader = mcap_io.McapRecordingReader(path)
    with rerun_view.RerunView(sink, url=url or None) as view:
        schema = {}
        for m in reader.messages(topics):
            if m.topic not in schema:
                schema[m.topic] = next(
                    (
                        reader.schemas[sid][2].decode()
                        for t, sid, _e, _m in reader.channels.values()
                        if t == m.topic
                    ),
                    '',
                )
            view.cdr(m.topic, m.type, schema[m.topic], m.data)
    return dict(view.counts), reader.report
