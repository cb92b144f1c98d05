"""
Publish a synthetic run (tests/helpers/synthetic_loop.py) on the testbed topics, with /clock.

Test helper for the monitor node without the rest of the graph: ``python tests/monitor_feeder.py
OUT.json [--duration S] [--start-kmh V] [--rate-kmh-s R] [--cl C] [--bad nan|inf|layout|none]
[--stop-after S]``. It publishes, per control step k: ``/clock`` = t_k, the aero state, the
sensor measurement and the controller command stamped t_k; collects the monitor's
``/diagnostics`` and margins; and writes them to OUT.json when done. ``--bad`` corrupts every
100th measurement (``layout``: without its ``current`` channel; the others then in a foreign
channel order); ``--stop-after`` stops publishing the sensor topic after S simulated seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from helpers.synthetic_loop import ramp_profile, simulate
from maglev_ros.io import topics as T
from maglev_ros.model.physics import MaglevParams
from maglev_ros.ros import qos
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState


def _js(names, values, ns):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    m.name = list(names)
    m.position = [float(v) for v in values]
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('out')
    ap.add_argument('--duration', type=float, default=12.0)
    ap.add_argument('--start-kmh', type=float, default=300.0)
    ap.add_argument('--rate-kmh-s', type=float, default=10.0)
    ap.add_argument('--cl', type=float, default=-0.03)
    ap.add_argument('--bad', choices=('nan', 'inf', 'layout', 'none'), default='none')
    ap.add_argument('--stop-after', type=float, default=math.inf)
    ap.add_argument(
        '--steps-per-s', type=float, default=0.0, help='throttle (0: as fast as possible)'
    )
    ap.add_argument(
        '--linger', type=float, default=3.0, help='wall seconds to keep listening after the data'
    )
    a = ap.parse_args(argv)
    p = MaglevParams(lift_coefficient=a.cl)
    log = simulate(p, a.duration, ramp_profile(a.start_kmh / 3.6, a.rate_kmh_s / 3.6), seed=5)
    rclpy.init()
    node = Node('monitor_feeder')
    lock = qos.qos_for_topic(T.SENSOR_MEASUREMENT)
    pc = node.create_publisher(Clock, T.CLOCK, qos.CLOCK)
    pa = node.create_publisher(JointState, T.AERO_STATE, lock)
    ps = node.create_publisher(JointState, T.SENSOR_MEASUREMENT, lock)
    pu = node.create_publisher(JointState, T.CONTROLLER_COMMAND, lock)
    got = {'diagnostics': [], 'margins': []}

    def on_diag(msg):
        st = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        got['diagnostics'].append(
            {
                'stamp': st,
                'status': [
                    {
                        'name': s.name,
                        'level': (
                            int(s.level[0])
                            if isinstance(s.level, (bytes, bytearray))
                            else int(s.level)
                        ),
                        'message': s.message,
                        'values': {kv.key: kv.value for kv in s.values},
                    }
                    for s in msg.status
                ],
            }
        )

    def on_margins(msg):
        got['margins'].append(
            dict(zip(msg.name, msg.position))
            | {'stamp': msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec}
        )

    node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, on_diag, qos.DIAGNOSTICS)
    node.create_subscription(JointState, T.MONITOR_MARGINS, on_margins, qos.MONITOR)
    # wait for the monitor to subscribe
    end = time.time() + 20
    while time.time() < end and ps.get_subscription_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.05)
    if ps.get_subscription_count() == 0:
        print('feeder: no monitor subscribed', file=sys.stderr)
        return 1
    time.sleep(0.5)
    t_start = time.perf_counter()
    for k in range(len(log.t)):
        if a.steps_per_s > 0:
            while time.perf_counter() - t_start < k / a.steps_per_s:
                pass
        ns = T.stamp_of_step(k, 1000.0)
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(ns, 1_000_000_000)
        pc.publish(c)
        pa.publish(_js(T.AERO_STATE_FIELDS, (log.speed[k], log.wind_speed[k], log.lift[k]), ns))
        if log.t[k] < a.stop_after:
            gap = log.gap_meas[k]
            if a.bad == 'layout':
                if k % 100 == 50:
                    ps.publish(_js(('gap', 'gap_acceleration'), (gap, log.accel_meas[k]), ns))
                else:  # another publisher's channel order: read by name
                    ps.publish(
                        _js(
                            ('current', 'gap_acceleration', 'gap'),
                            (log.current_meas[k], log.accel_meas[k], gap),
                            ns,
                        )
                    )
            else:
                if a.bad != 'none' and k % 100 == 50:
                    gap = math.nan if a.bad == 'nan' else math.inf
                ps.publish(
                    _js(
                        T.SENSOR_FIELDS_REALISTIC,
                        (gap, log.accel_meas[k], log.current_meas[k]),
                        ns,
                    )
                )
            pu.publish(_js(T.COMMAND_FIELDS, (log.voltage[k], log.voltage[k]), ns))
        if k % 20 == 0:
            rclpy.spin_once(node, timeout_sec=0.0)
    got['feed_wall_s'] = time.perf_counter() - t_start
    end = time.time() + a.linger
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(a.out, 'w') as fh:
        json.dump(got, fh)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
