"""The shipped recordings are reproducible: re-running their scenario through the real graph
(every node its own process, lockstep, SHM, with the monitor and the recorder) gives the same
bytes on every loop topic and on the monitor's outputs, message for message, as ``bags/``.

Only a prefix of each scenario is re-run (the run is causal, so the first seconds must match
the bag's first seconds). ``/diagnostics`` is not compared: the plant's and controller's status
reports and the monitor's watchdog go out on wall-clock timers. A change that alters the
numbers on purpose must re-record the bags (``bags/README.md``). Wall time ~30 s.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from maglev_ros import mcap_io, topics as T

REPO = Path(__file__).resolve().parent.parent
COMPARED = [T.CLOCK, T.PLANT_STATE, T.AERO_STATE, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND,
            T.MONITOR_EIGENVALUES, T.MONITOR_MARGINS]


def _by_topic(path: Path, until_ns: int) -> dict[str, list[tuple[int, bytes]]]:
    msgs, _report = mcap_io.read_messages(path, COMPARED, strict=True)
    out = {t: [] for t in COMPARED}
    for m in msgs:
        if m.publish_time <= until_ns:
            out[m.topic].append((m.publish_time, m.data))
    return out


@pytest.mark.parametrize('bag, scenario, seconds', [('ramp_A.mcap', 'scenario_ramp_A.yaml', 8.0),
                                                    ('ramp_B.mcap', 'scenario_ramp_B.yaml', 6.0)])
def test_rerun_of_the_scenario_reproduces_the_shipped_bag(ros_env, tmp_path, maglev_cmd, bag, scenario, seconds):
    out = tmp_path / bag
    proc = subprocess.run(maglev_cmd + ['run', '--scenario', scenario, '--duration', str(seconds), '--record',
                                        str(out), '--quiet'], env=ros_env, capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    until = int(seconds * 1e9) - 1_000_000          # the last step of the shorter run
    shipped, rerun = _by_topic(REPO / 'bags' / bag, until), _by_topic(out, until)
    for topic in COMPARED:
        assert rerun[topic], f'{topic}: nothing recorded'
        # the monitor's last update of the short run may still be due; compare what both have
        n = min(len(shipped[topic]), len(rerun[topic]))
        assert n >= len(shipped[topic]) - 1, f'{topic}: {len(rerun[topic])} of {len(shipped[topic])} messages'
        differ = [i for i in range(n) if shipped[topic][i] != rerun[topic][i]]
        assert not differ, (f'{topic}: {len(differ)} of {n} messages differ from bags/{bag}, first at '
                            f'{shipped[topic][differ[0]][0] / 1e9:.3f} s')
    print(f'\n[{bag}] {sum(len(v) for v in rerun.values())} messages over {seconds:g} s identical to the shipped bag')
