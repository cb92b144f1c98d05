#!/usr/bin/env python3
"""
Recorder throughput: the recorder node over SHM vs a bare ``mcap`` writer loop, same run.

Three figures, each in messages/s and MB/s of serialized payload (100-byte JointState CDR):

1. bare ``mcap.writer.Writer`` loop (zstd, 1 MiB chunks): the ceiling of writing in Python;
2. :class:`maglev_ros.io.mcap_io.McapRecordingWriter` loop (the recorder's writer, time-bounded
   chunks, no ROS): the cost of the crash-safety bookkeeping;
3. the recorder node process fed by a publisher process over SHM (3 topics as fast as the
   publisher can go, then at the testbed's default 1 kHz): received / published (drops) and the
   recorder's CPU.

Prints the figures and replaces the ``## Recorder`` section of ``docs/benchmarks.md``
(``--no-docs`` to skip). Run on an otherwise idle machine; figures depend on load.
"""

from __future__ import annotations

import argparse
import io
import json
import os
from pathlib import Path
import platform
import signal
import subprocess
import sys
import tempfile
import time

from _doc_section import update_section  # benchmarks/ is on sys.path when run as a script
from _ros_env import ros_env

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
HEADING = '## Recorder'


def payload() -> bytes:
    import numpy as np
    from rosbags.typesys import get_typestore, Stores

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    js = t['sensor_msgs/msg/JointState'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=1, nanosec=2), frame_id=''
        ),
        name=['gap', 'gap_rate', 'current'],
        position=np.array([0.01, 0.0, 17.9]),
        velocity=np.array([], dtype=float),
        effort=np.array([], dtype=float),
    )
    data = bytes(ts.serialize_cdr(js, 'sensor_msgs/msg/JointState'))
    return data + b'\x00' * (-len(data) % 4)


def bench_bare(n: int, data: bytes) -> float:
    from mcap.writer import CompressionType, Writer

    buf = io.BytesIO()
    w = Writer(buf, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start(profile='ros2')
    sid = w.register_schema('sensor_msgs/msg/JointState', 'ros2msg', b'')
    cid = w.register_channel('/x', 'cdr', sid)
    t0 = time.perf_counter()
    for k in range(n):
        w.add_message(cid, k * 1000, data, k * 1000)
    w.finish()
    return time.perf_counter() - t0


def bench_ours(n: int, data: bytes) -> float:
    from maglev_ros.io import mcap_io

    buf = io.BytesIO()
    w = mcap_io.McapRecordingWriter(buf)
    w.add_channel('/x', 'sensor_msgs/msg/JointState')
    t0 = time.perf_counter()
    for k in range(n):
        w.write('/x', data, k * 1000, k * 1000)  # 1 us apart: 0.5 s chunks hold 500k messages
    w.finish()
    return time.perf_counter() - t0


def bench_node(count: int, rate: float, env: dict, executor: str = 'events') -> dict:
    """Run the recorder process and a publisher process; return counts, rate, CPU."""
    import psutil

    helpers = REPO / 'tests' / 'helpers'
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'bench.mcap'
        rec = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'maglev_ros.ros.nodes.recorder_node',
                '--ros-args',
                '-p',
                f'output_path:={out}',
                '-p',
                f'executor:={executor}',
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            proc = psutil.Process(rec.pid)
            pub = subprocess.run(
                [sys.executable, str(helpers / 'fake_publisher.py'), str(count), str(rate)],
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            cpu = proc.cpu_times()
            rec.send_signal(signal.SIGINT)
            rec.communicate(timeout=60)
        finally:
            if rec.poll() is None:
                rec.kill()
        sent = json.loads(pub.stdout.strip().splitlines()[-1])
        from maglev_ros.io import mcap_io

        msgs, report = mcap_io.read_messages(out)
        logs = [m.log_time for m in msgs]
        span = (max(logs) - min(logs)) / 1e9 if logs else float('nan')
        nbytes = sum(len(m.data) for m in msgs)
        return {
            'sent': sum(sent['sent'].values()),
            'received': len(msgs),
            'elapsed_pub': sent['elapsed'],
            'span': span,
            'rate': len(msgs) / span if span else float('nan'),
            'mbps': nbytes / span / 1e6 if span else float('nan'),
            'cpu': cpu.user + cpu.system,
            'file_mb': out.stat().st_size / 1e6 if out.exists() else 0.0,
        }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--messages', type=int, default=200_000, help='messages for the writer loops')
    ap.add_argument(
        '--node-count', type=int, default=5000, help='steps published per node run (3 topics each)'
    )
    ap.add_argument('--no-docs', action='store_true', help='do not update docs/benchmarks.md')
    args = ap.parse_args()
    data = payload()
    mb = len(data) * args.messages / 1e6
    bare = min(bench_bare(args.messages, data) for _ in range(3))
    ours = min(bench_ours(args.messages, data) for _ in range(3))
    # SHM, a domain id claimed with an flock: a fixed default id let two runs share a graph
    env = ros_env(int(os.environ['ROS_DOMAIN_ID']) if 'ROS_DOMAIN_ID' in os.environ else None)
    fast = bench_node(args.node_count, 20000.0, env)
    nominal = bench_node(args.node_count, 1000.0, env)
    rows = [
        (
            'bare `mcap` Writer loop (zstd, 1 MiB chunks)',
            args.messages,
            args.messages / bare,
            mb / bare,
            '-',
        ),
        (
            '`McapRecordingWriter` loop (0.5 s chunks, no ROS)',
            args.messages,
            args.messages / ours,
            mb / ours,
            '-',
        ),
        (
            'recorder node over SHM, publisher flat out (3 topics)',
            fast['received'],
            fast['rate'],
            fast['mbps'],
            f"{fast['sent'] - fast['received']} of {fast['sent']}",
        ),
        (
            'recorder node over SHM, 3 topics at 1 kHz',
            nominal['received'],
            nominal['rate'],
            nominal['mbps'],
            f"{nominal['sent'] - nominal['received']} of {nominal['sent']}",
        ),
    ]
    for name, n, rate, mbps, drops in rows:
        print(f'{name}: {n} messages, {rate:,.0f} msg/s, {mbps:.2f} MB/s, dropped {drops}')
    print(
        f"recorder CPU: {fast['cpu']:.2f} s for {fast['received']} messages flat out "
        f"({1e6 * fast['cpu'] / max(fast['received'], 1):.0f} us/message incl. start-up); "
        f"{nominal['cpu']:.2f} s at 1 kHz over {nominal['span']:.1f} s"
    )
    if not args.no_docs:
        stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
        lines = [
            HEADING,
            '',
            f'`benchmarks/bench_recorder.py`: {len(data)}-byte JointState payloads. Last run '
            f'{stamp} on {platform.machine()}, {os.cpu_count()} CPU(s) shared, Python '
            f'{platform.python_version()}.',
            '',
            '| writer | messages | msg/s | MB/s (payload) | dropped |',
            '|---|---|---|---|---|',
        ]
        lines += [
            f'| {name} | {n:,} | {rate:,.0f} | {mbps:.2f} | {drops} |'
            for name, n, rate, mbps, drops in rows
        ]
        lines += [
            '',
            f'The typed writer runs at {ours and bare / ours:.0%} of the bare writer loop. The '
            "node is bounded by rclpy's executor (one Python callback per message), not by "
            f'writing: {fast["rate"] / (args.messages / bare):.1%} of the bare '
            "loop's rate, i.e. "
            f'{fast["rate"] / 8000:.1f}x the '
            "testbed's nominal load of 8 topics at 1 kHz (publisher flat out: "
            f'{fast["sent"] / fast["elapsed_pub"]:,.0f} msg/s offered; the drops there are the '
            "test publisher's depth-1000 history being overwritten before the recorder "
            'acknowledged it: the testbed publishes with depth 5000, see '
            '`maglev_ros/ros/qos.py`). Recorder CPU: '
            f'{1e6 * fast["cpu"] / max(fast["received"], 1):.0f} us per message (including '
            'process start-up).',
        ]
        update_section(HEADING, '\n'.join(lines))
        print(f'updated {REPO / "docs" / "benchmarks.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
