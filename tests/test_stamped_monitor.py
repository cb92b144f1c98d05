"""
The monitor driven by message stamps against the offline run, on a synthetic ramp.

The monitor driven by message stamps (:class:`maglev_ros.monitor.monitor.StampedMonitor`, what the
monitor node runs) against :func:`maglev_ros.monitor.monitor.run_offline` (what ``maglev analyze
log`` runs), on a synthetic ramp through v_A,eff. No ROS. Wall time ~15 s.

The messages of each step are delivered in several orders a live graph or a replay can produce
(aero first, sensor first, aero lagging 15 steps, aero 2-3 steps ahead): the reports must be
the same, at the same stamps, as offline -- that is what makes a replayed monitor raise the
same flags at the same stamps as the live one.
"""

from __future__ import annotations

import math

from helpers.synthetic_loop import monitor_offline, ramp_profile, simulate
from maglev_ros.model.physics import MaglevParams
from maglev_ros.monitor.monitor import ERROR, MonitorConfig, OK, StampedMonitor, WARN
import numpy as np
import pytest

P_A = MaglevParams(lift_coefficient=-0.03)
V_A_EFF = 668.659 / 3.6
CONFIG = MonitorConfig(params=P_A)


@pytest.fixture(scope='module')
def ramp():
    """0.85 -> 1.02 v_A,eff at 10 km/h/s after 1 s (14 s, gusts): OK, WARN and ERROR all occur."""
    log = simulate(P_A, 14.0, ramp_profile(0.85 * V_A_EFF, 10 / 3.6, t0=1.0), seed=11)
    offline = monitor_offline(CONFIG, log)
    return log, offline


def _deliver(
    log, aero_offset: float, sensor_offset: float, seed: int = 0, aero_stretch: float = 0.0
):
    """
    Feed every step's aero state and measurement at 'arrival times' k + offset.

    Jitter < 0.4 step; the aero state of step k at k * (1 + aero_stretch) + offset (a growing lag).
    """
    rng = np.random.default_rng(seed)
    n = len(log.t)
    stamps = np.round(log.t * 1e9).astype(np.int64)
    events = [(k * (1 + aero_stretch) + aero_offset + 0.4 * rng.random(), 0, k) for k in range(n)]
    events += [(k + sensor_offset + 0.4 * rng.random(), 1, k) for k in range(n)]
    events.sort()
    feed = StampedMonitor(CONFIG)
    out = []
    for arrival, topic, k in events:
        now = arrival * 1e-3
        if topic == 0:
            out += feed.on_aero(now, stamps[k], log.speed[k], log.wind_speed[k], log.lift[k])
        else:
            feed.on_command(now, log.voltage[k])
            out += feed.on_measurement(
                now, stamps[k], log.gap_meas[k], log.current_meas[k], log.accel_meas[k]
            )
    return out, feed


@pytest.mark.parametrize(
    'aero_offset, sensor_offset',
    [(0.0, 0.5), (0.5, 0.0), (15.0, 0.0), (0.0, 2.6)],
    ids=['aero first', 'sensor first', 'aero 15 steps late', 'aero 2-3 steps ahead'],
)
def test_stamp_driven_reports_equal_offline_in_any_arrival_order(ramp, aero_offset, sensor_offset):
    log, offline = ramp
    live, _ = _deliver(log, aero_offset, sensor_offset)
    assert [r.critical.level for r in offline].count(WARN) > 0
    assert {r.critical.level for r in offline} == {OK, WARN, ERROR}
    # the last sample's update is not due yet online (it waits for the next sample past the edge)
    assert len(live) == len(offline) or len(live) == len(offline) - 1
    for (ns, rep), ref in zip(live, offline):
        assert ns == round(ref.stamp * 1e9)
        assert rep.critical.level == ref.critical.level, f'at {ref.stamp:.1f} s'
        assert rep.critical.message == ref.critical.message
        for key, x in ref.eigenvalues.items():
            y = rep.eigenvalues[key]
            assert (math.isnan(x) and math.isnan(y)) or y == pytest.approx(
                x, rel=1e-12, abs=1e-15
            ), key
        assert rep.margins['speed_margin'] == pytest.approx(ref.margins['speed_margin'], rel=1e-12)


def test_updates_are_on_the_monitor_rate_grid_of_the_stamps(ramp):
    log, _ = ramp
    live, _ = _deliver(log, 0.0, 0.5)
    stamps = np.array([ns for ns, _ in live])
    assert stamps[0] == 100_000_000  # the first multiple of 0.1 s after the first sample (t = 0)
    assert np.all(np.diff(stamps) == 100_000_000)
    assert len(stamps) == 139  # 0.1 ... 13.9 s; the edge at the last sample waits for the next one


def test_silent_aero_topic_does_not_stall_the_monitor(ramp):
    """
    No aero state ever: updates come 10 s late.

    A measurement waits for its aero state until the newest one is pairing_wait (10 s) of stamps
    ahead, then updates come, 10 s late (no speed: no model estimate; inputs ERROR).
    """
    log, _ = ramp
    feed = StampedMonitor(CONFIG)
    out = []
    for k in range(len(log.t)):
        out += feed.on_measurement(
            k * 1e-3,
            round(log.t[k] * 1e9),
            log.gap_meas[k],
            log.current_meas[k],
            log.accel_meas[k],
        )
    assert [ns for ns, _ in out][:3] == [100_000_000, 200_000_000, 300_000_000]
    assert len(out) == 39  # 0.1 ... 3.9 s: the last 10 s still wait
    assert out[-1][1].model is None
    assert (
        out[-1][1].inputs.level == ERROR and 'no valid data on aero' in out[-1][1].inputs.message
    )


def test_a_lagging_aero_topic_is_waited_for(ramp):
    """
    The aero topic falling behind the sensor topic to 2.1 s: the same reports as offline.

    2,100 messages behind at the end (a loaded monitor taking one topic late, a resent sample
    holding a topic back): nothing is released without its aero state; the same reports as offline.
    """
    log, offline = ramp
    live, feed = _deliver(log, 0.0, 0.5, aero_stretch=0.15)
    assert feed.monitor.health.received['aero'] == len(log.t)
    assert [ns for ns, _ in live] == [round(r.stamp * 1e9) for r in offline][: len(live)]
    assert [r.critical.message for _, r in live] == [r.critical.message for r in offline][
        : len(live)
    ]


def test_stamps_going_back_start_a_fresh_monitor(ramp):
    """A replay restarted with --loop: time jumps back to 0; the monitor forgets, starts over."""
    log, _ = ramp
    feed = StampedMonitor(CONFIG)
    first, second = [], []
    for target in (first, second):
        for k in range(1500):
            ns = round(log.t[k] * 1e9)
            target += feed.on_aero(k * 1e-3, ns, log.speed[k], log.wind_speed[k], log.lift[k])
            target += feed.on_measurement(
                k * 1e-3, ns, log.gap_meas[k], log.current_meas[k], log.accel_meas[k]
            )
    assert feed.resets == 1
    assert [ns for ns, _ in first] == [ns for ns, _ in second]
    assert [r.margins['speed_margin'] for _, r in first] == [
        r.margins['speed_margin'] for _, r in second
    ]
    assert feed.monitor.health.received['sensor'] == 3000  # input counts survive the reset


def _feed_passes(logs, n, aero_lead):
    """
    Feed every log in turn over the same n stamps (as ``replay --loop``).

    The aero state of each step arrives ``aero_lead`` steps before the measurement.
    """
    stamps = np.round(logs[0].t[:n] * 1e9).astype(np.int64)
    events = sorted(
        [(j * n + k - aero_lead, 0, j, k) for j in range(len(logs)) for k in range(n)]
        + [(j * n + k + 0.0, 1, j, k) for j in range(len(logs)) for k in range(n)]
    )
    feed = StampedMonitor(CONFIG)
    out = []
    for arrival, topic, j, k in events:
        log = logs[j]
        if topic == 0:
            out += feed.on_aero(
                arrival * 1e-3, stamps[k], log.speed[k], log.wind_speed[k], log.lift[k]
            )
        else:
            out += feed.on_measurement(
                arrival * 1e-3, stamps[k], log.gap_meas[k], log.current_meas[k], log.accel_meas[k]
            )
    return out, feed


@pytest.mark.parametrize('aero_lead', [2.6, -2.6], ids=['aero ahead', 'aero behind'])
def test_time_going_back_restarts_the_estimates(ramp, aero_lead):
    """
    As ``replay --loop`` delivers it: the stamps go back to 0 after 12 s.

    The second pass (another run: other gusts) reports what a fresh monitor reports for it alone:
    exactly with the aero state ahead; with it behind, the 2-3 measurements that arrive before the
    first aero state after the jump are paired with the first pass's aero state of their stamp (the
    pairing cannot tell that it is old), which leaves the speed margins exact after the first
    update and the identified real part within 1e-3 1/s.
    """
    log, _ = ramp
    other = simulate(P_A, 12.0, ramp_profile(0.85 * V_A_EFF, 10 / 3.6, t0=1.0), seed=12)
    n = 12_000
    both, feed = _feed_passes([log, other], n, aero_lead)
    alone, _ = _feed_passes([other], n, aero_lead)
    assert feed.resets == 1
    second = both[len(both) - len(alone):]
    assert [ns for ns, _ in second] == [ns for ns, _ in alone]
    margins = [[r.margins['speed_margin'] for _, r in reps[1:]] for reps in (second, alone)]
    real = [
        np.array([r.eigenvalues['data_pair_real'] for _, r in reps]) for reps in (second, alone)
    ]
    assert np.isfinite(real[1]).sum() >= 15  # valid from 10 s on (2 s warm-up + 8 s window)
    if aero_lead > 0:
        assert margins[0] == margins[1]
        assert np.array_equal(real[0], real[1], equal_nan=True)
    else:
        assert margins[0] == pytest.approx(margins[1], rel=1e-12)
        assert np.allclose(real[0], real[1], atol=1e-3, equal_nan=True)


def test_gaps_in_the_data_give_the_same_updates_live_and_offline(ramp):
    """
    A realtime loop that stalls publishes no state for the steps it catches up on.

    After such a gap the live monitor updates once, not once per missed period, and
    run_offline (``maglev analyze log``) must do the same: gaps of 0.35 s (over three
    periods), 0.12 s and an edge-aligned one, in every arrival order of the first test.
    """
    log = ramp[0]
    keep = np.ones(len(log.t), dtype=bool)
    for a, b in ((3.02, 3.37), (6.55, 6.67), (9.0, 9.2)):
        keep &= ~((log.t > a) & (log.t < b))

    class Cut:
        pass

    cut = Cut()
    for name in ('t', 'gap_meas', 'current_meas', 'speed', 'wind_speed', 'lift', 'voltage',
                 'accel_meas'):
        setattr(cut, name, getattr(log, name)[keep])
    offline = monitor_offline(CONFIG, cut)
    stamps = [round(r.stamp * 1e9) for r in offline]
    # one update for the 0.35 s gap (3.1 s, due when the sample at 3.37 s comes), none at 3.2
    # and 3.3 s; the gap (9.0, 9.2) with samples on both edges: 9.0, 9.1 and 9.2 s all due
    assert 3_100_000_000 in stamps and 3_200_000_000 not in stamps
    assert 3_300_000_000 not in stamps and 3_400_000_000 in stamps
    assert {9_000_000_000, 9_100_000_000, 9_200_000_000} <= set(stamps)
    full = [round(r.stamp * 1e9) for r in ramp[1]]
    assert sorted(set(full) - set(stamps)) == [3_200_000_000, 3_300_000_000]
    for aero_offset, sensor_offset in ((0.0, 0.5), (0.5, 0.0), (15.0, 0.0)):
        live, _ = _deliver(cut, aero_offset, sensor_offset)
        assert len(live) in (len(offline), len(offline) - 1)
        for (ns, rep), ref in zip(live, offline):
            assert ns == round(ref.stamp * 1e9)
            assert rep.critical.level == ref.critical.level, f'at {ref.stamp:.1f} s'
            assert rep.critical.message == ref.critical.message
            assert rep.margins['speed_margin'] == pytest.approx(
                ref.margins['speed_margin'], rel=1e-12
            )
