"""
plant: the nonlinear EMS magnet (docs/model.md section 1) as an rclpy node; owns the clock.

Integrates :func:`maglev_ros.model.physics.rk4_step` (``plant_substeps`` RK4 sub-steps per control
step, limits of :class:`~maglev_ros.model.physics.PlantLimits`) from the commanded voltage and the
aerodynamic lift, starting at the equilibrium for the lift of ``t_0`` plus
``initial_gap_offset``.

Publishes ``/clock`` (lockstep: simulated time ``t_k``), ``/maglev/plant/state`` (JointState
``gap, gap_rate, current, gap_acceleration, voltage, lift``), ``/diagnostics`` (limits hit, stale
peers, loop statistics). Subscribes ``/maglev/aero/state`` and ``/maglev/controller/command``.

Clock modes (parameter ``clock_mode``):

* ``lockstep`` -- the handshake of :mod:`maglev_ros.io.topics`: step ``k`` is integrated only when
  the command stamped ``t_k`` has arrived; it applies ``u_{k-d}`` (``d = control_delay_steps``;
  before ``k = d`` the bias ``V0``). No wall-clock timer is involved, so the results do not
  depend on transport timing.
* ``realtime`` -- ticks at the absolute deadlines ``t0 + j T`` of a steady clock (sleep until
  ``spin_ahead`` before the deadline, then poll until it: no timer re-arming, no drift); each
  tick integrates the elapsed step(s) with the latest command received (a late tick catches up
  and counts each step without its own tick as a deadline miss), publishes the state, and
  measures the end-to-end delay from publishing sample ``k`` to applying the command that
  carries stamp ``t_k``. Garbage collection is kept out of the tick (off during the run, a
  young-generation pass in the slack after a tick). The summary says first whether real time
  was held (:func:`maglev_ros.testbed.run_summary.realtime_verdict`).

Both modes publish ``/maglev/plant/timing`` every ``topics.TIMING_PERIOD`` of stamps: the delay
(in steps) from each sample to the step its command acts in, as the loop really ran it -- the
monitor models that loop, not the configured one.

If a peer goes silent for ``handshake_timeout`` s (wall) the plant reports which one on
``/diagnostics`` and stderr, writes its summary and exits with status 3. At the end it writes
the run summary (``summary_path``, JSON; also one ``MAGLEV_SUMMARY {...}`` line on stdout),
optionally every step to ``state_log_path`` (.npz), and prints ``MAGLEV_PROGRESS {...}`` lines
on stdout about twice a second (the runner shows them).
"""

from __future__ import annotations

import gc
import json
import math
from pathlib import Path
import sys
import time

from maglev_ros import params
from maglev_ros.diagnostic_levels import ERROR, OK, WARN
from maglev_ros.io import cdr
from maglev_ros.io import topics as T
from maglev_ros.model import physics, sampled
from maglev_ros.ros import qos, ros_params
from maglev_ros.testbed import control, realtime, run_summary
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ._common import (
    diagnostic,
    foreign_publishers,
    make_dispatch_loop,
    missing_subscribers,
    PLANT_STATUS,
    RefusedInputs,
    RUN_COMPLETE_KEY,
    run_main,
    UNNAMED_NODE,
    wait_matched,
)

KEYS = tuple(params.PHYSICS_KEYS) + (
    'clock_mode',
    'duration',
    'handshake_timeout',
    'initial_gap_offset',
    'plant_substeps',
    'contact_gap',
    'stop_gap',
    'voltage_limit',
    'unipolar_current',
    'summary_path',
    'state_log_path',
    'wait_for_nodes',
    'spin_ahead',
    'process_layout',
    'observer_max_lag',
    'command_publishers',
    'aero_publishers',
    'measurement_publishers',
    'foreign_publisher_action',
)

EXIT_STALE = 3
CHAIN = (T.CLOCK, T.AERO_STATE, T.PLANT_STATE, T.SENSOR_MEASUREMENT, T.CONTROLLER_COMMAND)
PROGRESS_PERIOD = 0.5  # s wall
REALTIME_SERVICE_PERIOD = 2.0  # s wall between turns of the regular executor in realtime
DIAG_PERIOD = 1.0  # s wall
GRAPH_CHECK_PERIOD = 0.25  # s wall between checks for foreign publishers on the loop's topics
UNNAMED_WAIT = 1.0  # s wall a stopping plant waits for a foreign writer's node name
LIMIT_NAMES = (
    'rail_contact',
    'gap_stop',
    'voltage_saturated',
    'current_clamped',
    'lift_exceeds_weight',
)


class PlantNode(Node):
    """Thin rclpy wrapper around ``physics.rk4_step``; see the module docstring."""

    def __init__(self):
        super().__init__('plant')
        cfg = ros_params.declare(self, KEYS)
        self.cfg = cfg
        self.p = physics.MaglevParams.from_mapping(cfg)
        self.limits = physics.PlantLimits.from_mapping(cfg)
        self.rate = float(cfg['control_rate'])
        self.dt = 1.0 / self.rate
        self.delay = int(cfg['control_delay_steps'])
        self.substeps = int(cfg['plant_substeps'])
        self.mode = cfg['clock_mode']
        self.timeout = float(cfg['handshake_timeout'])
        self.n_steps = max(1, int(round(float(cfg['duration']) * self.rate)))
        self.nominal = float(cfg['nominal_gap'])
        self.c = physics._PlantConstants.of(
            self.p
        )  # plain floats for the per-step gap acceleration

        n = self.n_steps + 1
        self.log = np.full((n, 7), np.nan)  # t, gap, gap_rate, current, voltage, lift, speed
        self.cmd = np.full(n, np.nan)  # command voltage by step
        self.stamps = [T.stamp_of_step(k, self.rate) for k in range(n)]
        self.lift = {}  # step -> (speed, wind, lift), pruned as the run goes
        self.k = 0
        self.state = None  # (gap, rate, current) at t_k
        self.v_applied = float('nan')  # voltage applied over the step that ended at t_k
        self.v0 = float('nan')
        self.published = -1  # last step whose state was published
        self.logged = -1  # last step whose state is in self.log
        self.counts = dict.fromkeys(LIMIT_NAMES, 0)
        self.first_hit = {}
        self.done = False
        self.aborted = ''
        self.interrupted = False
        self.started_wall = None
        self.last_progress = time.monotonic()
        self.last_aero = self.last_progress
        self.last_print = 0.0
        self.last_diag = 0.0

        self.pub_clock = self.create_publisher(Clock, T.CLOCK, qos.CLOCK)
        self.pub_state = self.create_publisher(JointState, T.PLANT_STATE, qos.LOCKSTEP)
        self.pub_diag = self.create_publisher(
            type(diagnostic(0, '', OK, '', {})), T.DIAGNOSTICS, qos.DIAGNOSTICS
        )
        self.pub_timing = self.create_publisher(
            JointState, T.PLANT_TIMING, qos.qos_for_topic(T.PLANT_TIMING)
        )
        self.timing_out = cdr.JointStateLayout(T.PLANT_TIMING_FIELDS)
        self.timing_steps = max(1, int(round(T.TIMING_PERIOD * self.rate)))
        self.spin_ahead = float(cfg['spin_ahead'])
        # JointState and Clock as CDR bytes (maglev_ros.io.cdr): fixed layouts, checked on input
        self.sub_aero = self.create_subscription(
            JointState, T.AERO_STATE, self.on_aero, qos.LOCKSTEP, raw=True
        )
        self.sub_cmd = self.create_subscription(
            JointState,
            T.CONTROLLER_COMMAND,
            self.on_command_rt if self.mode == 'realtime' else self.on_command,
            qos.LOCKSTEP,
            raw=True,
        )
        if (
            self.mode == 'lockstep'
        ):  # the lift is taken with the command; waited for only when missing
            self.lazy_subscriptions = [(self.sub_aero, lambda: self.published < self.k)]
        # Lockstep: the monitor (an observer) must not fall further behind than observer_max_lag
        # of stamps. Its inputs queue in KEEP_LAST 5000 histories (5 s at 1 kHz); a loop that runs
        # faster than the monitor can follow (the composed loop on a loaded machine) would
        # overwrite what the monitor has not taken yet, and its estimates would silently differ
        # from the recording's. So the plant holds a step until the monitor's latest update is
        # recent enough (its outputs are stamped). Realtime: never (observers never delay the
        # loop).
        self.max_lag_ns = int(round(float(cfg['observer_max_lag']) * 1e9))
        self.watch_monitor = (
            self.mode == 'lockstep'
            and self.max_lag_ns > 0
            and 'monitor' in str(cfg['wait_for_nodes']).split(',')
        )
        self.monitor_ns = 0  # stamp of the monitor's latest update
        self.held_since = None  # wall time a step has been held for the monitor
        self.held_total = 0.0
        self.holds = 0
        # observers of the run (monitor, recorder, rerun bridge) that left the graph: reported
        # once each, and the loop goes on without them (docs/faults.md)
        self.run_observers = [
            n.strip()
            for n in str(cfg['wait_for_nodes']).split(',')
            if n.strip() in realtime.OBSERVER_NODES
        ]
        self.observers_gone: list[str] = []
        # who may publish on the loop's topics (docs/faults.md, "Intruders")
        own = self.get_fully_qualified_name()

        def names(key):
            return [n.strip() for n in str(cfg[key]).split(',') if n.strip()]

        self.allowed_publishers = {
            T.CLOCK: [own],
            T.PLANT_STATE: [own],
            T.AERO_STATE: names('aero_publishers'),
            T.SENSOR_MEASUREMENT: names('measurement_publishers'),
            T.CONTROLLER_COMMAND: names('command_publishers'),
        }
        self.stop_on_foreign = cfg['foreign_publisher_action'] == 'stop'
        self.foreign_seen: list[tuple[str, str]] = []
        self.last_graph_check = 0.0
        self.graph_turn = 0
        self.refused = RefusedInputs(self, self._report_refused)
        if self.watch_monitor:
            self.sub_monitor = self.create_subscription(
                JointState,
                T.MONITOR_MARGINS,
                self.on_monitor,
                qos.qos_for_topic(T.MONITOR_MARGINS),
                raw=True,
            )
            self.monitor_in = cdr.JointStateReader(('speed',))
        self.state_out = cdr.JointStateLayout(T.PLANT_STATE_FIELDS)
        self.aero_in = cdr.JointStateReader(T.AERO_STATE_FIELDS)
        self.cmd_in = cdr.JointStateReader(('voltage',))
        # realtime statistics
        self.rt_latest_cmd_step = -1
        self.rt_latest_cmd_v = float('nan')
        self.rt_pub_wall = np.full(n, np.nan)
        self.rt_arrival = np.full(
            n, np.nan
        )  # wall s from publishing sample k to its command arriving
        self.rt_applied = np.full(
            n, np.nan
        )  # wall s from publishing sample k to the command being applied
        self.rt_applied_steps = np.full(
            n, -1, dtype=np.int64
        )  # j - k: step it was applied in minus k
        self.rt_tick_wall = []
        self.rt_misses = 0
        self.rt_last_applied_step = -1
        self.rt_v = float('nan')
        self.rt_v_sample = -1  # sample whose command self.rt_v is (-1: the bias V0)
        self.rt_missed = np.zeros(n, dtype=bool)  # step integrated without its own tick
        self.rt_lateness = []  # s from each deadline to its tick
        self.gc_passes = 0
        # d_j: steps from the sample of the command acting during step j to j (-1: bias V0)
        self.delay_steps = np.full(n, -1, dtype=np.int64)
        self.timer = None
        self.process_policy = None  # set by run_main (what the OS applied)

    # -- inputs ---------------------------------------------------------------------------------
    def on_aero(self, data: bytes) -> None:
        taken = self.refused.read(self.aero_in, data, T.AERO_STATE)
        if taken is None:
            return
        ns, _, values = taken  # speed, wind_speed, lift
        k = int(round(ns * self.rate * 1e-9))
        self.lift[k] = values
        self.last_aero = time.monotonic()
        if self.mode == 'lockstep':
            # realtime: progress is the commands; the aero node, alive, would hide a dead
            # controller (seen: a killed controller went unnoticed, the magnet on the rail)
            self.last_progress = self.last_aero
        if (
            self.mode == 'lockstep'
            and k == self.k
            and self.published < k
            and not self.done
            and self.held_since is None
        ):
            self.publish_state()

    def read_command(self, data: bytes) -> tuple[int, float] | None:
        """``(stamp ns, voltage)`` of a command message, or None (refused: counted)."""
        taken = self.refused.read(self.cmd_in, data, T.CONTROLLER_COMMAND)
        if taken is None:
            return None
        ns, _, (voltage,) = taken
        return ns, voltage

    def on_command(self, data: bytes) -> None:
        cmd = self.read_command(data)
        if cmd is None:
            return
        ns, voltage = cmd
        k = self.k
        if self.done or ns != self.stamps[k] or self.published != k:
            return  # not the command this step waits for (duplicate or stray)
        self.cmd[k] = voltage
        self.last_progress = time.monotonic()
        self.delay_steps[k] = self.delay if k >= self.delay else -1
        self.advance(self.cmd[k - self.delay] if k >= self.delay else self.v0)
        if self.k % self.timing_steps == 0:
            self.publish_timing()
        if self.k >= self.n_steps:
            self.finish()
            return
        if self.watch_monitor and self.stamps[self.k] - self.monitor_ns > self.max_lag_ns:
            self.held_since = time.monotonic()  # on_monitor goes on when the monitor has caught up
            self.holds += 1
            return
        self.next_step()

    def next_step(self) -> None:
        """Lockstep: publish state k (if its lift is there) and the clock of step k."""
        if (
            self.k in self.lift
        ):  # the state first: it is on the critical path, /clock (5+ readers) is not
            self.publish_state()
        self.publish_clock()

    def on_monitor(self, data: bytes) -> None:
        try:
            ns, _, _ = self.monitor_in.read(data)
        except cdr.CdrError:
            return
        self.monitor_ns = max(self.monitor_ns, ns)
        if self.held_since is not None and not self.done:
            if self.stamps[self.k] - self.monitor_ns <= self.max_lag_ns:
                self.end_hold()

    def end_hold(self) -> None:
        """End a step held for the monitor (counted in held_total) and take the step."""
        now = time.monotonic()
        self.held_total += now - self.held_since
        self.held_since = None
        self.last_progress = now
        self.next_step()

    def release_monitor_hold(self) -> None:
        """Stop waiting for the monitor: it has not caught up within handshake_timeout (WARN)."""
        lag = (self.stamps[self.k] - self.monitor_ns) * 1e-9
        msg = (
            f'monitor {lag:.1f} s of stamps behind and not catching up within {self.timeout:g} s: '
            'no longer waiting for it (its estimates may miss samples)'
        )
        self.get_logger().warning(msg)
        self.pub_diag.publish(
            diagnostic(
                self.stamps[self.k],
                'maglev/plant/peers',
                WARN,
                msg,
                {'step': self.k, 'monitor_lag_s': f'{lag:.3f}'},
            )
        )
        self.watch_monitor = False
        self.end_hold()

    def on_command_rt(self, data: bytes) -> None:
        cmd = self.read_command(data)
        if cmd is None:
            return
        ns, voltage = cmd
        k = int(round(ns * self.rate * 1e-9))
        now = time.perf_counter()
        if 0 <= k <= self.n_steps:
            if math.isnan(self.rt_arrival[k]):
                self.rt_arrival[k] = now - self.rt_pub_wall[k]
            self.cmd[k] = voltage
        if k >= self.rt_latest_cmd_step:
            self.rt_latest_cmd_step = k
            self.rt_latest_cmd_v = voltage
        self.last_progress = time.monotonic()

    # -- the step ------------------------------------------------------------------------------
    def start_state(self, lift: float) -> None:
        # at rest at delta0 + offset with the current that carries the load there
        self.state, self.v0, exists = physics.plant_start(
            self.p, lift, float(self.cfg['initial_gap_offset'])
        )
        if not exists:
            self.hit('lift_exceeds_weight')

    def publish_clock(self) -> None:
        self.pub_clock.publish(cdr.encode_clock(self.stamps[self.k]))

    def publish_state(self) -> None:
        k = self.k
        speed, _, lift = self.lift[k]
        if self.state is None:
            self.start_state(lift)
        gap, rate, current = self.state
        c = self.c
        acc = c.gap_acceleration(gap, current, lift)
        if c.mass * c.gravity + lift <= 0.0:
            self.hit('lift_exceeds_weight')
        v = self.v_applied if k > 0 else self.v0
        self.pub_state.publish(
            self.state_out.encode(self.stamps[k], (gap, rate, current, acc, v, lift))
        )
        if self.mode == 'realtime':
            self.rt_pub_wall[k] = time.perf_counter()
        self.published = k
        self.log_row(k, gap, rate, current, v, lift, speed)
        self.lift.pop(k - 2, None)

    def log_row(self, k, gap, rate, current, v, lift, speed) -> None:
        row = self.log[k]
        row[0] = k * self.dt
        row[1] = gap
        row[2] = rate
        row[3] = current
        row[4] = v
        row[5] = lift
        row[6] = speed
        self.logged = k

    def log_skipped(self) -> None:
        """Realtime catch-up: log a step that is integrated without being published."""
        speed, _, lift = self.lift[self.k]
        gap, rate, current = self.state
        self.log_row(self.k, gap, rate, current, self.v_applied, lift, speed)

    def advance(self, voltage: float) -> None:
        """Integrate ``[t_k, t_{k+1})``, ``voltage`` and the lift of ``t_k`` held; ``k += 1``."""
        lift = self.lift[self.k][2]
        self.state, flags = physics.rk4_step(
            self.p, self.limits, self.state, voltage, lift, self.dt, self.substeps
        )
        lim = self.limits.voltage_limit
        self.v_applied = max(-lim, min(lim, voltage))
        if (
            flags.rail_contact
            or flags.gap_stop
            or flags.voltage_saturated
            or flags.current_clamped
        ):
            for name, hit in zip(LIMIT_NAMES, flags):
                if hit:
                    self.hit(name)
        self.k += 1

    def hit(self, name: str) -> None:
        self.counts[name] += 1
        if name not in self.first_hit:
            self.first_hit[name] = self.k
            level = WARN if name in ('voltage_saturated', 'current_clamped') else ERROR
            self.pub_diag.publish(
                diagnostic(
                    self.stamps[min(self.k, self.n_steps)],
                    'maglev/plant/limits',
                    level,
                    f'limit hit: {name} at step {self.k} (t = {self.k * self.dt:.3f} s)',
                    {'limit': name, 'step': self.k},
                )
            )

    # -- realtime -------------------------------------------------------------------------------
    def run_realtime(self, loop) -> None:
        """
        Tick at the absolute deadlines ``t0 + j T`` until the run is done.

        Before a deadline the loop waits for messages (commands) until ``spin_ahead`` before it,
        then polls without blocking until the deadline (a wait's wake-up comes late by tens to
        hundreds of microseconds); the tick runs at once after. Housekeeping (progress, the
        1 Hz diagnostics, parameter services, a young-generation garbage pass) runs in the slack
        after a tick, never in the poll window.
        """
        self.rt_t0 = time.perf_counter()
        self.publish_clock()
        gc.disable()  # collections run in the slack after a tick (see below), not in the tick
        try:
            _, deadline = realtime.next_deadline(self.rt_t0, self.dt, time.perf_counter())
            housekept = time.monotonic()
            while not self.done and not self.aborted:
                while True:
                    left = deadline - time.perf_counter()
                    if left <= 0.0:
                        break
                    loop.spin_once(
                        max(0.0, left - self.spin_ahead) if left > self.spin_ahead else 0.0,
                        service=False,
                    )
                now = time.perf_counter()
                self.rt_lateness.append(now - deadline)
                # the tick reached: the deadline waited for, or a later one if woken that late
                self.on_tick(now, realtime.next_deadline(self.rt_t0, self.dt, now)[0] - 1)
                # the next deadline still ahead (a tick that overran skips those it has caught up)
                _, deadline = realtime.next_deadline(self.rt_t0, self.dt, time.perf_counter())
                slack = deadline - time.perf_counter()
                overdue = time.monotonic() - housekept > 1.0  # no slack for a second: do it anyway
                if slack > 0.5 * self.dt or overdue:
                    if gc.get_count()[0] > 500 and not overdue:
                        gc.collect(0)
                        self.gc_passes += 1
                        continue
                    housekept = time.monotonic()
                    ok = self.housekeeping(loop)
                    if ok is None:
                        break
                    if ok:
                        loop.serve()
        finally:
            gc.enable()

    def on_tick(self, now: float, target: int) -> None:
        """
        Tick ``j = target``.

        Integrate ``[t_{j-1}, t_j)`` with the voltage chosen at ``t_{j-1}``, publish state ``j``,
        choose the voltage for ``[t_j, t_{j+1})`` from the commands received by now.
        """
        self.rt_tick_wall.append(now)
        if self.done:
            return
        target = min(self.n_steps, target)
        if self.published < self.k:  # waiting for the first lift
            if self.k in self.lift:
                self.publish_state()
                self.rt_v = self.select_command(now)
            return
        while self.k < target:
            if self.k + 1 < target:
                self.rt_misses += 1
                self.rt_missed[self.k] = True
            if self.logged < self.k:
                self.log_skipped()
            self.delay_steps[self.k] = self.k - self.rt_v_sample if self.rt_v_sample >= 0 else -1
            self.advance(self.rt_v)
            for s in [s for s in self.lift if s < self.k - 2]:
                del self.lift[s]
            if self.k % self.timing_steps == 0:
                self.publish_timing()
            if self.k >= self.n_steps:
                self.finish()
                return
            if self.k not in self.lift:  # lift: the latest known at or before k
                known = [s for s in self.lift if s <= self.k]
                self.lift[self.k] = self.lift[max(known)] if known else (0.0, 0.0, 0.0)
            self.publish_clock()
            if self.k == target:
                self.publish_state()
            self.rt_v = self.select_command(now)

    def select_command(self, now: float) -> float:
        """Voltage for ``[t_k, t_{k+1})``: the newest command from a sample ``<= k - 1 - d``."""
        k_cmd = min(self.rt_latest_cmd_step, self.k - 1 - self.delay)
        if k_cmd < 0:
            self.rt_v_sample = -1
            return self.v0
        v = self.rt_latest_cmd_v if k_cmd == self.rt_latest_cmd_step else self.cmd[k_cmd]
        if math.isnan(v):  # that sample's command never came: the newest one that did
            v = self.rt_latest_cmd_v
            k_cmd = self.rt_latest_cmd_step
        self.rt_v_sample = k_cmd
        if k_cmd > self.rt_last_applied_step:
            self.rt_applied[k_cmd] = now - self.rt_pub_wall[k_cmd]
            self.rt_applied_steps[k_cmd] = self.k - k_cmd  # the sampled-data convention's d
            self.rt_last_applied_step = k_cmd
        return v

    def publish_timing(self) -> None:
        """Publish how the loop ran in the last ``timing_steps`` steps (PLANT_TIMING_FIELDS)."""
        k = self.k
        lo = max(0, k - self.timing_steps)
        d = self.delay_steps[lo:k]
        d = d[d >= 0]
        mean = float(d.mean()) if d.size else float(self.delay)
        worst = float(d.max()) if d.size else float(self.delay)
        misses = float(np.count_nonzero(self.rt_missed[lo:k]))
        late = self.rt_lateness[-self.timing_steps:] if self.mode == 'realtime' else ()
        lateness = max(0.0, max(late)) if len(late) else 0.0
        self.pub_timing.publish(
            self.timing_out.encode(self.stamps[k], (mean, worst, misses, lateness))
        )

    # -- supervision ----------------------------------------------------------------------------
    def missing_peer(self) -> str:
        """Which peer the loop is waiting for, and whether its node is still in the graph."""
        if self.published < self.k or self.state is None:
            peer, what = 'aero', f'no aero state for step {self.k}'
        else:
            peer, what = 'controller', f'no controller command for step {self.k}'
        present = set(self.get_node_names())
        gone = [n for n in ('aero', 'sensor', 'controller') if n not in present]
        if gone:
            return (
                f"{what}; node(s) {', '.join(gone)} gone from the graph "
                f'(stale for > {self.timeout:g} s)'
            )
        return f'{what} within {self.timeout:g} s ({peer} or an upstream node is stale)'

    def unsubscribed(self, run_nodes) -> list[str]:
        """
        Return ``'topic: node'`` for each subscription a loop node's first message waits for.

        Every loop node blocks before its first message until the subscriptions of
        :func:`topics.required_subscribers` are matched (``wait_matched``). An observer creates
        its subscriptions after its own start-up (the monitor's model set-up), which can end
        seconds after its node appears; in realtime the deadlines run from the first tick, and
        the aero node blocked in its first tick for 2.0 s in 5 of 20 runs (2,000 deadlines
        missed at the start). So the plant starts only once every such subscription is known.
        """
        return [
            f'{topic}: {name}'
            for topic in CHAIN
            for name in sorted(missing_subscribers(self, topic, run_nodes))
        ]

    def wait_for_peers(self, executor) -> bool:
        """Wait until the nodes of ``wait_for_nodes`` are up and every topic is matched."""
        wanted = [n.strip() for n in str(self.cfg['wait_for_nodes']).split(',') if n.strip()]
        deadline = time.monotonic() + max(30.0, 10 * self.timeout)
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            names = set(self.get_node_names())
            if (
                all(w in names for w in wanted)
                and self.pub_state.get_subscription_count() > 0
                and self.pub_clock.get_subscription_count() > 0
                and self.sub_aero.get_publisher_count() > 0
                and self.sub_cmd.get_publisher_count() > 0
                and all(
                    self.count_publishers(t) > 0 and self.count_subscribers(t) > 0 for t in CHAIN
                )
                and not self.unsubscribed(wanted)
            ):
                # let the remaining endpoints (recorder, monitor, TimeSources) finish matching
                t_grace = time.monotonic() + 0.5
                while time.monotonic() < t_grace:
                    executor.spin_once(timeout_sec=0.05)
                wait_matched(self, self.pub_clock, T.CLOCK, self.cfg['wait_for_nodes'])
                wait_matched(self, self.pub_state, T.PLANT_STATE, self.cfg['wait_for_nodes'])
                stop = self.check_foreign()  # before step 0: nothing has been steered yet
                if stop:
                    self.aborted = stop
                    return False
                return True
        missing = [w for w in wanted if w not in set(self.get_node_names())]
        missing = missing or self.unsubscribed(wanted)
        self.aborted = (
            f'peers not up within {max(30.0, 10 * self.timeout):g} s: '
            f"{', '.join(missing) or 'topics unmatched'}"
        )
        return False

    def spin(self, executor, nodes=None) -> int:
        """
        Run the plant's own loop.

        ``nodes``: every node of this process (``process_layout = composed``), dispatched by the
        same loop (LeanLoop, or the standard executor: make_dispatch_loop).
        """
        # realtime: the regular executor's turn (parameter services; 0.3-1.6 ms with four nodes)
        # is longer than the slack after a tick, so each one could cost a deadline: every 2 s
        period = REALTIME_SERVICE_PERIOD if self.mode == 'realtime' else 0.25
        loop = make_dispatch_loop(
            nodes if nodes is not None else self, executor, service_period=period
        )
        if not self.wait_for_peers(loop):
            return self.abort(loop)
        self.started_wall = time.perf_counter()
        self.last_progress = self.last_aero = time.monotonic()
        if self.mode == 'lockstep':
            self.publish_clock()
            while not self.done:
                loop.spin_once(timeout_sec=0.1)
                if self.housekeeping(loop) is None:
                    return self.abort(loop)
        else:
            self.run_realtime(loop)
            if self.aborted and not self.interrupted:
                return self.abort(loop)
        for _ in range(5):  # flush the last diagnostics
            loop.spin_once(timeout_sec=0.01)
        return 0

    def housekeeping(self, loop) -> bool | None:
        """
        Progress lines, 1 Hz diagnostics, stale-peer check; None when a peer is stale.

        Returns True when the regular executor may be served now (realtime: in the slack).
        """
        now = time.monotonic()
        if now - self.last_print > PROGRESS_PERIOD:
            self.last_print = now
            self.progress()
            return False
        if now - self.last_diag > DIAG_PERIOD and not self.done:  # done: the end is announced
            self.last_diag = now
            self.publish_diagnostics()
            self.check_observers()
            return False
        if now - self.last_graph_check > GRAPH_CHECK_PERIOD / len(CHAIN) and not self.done:
            # one topic per turn (a graph query is ~30 us: realtime runs this in a tick's
            # slack), every topic each GRAPH_CHECK_PERIOD
            self.graph_turn = (self.graph_turn + 1) % len(CHAIN)
            stop = self.check_foreign([CHAIN[self.graph_turn]])
            if stop:
                self.aborted = stop
                return None
        if self.held_since is not None and now - self.held_since > self.timeout:
            self.release_monitor_hold()
            return False
        # step 0 gets extra time: each node waits for its first publisher's matches then
        limit = self.timeout if self.k > 0 else self.timeout + 10.0
        if not self.done and now - self.last_progress > limit:
            self.aborted = self.missing_peer()
            return None
        if self.mode == 'realtime' and not self.done and now - self.last_aero > limit:
            self.aborted = (
                f'no aero state for {now - self.last_aero:.1f} s (> {self.timeout:g} s): aero '
                'stale'
            )
            return None
        return loop.service_due

    def _report_refused(self, message: str, counts: dict) -> None:
        k = min(max(self.published, 0), self.n_steps)
        values = {'step': k, **{f'refused {t}': n for t, n in counts.items()}}
        self.pub_diag.publish(
            diagnostic(self.stamps[k], 'maglev/plant/inputs', ERROR, message, values)
        )

    def check_foreign(self, topics: list[str] | None = None) -> str | None:
        """
        Report publishers of the loop's topics that are not the graph's; the reason to stop.

        Each new ``(topic, node)`` is one ERROR (``maglev/plant/peers``) naming both. rclpy gives
        no publisher identity per message, so a foreign command with the right stamp cannot be
        told from the controller's: with ``foreign_publisher_action = stop`` (the default) the
        run stops (before step 0 when the publisher is there at the start), so that no result
        comes from a loop that something else was steering; with ``report`` it goes on.
        """
        self.last_graph_check = time.monotonic()
        if topics is None:
            topics = list(self.allowed_publishers)
        allowed = {t: self.allowed_publishers[t] for t in topics}
        found = foreign_publishers(self, allowed)
        new = [f for f in found if f not in self.foreign_seen]
        if not new:
            return None
        # DDS announces a writer before ROS says which node it belongs to: the run is about to
        # stop, so wait (bounded; the loop is not stepping meanwhile) for the name to report
        deadline = time.monotonic() + UNNAMED_WAIT
        while (
            self.stop_on_foreign
            and any(n == UNNAMED_NODE for _, n in new)
            and time.monotonic() < deadline
        ):
            time.sleep(0.02)
            new = [f for f in foreign_publishers(self, allowed) if f not in self.foreign_seen]
        self.foreign_seen += new
        k = min(max(self.published, 0), self.n_steps)
        what = '; '.join(f"'{node}' on {topic}" for topic, node in new)
        action = 'stopping the run' if self.stop_on_foreign else 'going on (report only)'
        msg = (
            f'foreign publisher(s) on loop topics at step {k}: {what} (not among the allowed '
            f'publishers: its messages cannot be told from those of the loop); {action}'
        )
        self.get_logger().error(msg)
        self.pub_diag.publish(
            diagnostic(self.stamps[k], 'maglev/plant/peers', ERROR, msg, {'step': k})
        )
        return msg if self.stop_on_foreign else None

    def check_observers(self) -> None:
        """
        ERROR once for each observer of the run that has left the graph; the loop goes on.

        An observer never stops the loop, not even by dying: its outputs can be rebuilt from the
        recording (the monitor's exactly, ``maglev analyze log``). A node that exits or is
        stopped leaves the graph at once; one killed with SIGKILL when DDS's participant lease
        runs out (Fast DDS: 20 s). A lockstep plant holding a step for a monitor that is gone
        stops waiting for it.
        """
        if not self.run_observers:
            return
        present = set(self.get_node_names())
        for name in self.run_observers:
            if name in present or name in self.observers_gone:
                continue
            self.observers_gone.append(name)
            k = min(max(self.published, 0), self.n_steps)
            msg = (
                f"observer '{name}' has left the graph at step {k} (stopped or dead); the loop "
                'goes on without it'
            )
            self.get_logger().error(msg)
            self.pub_diag.publish(
                diagnostic(self.stamps[k], 'maglev/plant/peers', ERROR, msg, {'step': k})
            )
            if name == 'monitor' and self.watch_monitor:
                self.watch_monitor = False
                if self.held_since is not None and not self.done:
                    self.end_hold()

    def abort(self, executor) -> int:
        msg = f'plant: stopping the run: {self.aborted}'
        print(msg, file=sys.stderr, flush=True)
        self.get_logger().error(self.aborted)
        self.pub_diag.publish(
            diagnostic(
                self.stamps[min(self.k, self.n_steps)],
                'maglev/plant/peers',
                ERROR,
                self.aborted,
                {'step': self.k},
            )
        )
        executor.spin_once(timeout_sec=0.05)
        self.finish()
        return EXIT_STALE

    def on_interrupt(self) -> int:
        if not self.done:
            self.interrupted = True
            self.finish()
        return 0

    # -- reporting ------------------------------------------------------------------------------
    def progress(self) -> None:
        k = self.logged
        if k < 0:
            return
        row = self.log[k]
        print(
            'MAGLEV_PROGRESS '
            + json.dumps(
                {'t': row[0], 'step': k, 'steps': self.n_steps, 'gap': row[1], 'speed': row[6]}
            ),
            flush=True,
        )

    def publish_diagnostics(self, run_complete: bool = False) -> None:
        k = max(self.published, 0)
        bad = [n for n in ('rail_contact', 'gap_stop', 'lift_exceeds_weight') if self.counts[n]]
        level = (
            ERROR
            if bad
            else (
                WARN if self.counts['voltage_saturated'] or self.counts['current_clamped'] else OK
            )
        )
        values = {'step': k, 'sim_time_s': f'{k * self.dt:.3f}', 'clock_mode': self.mode}
        values.update({f'{n}_steps': c for n, c in self.counts.items()})
        if self.mode == 'realtime':
            values['deadline_misses'] = self.rt_misses
        message = 'limits hit: ' + ', '.join(bad) if bad else 'running'
        if run_complete:
            values[RUN_COMPLETE_KEY] = 'true'
            message = f'run complete: {self.n_steps} steps' + (f'; {message}' if bad else '')
        self.pub_diag.publish(diagnostic(self.stamps[k], PLANT_STATUS, level, message, values))

    def summary(self) -> dict:
        wall = time.perf_counter() - self.started_wall if self.started_wall is not None else 0.0
        n = self.logged + 1
        log = self.log[: max(n, 0)]
        s = {
            'clock_mode': self.mode,
            'control_rate': self.rate,
            'control_delay_steps': self.delay,
            'steps': int(self.k),
            'planned_steps': self.n_steps,
            'sim_time': self.k * self.dt,
            'wall_time': wall,
            'real_time_factor': (self.k * self.dt / wall) if wall > 0 else None,
            'steps_per_second': (self.k / wall) if wall > 0 else None,
            'completed': self.k >= self.n_steps and not self.aborted,
            'aborted': self.aborted or None,
            'interrupted': self.interrupted,
            'limits': dict(self.counts),
            'limits_first_step': dict(self.first_hit),
            'held_for_monitor': {'steps': self.holds, 'wall_time': self.held_total},
            'refused_inputs': dict(self.refused.counts),
            'foreign_publishers': [{'topic': t, 'node': n} for t, n in self.foreign_seen],
            'observers_gone': list(self.observers_gone),
            'nominal_gap': self.nominal,
        }
        if n >= 2:
            s.update(run_summary.verdict(log[:, 0], log[:, 1], self.nominal, self.counts))
            s['final_speed_kmh'] = float(log[-1, 6]) * 3.6
        if self.mode == 'realtime':
            s['realtime'] = self.realtime_stats()
        return s

    def realtime_stats(self) -> dict:
        ticks = (
            np.diff(np.asarray(self.rt_tick_wall)) if len(self.rt_tick_wall) > 2 else np.zeros(0)
        )
        jit = np.abs(ticks - self.dt)
        applied = self.rt_applied[np.isfinite(self.rt_applied)]
        arrival = self.rt_arrival[np.isfinite(self.rt_arrival)]
        d_steps = self.rt_applied_steps[self.rt_applied_steps >= 0]

        def pct(a, q):
            return float(np.percentile(a, q)) if a.size else None

        out = {
            'ticks': int(len(self.rt_tick_wall)),
            'deadline_misses': int(self.rt_misses),
            'jitter_p50_s': pct(jit, 50),
            'jitter_p99_s': pct(jit, 99),
            'jitter_max_s': float(jit.max()) if jit.size else None,
            'command_arrival_p50_s': pct(arrival, 50),
            'command_arrival_p99_s': pct(arrival, 99),
            'end_to_end_delay_p50_s': pct(applied, 50),
            'end_to_end_delay_p99_s': pct(applied, 99),
            'end_to_end_delay_mean_s': float(applied.mean()) if applied.size else None,
            'commands_applied': int(applied.size),
        }
        if d_steps.size:
            out['delay_steps_median'] = int(np.median(d_steps))
            out['delay_steps_histogram'] = {
                str(int(v)): int(c) for v, c in zip(*np.unique(d_steps, return_counts=True))
            }
        lateness = np.asarray(self.rt_lateness)
        out['tick_lateness_p50_s'] = pct(lateness, 50)
        out['tick_lateness_p99_s'] = pct(lateness, 99)
        out['tick_lateness_max_s'] = float(lateness.max()) if lateness.size else None
        out['gc_passes'] = self.gc_passes
        worst = np.argsort(-lateness)[:5] if lateness.size else []
        out['latest_ticks'] = [{'tick': int(i), 'lateness_s': float(lateness[i])} for i in worst]
        steps = int(self.k)
        loop = run_summary.realtime_verdict(
            steps, self.rt_misses, self.delay_steps[:steps], 1 + self.delay
        )
        out.update(loop)
        if loop['delay_steps_mean'] is not None:
            # the loop that ran: the sampled-data model with the measured mean delay (at most
            # MAX_MODELLED_DELAY_STEPS: beyond it the critical speed found is an upper bound)
            modelled = min(loop['delay_steps_mean'], control.MAX_MODELLED_DELAY_STEPS)
            out['modelled_delay_steps'] = modelled
            model = control.LoopModel.with_delay(modelled / self.rate, self.rate)
            crit = model.critical_speeds(self.p)
            out['critical_speed_A_kmh'] = crit.A.speed_kmh
            out['critical_speed_B_kmh'] = crit.B.speed_kmh
            designed = sampled.sampled_critical_speeds(self.p, self.rate, 1 + self.delay)
            out['designed_critical_speed_A_kmh'] = designed.A.speed_kmh
        policy = getattr(self, 'process_policy', None)
        if policy is not None:
            out['process_policy'] = policy.as_dict()
        return out

    def finish(self) -> None:
        if self.done:
            return
        self.done = True
        completed = self.k >= self.n_steps and not self.aborted and not self.interrupted
        if completed:
            # the end is announced before the summary work: the controller and the monitor
            # would otherwise read the silence that follows as stale inputs (an ERROR at the end
            # of every healthy recording)
            self.publish_diagnostics(run_complete=True)
        if self.mode == 'realtime':
            # the run is over: the analysis and the shutdown run with the normal scheduler (the
            # middleware's teardown has waits that a SCHED_FIFO thread can starve)
            realtime.drop_priority()
        if self.timer is not None:
            self.timer.cancel()
        s = self.summary()
        text = json.dumps(s, default=float)
        print('MAGLEV_SUMMARY ' + text, flush=True)
        path = self.cfg['summary_path']
        if path:
            Path(path).write_text(json.dumps(s, indent=2, default=float) + '\n')
        path = self.cfg['state_log_path']
        if path:
            n = self.logged + 1
            log = self.log[:n]
            np.savez(
                path,
                t=log[:, 0],
                gap=log[:, 1],
                gap_rate=log[:, 2],
                current=log[:, 3],
                voltage=log[:, 4],
                lift=log[:, 5],
                speed=log[:, 6],
                command=self.cmd[:n],
                control_rate=self.rate,
            )
        if not completed:  # a completed run's last status is the announcement above
            try:
                self.publish_diagnostics()
            except Exception:  # context already shut down (interrupt)
                pass


def main(args=None) -> int:
    """Entry point: ``plant --ros-args --params-file F -p use_sim_time:=true``."""
    return run_main(PlantNode, args, spin=lambda node, ex: node.spin(ex))


if __name__ == '__main__':
    sys.exit(main())
