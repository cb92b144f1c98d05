"""
Real-time process set-up and the deadline rule of the realtime loop (no rclpy).

A hardware-in-the-loop run holds its rate only if the loop's processes run ahead of everything
else on the machine. What real-time ROS 2 systems do, and what this module gives the nodes:

* **priority** -- ``SCHED_FIFO`` at ``realtime_priority`` for the loop's processes (plant, aero,
  sensor, controller), applied to *every thread* of the process (the middleware's receive and
  event threads carry the messages, so a FIFO main thread alone does not help) but the
  middleware's asynchronous sender (:data:`NORMAL_SCHEDULER_THREADS`). In realtime for the
  deadlines; in lockstep, for an unpinned loop, for throughput: it changes no result but keeps
  the observers' wake-ups off the loop's critical path (``per_node``: the default graph stepped
  1.6-1.9 times as fast, :func:`policy_for`). Refused by the OS, it is a warning in realtime and a
  note in lockstep (the same results, fewer steps/s);
* **CPU affinity** -- the loop on ``loop_cpus``, the observers (monitor, recorder, rerun bridge)
  on the other CPUs, so that an observer busy with an estimate never shares a core with the loop;
* **locked memory** -- ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault in the tick;
* **observers niced** -- ``observer_nice`` for the observers' processes;
* **loop CPU kept awake** -- :class:`KeepAwake`: a ``SCHED_IDLE`` busy process on each loop CPU,
  so that the CPU never idles between ticks. On a virtual machine an idle virtual CPU is given
  back to the host, and the timer that ends the tick's sleep then waits for the host to run it
  again: a bare deadline loop with no ROS at all missed 11-30 of 10,000 deadlines (late by up to
  11 ms) on these machines, and none (at most 0.5 ms late) with the CPU kept busy this way.
  ``SCHED_IDLE`` runs only when nothing else wants the CPU, so it takes nothing from the loop;
* **garbage collection** -- :func:`freeze_garbage` after start-up moves every object built so far
  out of the collector's reach, so that a collection in the run walks only the few objects the
  run allocates (a full collection of a freshly imported rclpy + numpy process takes
  milliseconds, the whole budget of a 1 kHz step).

Where the OS refuses a setting (no privilege, no such CPU), :func:`apply_policy` says so in
one line per setting and the run goes on with what it could apply; :class:`AppliedPolicy`
records what really holds, read back from the kernel, for the run summary.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
import gc
import os
from typing import Any, Iterable, Mapping

__all__ = [
    'LOOP_NODES',
    'OBSERVER_NODES',
    'ProcessPolicy',
    'AppliedPolicy',
    'parse_cpus',
    'policy_for',
    'role_of',
    'apply_policy',
    'read_policy',
    'drop_priority',
    'KeepAwake',
    'freeze_garbage',
    'next_deadline',
    'NORMAL_SCHEDULER_THREADS',
]

LOOP_NODES = ('plant', 'aero', 'sensor', 'controller')
"""Nodes on the loop's critical path: the ones given real-time priority."""

OBSERVER_NODES = ('monitor', 'recorder', 'rerun_bridge')
"""Nodes that watch the loop and must never delay it."""

_MCL_CURRENT, _MCL_FUTURE = 1, 2

# Every thread of a loop process gets the priority, the middleware's included: its event thread
# (heartbeats, acknowledgements, repairs) holds locks the loop's publish needs. Demoted to the
# normal scheduler on the other CPU it was starved there by a busy process, and the loop waited
# for it: an 8 s SCHED_FIFO hog on the other CPU made the realtime loop run away (gap 15 mm);
# with every thread at FIFO on the loop's CPU the same hog cost 0.69 % of the deadlines and the
# run stayed stable (docs/testbed.md, "Real time").


def parse_cpus(text: str, available: Iterable[int] | None = None) -> tuple[int, ...] | None:
    """
    CPU set of a ``loop_cpus`` value.

    Parameters
    ----------
    text : str
        ``''`` (no pinning), ``'auto'`` (the last CPU this process may use, when it may use at
        least two; otherwise no pinning) or a comma-separated list of CPU numbers and ranges
        (``'1'``, ``'2,3'``, ``'0-1'``).
    available : iterable of int, optional
        CPUs this process may use (default: ``os.sched_getaffinity(0)``).

    Returns
    -------
    tuple of int or None
        The CPUs, or None for no pinning.

    Raises
    ------
    ValueError
        Not a CPU list, or a CPU this process may not use.

    """
    avail = sorted(os.sched_getaffinity(0) if available is None else available)
    text = str(text).strip()
    if text == '':
        return None
    if text == 'auto':
        return (avail[-1],) if len(avail) >= 2 else None
    cpus: set[int] = set()
    for part in text.split(','):
        lo, sep, hi = part.strip().partition('-')
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f'{text!r} is not a CPU list')
        first, last = int(lo), int(hi) if sep else int(lo)
        if last < first:
            raise ValueError(f'{text!r}: range {part.strip()} runs backwards')
        cpus.update(range(first, last + 1))
    missing = sorted(cpus - set(avail))
    if missing:
        raise ValueError(f'{text!r}: CPU(s) {missing} not available (this machine: {avail})')
    return tuple(sorted(cpus))


@dataclass(frozen=True)
class ProcessPolicy:
    """
    What a process should run with.

    Attributes
    ----------
    priority : int
        ``SCHED_FIFO`` priority 1..98; 0 keeps the normal scheduler.
    cpus : tuple of int or None
        CPU affinity; None leaves it alone.
    nice : int
        Niceness to add (observers); 0 leaves it alone.
    lock_memory : bool
        ``mlockall`` current and future pages.
    dispatch_period : float
        Observers: s between batches of messages taken (0: every message wakes the process).
        Not an OS setting: the dispatch loop of the process applies it.
    keep_awake : bool
        Loop: keep the loop's CPUs from idling (:class:`KeepAwake`), started by the process
        that holds the plant.
    priority_optional : bool
        A refused ``priority`` is a note, not a warning (lockstep: it changes the speed only).

    """

    priority: int = 0
    cpus: tuple[int, ...] | None = None
    nice: int = 0
    lock_memory: bool = False
    dispatch_period: float = 0.0
    keep_awake: bool = False
    priority_optional: bool = False

    @property
    def empty(self) -> bool:
        return not (self.priority or self.cpus or self.nice or self.lock_memory)


def role_of(nodes: Iterable[str]) -> str:
    """Return the role of a process holding ``nodes``: ``'loop'`` if any is a loop node."""
    return 'loop' if set(nodes) & set(LOOP_NODES) else 'observer'


def policy_for(role: str, cfg: Mapping[str, Any]) -> ProcessPolicy:
    """
    Return the policy of a process holding ``role`` nodes (``'loop'`` or ``'observer'``) in a run.

    CPU affinity (``loop_cpus``: the loop on its CPUs, observers on the others) applies in both
    clock modes; the loop's ``SCHED_FIFO`` priority in realtime, and in lockstep when the loop is
    not pinned; locked memory, niceness and keeping CPUs awake in realtime only (they serve
    wall-clock deadlines).

    In lockstep no wall clock is involved and results do not depend on scheduling, but the speed
    does. An unpinned loop (``per_node``: six processes on the machine's CPUs) shares its CPUs
    with the observers, and 17 deliveries per step wake the observers' middleware threads: at the
    normal scheduler each wake-up could preempt the loop process whose message is on the critical
    path; at ``SCHED_FIFO`` the loop's threads run first and the observers take the CPU the loop
    leaves. Measured (``bench_lockstep.py``, 3 interleaved rounds, default graph, per node): 1.17
    (1.14-1.29) x the raw 3-process chain with the priority, 0.74 (0.59-0.85) x without (another 3
    rounds: 1.35 against 0.72). The
    observers still keep up: the plant holds a step for the monitor (``observer_max_lag``). A
    pinned loop (``composed`` with ``loop_cpus = auto``) has its CPU to itself, and there the
    priority cost speed instead, 2.02 (1.62-2.30) x against 2.31 (2.12-2.48) x in the same rounds
    (its threads at one FIFO priority on one CPU wait for each other instead of sharing it).
    Pinned, the loop kept apart from the observers' threads is faster: the composed loop with the
    default graph stepped 10-14 % faster pinned than unpinned (docs/benchmarks.md).
    """
    # Observers take their messages in batches, in both clock modes: woken for every message
    # (about 2,000 a second for the monitor, 5,000 for the recorder) they spent more CPU in
    # waking up than in their work, on the machine the loop runs on (docs/testbed.md).
    period = float(cfg.get('observer_period', 0.0)) if role == 'observer' else 0.0
    realtime_mode = cfg.get('clock_mode') == 'realtime'
    cpus_text = cfg.get('loop_cpus', '')
    if cpus_text == 'auto' and cfg.get('process_layout', 'per_node') != 'composed':
        # four FIFO processes on one CPU queue behind each other's middleware threads (measured:
        # half the commands a step late); per node, the loop spreads over the CPUs instead
        cpus_text = ''
    loop_cpus = parse_cpus(cpus_text)
    if role == 'loop':
        priority = int(cfg.get('realtime_priority', 0))
        if not realtime_mode:
            return ProcessPolicy(
                priority=priority if loop_cpus is None else 0,
                cpus=loop_cpus,
                priority_optional=True,
            )
        return ProcessPolicy(
            priority=priority,
            cpus=loop_cpus,
            lock_memory=bool(cfg.get('lock_memory', False)),
            keep_awake=bool(cfg.get('keep_cpu_awake', False)),
        )
    others = None
    if loop_cpus is not None:
        rest = tuple(c for c in sorted(os.sched_getaffinity(0)) if c not in loop_cpus)
        others = rest or None
    if not realtime_mode:
        return ProcessPolicy(cpus=others, dispatch_period=period)
    nice = int(cfg.get('observer_nice', 0))
    return ProcessPolicy(cpus=others, nice=nice, dispatch_period=period)


@dataclass
class AppliedPolicy:
    """What holds for a process after :func:`apply_policy` (read back from the kernel)."""

    scheduler: str = 'other'
    priority: int = 0
    threads: int = 0
    threads_fifo: int = 0
    cpus: tuple[int, ...] = ()
    nice: int = 0
    memory_locked: bool = False
    dispatch_period: float = 0.0
    awake_cpus: tuple[int, ...] = ()
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # refusals that change no result

    def as_dict(self) -> dict[str, Any]:
        return {
            'scheduler': self.scheduler,
            'priority': self.priority,
            'threads': self.threads,
            'threads_fifo': self.threads_fifo,
            'cpus': list(self.cpus),
            'nice': self.nice,
            'memory_locked': self.memory_locked,
            'dispatch_period': self.dispatch_period,
            'awake_cpus': list(self.awake_cpus),
            'warnings': list(self.warnings),
            'notes': list(self.notes),
        }


NORMAL_SCHEDULER_THREADS = ('dds.asyn',)
"""Threads of a loop process left at the normal scheduler (on the loop's CPU), by name prefix.

Fast DDS's asynchronous sender (``dds.asyn``): a sample the publishing thread could not send at
once (a reader's shared-memory port full: an observer starved of CPU) is queued to it, and while
the queue is not empty it polls the writers' locks without ever sleeping. At SCHED_FIFO, with the
loop's thread at the same priority on the same CPU, that poll never gave the CPU back: with the
recorder and monitor starved for 8 s by a busy SCHED_FIFO 60 process on their CPU, the realtime
loop stopped for good (4 of 4 runs; 10 s of that thread's CPU in 12 s). At the normal scheduler it
runs whenever the loop's thread waits, and the loop's thread preempts it."""


def _thread_name(tid: int) -> str:
    try:
        with open(f'/proc/self/task/{tid}/comm') as f:
            return f.read().strip()
    except OSError:
        return ''


def _threads(pid: int | None = None) -> list[int]:
    base = f'/proc/{pid}/task' if pid else '/proc/self/task'
    try:
        return sorted(int(t) for t in os.listdir(base))
    except OSError:
        return [pid or os.getpid()]


def apply_policy(policy: ProcessPolicy) -> AppliedPolicy:
    """
    Apply ``policy`` to every thread of this process; one line per refused setting.

    Threads created later inherit the creating thread's policy and affinity (pthreads'
    default), so calling this once after the node and its middleware are up covers the run.
    """
    warnings: list[str] = []
    notes: list[str] = []
    if policy.cpus is not None:
        for tid in _threads():
            try:
                os.sched_setaffinity(tid, policy.cpus)
            except OSError as exc:
                warnings.append(
                    f'CPU affinity {list(policy.cpus)} refused by the OS ({exc.strerror}); '
                    'running unpinned'
                )
                break
    if policy.nice:
        try:
            os.nice(policy.nice)
        except OSError as exc:
            warnings.append(f'nice {policy.nice} refused by the OS ({exc.strerror})')
    if policy.priority:
        param = os.sched_param(policy.priority)
        for tid in _threads():
            if _thread_name(tid).startswith(NORMAL_SCHEDULER_THREADS):
                continue
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except OSError as exc:
                line = (
                    f'SCHED_FIFO priority {policy.priority} refused by the OS ({exc.strerror}); '
                    'running with the normal scheduler'
                )
                if policy.priority_optional:
                    notes.append(f'{line} (lockstep: the same results, fewer steps/s)')
                else:
                    warnings.append(
                        f'{line} (give the user CAP_SYS_NICE or an rtprio limit in '
                        '/etc/security/limits.conf)'
                    )
                break
    locked = False
    if policy.lock_memory:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            warnings.append(
                f'mlockall refused by the OS ({os.strerror(err)}); memory not locked '
                '(raise the memlock limit, ulimit -l)'
            )
        else:
            locked = True
    applied = read_policy()
    applied.memory_locked = applied.memory_locked or locked
    applied.warnings = warnings
    applied.notes = notes
    return applied


def read_policy(pid: int | None = None) -> AppliedPolicy:
    """Scheduler, priority and affinity of a process's threads as the kernel reports them."""
    target = pid or 0
    tids = _threads(pid)
    fifo = 0
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) == os.SCHED_FIFO:
                fifo += 1
        except OSError:  # a thread that ended meanwhile
            pass
    try:
        sched = os.sched_getscheduler(target)
        prio = os.sched_getparam(target).sched_priority
        cpus = tuple(sorted(os.sched_getaffinity(target)))
        nice = os.getpriority(os.PRIO_PROCESS, target)
    except OSError:
        return AppliedPolicy(threads=len(tids), threads_fifo=fifo)
    name = {os.SCHED_FIFO: 'fifo', os.SCHED_RR: 'rr'}.get(sched, 'other')
    locked = False
    try:
        with open(f"/proc/{pid or 'self'}/status") as f:
            for line in f:
                if line.startswith('VmLck:'):
                    locked = int(line.split()[1]) > 0
    except (OSError, ValueError, IndexError):
        pass
    return AppliedPolicy(
        scheduler=name,
        priority=prio,
        threads=len(tids),
        threads_fifo=fifo,
        cpus=cpus,
        nice=nice,
        memory_locked=locked,
    )


KEEP_AWAKE_BUSY_LIMIT = 0.75
"""Busy share of the other CPUs above which :class:`KeepAwake` pauses (for 0.1 s at a time).

With the other virtual CPU(s) busy as well, a CPU kept busy made the host take time from both:
a bare deadline loop missed 139 of 30,000 deadlines kept awake against 6 left to idle, with the
other CPU 100 % busy (and 0 against 32 with it idle)."""

_KEEP_AWAKE_SCRIPT = (
    'import ctypes, os, signal, sys, time\n'
    'cpu, parent, limit = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])\n'
    # die with the process that started it, even by SIGKILL (PR_SET_PDEATHSIG = 1)
    'ctypes.CDLL(None).prctl(1, signal.SIGKILL)\n'
    'if os.getppid() != parent:\n'
    '    sys.exit(0)\n'
    'os.sched_setaffinity(0, {cpu})\n'
    'os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n'
    'def others():\n'
    '    total = idle = 0\n'
    "    with open('/proc/stat') as f:\n"
    '        for line in f:\n'
    "            if line[:3] == 'cpu' and line[3].isdigit() and int(line.split()[0][3:]) != cpu:\n"
    '                v = [int(x) for x in line.split()[1:8]]\n'
    '                total, idle = total + sum(v), idle + v[3] + v[4]\n'
    '    return total, idle\n'
    'last = others()\n'
    'while True:\n'
    '    end = time.monotonic() + 0.1\n'
    '    now = others()\n'
    '    total, idle = now[0] - last[0], now[1] - last[1]\n'
    '    last = now\n'
    '    if total <= 0 or 1.0 - idle / total < limit:\n'
    '        while time.monotonic() < end:\n'
    '            pass\n'
    '    else:\n'
    '        time.sleep(0.1)\n'
)


class KeepAwake:
    """
    One ``SCHED_IDLE`` busy process per CPU of ``cpus``: the CPUs never idle.

    ``SCHED_IDLE`` threads run only when no other thread of the CPU is runnable, so the loop's
    threads (SCHED_FIFO, or the normal scheduler) preempt them at once. Each one pauses for 0.1 s
    while the other CPUs were more than :data:`KEEP_AWAKE_BUSY_LIMIT` busy in the last 0.1 s
    (``/proc/stat``). The processes die with the process that started them
    (``PR_SET_PDEATHSIG``), and :meth:`stop` ends them (idempotent).

    Parameters
    ----------
    cpus : iterable of int
        CPUs to keep awake.

    """

    def __init__(self, cpus: Iterable[int]):
        import subprocess
        import sys

        self.cpus = tuple(sorted({int(c) for c in cpus}))
        self.procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    '-c',
                    _KEEP_AWAKE_SCRIPT,
                    str(cpu),
                    str(os.getpid()),
                    str(KEEP_AWAKE_BUSY_LIMIT),
                ],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env={k: v for k, v in os.environ.items() if not k.startswith('PYTHON')},
            )
            for cpu in self.cpus
        ]

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def stop(self) -> None:
        """End the busy processes (idempotent)."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
        for proc in self.procs:
            try:
                proc.wait(timeout=5)
            except Exception:  # noqa: BLE001 - nothing more to do at shutdown
                pass
        self.procs = []


def drop_priority() -> None:
    """Every thread of this process back to the normal scheduler (end of a run, shutdown)."""
    if os.sched_getscheduler(0) == os.SCHED_OTHER:
        return
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


def freeze_garbage() -> None:
    """
    Collect once, then move every object alive now out of the collector's generations.

    Called after start-up (imports, node, middleware, preallocated logs): collections during
    the run then walk only what the run allocates itself, microseconds instead of milliseconds.
    """
    gc.collect()
    gc.freeze()


def next_deadline(start: float, period: float, now: float) -> tuple[int, float]:
    """
    Index and time of the first tick ``start + j * period`` strictly after ``now``.

    Absolute deadlines: a late wake-up does not shift the ticks after it (a relative timer
    that re-arms after each callback drifts by every delay it meets).
    """
    j = int((now - start) // period) + 1
    # the float division can land one tick off either way when now is (almost) on a tick
    while start + j * period <= now:
        j += 1
    while j > 0 and start + (j - 1) * period > now:
        j -= 1
    return j, start + j * period
