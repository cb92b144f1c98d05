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
import math
import os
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
    p.add_argument(
        '--screenshot',
        metavar='OUT.png',
        help='with --rrd: also save a screenshot of the layout (headless viewer, needs Vulkan)',
    )
    p.add_argument(
        '--at', type=float, metavar='S', help='time cursor of --screenshot (s of stamps)'
    )
    p.add_argument(
        '--view-rate',
        type=float,
        metavar='HZ',
        default=None,
        help='rate at which the 1 kHz series are kept (default 100; 0: every sample)',
    )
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
    rate = rerun_view.VIEW_RATE if args.view_rate is None else args.view_rate
    if not (rate >= 0 and math.isfinite(rate)):
        raise ConfigError(
            f"invalid value for '--view-rate': {args.view_rate!r}; allowed: a number >= 0 (Hz; "
            '0: every sample)'
        )
    if args.screenshot and not (args.rrd and args.path):
        raise ConfigError("'--screenshot' needs a log and --rrd OUT.rrd (it shoots that file)")
    if args.screenshot and not str(args.screenshot).endswith('.png'):
        raise ConfigError(
            f"invalid value for '--screenshot': {args.screenshot!r}; allowed: a path ending in "
            '.png'
        )
    if args.path is None:
        from maglev_ros.ros.nodes.rerun_bridge_node import run

        return run(
            {'sink': sink, 'rrd_path': args.rrd, 'url': args.connect or None, 'view_rate': rate},
            duration=args.duration,
        )
    path = Path(args.path)
    if not path.is_file():
        raise ConfigError(f'{path}: no such file')
    from maglev_ros.io import mcap_io

    # a file is written under a temporary name and renamed when complete: a failed or damaged
    # conversion leaves nothing behind under the name asked for
    target = Path(args.rrd) if sink == 'rrd' else None
    partial = target.with_name(f'.{target.name}.partial') if target else None
    try:
        if sink == 'rrd':
            counts, report = rerun_view.convert_mcap(
                path, partial, topics=args.topics, view_rate=rate
            )
        else:
            counts, report = _show(path, sink, args.connect, args.topics, rate)
    except (mcap_io.McapError, rerun_view.RerunSinkError) as exc:
        if partial is not None:
            partial.unlink(missing_ok=True)
        print(f'maglev view: error: {exc}', file=sys.stderr)
        return 2
    if partial is not None:
        if not report.complete:
            partial.unlink(missing_ok=True)
            print(
                f'maglev view: error: {path} is damaged ({"; ".join(report.errors)}); nothing '
                f'written: salvage it with `maglev replay --recover {path} -o FIXED.mcap` and '
                'view that',
                file=sys.stderr,
            )
            return 2
        os.replace(partial, target)
    if not report.complete:
        print(
            f'maglev view: error: {path} is damaged ({"; ".join(report.errors)}); converted the '
            f'readable part: {report.messages} messages, {report.duration:.3f} s',
            file=sys.stderr,
        )
    where = args.rrd if sink == 'rrd' else 'the viewer'
    print(f'maglev view: {sum(counts.values())} samples in {len(counts)} entities to {where}')
    if args.screenshot:
        from maglev_ros.io import rerun_screenshot

        try:
            rerun_screenshot.screenshot(args.rrd, args.screenshot, args.at)
        except rerun_screenshot.ScreenshotError as exc:
            print(f'maglev view: error: {exc}', file=sys.stderr)
            return 2
        print(f'maglev view: screenshot {args.screenshot}')
    return 0 if report.complete else 1


def _show(path: Path, sink: str, url: str | None, topics, view_rate: float):
    from maglev_ros.io import mcap_io, rerun_view

    reader = mcap_io.McapRecordingReader(path)
    with rerun_view.RerunView(sink, url=url or None, view_rate=view_rate) as view:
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
            view.cdr(m.topic, m.type, schema[m.topic], m.data, m.log_time)
    return dict(view.counts), reader.report
