"""
Test helper process: publishes JointState, Clock and DiagnosticArray at a fixed rate.

``python fake_publisher.py COUNT RATE [extra] [nowait=TOPIC,...]`` waits until every topic
(but the ``nowait`` ones) has a subscriber, then publishes COUNT messages per topic at RATE Hz
(stamps k/RATE s; values a deterministic
function of k, see :func:`values`), waits 1 s and prints one JSON line with the counts.
"""

from __future__ import annotations

import json
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
STATE = '/maglev/plant/state'
DIAG = '/diagnostics'
CLOCK = '/clock'
EXTRA = '/maglev/test/extra'  # not in topics.TOPIC_TYPES: found by the recorder's discovery


def values(k: int) -> list[float]:
    return [0.01 + 1e-4 * math.sin(0.01 * k), 1e-3 * math.cos(0.01 * k), 17.88 + 0.001 * k]


def stamp_ns(k: int, rate: float) -> int:
    return int(round(k * 1e9 / rate))


def main() -> int:
    count, rate = int(sys.argv[1]), float(sys.argv[2])
    extra = 'extra' in sys.argv[3:]
    nowait = set()
    for arg in sys.argv[3:]:
        if arg.startswith('nowait='):
            nowait.update(arg.split('=', 1)[1].split(','))
    rclpy.init()
    node = rclpy.create_node('fake_publisher')
    pubs = {
        STATE: node.create_publisher(JointState, STATE, QOS),
        DIAG: node.create_publisher(DiagnosticArray, DIAG, QOS),
        CLOCK: node.create_publisher(Clock, CLOCK, QOS),
    }
    if extra:
        pubs[EXTRA] = node.create_publisher(JointState, EXTRA, QOS)
    end = time.monotonic() + 30
    while (
        any(p.get_subscription_count() == 0 for t, p in pubs.items() if t not in nowait)
        and time.monotonic() < end
    ):
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.3)  # let discovery settle
    sent = dict.fromkeys(pubs, 0)
    period = 1.0 / rate
    t0 = time.monotonic()
    for k in range(count):
        target = t0 + k * period
        while (now := time.monotonic()) < target:
            time.sleep(min(target - now, 0.0005))
        ns = stamp_ns(k, rate)
        sec, nsec = divmod(ns, 1_000_000_000)
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, nsec
        pubs[CLOCK].publish(c)
        js = JointState()
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
        js.name = ['gap', 'gap_rate', 'current']
        js.position = values(k)
        pubs[STATE].publish(js)
        if extra:
            pubs[EXTRA].publish(js)
            sent[EXTRA] += 1
        d = DiagnosticArray()
        d.header.stamp.sec, d.header.stamp.nanosec = sec, nsec
        d.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name='maglev: critical_speed',
                message=f'k={k}',
                values=[KeyValue(key='k', value=str(k))],
            )
        ]
        pubs[DIAG].publish(d)
        for t in (CLOCK, STATE, DIAG):
            sent[t] += 1
    elapsed = time.monotonic() - t0
    time.sleep(1.0)
    print(json.dumps({'sent': sent, 'elapsed': elapsed}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
