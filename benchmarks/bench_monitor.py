"""
CPU cost of the monitor at its default rate; writes the '## Monitor' section of docs/benchmarks.md.

1. The estimation code alone (:class:`maglev_ros.monitor.monitor.Monitor`): per update at the
   default 10 Hz (model-based + ARMAX identification over the 8 s window + trend prediction +
   flags), per input message (the node's callbacks' share), and the one-off sampled critical-speed
   scan.
2. The monitor node process: CPU time (user + system from /proc) while a feeder publishes the
   three input topics at 1 kHz simulated = 1 kHz wall (lockstep-like), over SHM.

Usage: ``python benchmarks/bench_monitor.py [--no-write] [--node-seconds S]``.
"""

from __future__ import annotations

import argparse
from datetime import datetime, timezone
import json
import os
from pathlib import Path
import platform
import re
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'tests'))  # the synthetic loop is a test helper

from _ros_env import ros_env  # noqa: E402  (benchmarks/ is on sys.path when run as a script)
from helpers.synthetic_loop import ramp_profile, simulate  # noqa: E402
from maglev_ros.model.physics import MaglevParams  # noqa: E402
from maglev_ros.monitor import model_estimate  # noqa: E402
from maglev_ros.monitor import monitor as E  # noqa: E402
import numpy as np  # noqa: E402


def bench_logic(seconds: float = 40.0) -> dict:
    p = MaglevParams(lift_coefficient=-0.03)
    log = simulate(p, seconds, ramp_profile(450 / 3.6, 5 / 3.6), seed=1)
    cfg = E.MonitorConfig(params=p)
    t0 = time.perf_counter()
    model_estimate._critical_speeds_key.cache_clear()
    E.critical_speeds_cached(p, cfg.control_rate, cfg.control_delay_steps)
    t_crit = time.perf_counter() - t0
    mon = E.Monitor(cfg)
    n = len(log.t)
    per = int(cfg.control_rate / cfg.monitor_rate)
    t_msg = 0.0
    t_upd = []
    for start in range(0, n - per + 1, per):
        t1 = time.perf_counter()
        for k in range(start, start + per):  # the node's per-message path
            now = log.t[k]
            mon.on_aero(now, log.speed[k], log.wind_speed[k], log.lift[k])
            mon.on_measurement(now, log.gap_meas[k], log.current_meas[k], log.accel_meas[k])
            mon.on_command(now, log.voltage[k])
        t2 = time.perf_counter()
        mon.update(log.t[start + per - 1])
        t3 = time.perf_counter()
        t_msg += t2 - t1
        t_upd.append(t3 - t2)
    t_upd = np.array(t_upd)
    warm = t_upd[int(cfg.identification_window * cfg.monitor_rate):]  # with a full window
    return {
        'critical_scan_s': t_crit,
        'update_ms_median': 1e3 * float(np.median(warm)),
        'update_ms_p99': 1e3 * float(np.quantile(warm, 0.99)),
        'update_ms_max': 1e3 * float(warm.max()),
        'message_us': 1e6 * t_msg / (3 * n),
        'updates': len(t_upd),
        'monitor_rate': cfg.monitor_rate,
        'control_rate': cfg.control_rate,
    }


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_node(seconds: float = 10.0, module: str = 'maglev_ros.ros.nodes.monitor_node') -> dict:
    env = ros_env()  # SHM, a domain id claimed with an flock (not shared with a concurrent run)
    mon = subprocess.Popen(
        [sys.executable, '-m', module, '--ros-args', '-p', 'use_sim_time:=true'],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(3.0)  # start-up (imports, critical-speed scan)
        cpu0 = _cpu_seconds(mon.pid)
        w0 = time.monotonic()
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / 'feed.json'
            subprocess.run(
                [
                    sys.executable,
                    str(REPO / 'tests' / 'monitor_feeder.py'),
                    str(out),
                    '--duration',
                    str(seconds),
                    '--steps-per-s',
                    '1000',
                    '--linger',
                    '3',
                    '--start-kmh',
                    '450',
                    '--rate-kmh-s',
                    '5',
                ],
                env=env,
                check=True,
                capture_output=True,
                timeout=seconds * 6 + 60,
            )
            got = json.loads(out.read_text())
        cpu1 = _cpu_seconds(mon.pid)
        wall = time.monotonic() - w0
    finally:
        mon.send_signal(2)
        try:
            mon.wait(timeout=10)
        except subprocess.TimeoutExpired:
            mon.kill()
    last = [s for d in got['diagnostics'] for s in d['status'] if 'inputs' in s['name']][-1][
        'values'
    ]
    return {
        'wall_s': wall,
        'cpu_s': cpu1 - cpu0,
        'core_percent': 100 * (cpu1 - cpu0) / wall,
        'feed_wall_s': got['feed_wall_s'],
        'received': int(last.get('sensor received', 0)),
        'published': int(seconds * 1000),
        'updates': len(got['margins']),
    }


def section(logic: dict, node: dict | None) -> str:
    when = datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    share = (
        logic['update_ms_median'] * logic['monitor_rate']
        + logic['message_us'] * 3 * logic['control_rate'] / 1e3
    )
    lines = [
        '## Monitor',
        '',
        f'`benchmarks/bench_monitor.py`. Last run {when} on {platform.machine()}, '
        f'{os.cpu_count()} CPU(s) shared, Python {platform.python_version()}, NumPy '
        f'{np.__version__}.',
        '',
        '| what | figure |',
        '|---|---|',
        f"| estimate per update at {logic['monitor_rate']:g} Hz (model-based + ARMAX over the 8 s "
        f"window + trend + flags), median / p99 / max | {logic['update_ms_median']:.2f} / "
        f"{logic['update_ms_p99']:.2f} / {logic['update_ms_max']:.2f} ms |",
        f"| input handling per message (3 topics at {logic['control_rate']:g} Hz), estimation "
        f"code only | {logic['message_us']:.1f} us |",
        f'| estimation code at the default rates, share of one core | {share / 10:.1f} % |',
        '| one-off sampled critical-speed scan (cached per parameter set) | '
        f"{logic['critical_scan_s']:.2f} s |",
    ]
    if node:
        lines += [
            '| monitor node process, inputs at 1 kHz wall (3 topics, SHM), CPU | '
            f"{node['core_percent']:.0f} % of a core ({node['cpu_s']:.1f} s CPU in "
            f"{node['wall_s']:.1f} s) |",
            f"| ... messages received / published, updates | {node['received']} / "
            f"{node['published']}, {node['updates']} |",
        ]
    lines += [
        '',
        'The estimate itself is cheap; the node process is message handling, now much less of it. '
        'Updates are driven by the message stamps (no timer on the node clock), so '
        "`_common.LeanLoop` polls the `TimeSource`'s `/clock` instead of waking up for it, and "
        'the three inputs are taken as CDR bytes and read with `maglev_ros.io.cdr` (checked per '
        'layout) instead of rclpy `JointState` objects (~45 us each of `take_message` in a '
        'profile before). Same measurement before these changes (timer-driven node, rclpy '
        'messages): 61 % of a core (8.7 s CPU in 14.2 s); A/B of the CDR reading alone, 3 pairs '
        'of 8 s at load ~3: 2.21 -> 1.74 s CPU (-21 %).',
        '',
    ]
    return '\n'.join(lines)


def write_section(text: str, path: Path = REPO / 'docs' / 'benchmarks.md') -> None:
    doc = path.read_text() if path.exists() else '# Benchmarks\n\n'
    pattern = re.compile(r'^## Monitor\n.*?(?=^## |\Z)', re.S | re.M)
    if pattern.search(doc):
        doc = pattern.sub(text + '\n', doc)
    else:
        doc = doc.rstrip('\n') + '\n\n' + text + '\n'
    path.write_text(doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--no-write', action='store_true')
    ap.add_argument(
        '--node-seconds', type=float, default=10.0, help='0: skip the node measurement'
    )
    a = ap.parse_args(argv)
    logic = bench_logic()
    node = bench_node(a.node_seconds) if a.node_seconds > 0 else None
    text = section(logic, node)
    print(text)
    if not a.no_write:
        write_section(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
