"""
The shipped recordings are reproducible.

Re-running their scenario through the real graph (every node its own process, lockstep, SHM, with
the monitor and the recorder) gives the same messages on every loop topic and on the monitor's
outputs as ``bags/``: same stamps, same channels, the values equal to 1e-9 relative on the loop
topics and 1e-6 on the monitor's (the bags were made on another machine, whose libm and BLAS
kernels may round the last bits differently; on the machine that made them every message is
byte-identical, which is printed).

Only a prefix of each scenario is re-run (the run is causal, so the first seconds must match
the bag's first seconds). ``/diagnostics`` is not compared: the plant's and controller's status
reports and the monitor's watchdog go out on wall-clock timers. A change that alters the
numbers on purpose must re-record the bags (``bags/README.md``). Wall time ~30 s.
"""

from __future__ import annotations

from pathlib import Path
import subprocess

from _testbed import RECORDED_OUTPUTS
from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores

REPO = Path(__file__).resolve().parent.parent
TS = get_typestore(Stores.ROS2_JAZZY)
COMPARED = RECORDED_OUTPUTS


def _by_topic(path: Path, until_ns: int) -> dict[str, list[tuple[int, bytes]]]:
    msgs, _report = mcap_io.read_messages(path, COMPARED, strict=True)
    out = {t: [] for t in COMPARED}
    for m in msgs:
        if m.publish_time <= until_ns:
            out[m.topic].append((m.publish_time, m.data))
    return out


def _values(topic: str, data: bytes) -> tuple:
    """(stamp ns, names, values) read with rosbags (an independent CDR reader)."""
    if topic == T.CLOCK:
        c = TS.deserialize_cdr(data, 'rosgraph_msgs/msg/Clock').clock
        return c.sec * 10**9 + c.nanosec, (), np.zeros(0)
    js = TS.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
    return (
        js.header.stamp.sec * 10**9 + js.header.stamp.nanosec,
        tuple(js.name),
        np.asarray(js.position),
    )


@pytest.mark.parametrize(
    'bag, scenario, seconds',
    [('ramp_A.mcap', 'scenario_ramp_A.yaml', 8.0), ('ramp_B.mcap', 'scenario_ramp_B.yaml', 6.0)],
)
def test_rerun_of_the_scenario_reproduces_the_shipped_bag(
    ros_env, tmp_path, maglev_cmd, bag, scenario, seconds
):
    out = tmp_path / bag
    proc = subprocess.run(
        maglev_cmd
        + [
            'run',
            '--scenario',
            scenario,
            '--duration',
            str(seconds),
            '--record',
            str(out),
            '--quiet',
        ],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    until = int(seconds * 1e9) - 1_000_000  # the last step of the shorter run
    shipped, rerun = _by_topic(REPO / 'bags' / bag, until), _by_topic(out, until)
    identical = total = 0
    for topic in COMPARED:
        assert rerun[topic], f'{topic}: nothing recorded'
        # the monitor's last update of the short run may still be due; compare what both have
        n = min(len(shipped[topic]), len(rerun[topic]))
        assert (
            n >= len(shipped[topic]) - 1
        ), f'{topic}: {len(rerun[topic])} of {len(shipped[topic])} messages'
        rel = 1e-6 if topic.startswith('/maglev/monitor/') else 1e-9
        for (_t, a), (_t2, b) in zip(shipped[topic][:n], rerun[topic][:n]):
            total += 1
            if a == b:
                identical += 1
                continue
            (sa, na, va), (sb, nb, vb) = _values(topic, a), _values(topic, b)
            assert (sa, na) == (sb, nb), f'{topic}: stamp or channels differ at {sa / 1e9:.3f} s'
            assert np.array_equal(
                np.isnan(va), np.isnan(vb)
            ), f'{topic}: NaN pattern differs at {sa / 1e9:.3f} s'
            ok = np.isnan(va) | np.isclose(va, vb, rtol=rel, atol=1e-12)
            assert ok.all(), (
                f'{topic} at {sa / 1e9:.3f} s: {[na[i] for i in np.flatnonzero(~ok)]} = '
                f'{vb[~ok]} against {va[~ok]} in bags/{bag}'
            )
    print(
        f'\n[{bag}] {total} messages over {seconds:g} s equal to the shipped bag, {identical} '
        'byte-identical'
    )


@pytest.mark.parametrize('bag', ['ramp_A.mcap', 'ramp_B.mcap'])
def test_shipped_bag_ends_without_a_shutdown_error(bag):
    # the end of the run is announced by the plant (run_complete on its /diagnostics status) and
    # the controller and the monitor's input check stop on it without raising ERROR; the ERRORs
    # left in a bag are the physics' (the monitor's critical_speed, the plant's limits)
    msgs, _ = mcap_io.read_messages(REPO / 'bags' / bag, [T.DIAGNOSTICS], strict=True)
    statuses = []
    for m in msgs:
        arr = TS.deserialize_cdr(m.data, 'diagnostic_msgs/msg/DiagnosticArray')
        stamp = arr.header.stamp.sec * 10**9 + arr.header.stamp.nanosec
        for st in arr.status:
            values = {kv.key: kv.value for kv in st.values}
            statuses.append((stamp, st.name, int(st.level), st.message, values))
    plant = [s for s in statuses if s[1] == 'maglev/plant']
    assert plant[-1][4].get('run_complete') == 'true', plant[-1]
    end = plant[-1][0]
    for name in ('maglev/controller', 'maglev monitor: inputs'):
        # after the first second (the monitor's watchdog reports before the first measurement)
        late = [s for s in statuses if s[1] == name and s[0] > 10**9]
        assert late and all(s[2] < 2 for s in late), [s for s in late if s[2] >= 2][:3]
    assert max(s[0] for s in statuses) <= end  # nothing stamped after the end of the run
