"""
maglev replay: publish a recorded MCAP log on its topics with the recorded timing.

``maglev replay PATH.mcap [--rate R] [--topics T ...] [--loop] [--clock] [--wait-subscribers S]``
publishes every recorded message (the recorded CDR bytes, no re-encoding) on its topic, spaced
as recorded (receive times, divided by ``--rate``). ``--clock`` publishes ``/clock`` from the
messages' stamps (sim time) instead of the recorded ``/clock``.

A truncated or damaged file gives a one-line error naming what is wrong and how much is
readable; the readable part is still played (exit status 1 afterwards).
``maglev replay --recover PATH.mcap [-o OUT.mcap]`` writes the readable part as a finished MCAP
file (default ``PATH.recovered.mcap``) and exits; no ROS needed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

from maglev_ros.io import mcap_io
from maglev_ros.params import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='maglev replay', description=__doc__.strip().splitlines()[0])
    p.add_argument('path', help='MCAP file to play')
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        help='playback rate factor (default 1; 0 = as fast as possible)',
    )
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C')
    p.add_argument(
        '--clock',
        action='store_true',
        help='publish /clock from the message stamps (the recorded /clock is not played)',
    )
    p.add_argument(
        '--wait-subscribers',
        type=float,
        default=0.0,
        metavar='S',
        help='wait up to S seconds until every topic has a subscriber before playing',
    )
    p.add_argument(
        '--start-delay',
        type=float,
        default=0.0,
        metavar='S',
        help='sleep S seconds before playing',
    )
    p.add_argument(
        '--recover',
        action='store_true',
        help='write the readable part of a damaged file as a finished MCAP file and exit',
    )
    p.add_argument('-o', '--output', help='output of --recover (default PATH.recovered.mcap)')
    p.add_argument('-q', '--quiet', action='store_true', help='no summary line')
    return p


def _message_class(type_name: str):
    import importlib

    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _publisher_qos(topic: str, meta: dict[str, str]):
    """Return the testbed's profile of a testbed topic, else one adapted to the recorded offers."""
    from maglev_ros.ros import qos as named
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    if topic in named.TOPIC_QOS:
        base = named.qos_for_topic(topic)
        # a deep publisher history: playing faster than recorded must not overwrite unacknowledged
        # samples of a reliable reader (the live graph's /diagnostics depth is only 100)
        return QoSProfile(
            history=base.history,
            reliability=base.reliability,
            durability=base.durability,
            depth=max(base.depth, named.LOCKSTEP_DEPTH),
        )
    qos = QoSProfile(
        **{
            k: getattr(named.LOCKSTEP, k)
            for k in ('history', 'depth', 'reliability', 'durability')
        }
    )
    text = meta.get('offered_qos_profiles')
    if text:
        try:
            offered = mcap_io.parse_qos_profiles_yaml(text)
        except Exception:  # noqa: BLE001 - unreadable QoS metadata: keep the default
            offered = []
        if offered:
            if all(o.reliability == 'best_effort' for o in offered):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if all(o.durability == 'transient_local' for o in offered):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    if args.rate < 0:
        raise ConfigError(f'--rate {args.rate}: must be >= 0 (0 = as fast as possible)')
    path = Path(args.path)
    if not path.is_file():
        raise ConfigError(f'{path}: no such file')
    if args.recover:
        out = Path(args.output) if args.output else path.with_name(path.stem + '.recovered.mcap')
        try:
            report = mcap_io.recover(path, out)
        except mcap_io.McapError as exc:
            print(f'maglev replay: error: {exc}', file=sys.stderr)
            return 2
        print(
            f'{report.summary()}\nrecovered {report.messages} messages '
            f'({report.duration:.3f} s of log time) into {out}'
        )
        return 0
    try:
        reader = mcap_io.McapRecordingReader(path)
        messages = list(reader.messages(args.topics))
    except mcap_io.McapError as exc:
        print(f'maglev replay: error: {exc}', file=sys.stderr)
        return 2
    report = reader.report
    if not report.complete:
        print(
            f'maglev replay: error: {path} is damaged ({"; ".join(report.errors)}); '
            f'playing the readable part: {report.messages} messages, {report.duration:.3f} s '
            f'(recover it with: maglev replay --recover {path})',
            file=sys.stderr,
        )
    if not messages:
        print(f'maglev replay: nothing to play in {path}', file=sys.stderr)
        return 1 if report.complete else 2
    if args.clock:
        messages = [m for m in messages if m.topic != '/clock']
    played = play(
        messages,
        reader.channels,
        rate=args.rate,
        loop=args.loop,
        clock=args.clock,
        wait_subscribers=args.wait_subscribers,
        start_delay=args.start_delay,
    )
    if not args.quiet:
        print(f'maglev replay: played {played} messages from {path}')
    return 0 if report.complete else 1


def play(
    messages: list[mcap_io.RecordedMessage],
    channels: dict,
    *,
    rate: float = 1.0,
    loop: bool = False,
    clock: bool = False,
    wait_subscribers: float = 0.0,
    start_delay: float = 0.0,
) -> int:
    """Publish ``messages`` (serialized) with their recorded spacing; return how many were sent."""
    import rclpy

    meta_by_topic = {topic: meta for topic, _sid, _enc, meta in channels.values()}
    rclpy.init()
    node = rclpy.create_node('maglev_replay')
    sent = 0
    try:
        pubs = {}
        for m in messages:
            if m.topic not in pubs:
                pubs[m.topic] = node.create_publisher(
                    _message_class(m.type),
                    m.topic,
                    _publisher_qos(m.topic, meta_by_topic.get(m.topic, {})),
                )
        clock_pub = None
        stamped = (
            {m.topic for m in messages if mcap_io.stamp_reader(m.type) is not None}
            if clock
            else set()
        )
        if clock:
            from maglev_ros.ros import qos as named
            from rosgraph_msgs.msg import Clock

            clock_pub = node.create_publisher(Clock, '/clock', named.CLOCK)
        if wait_subscribers > 0:
            end = time.monotonic() + wait_subscribers
            everyone = list(pubs.values()) + ([clock_pub] if clock_pub else [])
            while time.monotonic() < end and any(
                p.get_subscription_count() == 0 for p in everyone
            ):
                time.sleep(0.02)
            time.sleep(0.2)  # matched: give the other side's discovery a moment too
        if start_delay > 0:
            time.sleep(start_delay)
        while True:
            log0 = messages[0].log_time
            t0 = time.monotonic()
            last_clock = -1
            for m in messages:
                if rate > 0:
                    target = t0 + (m.log_time - log0) / 1e9 / rate
                    delay = target - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                if clock_pub is not None and m.topic in stamped and m.publish_time > last_clock:
                    from rosgraph_msgs.msg import Clock

                    c = Clock()
                    c.clock.sec, c.clock.nanosec = divmod(m.publish_time, 1_000_000_000)
                    clock_pub.publish(c)
                    last_clock = m.publish_time
                pubs[m.topic].publish(m.data)
                sent += 1
            if not loop:
                break
        time.sleep(0.5)  # let reliable delivery finish before the publishers go away
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return sent
