"""
The dispatch loop's fallback: LeanLoop where rclpy has what it needs, else the stock executor.

* (1) Unit, in this process (own rclpy context, SHM, a private domain): on the installed rclpy
  the check (``lean_loop_missing``) names nothing and ``make_dispatch_loop`` returns a LeanLoop
  without a warning. With one internal missing -- the WaitSet binding (a stand-in of
  ``rclpy_implementation`` without it), a WaitSet whose constructor or a method changed, or one
  attribute / method of a fake node, subscription, timer, TimeSource or clock -- the factory
  returns the ExecutorLoop and logs exactly one WARN line naming that item and the slower
  standard executor. ``MAGLEV_DISPATCH=executor`` forces the fallback (one WARN naming it);
  another value is a ConfigError (``maglev run``: one line, exit 2, nothing started). Both loops
  deliver a message and fire a timer.
* (2) Integration over real processes: 2 s lockstep ``maglev run`` (ramp, gusts, realistic
  sensors, seed 7), normal and with ``MAGLEV_DISPATCH=executor`` in every node process, for
  ``per_node`` and ``composed``: exit 0, 2000 steps; no fallback WARN in the normal run; in the
  forced run exactly one per node process (its pid and node names, matched against the runner's
  process table); the plant's state logs bit-identical (np.array_equal). Steps/s of both printed.

Every ROS process gets FASTDDS_BUILTIN_TRANSPORTS=SHM and a private ROS_DOMAIN_ID.
Four runs of 2 s simulated; about 1 min wall on the shared 2-core machine.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
import types

from _testbed import LOG_KEYS, MAGLEV, run_graph, SCENARIO
from conftest import claim_domain_id, release_domain_id
from maglev_ros import runner
from maglev_ros.params import ConfigError
from maglev_ros.ros.nodes import _common
from maglev_ros.ros.nodes._common import (
    DISPATCH_ENV,
    ExecutorLoop,
    lean_loop_missing,
    LeanLoop,
    make_dispatch_loop,
)
import numpy as np
import pytest
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

FALLBACK = 'falling back to the slower standard rclpy SingleThreadedExecutor'


class Logger:
    """Records what a node logs (severity, message)."""

    def __init__(self):
        self.lines: list[tuple[str, str]] = []

    def warning(self, msg, **_kw):
        self.lines.append(('WARN', msg))

    warn = warning

    def info(self, msg, **_kw):
        self.lines.append(('INFO', msg))

    @property
    def warnings(self) -> list[str]:
        return [m for s, m in self.lines if s == 'WARN']


@pytest.fixture(scope='module')
def context():
    """Give an rclpy context of its own, SHM only, on a domain no other test run holds."""
    domain = claim_domain_id()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('FASTDDS_BUILTIN_TRANSPORTS', 'SHM')
        mp.setenv('ROS_DOMAIN_ID', str(domain))
        ctx = Context()
        rclpy.init(context=ctx)
        try:
            yield ctx
        finally:
            rclpy.shutdown(context=ctx)
            release_domain_id(domain)


@pytest.fixture
def node(context, monkeypatch):
    """
    Build a real node as the testbed builds them.

    use_sim_time (TimeSource with a /clock subscription), a raw subscription, a lazy one, a timer;
    its logger recorded.
    """
    monkeypatch.delenv(DISPATCH_ENV, raising=False)
    n = Node(
        'dispatch_probe',
        context=context,
        parameter_overrides=[Parameter('use_sim_time', value=True)],
    )
    n.got = []
    n.create_subscription(
        String, 'dispatch_probe/a', lambda m: n.got.append(('a', m)), 10, raw=True
    )
    lazy = n.create_subscription(String, 'dispatch_probe/b', lambda m: n.got.append(('b', m)), 10)
    n.lazy_subscriptions = [(lazy, lambda: True)]
    n.ticks = []
    # on the steady clock: a ROS-time timer waits for /clock, which nobody publishes here
    n.create_timer(0.01, lambda: n.ticks.append(1), clock=Clock(clock_type=ClockType.STEADY_TIME))
    log = Logger()
    n.get_logger = lambda: log
    n.log = log
    try:
        yield n
    finally:
        n.destroy_node()


@pytest.fixture
def executor(context, node):
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    try:
        yield ex
    finally:
        ex.shutdown(timeout_sec=1.0)


# --- (1) the check and the factory ---------------------------------------------------------------


def test_check_passes_on_installed_rclpy(node, executor):
    assert node._time_source._clock_sub is not None  # the /clock path is checked too
    assert lean_loop_missing([node]) == []
    loop = make_dispatch_loop(node, executor)
    assert type(loop) is LeanLoop
    assert node.log.warnings == []


def _rclpy_stand_in(**replace):
    """Return the rcl binding with attributes replaced (None: deleted)."""
    real = _common._rclpy
    attrs = {k: getattr(real, k) for k in dir(real) if not k.startswith('__')}
    attrs.update(replace)
    return types.SimpleNamespace(**{k: v for k, v in attrs.items() if v is not None})


class WaitSetNoReady:
    """A WaitSet whose ``get_ready_entities`` is gone (renamed in a patch release, say)."""

    def __init__(self, *args):
        self.args = args

    def add_subscription(self, h): ...
    def add_timer(self, h): ...
    def clear_entities(self): ...
    def wait(self, ns): ...


def _waitset_new_signature(*args):
    raise TypeError('WaitSet(): incompatible constructor arguments')


@pytest.mark.parametrize(
    'replace,named',
    [
        ({'WaitSet': None}, 'rclpy_implementation.WaitSet()'),
        (
            {'WaitSet': _waitset_new_signature},
            'rclpy_implementation.WaitSet(1, 0, 1, 0, 0, 0, context) (TypeError: WaitSet(): ',
        ),
        ({'WaitSet': WaitSetNoReady}, 'WaitSet.get_ready_entities()'),
    ],
)
def test_waitset_missing_falls_back_with_one_warn(node, executor, monkeypatch, replace, named):
    monkeypatch.setattr(_common, '_rclpy', _rclpy_stand_in(**replace))
    assert [m for m in lean_loop_missing([node]) if m.startswith(named)], named
    loop = make_dispatch_loop([node], executor)
    assert type(loop) is ExecutorLoop and loop.executor is executor
    assert len(node.log.lines) == 1, node.log.lines
    (line,) = node.log.warnings
    assert named in line and FALLBACK in line
    assert f'process {os.getpid()}: dispatch_probe' in line


# Fakes of what LeanLoop reads: every item present by default; one left out per case.
def _obj(name: str, attrs: dict, omit: str):
    """Return an instance of a class ``name`` with ``attrs`` as class attributes, less ``omit``."""
    return type(name, (), {k: v for k, v in attrs.items() if f'{name}.{k}' != omit})()


def _fake_node(context, omit: str):
    def fn(*a):
        return None

    sub_handle = _obj('SubHandle', {'pointer': 1, 'take_message': fn}, omit)
    sub = _obj(
        'Sub', {'handle': sub_handle, 'msg_type': String, 'raw': True, 'callback': fn}, omit
    )
    timer_handle = _obj(
        'TimerHandle', {'pointer': 2, 'call_timer': fn, 'is_timer_ready': fn}, omit
    )
    timer_clock = types.SimpleNamespace(clock_type=ClockType.STEADY_TIME)
    timer = _obj('Timer', {'handle': timer_handle, 'callback': fn, 'clock': timer_clock}, omit)
    clock_handle = _obj(
        'ClockHandle', {'set_ros_time_override': fn, '__enter__': fn, '__exit__': fn}, omit
    )
    clock = _obj('Clock', {'handle': clock_handle}, omit)
    ts = _obj(
        'TimeSource',
        {'_clock_sub': sub, '_last_time_set': None, '_associated_clocks': [clock]},
        omit,
    )
    log = Logger()
    node = _obj(
        'Node',
        {
            '_subscriptions': [sub],
            '_timers': [timer],
            'subscriptions': [sub],
            'timers': [timer],
            'context': context,
            '_time_source': ts,
            'get_name': lambda self: 'fake',
            'get_logger': lambda self: log,
        },
        omit,
    )
    return node, log


class FakeExecutor:
    def __init__(self):
        self.nodes = []

    def add_node(self, node):
        self.nodes.append(node)
        return True


# what the check names, for each item left out of the fakes
OMITTED = {
    'Node._subscriptions': 'Node._subscriptions',
    'Node._time_source': 'Node._time_source',
    'Sub.raw': 'Subscription.raw',
    'Sub.callback': 'Subscription.callback',
    'SubHandle.pointer': 'Subscription.handle.pointer',
    'SubHandle.take_message': 'Subscription.handle.take_message()',
    'TimerHandle.call_timer': 'Timer.handle.call_timer()',
    'TimerHandle.is_timer_ready': 'Timer.handle.is_timer_ready()',
    'TimeSource._last_time_set': 'TimeSource._last_time_set',
    'TimeSource._associated_clocks': 'TimeSource._associated_clocks',
    'ClockHandle.set_ros_time_override': 'Clock.handle.set_ros_time_override()',
}


def test_complete_fake_node_passes(context, monkeypatch):
    """The fakes below are complete: what makes each case fall back is the one item left out."""
    monkeypatch.delenv(DISPATCH_ENV, raising=False)
    node, log = _fake_node(context, omit='')
    assert lean_loop_missing([node]) == []
    assert type(make_dispatch_loop(node, FakeExecutor())) is LeanLoop and log.lines == []


@pytest.mark.parametrize('omit', list(OMITTED))
def test_fake_node_missing_internal_falls_back_with_one_warn(context, monkeypatch, omit):
    monkeypatch.delenv(DISPATCH_ENV, raising=False)
    node, log = _fake_node(context, omit)
    assert lean_loop_missing([node]) == [OMITTED[omit]]
    ex = FakeExecutor()
    loop = make_dispatch_loop([node], ex)
    assert type(loop) is ExecutorLoop and ex.nodes == [node]  # the executor holds the node
    assert len(log.lines) == 1, log.lines
    (line,) = log.warnings
    assert OMITTED[omit] in line and FALLBACK in line


def test_env_forces_fallback(node, executor, monkeypatch):
    monkeypatch.setenv(DISPATCH_ENV, 'executor')
    loop = make_dispatch_loop(node, executor)
    assert type(loop) is ExecutorLoop
    (line,) = node.log.warnings
    assert f'{DISPATCH_ENV}=executor' in line and FALLBACK in line and len(node.log.lines) == 1
    monkeypatch.setenv(DISPATCH_ENV, 'auto')
    assert type(make_dispatch_loop(node, executor)) is LeanLoop and len(node.log.lines) == 1
    monkeypatch.setenv(DISPATCH_ENV, 'lean-please')
    with pytest.raises(ConfigError, match=f"{DISPATCH_ENV}.*'lean-please'.*auto, executor"):
        make_dispatch_loop(node, executor)


@pytest.mark.parametrize('kind', ['lean', 'executor'])
def test_both_loops_dispatch_messages_and_timers(node, executor, monkeypatch, kind):
    monkeypatch.setenv(DISPATCH_ENV, 'executor' if kind == 'executor' else 'auto')
    if kind == 'executor':  # an executor without the node: the fallback adds it
        executor.remove_node(node)
        assert node not in executor.get_nodes()
    loop = make_dispatch_loop(node, executor)
    assert type(loop) is (ExecutorLoop if kind == 'executor' else LeanLoop)
    pub_a = node.create_publisher(String, 'dispatch_probe/a', 10)
    pub_b = node.create_publisher(String, 'dispatch_probe/b', 10)
    assert loop.service_due
    loop.spin_once(0.01)
    assert not loop.service_due  # served on the first turn; due again after service_period
    for _ in range(500):
        if {k for k, _m in node.got} == {'a', 'b'} and node.ticks:
            break
        pub_a.publish(String(data='x'))
        pub_b.publish(String(data='y'))
        loop.spin_once(0.01)
    kinds = dict(node.got)
    assert set(kinds) == {'a', 'b'} and node.ticks, (node.got, node.ticks)
    # the raw subscription gets CDR bytes, the other a message: the same in both loops
    assert isinstance(kinds['a'], bytes) and kinds['b'].data == 'y'


def test_bad_dispatch_env_exits_2_before_any_process(ros_env, tmp_path):
    summary = tmp_path / 's.json'
    proc = subprocess.run(
        [*MAGLEV, 'run', '--no-record', '--no-monitor', '--summary-json', str(summary)],
        env=dict(ros_env, **{DISPATCH_ENV: 'fast'}),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert f"'{DISPATCH_ENV}'" in line and "'fast'" in line and 'auto, executor' in line
    assert 'started' not in proc.stderr and not summary.exists()


# --- (2) real processes: the same run, only slower -----------------------------------------------

WARN_LINE = re.compile(
    r'^\[WARN\] \[[^\]]*\] \[(\w+)\]: dispatch \(process (\d+): ([\w, ]+)\): '
    + re.escape(f'{DISPATCH_ENV}=executor; {FALLBACK}')
    + '$'
)


def fallback_warnings(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if 'WARN' in ln and 'dispatch' in ln]


@pytest.mark.parametrize('layout', ['per_node', 'composed'])
def test_forced_fallback_gives_the_same_run(ros_env, tmp_path, layout):
    assert ros_env['FASTDDS_BUILTIN_TRANSPORTS'] == 'SHM'
    base = {k: v for k, v in ros_env.items() if k != DISPATCH_ENV}
    sets = SCENARIO + [f'process_layout={layout}']
    runs = {
        'lean': run_graph(base, tmp_path, 'lean', sets, 2.0),
        'executor': run_graph(
            dict(base, **{DISPATCH_ENV: 'executor'}), tmp_path, 'executor', sets, 2.0
        ),
    }
    for kind, r in runs.items():
        assert r.rc == 0, f'{kind}: {r.stderr[-2000:]}'
        assert r.summary['steps'] == 2000 and r.summary['completed'] is True, kind
        assert r.summary['runner']['process_layout'] == layout
    with open('/proc/loadavg') as f:
        load = f.read().split()[0]
    print(
        f"{layout}: LeanLoop {runs['lean'].summary['steps_per_second']:.0f} steps/s, "
        f"executor {runs['executor'].summary['steps_per_second']:.0f} steps/s "
        f'(load {load})'
    )
    lean, fb = runs['lean'], runs['executor']
    assert fallback_warnings(lean.stderr) == []
    # exactly one line per node process: its pid and its nodes
    procs = fb.summary['runner']['processes']
    pids = {str(v['pid']): name for name, v in fb.summary['runner']['nodes'].items()}
    seen: dict[str, list[str]] = {}
    for ln in fallback_warnings(fb.stderr):
        m = WARN_LINE.match(ln)
        assert m, ln
        logger, pid, names = m.groups()
        assert pid in pids, (ln, pids)
        assert pid not in seen, f'two fallback lines from process {pid}'
        seen[pid] = names.split(', ')
        assert logger == seen[pid][0]
    assert len(seen) == len(procs) == (4 if layout == 'per_node' else 1)
    for pid, names in seen.items():
        assert sorted(names) == sorted(procs[pids[pid]]), (pid, names)
    # the same run: the plant's log bit for bit (and there is something to compare)
    assert np.ptp(lean.log['lift']) > 0 and np.ptp(lean.log['speed']) > 0
    for key in LOG_KEYS:
        a, b = lean.log[key], fb.log[key]
        assert a.shape == b.shape == (2000,), (key, a.shape, b.shape)
        assert np.array_equal(a, b, equal_nan=True), (
            f'{key} differs: first at step {int(np.argmax(a != b))}, max |diff| '
            f'{np.nanmax(np.abs(a - b)):.3g}'
        )
    assert set(procs) == (set(runner.CORE_NODES) if layout == 'per_node' else {'loop'})


# --- (4) composed: one /clock subscription for the process ---------------------------------------


def test_composed_nodes_share_one_time_source(context):
    from maglev_ros.ros.nodes.composed_loop import share_time_source
    from rosgraph_msgs.msg import Clock as ClockMsg

    sim = [Parameter('use_sim_time', value=True)]
    owner = Node('clock_owner', context=context, parameter_overrides=sim)
    others = [Node(f'clock_user_{i}', context=context, parameter_overrides=sim) for i in range(2)]
    wall = Node('clock_wall', context=context)  # use_sim_time false: left alone
    nodes = [owner, *others, wall]
    ex = SingleThreadedExecutor(context=context)
    try:
        for n in nodes:
            ex.add_node(n)
        assert all(n._time_source._clock_sub is not None for n in (owner, *others))
        assert share_time_source(owner, [*others, wall]) == 2
        # the others' /clock subscriptions are gone; the owner's TimeSource sets their clocks
        assert all(n._time_source._clock_sub is None for n in others)
        assert sum(1 for s in owner.subscriptions if s.topic_name == '/clock') == 1
        pub = owner.create_publisher(ClockMsg, '/clock', 10)
        loop = make_dispatch_loop(nodes, ex)
        for ns in (1_000_000, 2_500_000_000):
            pub.publish(_clock(ns))
            end = time.monotonic() + 5.0
            while time.monotonic() < end and owner.get_clock().now().nanoseconds != ns:
                loop.spin_once(0.05)
            assert [n.get_clock().now().nanoseconds for n in (owner, *others)] == [ns] * 3
            assert wall.get_clock().now().nanoseconds > 1_000_000_000_000_000_000  # wall time
        assert all(n.get_parameter('use_sim_time').value for n in (owner, *others))
    finally:
        ex.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()


def _clock(ns: int):
    from rosgraph_msgs.msg import Clock as ClockMsg

    msg = ClockMsg()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
    return msg
