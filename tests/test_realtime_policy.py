"""
The real-time process policy (maglev_ros/testbed/realtime.py) and its parameters, no ROS graph.

* parse_cpus: '' / 'auto' (one and two CPUs available) / lists and ranges; bad strings and CPUs
  this process may not use raise ValueError.
* policy_for: lockstep gives the loop CPU affinity (loop_cpus) and, unpinned, its priority (a
  refusal only a note), the observers the complement, nothing else; realtime gives the loop
  priority, loop_cpus and lock_memory, the observers the complement of loop_cpus and
  observer_nice.
* next_deadline: an absolute grid ``start + j * period``; a late ``now`` skips to the next
  future tick; 1e6 periods of late wake-ups do not drift the grid (exact: the deadline is
  recomputed from ``start`` each time; a relative timer drifts by every delay).
* realtime_verdict: held / not held by deadline misses and by late commands, with the
  thresholds REALTIME_MISS_LIMIT and REALTIME_LATE_LIMIT exactly at the boundary (``>``).
* apply_policy in a child process (so that the test process never runs SCHED_FIFO): as root,
  FIFO priority 10 + the last CPU + mlockall, read back from the kernel for every thread; and a
  child that may not use SCHED_FIFO (RLIMIT_RTPRIO 0, uid 65534): one warning line naming
  SCHED_FIFO, normal scheduler, no exception; with the lockstep policy the same refusal is one
  note line instead, and no warning.
* params: bad process_layout / realtime_priority / loop_cpus raise ConfigError naming the key,
  the value and the allowed range.

Wall time: about 2 s (1 s of it the 1e6-period loop, the rest the two child processes).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from maglev_ros import params
from maglev_ros.params import ConfigError
from maglev_ros.testbed import realtime
from maglev_ros.testbed.realtime import next_deadline, parse_cpus, policy_for, ProcessPolicy
from maglev_ros.testbed.run_summary import (
    REALTIME_LATE_LIMIT,
    REALTIME_MISS_LIMIT,
    realtime_verdict,
)
import numpy as np
import pytest

# --- parse_cpus --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'text,available,expected',
    [
        ('', [0, 1], None),
        ('  ', [0, 1], None),
        ('auto', [0], None),  # one CPU: nothing to keep free for the observers
        ('auto', [0, 1], (1,)),  # the last CPU
        ('auto', [0, 2, 5], (5,)),
        ('0-1', [0, 1], (0, 1)),
        ('1,0', [0, 1], (0, 1)),  # sorted
        ('1', [0, 1], (1,)),
        (' 0 , 1 ', [0, 1], (0, 1)),
        ('0-1,1', [0, 1], (0, 1)),  # overlapping parts, once each
        ('2-3', [0, 1, 2, 3], (2, 3)),
    ],
)
def test_parse_cpus(text, available, expected):
    assert parse_cpus(text, available) == expected


def test_parse_cpus_default_is_this_process_affinity():
    mine = sorted(os.sched_getaffinity(0))
    assert parse_cpus(','.join(map(str, mine))) == tuple(mine)
    assert parse_cpus('auto') == ((mine[-1],) if len(mine) >= 2 else None)


@pytest.mark.parametrize(
    'text', ['x', '1-', '-1', '1-x', '1,,0', '1.5', '0:1', 'auto,1', '1-0', '0 - 1 - 2', 'none']
)
def test_parse_cpus_rejects_bad_strings(text):
    with pytest.raises(ValueError):
        parse_cpus(text, [0, 1])


@pytest.mark.parametrize('text,missing', [('2', '[2]'), ('7-9', '[7, 8, 9]'), ('0,3', '[3]')])
def test_parse_cpus_rejects_unavailable_cpus(text, missing):
    with pytest.raises(ValueError, match=r'not available') as err:
        parse_cpus(text, [0, 1])
    assert missing in str(err.value)


# --- policy_for --------------------------------------------------------------------------------

RT = {
    'clock_mode': 'realtime',
    'realtime_priority': 50,
    'loop_cpus': '3',
    'lock_memory': True,
    'observer_nice': 5,
}


@pytest.fixture
def four_cpus(monkeypatch):
    """Let this process use CPUs 0-3 (policy_for reads os.sched_getaffinity)."""
    monkeypatch.setattr(realtime.os, 'sched_getaffinity', lambda pid: {0, 1, 2, 3})


@pytest.mark.parametrize(
    'layout,loop_cpus,loop,observers',
    [
        ('composed', 'auto', (3,), (0, 1, 2)),
        ('composed', '', None, None),
        ('per_node', 'auto', None, None),
        ('per_node', '1', (1,), (0, 2, 3)),
    ],
)
def test_policy_lockstep_is_priority_and_affinity(four_cpus, layout, loop_cpus, loop, observers):
    # no locked memory, niceness or keepers in lockstep, whatever the settings say; the loop's
    # priority (throughput), optional: refused, it is a note
    cfg = dict(RT, clock_mode='lockstep', loop_cpus=loop_cpus, process_layout=layout,
               keep_cpu_awake=True)
    # priority for an unpinned loop only (sharing its CPUs with the observers)
    priority = 50 if loop is None else 0
    assert policy_for('loop', cfg) == ProcessPolicy(
        priority=priority, cpus=loop, priority_optional=True
    )
    assert policy_for('observer', cfg) == ProcessPolicy(cpus=observers)
    assert not policy_for('loop', cfg).empty
    off = policy_for('loop', dict(cfg, realtime_priority=0))
    assert off.priority == 0 and off.empty == (loop is None)


@pytest.mark.parametrize(
    'layout,loop_cpus,loop,observers',
    [
        ('composed', '3', (3,), (0, 1, 2)),
        ('composed', '0-1', (0, 1), (2, 3)),
        ('composed', 'auto', (3,), (0, 1, 2)),
        ('per_node', 'auto', None, None),  # four FIFO processes are not packed onto one CPU
        ('per_node', '3', (3,), (0, 1, 2)),  # an explicit list holds for either layout
        ('composed', '', None, None),  # no pinning: the observers are not pinned either
        ('composed', '0-3', (0, 1, 2, 3), None),  # nothing left for the observers: unpinned
    ],
)
def test_policy_realtime_roles(four_cpus, layout, loop_cpus, loop, observers):
    cfg = dict(RT, loop_cpus=loop_cpus, process_layout=layout)
    lp = policy_for('loop', cfg)
    assert lp == ProcessPolicy(priority=50, cpus=loop, nice=0, lock_memory=True)
    assert not lp.priority_optional  # refused in realtime: a warning
    ob = policy_for('observer', cfg)
    assert ob == ProcessPolicy(priority=0, cpus=observers, nice=5, lock_memory=False)
    if loop and observers:
        assert not set(loop) & set(observers)
        assert set(loop) | set(observers) == {0, 1, 2, 3}


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_observers_take_messages_in_batches_the_loop_does_not(four_cpus, mode):
    cfg = dict(RT, clock_mode=mode, observer_period=0.02)
    assert policy_for('observer', cfg).dispatch_period == 0.02
    assert policy_for('loop', cfg).dispatch_period == 0.0
    assert policy_for('observer', dict(cfg, observer_period=0.0)).dispatch_period == 0.0
    if mode == 'lockstep':  # not an OS setting: nothing to apply in lockstep but the CPUs
        assert policy_for('observer', dict(cfg, loop_cpus='')).empty


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_keep_awake_is_for_the_loop_in_realtime_only(four_cpus, mode):
    cfg = dict(RT, clock_mode=mode, keep_cpu_awake=True)
    assert policy_for('loop', cfg).keep_awake == (mode == 'realtime')
    assert not policy_for('observer', cfg).keep_awake
    assert not policy_for('loop', dict(cfg, keep_cpu_awake=False)).keep_awake


def _sched(pid: int) -> tuple[int, set[int]] | None:
    try:
        return os.sched_getscheduler(pid), os.sched_getaffinity(pid)
    except (ProcessLookupError, PermissionError):
        return None


def _gone(pid: int, timeout: float = 5.0) -> bool:
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with open(f'/proc/{pid}/stat') as f:
                if f.read().rsplit(')', 1)[1].split()[0] == 'Z':
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.02)
    return False


def test_keep_awake_runs_sched_idle_on_its_cpu_and_stops():
    cpu = max(os.sched_getaffinity(0))
    keeper = realtime.KeepAwake([cpu])
    try:
        import time

        time.sleep(0.5)  # the child sets its own policy after it starts
        (pid,) = keeper.pids
        assert _sched(pid) == (os.SCHED_IDLE, {cpu})
    finally:
        keeper.stop()
        keeper.stop()  # idempotent
    assert _gone(pid)


def _cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason='needs another CPU to load')
def test_keep_awake_pauses_while_the_other_cpus_are_busy():
    import time

    cpu = max(os.sched_getaffinity(0))
    others = sorted(os.sched_getaffinity(0) - {cpu})
    # the other CPUs busy: the keeper must give them back to the host (KEEP_AWAKE_BUSY_LIMIT)
    busy = [
        subprocess.Popen(['taskset', '-c', str(c), sys.executable, '-c', 'while True: pass'])
        for c in others
    ]
    keeper = realtime.KeepAwake([cpu])
    try:
        time.sleep(0.5)  # its first look at /proc/stat
        (pid,) = keeper.pids
        before, t0 = _cpu_seconds(pid), time.monotonic()
        time.sleep(1.5)
        share = (_cpu_seconds(pid) - before) / (time.monotonic() - t0)
    finally:
        keeper.stop()
        for proc in busy:
            proc.kill()
            proc.wait()
    assert share < 0.4, f'kept its CPU {100 * share:.0f} % busy beside busy CPUs'


def test_keep_awake_dies_with_a_killed_parent():
    # the parent starts a keeper, prints its pid and is then SIGKILLed: no cleanup code runs
    parent = subprocess.Popen(
        [
            sys.executable,
            '-c',
            'import os, sys, time\n'
            'from maglev_ros.testbed.realtime import KeepAwake\n'
            'k = KeepAwake([max(os.sched_getaffinity(0))])\n'
            'print(k.pids[0], flush=True)\n'
            'time.sleep(60)\n',
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        pid = int(parent.stdout.readline())
        import time

        time.sleep(0.5)
        assert _sched(pid) is not None and _sched(pid)[0] == os.SCHED_IDLE
    finally:
        parent.kill()
        parent.wait()
    assert _gone(pid), f'keep-awake process {pid} outlived its parent'


def test_policy_realtime_priority_zero_and_no_lock(four_cpus):
    pol = policy_for('loop', dict(RT, realtime_priority=0, lock_memory=False, loop_cpus=''))
    assert pol.empty


# --- next_deadline -----------------------------------------------------------------------------

P2 = 2.0**-10  # a period exact in binary: ticks are exact, so boundaries are testable


@pytest.mark.parametrize(
    'now_ticks,j',
    [
        (0.0, 1),  # at the start: the first tick after it
        (0.25, 1),
        (0.999, 1),
        (1.0, 2),  # exactly on a tick: strictly after it
        (1.5, 2),
        (7.01, 8),  # late by 6 periods: the next future tick, the missed ones are skipped
        (1e6 + 0.5, 1_000_001),
    ],
)
def test_next_deadline_grid(now_ticks, j):
    start = 1024.0
    got_j, t = next_deadline(start, P2, start + now_ticks * P2)
    assert got_j == j
    assert t == start + j * P2  # on the absolute grid, bit for bit
    assert t > start + now_ticks * P2


def test_next_deadline_no_drift_over_1e6_periods():
    """Wake up late (0..40 % of a period, random) at every tick for 1e6 ticks: the grid holds."""
    start, period, n = 12345.678, 1e-3, 1_000_000
    late = np.random.default_rng(3).uniform(0.0, 0.4 * period, n).tolist()
    j, t = next_deadline(start, period, start)
    relative = t  # a timer re-armed one period after each wake-up
    for i in range(n - 1):
        now = t + late[i]
        j_next, t = next_deadline(start, period, now)
        assert j_next == j + 1, f'tick {j}: next {j_next}'
        j = j_next
        relative = relative + late[i] + period
    assert j == n
    assert t == start + n * period
    # the float grid itself: within a few ulp of the exact value n * period after start
    assert abs((t - start) - n * period) < 1e-8
    # the relative timer has drifted by the sum of the delays (~200 s here); the grid has not
    assert relative - t == pytest.approx(sum(late[:-1]), rel=1e-6)


def test_next_deadline_strictly_after_now_on_float_ticks():
    rng = np.random.default_rng(11)
    period = 1e-3
    for start, j in zip(rng.uniform(0.0, 1e4, 2000), rng.integers(0, 10**6, 2000)):
        now = float(start) + int(j) * period
        got_j, t = next_deadline(float(start), period, now)
        assert t > now, (start, j, got_j, t, now)
        assert float(start) + (got_j - 1) * period <= now, (start, j, got_j, t, now)


# --- realtime_verdict --------------------------------------------------------------------------


def test_verdict_thresholds_are_what_the_docs_say():
    assert REALTIME_MISS_LIMIT == 0.001 and REALTIME_LATE_LIMIT == 0.01


@pytest.mark.parametrize('misses,held', [(0, True), (1, True), (2, False), (1000, False)])
def test_verdict_by_misses_at_the_boundary(misses, held):
    """1000 steps: 1 miss = 0.1 % = the limit (held); 2 misses are over it."""
    d = np.ones(1000, dtype=int)
    v = realtime_verdict(1000, misses, d, 1)
    assert v['held'] is held
    assert v['miss_fraction'] == misses / 1000
    assert v['late_fraction'] == 0.0
    if held:
        assert v['reasons'] == []
    else:
        assert len(v['reasons']) == 1
        assert v['reasons'][0].startswith(f'{misses} of 1000 steps missed their deadline')


@pytest.mark.parametrize('late,held', [(0, True), (10, True), (11, False), (500, False)])
def test_verdict_by_late_commands_at_the_boundary(late, held):
    """1000 applied steps, design delay 1: 10 at delay 2 = 1 % = the limit (held); 11 are over."""
    d = np.ones(1000, dtype=int)
    d[:late] = 2
    v = realtime_verdict(1000, 0, d, 1)
    assert v['held'] is held
    assert v['late_fraction'] == late / 1000
    assert v['delay_histogram'] == ({'1': 1000 - late, '2': late} if late else {'1': 1000})
    assert v['delay_steps_max'] == (2 if late else 1)
    if not held:
        assert len(v['reasons']) == 1
        assert v['reasons'][0].startswith(f'{late} of 1000 steps ran on a command older than 1')


def test_verdict_histogram_mean_and_bias_steps():
    # 5 bias steps before the first command (-1) are no delay and count nowhere
    d = np.array([-1] * 5 + [1] * 90 + [2] * 3 + [4] * 2)
    v = realtime_verdict(100, 0, d, 1)
    assert v['delay_histogram'] == {'1': 90, '2': 3, '4': 2}
    assert v['delay_steps_mean'] == pytest.approx((90 + 6 + 8) / 95, rel=1e-12)
    assert v['delay_steps_max'] == 4
    assert v['late_fraction'] == pytest.approx(5 / 95, rel=1e-12)
    assert v['held'] is False and 'max 4 steps' in v['reasons'][0]


def test_verdict_design_delay_shifts_what_is_late():
    d = np.full(1000, 2)
    assert realtime_verdict(1000, 0, d, 1)['held'] is False  # designed d = 1, ran with 2
    assert realtime_verdict(1000, 0, d, 2)['held'] is True  # control_delay_steps = 1


def test_verdict_both_reasons_and_no_commands():
    d = np.full(1000, 3)
    v = realtime_verdict(1000, 50, d, 1)
    assert v['held'] is False and len(v['reasons']) == 2
    e = realtime_verdict(0, 0, np.zeros(0, dtype=int), 1)
    assert e['held'] is True and e['delay_histogram'] == {}
    assert e['delay_steps_mean'] is None and e['delay_steps_max'] is None


# --- apply_policy in a child process -----------------------------------------------------------

CHILD_APPLY = textwrap.dedent("""
    import json, os, threading
    from maglev_ros.testbed import realtime
    stop = threading.Event()
    before = [threading.Thread(target=stop.wait) for _ in range(2)]
    for t in before:
        t.start()
    cpu = max(os.sched_getaffinity(0))
    pol = realtime.ProcessPolicy(priority=10, cpus=(cpu,), lock_memory=True)
    applied = realtime.apply_policy(pol)
    after = threading.Thread(target=stop.wait)   # started later: inherits the policy
    after.start()

    def kernel():
        tids = [int(t) for t in os.listdir('/proc/self/task')]
        vmlck = [ln.split()[1] for ln in open('/proc/self/status') if ln.startswith('VmLck')]
        return {'tids': len(tids),
                'sched': sorted({os.sched_getscheduler(t) for t in tids}),
                'prio': sorted({os.sched_getparam(t).sched_priority for t in tids}),
                'cpus': sorted({tuple(sorted(os.sched_getaffinity(t))) for t in tids}),
                'vmlck_kb': int(vmlck[0])}
    out = {'cpu': cpu, 'applied': applied.as_dict(), 'kernel': kernel(), 'FIFO': os.SCHED_FIFO,
           'OTHER': os.SCHED_OTHER}
    realtime.drop_priority()
    out['dropped'] = kernel()
    stop.set()
    print(json.dumps(out))
""")


def run_child(code: str) -> dict:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE='1')
    proc = subprocess.run(
        [sys.executable, '-c', code], capture_output=True, text=True, timeout=60, env=env
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO and mlockall beyond the limit need root')
def test_apply_policy_as_root_reads_back_from_the_kernel():
    out = run_child(CHILD_APPLY)
    k, a = out['kernel'], out['applied']
    assert k['tids'] >= 4  # main + 2 before + 1 after
    assert k['sched'] == [out['FIFO']], 'every thread SCHED_FIFO'
    assert k['prio'] == [10]
    assert k['cpus'] == [[out['cpu']]]
    assert k['vmlck_kb'] > 0, 'memory locked (VmLck in /proc/self/status)'
    assert a['scheduler'] == 'fifo' and a['priority'] == 10
    assert a['threads'] == a['threads_fifo'] == 3  # main + 2 (the later one did not exist yet)
    assert a['cpus'] == [out['cpu']] and a['memory_locked'] is True and a['warnings'] == []
    # drop_priority: every thread back to the normal scheduler
    assert out['dropped']['sched'] == [out['OTHER']] and out['dropped']['prio'] == [0]


CHILD_ASYNC_SENDER = textwrap.dedent("""
    import ctypes, json, os, threading
    from maglev_ros.testbed import realtime
    stop, named = threading.Event(), threading.Event()

    def sender():  # stands for Fast DDS's asynchronous sender thread
        ctypes.CDLL(None).prctl(15, b'dds.asyn.0.0')  # PR_SET_NAME
        named.set()
        stop.wait()
    threads = [threading.Thread(target=sender), threading.Thread(target=stop.wait)]
    for t in threads:
        t.start()
    named.wait()
    cpu = max(os.sched_getaffinity(0))
    realtime.apply_policy(realtime.ProcessPolicy(priority=10, cpus=(cpu,)))
    out = {}
    for t in os.listdir('/proc/self/task'):
        name = open(f'/proc/self/task/{t}/comm').read().strip()
        out[f'{t}:{name}'] = [os.sched_getscheduler(int(t)), sorted(os.sched_getaffinity(int(t)))]
    stop.set()
    print(json.dumps({'threads': out, 'cpu': cpu, 'FIFO': os.SCHED_FIFO, 'OTHER': os.SCHED_OTHER}))
""")


@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO needs root')
def test_the_middleware_async_sender_stays_at_the_normal_scheduler_on_the_loop_cpu():
    out = run_child(CHILD_ASYNC_SENDER)
    names = {key.split(':', 1)[1]: v for key, v in out['threads'].items()}
    assert len(out['threads']) == 3, out
    for key, (sched, cpus) in out['threads'].items():
        want = out['OTHER'] if key.endswith(':dds.asyn.0.0') else out['FIFO']
        assert sched == want, (key, sched)
        assert cpus == [out['cpu']], (key, cpus)  # pinned all the same: it runs beside the loop
    assert 'dds.asyn.0.0' in names


CHILD_READ_LOCKED = textwrap.dedent("""
    import json, os
    from maglev_ros.testbed import realtime
    applied = realtime.apply_policy(realtime.ProcessPolicy(lock_memory=True))
    vmlck = [int(ln.split()[1]) for ln in open('/proc/self/status') if ln.startswith('VmLck')]
    print(json.dumps({'applied': applied.memory_locked, 'vmlck_kb': vmlck[0],
                      'read': realtime.read_policy(os.getpid()).memory_locked}))
""")


@pytest.mark.skipif(os.geteuid() != 0, reason='mlockall beyond the memlock limit needs root')
def test_read_policy_reports_locked_memory():
    out = run_child(CHILD_READ_LOCKED)
    assert out['applied'] is True and out['vmlck_kb'] > 0  # it is locked ...
    assert out['read'] is True  # ... and read_policy should say so


CHILD_REFUSED = textwrap.dedent("""
    import json, os, resource, sys
    from maglev_ros.testbed import realtime
    lock = sys.argv[1] == 'lock'
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    if lock:
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (0, 0))
    if os.geteuid() == 0:
        try:
            os.setgroups([])
            os.setresgid(65534, 65534, 65534)
            os.setresuid(65534, 65534, 65534)   # all uids non-zero: the capabilities go
        except OSError as exc:
            print(json.dumps({'skip': f'cannot drop to uid 65534: {exc}'}))
            sys.exit(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        pass
    else:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        print(json.dumps({'skip': 'SCHED_FIFO is still allowed after dropping privileges'}))
        sys.exit(0)
    pol = realtime.ProcessPolicy(priority=10, lock_memory=lock,
                                 priority_optional=sys.argv[2] == 'optional')
    applied = realtime.apply_policy(pol)   # must not raise
    print(json.dumps({'applied': applied.as_dict(), 'sched': os.sched_getscheduler(0),
                      'OTHER': os.SCHED_OTHER, 'uid': os.getuid()}))
""")


@pytest.mark.parametrize(
    'lock,expected', [('nolock', ['SCHED_FIFO']), ('lock', ['SCHED_FIFO', 'mlockall'])]
)
def test_apply_policy_refused_warns_and_goes_on(lock, expected):
    out = _refused(lock, 'required')
    a = out['applied']
    print('refused:', a['warnings'])
    assert len(a['warnings']) == len(expected)  # one line per refused setting
    for line, word in zip(a['warnings'], expected):
        assert word in line and '\n' not in line
    assert 'priority 10' in a['warnings'][0]
    assert a['notes'] == []
    assert a['scheduler'] == 'other' and a['threads_fifo'] == 0 and a['priority'] == 0
    assert out['sched'] == out['OTHER']
    assert a['memory_locked'] is False


def test_apply_policy_refused_optional_priority_is_a_note():
    # lockstep: a refused priority changes the speed only, so it is a note (INFO), not a WARN
    out = _refused('nolock', 'optional')
    a = out['applied']
    assert a['warnings'] == []
    assert len(a['notes']) == 1 and 'SCHED_FIFO priority 10' in a['notes'][0]
    assert 'lockstep: the same results' in a['notes'][0] and '\n' not in a['notes'][0]
    assert a['scheduler'] == 'other' and out['sched'] == out['OTHER']


def _refused(lock: str, priority: str) -> dict:
    proc = subprocess.run(
        [sys.executable, '-c', CHILD_REFUSED, lock, priority],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ, PYTHONDONTWRITEBYTECODE='1'),
    )
    assert proc.returncode == 0, proc.stderr  # no exception
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if 'skip' in out:
        pytest.skip(out['skip'])
    return out


# --- parameters --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    'key,value,allowed',
    [
        ('process_layout', 'foo', ['per_node', 'composed']),
        ('realtime_priority', '99', ['0', '98']),
        ('realtime_priority', '-1', ['0', '98']),
        ('realtime_priority', '1.5', ['0', '98']),
        ('loop_cpus', '7-9', ['auto', str(sorted(os.sched_getaffinity(0)))]),
        ('loop_cpus', 'x', ['auto', str(sorted(os.sched_getaffinity(0)))]),
        ('observer_nice', '20', ['0', '19']),
        ('spin_ahead', '0.5', ['0', '0.01']),
    ],
)
def test_bad_realtime_parameters(key, value, allowed):
    for call in (
        lambda: params.parse_assignment(f'{key}={value}'),
        lambda: params.validate_value(key, value),
    ):
        with pytest.raises(ConfigError) as err:
            call()
        msg = str(err.value)
        assert '\n' not in msg
        assert f"'{key}'" in msg and repr(value) in msg and 'allowed' in msg
        for word in allowed:
            assert word in msg.split('allowed')[-1], (word, msg)


@pytest.mark.parametrize(
    'key,value,expected',
    [
        ('process_layout', 'composed', 'composed'),
        ('realtime_priority', '98', 98),
        ('realtime_priority', '0', 0),
        ('loop_cpus', '', ''),
        ('loop_cpus', 'auto', 'auto'),
        ('loop_cpus', '0', '0'),
        ('lock_memory', 'false', False),
        ('observer_nice', '19', 19),
    ],
)
def test_good_realtime_parameters(key, value, expected):
    assert params.validate_value(key, value) == expected
    assert params.load_config(overrides=[f'{key}={value}'])[key] == expected
