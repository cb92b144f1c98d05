"""
Process orchestration of a testbed run (no rclpy import): ``maglev run`` is a thin CLI over this.

Every node is its own OS process (``python -m maglev_ros.ros.nodes.<name>_node --ros-args
--params-file F -p use_sim_time:=...``), in its own process group, on real DDS. The transport is
shared memory only (``FASTDDS_BUILTIN_TRANSPORTS=SHM``) unless the user has set
``FASTDDS_BUILTIN_TRANSPORTS`` (e.g. ``DEFAULT`` or ``UDPv4`` to let other machines see the graph).

Life of a run:

1. :func:`plan` validates the config, the scenario and every ``--set`` *before* any process starts
   (:class:`~maglev_ros.params.ConfigError`, exit status 2) and writes the merged parameters to one
   ROS parameter file (the same file ``launch/testbed.launch.py`` takes).
2. :class:`Runner` starts the recorder and monitor (if asked for), the controller, sensor and aero,
   and the plant last; the plant waits until the others are in the graph, then steps.
3. The plant's ``MAGLEV_PROGRESS`` lines are shown on stderr (simulated time, speed, gap); its
   ``MAGLEV_SUMMARY`` line is the run's result.
4. When the plant exits, the others get SIGINT (then SIGTERM, then SIGKILL, each after a grace
   period); on Ctrl-C / SIGTERM the runner does the same to all. A node that dies during the run
   is reported at once; the plant notices the silence within ``handshake_timeout`` and reports it
   too; then everything is stopped and the exit status is 3. Nothing is left running.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Iterable

from maglev_ros import params
from maglev_ros.params import ConfigError
from maglev_ros.testbed.realtime import role_of

__all__ = [
    'CORE_NODES',
    'OPTIONAL_NODES',
    'RunPlan',
    'plan',
    'node_command',
    'node_names',
    'ros_env',
    'Runner',
    'format_summary',
    'EXIT_OK',
    'EXIT_NODE_FAILED',
    'EXIT_INTERRUPTED',
]

CORE_NODES = ('controller', 'sensor', 'aero', 'plant')
"""The loop's nodes in start order (the plant last: it owns the clock and waits for the rest)."""

OPTIONAL_NODES = ('recorder', 'monitor', 'rerun_bridge')

COMPOSED_PROCESS = 'loop'
"""Name of the one process of the four loop nodes with ``process_layout = composed``."""

EXIT_OK, EXIT_NODE_FAILED, EXIT_INTERRUPTED = 0, 3, 130
STOP_GRACE = (5.0, 3.0)  # s after SIGINT, then after SIGTERM, before SIGKILL
NODES_DIR = Path(__file__).resolve().parent / 'ros' / 'nodes'


def node_available(name: str) -> bool:
    """Whether ``maglev_ros/ros/nodes/<name>_node.py`` exists (optional nodes land separately)."""
    return (NODES_DIR / f'{name}_node.py').is_file()


@dataclass
class RunPlan:
    """
    Everything a run needs, validated.

    Attributes
    ----------
    config : dict
        Merged, validated parameters (schema names).
    nodes : list of str
        Node names in start order.
    params_file : Path
        The ROS parameter file every node gets.
    record : Path or None
        MCAP output of the recorder.
    use_sim_time : bool
        True in lockstep.

    """

    config: dict[str, Any]
    nodes: list[str]
    params_file: Path
    workdir: Path
    record: Path | None = None
    summary_json: Path | None = None
    domain_id: int | None = None
    scenario: str = ''
    extra_args: dict[str, list[str]] = field(default_factory=dict)

    @property
    def use_sim_time(self) -> bool:
        return self.config['clock_mode'] == 'lockstep'

    @property
    def processes(self) -> list[tuple[str, list[str]]]:
        """
        ``(process name, its nodes)`` in start order.

        ``per_node``: one process per node, named after it. ``composed``: the observers as
        before, and one process ``loop`` holding controller, sensor, aero and plant.
        """
        if self.config.get('process_layout') != 'composed':
            return [(n, [n]) for n in self.nodes]
        observers = [(n, [n]) for n in self.nodes if n not in CORE_NODES]
        return observers + [(COMPOSED_PROCESS, [n for n in self.nodes if n in CORE_NODES])]


def plan(
    config: str | None = None,
    scenario: str | None = None,
    sets: Iterable[str] = (),
    duration: float | None = None,
    mode: str | None = None,
    record: str | None = None,
    summary_json: str | None = None,
    domain_id: int | None = None,
    monitor: bool | None = None,
    workdir: str | os.PathLike | None = None,
    view: str | None = None,
) -> RunPlan:
    """
    Validate the inputs and write the run's parameter file; no process is started.

    ``view``: None (no rerun view), ``'spawn'`` (spawn a viewer), ``'connect'`` or a
    ``rerun+http://`` URL (connect to a running viewer), or a path ending in ``.rrd`` (save).

    Raises
    ------
    ConfigError
        Any bad file, key or value (one line naming key, value and the allowed range).

    """
    overrides = list(sets)
    if duration is not None:
        overrides.append(f'duration={duration}')
    if mode is not None:
        overrides.append(f'clock_mode={mode}')
    cfg = params.load_config(config, scenario, overrides)
    params.dispatch_mode()  # MAGLEV_DISPATCH, inherited by every node process
    if domain_id is not None and not (0 <= int(domain_id) <= 232):
        raise ConfigError(
            f"invalid value for '--domain-id': {domain_id!r}; allowed: an integer 0..232"
        )
    if cfg['speed_profile'] == 'csv':
        path = Path(cfg['speed_csv'])
        if not cfg['speed_csv'] or not path.is_file():
            raise ConfigError(
                f"invalid value for 'speed_csv': {cfg['speed_csv']!r}; allowed: an existing CSV "
                'file of time_s,speed_kmh rows (speed_profile=csv)'
            )
        try:
            from maglev_ros.testbed.aero import load_speed_csv

            load_speed_csv(path)
        except ValueError as exc:
            raise ConfigError(f"invalid value for 'speed_csv': {str(path)!r}; {exc}") from None
    if record is not None:
        rec = Path(record)
        if rec.suffix != '.mcap':
            raise ConfigError(
                f"invalid value for '--record': {record!r}; allowed: a path ending in .mcap"
            )
        if not rec.resolve().parent.is_dir():
            raise ConfigError(
                f"invalid value for '--record': {record!r}; allowed: a file in an existing "
                'directory'
            )
    use_monitor = node_available('monitor') if monitor is None else bool(monitor)
    if use_monitor and not node_available('monitor'):
        raise ConfigError("invalid option '--monitor': the monitor node is not installed")
    if record is not None and not node_available('recorder'):
        raise ConfigError("invalid option '--record': the recorder node is not installed")
    view_args = _view_args(view)
    nodes = (
        (['recorder'] if record is not None else [])
        + (['monitor'] if use_monitor else [])
        + (['rerun_bridge'] if view_args else [])
        + list(CORE_NODES)
    )
    wait_for = [n for n in nodes if n != 'plant']
    cfg['wait_for_nodes'] = ','.join(wait_for)
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix='maglev_run_'))
    work.mkdir(parents=True, exist_ok=True)
    if not cfg['summary_path']:
        cfg['summary_path'] = str(work / 'summary.json')
    params_file = work / 'params.yaml'
    params_file.write_text(
        '# written by maglev run: merged, validated parameters of this run\n'
        + params.dump_ros_yaml(cfg)
    )
    extra: dict[str, list[str]] = {}
    if record is not None:
        extra['recorder'] = [
            '-p',
            f'output_path:={Path(record).resolve()}',
            '-p',
            f'params_file:={params_file}',
            '-p',
            f"seed:={cfg['seed']}",
        ] + (['-p', f'scenario:={scenario}'] if scenario else [])
    if view_args:
        extra['rerun_bridge'] = view_args
    return RunPlan(
        cfg,
        nodes,
        params_file,
        work,
        Path(record) if record else None,
        Path(summary_json) if summary_json else None,
        domain_id,
        scenario or '',
        extra,
    )


def _die_with_parent() -> None:
    """
    In the child, before exec: SIGTERM when the runner dies, even by SIGKILL (Linux prctl).

    The nodes run in their own sessions (so that a terminal's Ctrl-C reaches the runner, which
    stops them in order); without this a runner killed outright would leave them running.
    """
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the runner's own shutdown still stops them
        pass


def _view_args(view: str | None) -> list[str]:
    """ROS arguments of the rerun bridge for a ``--view`` target (empty: no view)."""
    if view is None:
        return []
    if view == 'spawn':
        return ['-p', 'sink:=spawn']
    if view == 'connect':
        return ['-p', 'sink:=connect']
    if view.startswith(('rerun://', 'rerun+http://', 'rerun+https://', 'http://', 'https://')):
        return ['-p', 'sink:=connect', '-p', f'url:={view}']
    out = Path(view)
    if out.suffix == '.rrd':
        if not out.resolve().parent.is_dir():
            raise ConfigError(
                f"invalid value for '--view': {view!r}; allowed: an .rrd file in an existing "
                'directory'
            )
        return ['-p', 'sink:=rrd', '-p', f'rrd_path:={out.resolve()}']
    raise ConfigError(
        f"invalid value for '--view': {view!r}; allowed: spawn, connect, a rerun+http:// URL "
        'or a path ending in .rrd'
    )


def node_command(
    name: str,
    params_file: str | os.PathLike,
    use_sim_time: bool,
    extra: Iterable[str] = (),
    python: str = sys.executable,
) -> list[str]:
    """Command line that starts one node as its own process (``loop``: the composed loop nodes)."""
    module = (
        'maglev_ros.ros.nodes.composed_loop'
        if name == COMPOSED_PROCESS
        else f'maglev_ros.ros.nodes.{name}_node'
    )
    return [
        python,
        '-m',
        module,
        '--ros-args',
        '--params-file',
        str(params_file),
        '-p',
        f"use_sim_time:={'true' if use_sim_time else 'false'}",
        *extra,
    ]


def node_names(with_recorder: bool = False, with_monitor: bool = False) -> list[str]:
    """Node names of a run, in start order (the launch file uses the same list)."""
    return (
        (['recorder'] if with_recorder else [])
        + (['monitor'] if with_monitor else [])
        + list(CORE_NODES)
    )


def ros_env(domain_id: int | None = None, base: dict[str, str] | None = None) -> dict[str, str]:
    """Node processes' environment: SHM transport unless the user chose one; the domain id."""
    env = dict(os.environ if base is None else base)
    env.setdefault('FASTDDS_BUILTIN_TRANSPORTS', 'SHM')
    # One BLAS thread per node: OpenBLAS's workers spin while they wait for work, and in a loop
    # process at SCHED_FIFO pinned to one CPU they spin against the thread they work for (the
    # plant's end-of-run analysis took > 10 s instead of 0.04 s); the nodes' matrices are 3x3-6x6.
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    # the project's Fast DDS profile (msg_config/fastdds_profiles.xml: 50 ms heartbeats, without
    # which acknowledgements come in 3 s bursts that stall the loop), unless the user has one
    if not (env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or env.get('FASTDDS_DEFAULT_PROFILES_FILE')):
        profile = params.config_dir() / 'fastdds_profiles.xml'
        if profile.is_file():
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


class Runner:
    """
    Start the plan's nodes, follow the plant, stop everything, return the summary.

    Parameters
    ----------
    plan : RunPlan
    progress : bool
        Show progress on stderr.
    stream : text stream
        Where progress and reports go (stderr).

    """

    def __init__(self, plan_: RunPlan, progress: bool = True, stream=None):
        self.plan = plan_
        self.progress_enabled = progress
        self.stream = stream if stream is not None else sys.stderr
        self.procs: dict[str, subprocess.Popen] = {}
        self.summary: dict[str, Any] | None = None
        self.last_progress: dict[str, Any] | None = None
        self.last_progress_wall = time.monotonic()
        self.failures: list[str] = []
        self.stop_requested = ''
        self._lock = threading.Lock()
        self._tty = hasattr(self.stream, 'isatty') and self.stream.isatty()
        self._last_shown = 0.0
        self.plant_process = next(p for p, nodes in plan_.processes if 'plant' in nodes)
        self.policies: dict[str, dict[str, Any]] = {}

    # -- output -----------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        with self._lock:
            if self._tty and self.last_progress is not None:
                self.stream.write('\r\033[K')
            self.stream.write(f'maglev run: {text}\n')
            self.stream.flush()

    def show_progress(self, p: dict[str, Any]) -> None:
        now = time.monotonic()
        if not self.progress_enabled or (not self._tty and now - self._last_shown < 2.0):
            return
        self._last_shown = now
        total = self.plan.config['duration']
        line = (
            f"t = {p['t']:7.2f} / {total:.2f} s   speed = {p['speed'] * 3.6:7.1f} km/h   "
            f"gap = {p['gap'] * 1e3:7.3f} mm"
        )
        with self._lock:
            self.stream.write(('\r\033[K' + line) if self._tty else (line + '\n'))
            self.stream.flush()

    def _read_plant(self, pipe) -> None:
        for raw in pipe:
            line = raw.rstrip('\n')
            if line.startswith('MAGLEV_PROGRESS '):
                try:
                    p = json.loads(line[16:])
                except ValueError:
                    continue
                if self.last_progress is None:
                    self._read_policies()
                self.last_progress = p
                self.last_progress_wall = time.monotonic()
                self.show_progress(p)
            elif line.startswith('MAGLEV_SUMMARY '):
                try:
                    self.summary = json.loads(line[15:])
                except ValueError:
                    pass
            else:
                with self._lock:
                    self.stream.write(line + '\n')

    def _read_policies(self) -> None:
        """Read what each process runs with from the kernel, once the run has started."""
        from maglev_ros.testbed.realtime import policy_for, read_policy

        nodes = dict(self.plan.processes)
        for name, proc in self.procs.items():
            if proc.poll() is None:
                applied = read_policy(proc.pid)
                # not an OS setting, so not in /proc: the process's dispatch loop applies it
                role = role_of(nodes.get(name, ()))
                applied.dispatch_period = policy_for(role, self.plan.config).dispatch_period
                self.policies[name] = applied.as_dict()

    # -- processes --------------------------------------------------------------------------------
    def start(self) -> None:
        env = ros_env(self.plan.domain_id)
        for name, _nodes in self.plan.processes:
            cmd = node_command(
                name,
                self.plan.params_file,
                self.plan.use_sim_time,
                self.plan.extra_args.get(name, ()),
            )
            is_plant = name == self.plant_process
            proc = subprocess.Popen(
                cmd,
                env=env,
                start_new_session=True,
                preexec_fn=_die_with_parent,
                stdin=subprocess.DEVNULL,
                stdout=(
                    subprocess.PIPE
                    if is_plant
                    else self.stream.fileno() if hasattr(self.stream, 'fileno') else None
                ),
                text=True if is_plant else None,
                bufsize=1 if is_plant else -1,
            )
            self.procs[name] = proc
            if is_plant:
                threading.Thread(target=self._read_plant, args=(proc.stdout,), daemon=True).start()
        pids = ', '.join(f'{n} {p.pid}' for n, p in self.procs.items())
        layout = self.plan.config.get('process_layout', 'per_node')
        self.say(
            f'started {len(self.procs)} node processes ({pids}); layout {layout}; domain '
            f"{env.get('ROS_DOMAIN_ID', '0')}, transport {env['FASTDDS_BUILTIN_TRANSPORTS']}, "
            f"{self.plan.config['clock_mode']} at {self.plan.config['control_rate']:g} Hz"
        )

    def stop_all(self, names: Iterable[str] | None = None) -> None:
        """SIGINT to each process group, then SIGTERM, then SIGKILL after the grace periods."""
        names = list(names if names is not None else list(self.procs)[::-1])
        alive = {n: self.procs[n] for n in names if self.procs[n].poll() is None}
        for sig, grace in (
            (signal.SIGINT, STOP_GRACE[0]),
            (signal.SIGTERM, STOP_GRACE[1]),
            (signal.SIGKILL, 2.0),
        ):
            if not alive:
                break
            for name, proc in alive.items():
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + grace
            while alive and time.monotonic() < end:
                alive = {n: p for n, p in alive.items() if p.poll() is None}
                time.sleep(0.05)
            if alive and sig != signal.SIGKILL:
                self.say(
                    f"{', '.join(alive)} did not stop on {signal.Signals(sig).name}; escalating"
                )
        # reap process groups' leftovers (a node's own children)
        for proc in self.procs.values():
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def _on_signal(self, signum, frame) -> None:
        self.stop_requested = signal.Signals(signum).name

    def run(self) -> int:
        """Run to completion; returns the exit status (0, 3 node failure, 130 interrupted)."""
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        t0 = time.monotonic()
        status = EXIT_OK
        try:
            self.start()
            plant = self.procs[self.plant_process]
            timeout = float(self.plan.config['handshake_timeout'])
            startup = max(60.0, 10 * timeout)
            failed_at = None
            while True:
                if self.stop_requested:
                    self.say(f'{self.stop_requested}: stopping all nodes')
                    status = EXIT_INTERRUPTED
                    break
                rc = plant.poll()
                if rc is not None:
                    if rc != 0:
                        self.failures.append(f'plant exited with status {describe_status(rc)}')
                        status = EXIT_NODE_FAILED
                    break
                for name, proc in self.procs.items():
                    if (
                        name != self.plant_process
                        and proc.poll() is not None
                        and not any(name in f for f in self.failures)
                    ):
                        self.failures.append(
                            f"node '{name}' (pid {proc.pid}) died during the run: "
                            f'{describe_status(proc.returncode)}'
                        )
                        status = EXIT_NODE_FAILED
                        if role_of(dict(self.plan.processes)[name]) == 'observer':
                            # an observer never stops the loop (docs/faults.md): the run goes
                            # on to its end and exits with 3
                            self.say(self.failures[-1] + '; the loop goes on without it')
                            continue
                        self.say(self.failures[-1] + '; waiting for the plant to notice')
                        failed_at = time.monotonic() if failed_at is None else failed_at
                if failed_at is not None and time.monotonic() - failed_at > timeout + 10.0:
                    self.say('the plant did not stop by itself; stopping all nodes')
                    break
                silent = time.monotonic() - self.last_progress_wall
                if silent > (
                    startup if self.last_progress is None else max(30.0, 5 * timeout) + 5.0
                ):
                    self.failures.append(f'no progress from the plant for {silent:.0f} s')
                    self.say(self.failures[-1] + '; stopping all nodes')
                    status = EXIT_NODE_FAILED
                    break
                time.sleep(0.05)
        finally:
            self.stop_all()
            for s, h in old.items():
                signal.signal(s, h)
            if self._tty and self.last_progress is not None:
                self.stream.write('\n')
        time.sleep(0.1)  # let the reader thread take the plant's last lines
        if self.summary is None:
            path = Path(self.plan.config['summary_path'])
            if path.is_file():
                try:
                    self.summary = json.loads(path.read_text())
                except ValueError:
                    pass
        s = dict(self.summary or {})
        if s.get('aborted') and status == EXIT_OK:
            status = EXIT_NODE_FAILED
        if s.get('interrupted') and status == EXIT_OK and not self.stop_requested:
            # the plant was stopped by a signal that did not come from here (SIGTERM, SIGINT
            # to its process): an incomplete run, not a completed one
            self.failures.append(
                f"plant stopped by a signal from outside at step {s.get('steps')} of "
                f"{s.get('planned_steps')}"
            )
            self.say(self.failures[-1])
            status = EXIT_NODE_FAILED
        s['runner'] = {
            'exit_status': status,
            'total_wall_time': time.monotonic() - t0,
            'failures': self.failures,
            'interrupted_by': self.stop_requested or None,
            'nodes': {
                n: {'pid': p.pid, 'returncode': p.returncode} for n, p in self.procs.items()
            },
            'process_layout': self.plan.config.get('process_layout', 'per_node'),
            'processes': dict(self.plan.processes),
            'process_policies': self.policies,
            'params_file': str(self.plan.params_file),
            'record': str(self.plan.record) if self.plan.record else None,
        }
        self.summary = s
        if self.plan.summary_json is not None:
            self.plan.summary_json.write_text(json.dumps(s, indent=2, default=float) + '\n')
        return status


def describe_status(rc: int) -> str:
    """``'3'`` or ``'killed by SIGKILL'`` from a Popen return code."""
    if rc is None:
        return 'running'
    if rc < 0:
        try:
            return f'killed by {signal.Signals(-rc).name}'
        except ValueError:
            return f'killed by signal {-rc}'
    return str(rc)


def _mm(x) -> str:
    return (
        'n/a'
        if x is None or (isinstance(x, float) and not math.isfinite(x))
        else f'{x * 1e3:.4f} mm'
    )


def _kmh(x) -> str:
    return 'never reached' if x is None else f'{x:.1f} km/h'


def _realtime_lines(rt: dict[str, Any]) -> list[str]:
    """First lines of a realtime summary: was real time held, and which loop ran."""
    hist = ', '.join(f'{d}: {n}' for d, n in rt.get('delay_histogram', {}).items())
    mean = rt.get('delay_steps_mean')
    ran = (
        f'the loop that ran: command delay mean {mean:.3f} steps (steps: count {hist}), critical '
        f"speed A {_kmh(rt.get('critical_speed_A_kmh'))} (designed loop "
        f"{_kmh(rt.get('designed_critical_speed_A_kmh'))})"
        if mean is not None
        else 'no command was applied'
    )
    if rt['held']:
        return [
            f"  real time          held: {rt['deadline_misses']} of {rt['ticks']} ticks missed; "
            f'{ran}'
        ]
    pad = ' ' * 21
    out = [f"  REAL TIME NOT HELD {rt['reasons'][0]}"]
    out += [pad + r for r in rt['reasons'][1:]]
    out += [
        pad + ran,
        pad + "the stability verdict below is that loop's, not the designed one's",
    ]
    return out


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable summary of a run (the plant's summary plus the runner's)."""
    r = s.get('runner', {})
    lines = ['maglev run summary']
    rt = s.get('realtime')
    if rt and 'held' in rt:
        lines.extend(_realtime_lines(rt))
    if 'steps' in s:
        lines.append(
            f"  mode               {s.get('clock_mode')} at {s.get('control_rate', 0):g} Hz, "
            f"delay {s.get('control_delay_steps', 0)} step(s)"
        )
        lines.append(
            f"  steps              {s['steps']} of {s.get('planned_steps')} "
            f"({s.get('sim_time', 0):.3f} s simulated)"
        )
        rtf = s.get('real_time_factor')
        lines.append(
            f"  wall time          {s.get('wall_time', 0):.2f} s stepping, "
            f"{r.get('total_wall_time', 0):.2f} s in all; real-time factor {rtf:.2f}"
            if rtf
            else f"  wall time          {s.get('wall_time', 0):.2f} s"
        )
        lines.append(
            f"  final gap          {_mm(s.get('final_gap'))}   (nominal "
            f"{_mm(s.get('nominal_gap'))})"
        )
        lines.append(f"  max gap deviation  {_mm(s.get('max_gap_deviation'))}")
        g, f = s.get('envelope_growth'), s.get('final_growth_rate')
        if isinstance(f, float) and math.isfinite(f):
            lines.append(f'  growth rate        {f:+.4f} 1/s (gap oscillation, last 3 s)')
        if isinstance(g, float) and math.isfinite(g):
            lines.append(f'  envelope growth    {g:+.4f} 1/s (second half of the run)')
        if s.get('final_speed_kmh') is not None:
            lines.append(f"  final speed        {s['final_speed_kmh']:.1f} km/h")
        hits = {k: v for k, v in s.get('limits', {}).items() if v}
        first = s.get('limits_first_step', {})
        lines.append(
            '  limits hit         '
            + (
                ', '.join(
                    f'{k} ({v} steps, first at step {first.get(k)})' for k, v in hits.items()
                )
                if hits
                else 'none'
            )
        )
        if 'stable' in s:
            lines.append(
                f"  stable             {'yes' if s['stable'] else 'NO'} ({s.get('reason')})"
            )
        if rt:

            def us(x):
                return 'n/a' if x is None else f'{x * 1e6:.0f} us'

            lines.append(
                f"  deadline misses    {rt['deadline_misses']} of {rt['ticks']} ticks; jitter p50 "
                f"{us(rt['jitter_p50_s'])}, p99 {us(rt['jitter_p99_s'])}"
            )
            lines.append(
                '  end-to-end delay   sample -> command applied: p50 '
                f"{us(rt['end_to_end_delay_p50_s'])}, p99 {us(rt['end_to_end_delay_p99_s'])}; "
                f"median {rt.get('delay_steps_median')} step(s)"
            )
            pol = rt.get('process_policy')
            if pol:
                lines.append(
                    f"  loop process       scheduler {pol['scheduler']} priority "
                    f"{pol['priority']} on {pol['threads_fifo']}/{pol['threads']} threads, CPUs "
                    f"{pol['cpus']}, memory {'locked' if pol['memory_locked'] else 'not locked'}"
                )
                for w in pol.get('warnings', []):
                    lines.append(f'  WARN               {w}')
        if s.get('aborted'):
            lines.append(f"  ABORTED            {s['aborted']}")
        if s.get('interrupted'):
            lines.append('  interrupted        yes')
    else:
        lines.append('  no summary from the plant')
    for f in r.get('failures', []):
        lines.append(f'  FAILURE            {f}')
    if r.get('record'):
        lines.append(f"  recording          {r['record']}")
    return '\n'.join(lines)
