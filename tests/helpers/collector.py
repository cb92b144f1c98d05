"""
Test helper process: subscribe (raw) to topics and dump what arrives as JSON.

``python collector.py OUT.json IDLE_S TIMEOUT_S TOPIC:TYPE[:COUNT] ...`` prints ``ready`` once its
subscriptions exist, then collects until IDLE_S seconds pass without a message (after the
first one), TIMEOUT_S in all, SIGINT/SIGTERM, or every topic given a COUNT > 0 has had that many
messages, and writes ``[[topic, receive_ns, hex_data], ...]``. Topics given a COUNT (0: no
count) are waited for: ``ready`` comes only once each has a matched publisher, so nothing
published after ``ready`` is missed.
"""

from __future__ import annotations

import importlib
import json
import signal
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def main() -> int:
    out, idle, timeout = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = rclpy.create_node('collector')
    got: list = []
    counts: dict[str, int] = {}
    awaited = []
    for spec in sys.argv[4:]:
        topic, type_name, *count = spec.split(':')
        if count:
            counts[topic] = int(count[0])
        package, kind, name = type_name.split('/')
        cls = getattr(importlib.import_module(f'{package}.{kind}'), name)
        sub = node.create_subscription(
            cls,
            topic,
            lambda data, topic=topic: got.append((topic, time.time_ns(), data)),
            QOS,
            raw=True,
        )
        if count:
            awaited.append(sub)
    start = time.monotonic()
    while (
        any(sub.get_publisher_count() == 0 for sub in awaited)
        and time.monotonic() - start < timeout
        and not stop
    ):
        rclpy.spin_once(node, timeout_sec=0.05)
    counts = {topic: c for topic, c in counts.items() if c > 0}
    print('ready', flush=True)
    start = last = time.monotonic()
    n = 0
    while time.monotonic() - start < timeout and not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(got) != n:
            n, last = len(got), time.monotonic()
            if counts and all(
                sum(1 for t, _ns, _d in got if t == topic) >= c for topic, c in counts.items()
            ):
                break
        elif n and time.monotonic() - last > idle:
            break
    with open(out, 'w') as f:
        json.dump([[t, ns, d.hex()] for t, ns, d in got], f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
