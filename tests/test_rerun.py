"""
rerun view: an MCAP log converted to .rrd and the live bridge, read back with rerun.

An MCAP log converted to .rrd (``maglev view LOG --rrd OUT``) and the live bridge (``maglev view
--rrd OUT``), read back with rerun's own reader (``rerun.chunk.RrdReader``): entities, sample
counts, the ``sim_time`` timeline from the stamps. Missing rerun -> install hint.

Wall time: about 5 s.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import signal
import subprocess
import sys

from maglev_ros.io import mcap_io
from maglev_ros.io import topics as T
from maglev_ros.monitor.fields import MONITOR_EIGENVALUE_FIELDS, MONITOR_MARGIN_FIELDS
import numpy as np
import pytest

pytest.importorskip('rerun')
from rerun.chunk import RrdReader  # noqa: E402
from rosbags.typesys import get_typestore, Stores  # noqa: E402

HELPERS = Path(__file__).parent / 'helpers'
TS = get_typestore(Stores.ROS2_JAZZY)
N = 500  # control steps at 1 kHz
MONITOR_EVERY = 100
FLAGS = [
    (0, 'ok'),
    (0, 'ok'),
    (1, 'approaching A: 5 %'),
    (1, 'approaching A: 3 %'),
]  # + ERROR below


def _cdr(obj, type_name):
    data = bytes(TS.serialize_cdr(obj, type_name))
    return data + b'\x00' * (-len(data) % 4)


def _header(stamp):
    sec, nsec = divmod(stamp, 1_000_000_000)
    return TS.types['std_msgs/msg/Header'](
        stamp=TS.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=''
    )


def _js(stamp, names, values):
    return _cdr(
        TS.types['sensor_msgs/msg/JointState'](
            header=_header(stamp),
            name=list(names),
            position=np.array(values, dtype=float),
            velocity=np.array([], dtype=float),
            effort=np.array([], dtype=float),
        ),
        'sensor_msgs/msg/JointState',
    )


def _diag(stamp, level, message):
    st = TS.types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level,
        name='maglev monitor: critical_speed',
        message=message,
        hardware_id='',
        values=[],
    )
    return _cdr(
        TS.types['diagnostic_msgs/msg/DiagnosticArray'](header=_header(stamp), status=[st]),
        'diagnostic_msgs/msg/DiagnosticArray',
    )


@pytest.fixture(scope='module')
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp('rerun') / 'log.mcap'
    flags = FLAGS + [(2, 'past critical speed A')]
    with mcap_io.McapRecordingWriter(path) as w:
        for topic in (
            T.PLANT_STATE,
            T.AERO_STATE,
            T.CONTROLLER_COMMAND,
            T.MONITOR_EIGENVALUES,
            T.MONITOR_MARGINS,
            T.DIAGNOSTICS,
        ):
            w.add_channel(topic, T.TOPIC_TYPES[topic])
        for k in range(N):
            stamp = T.stamp_of_step(k, 1000.0)
            log_time = 10**18 + stamp
            plant = [0.01 + 1e-4 * math.sin(0.02 * k), 0.0, 17.9, 0.0, 179.0, -5000.0]
            w.write(T.PLANT_STATE, _js(stamp, T.PLANT_STATE_FIELDS, plant), log_time, stamp)
            w.write(
                T.AERO_STATE,
                _js(stamp, T.AERO_STATE_FIELDS, [150.0 + 0.01 * k, 10.7, -5000.0]),
                log_time,
                stamp,
            )
            w.write(
                T.CONTROLLER_COMMAND,
                _js(stamp, T.COMMAND_FIELDS, [179.0 + k * 1e-3, 179.0]),
                log_time,
                stamp,
            )
            if k % MONITOR_EVERY == 0:
                i = k // MONITOR_EVERY
                eig = {n: float('nan') for n in MONITOR_EIGENVALUE_FIELDS}
                eig.update(
                    model_pair_real=-0.2 + 0.01 * i,
                    model_pair_imag=6.3,
                    model_real_root=-4.5,
                    model_continuous_pair_real=-0.25,
                    model_continuous_pair_imag=6.35,
                    model_continuous_real_root=-4.4,
                    data_pair_real=-0.19,
                    data_pair_imag=6.31,
                    data_pair_damping=0.03,
                    data_real_root=-4.6,
                    data_valid=1.0 if i >= 1 else 0.0,
                )
                w.write(
                    T.MONITOR_EIGENVALUES,
                    _js(stamp, list(eig), list(eig.values())),
                    log_time,
                    stamp,
                )
                mar = dict.fromkeys(MONITOR_MARGIN_FIELDS, 0.0)
                mar.update(speed_margin_fraction=0.1 - 0.02 * i)
                w.write(
                    T.MONITOR_MARGINS, _js(stamp, list(mar), list(mar.values())), log_time, stamp
                )
                level, message = flags[i]
                w.write(T.DIAGNOSTICS, _diag(stamp, level, message), log_time, stamp)
    return path


def rows(rrd: Path) -> tuple[dict[str, int], dict[str, list[int]]]:
    counts: dict[str, int] = {}
    times: dict[str, list[int]] = {}
    for chunk in RrdReader(rrd).stream():
        if chunk.is_static or 'sim_time' not in chunk.timeline_names:
            continue
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
        times.setdefault(chunk.entity_path, []).extend(
            chunk.to_record_batch().column('sim_time').cast('int64').to_pylist()
        )
    return counts, times


def test_log_to_rrd(tmp_path, log, maglev_cmd):
    out = tmp_path / 'log.rrd'
    r = subprocess.run(
        maglev_cmd + ['view', str(log), '--rrd', str(out), '--view-rate', '0'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    counts, times = rows(out)
    n_mon = N // MONITOR_EVERY
    for field in T.PLANT_STATE_FIELDS:
        assert counts[f'/plant/{field}'] == N
    for entity in ('/aero/speed', '/aero/lift', '/aero/wind_speed', '/controller/voltage'):
        assert counts[entity] == N
    assert counts['/monitor/eigenvalues/model'] == n_mon
    assert counts['/monitor/eigenvalues/continuous'] == n_mon
    assert counts['/monitor/eigenvalues/data'] == n_mon - 1  # not while data_valid = 0
    assert counts['/monitor/damping_ratio'] == n_mon - 1
    assert counts['/monitor/margin'] == n_mon
    assert (
        counts['/monitor/flags'] == 4
    )  # OK once, WARN twice (message changed), ERROR (the repeat OK is not)
    assert counts['/monitor/eig/model_pair_real'] == n_mon  # every finite channel as a scalar
    assert '/monitor/eig/model_current' not in counts  # NaN channels are not logged
    assert sorted(times['/plant/gap']) == [
        T.stamp_of_step(k, 1000.0) for k in range(N)
    ]  # timeline = stamps
    assert sorted(times['/monitor/flags']) == [
        T.stamp_of_step(k, 1000.0) for k in (0, 200, 300, 400)
    ]


def test_points_are_the_eigenvalues(tmp_path, log):
    from maglev_ros.io.rerun_view import convert_mcap

    out = tmp_path / 'b.rrd'
    counts, report = convert_mcap(log, out, view_rate=0.0)
    assert report.complete and counts['plant/gap'] == N
    for chunk in RrdReader(out).stream():
        if chunk.entity_path == '/monitor/eigenvalues/model' and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(c for c in batch.schema.names if 'positions' in c.lower())
            first = batch.column(col)[0].as_py()
            # the pair, its conjugate and the real root (rerun stores float32)
            np.testing.assert_allclose(first, [[-0.2, 6.3], [-0.2, -6.3], [-4.5, 0.0]], rtol=1e-6)
            break
    else:
        pytest.fail('no eigenvalue points')


def _live_bridge_to_rrd(ros_env, maglev_cmd, out: Path, steps: int, extra=()) -> dict:
    """Run ``maglev view --rrd OUT`` on the fake publisher's ``steps`` steps; its last report."""
    view = subprocess.Popen(
        maglev_cmd + ['view', '--rrd', str(out), *extra],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        pub = subprocess.run(
            [sys.executable, str(HELPERS / 'fake_publisher.py'), str(steps), '1000']
            + ['nowait=/clock'],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert pub.returncode == 0, pub.stderr
        view.send_signal(signal.SIGINT)
        log_text, _ = view.communicate(timeout=30)
    finally:
        if view.poll() is None:
            view.kill()
    assert view.returncode == 0, log_text
    return json.loads(pub.stdout.strip().splitlines()[-1])


def test_live_bridge_to_rrd(ros_env, tmp_path, maglev_cmd):
    out = tmp_path / 'live.rrd'
    report = _live_bridge_to_rrd(ros_env, maglev_cmd, out, 500, ['--view-rate', '0'])
    assert report['sent'][T.PLANT_STATE] == 500
    counts, times = rows(out)
    assert counts['/plant/gap'] == 500 and counts['/plant/current'] == 500
    assert sorted(times['/plant/gap']) == [k * 1_000_000 for k in range(500)]
    assert counts['/monitor/flags'] == 1  # always OK: logged once


def test_missing_rerun_gives_install_hint(tmp_path, log):
    code = (
        'import sys; sys.modules["rerun"] = None; from maglev_ros.cli import main; '
        f'sys.exit(main(["view", {str(log)!r}, "--rrd", {str(tmp_path / "x.rrd")!r}]))'
    )
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert 'pip install rerun-sdk==0.41.0' in r.stderr and 'Traceback' not in r.stderr


def test_spawn_gives_the_viewer_path_to_the_spawn_only(monkeypatch):
    # the venv's viewer goes to rerun's spawn as executable_path; the process-wide PATH that every
    # later child of this process inherits is left alone
    import os

    import rerun as rr
    from maglev_ros.io import rerun_view

    spawns = []
    monkeypatch.setattr(rr, 'spawn', lambda **kwargs: spawns.append(kwargs))
    monkeypatch.setenv('PATH', '/usr/bin:/bin')
    venv_viewer = str(Path(sys.executable).parent / 'rerun')
    with rerun_view.RerunView('spawn') as view:
        assert len(spawns) == 1
        assert spawns[0]['recording'] is view.rec
        assert spawns[0]['executable_path'] == venv_viewer
        assert spawns[0]['default_blueprint'] is not None  # the layout goes with the stream
    assert os.environ['PATH'] == '/usr/bin:/bin'


# --- the layout (blueprint), the view rate, size ------------------------------------------------


def test_default_view_rate_keeps_every_tenth_1khz_sample(tmp_path, log):
    from maglev_ros.io.rerun_view import convert_mcap

    out = tmp_path / 'rate.rrd'
    convert_mcap(log, out)  # default 100 Hz
    counts, times = rows(out)
    assert counts['/plant/gap'] == N // 10
    assert sorted(times['/plant/gap']) == [T.stamp_of_step(k, 1000.0) for k in range(0, N, 10)]
    assert counts['/gap/gap_mm'] == N // 10
    n_mon = N // MONITOR_EVERY
    assert counts['/monitor/eig/model_pair_real'] == n_mon  # 10 Hz series are kept whole
    assert counts['/real_parts/pair/sampled_model'] == n_mon


def test_story_series_are_in_display_units(tmp_path, log):
    from maglev_ros.io.rerun_view import convert_mcap

    out = tmp_path / 'units.rrd'
    convert_mcap(log, out, view_rate=0.0)
    mcap = {m.topic: m for m in mcap_io.McapRecordingReader(log).messages([T.PLANT_STATE])}
    assert mcap
    first = {}
    for chunk in RrdReader(out).stream():
        if chunk.is_static or chunk.entity_path not in ('/gap/gap_mm', '/plant/gap'):
            continue
        batch = chunk.to_record_batch()
        col = next(c for c in batch.schema.names if 'scalars' in c.lower())
        first.setdefault(chunk.entity_path, batch.column(col)[0].as_py()[0])
    assert first['/gap/gap_mm'] == pytest.approx(1e3 * first['/plant/gap'], rel=1e-12)


def _blueprint_views(rrd: Path) -> dict[str, tuple[str, str]]:
    reader = RrdReader(rrd)
    stores = reader.blueprints()
    assert stores, 'no blueprint in the .rrd'
    views = {}
    for chunk in reader.stream(store=stores[0]):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if 'ViewBlueprint:display_name' in names:
            name = batch.column('ViewBlueprint:display_name').to_pylist()[0][0]
            kind = batch.column('ViewBlueprint:class_identifier').to_pylist()[0][0]
            origin = batch.column('ViewBlueprint:space_origin').to_pylist()[0][0]
            views[name] = (kind, origin)
    return views


def test_every_rrd_carries_the_layout(tmp_path, log, ros_env, maglev_cmd):
    from maglev_ros.io.rerun_blueprint import S_PLANE, VIEWS
    from maglev_ros.io.rerun_view import convert_mcap

    out = tmp_path / 'layout.rrd'
    convert_mcap(log, out)
    views = _blueprint_views(out)
    assert {name: origin for name, (_, origin) in views.items()} == {
        name: f'/{origin}' for name, origin in VIEWS.items()
    }
    assert views['s-plane (1/s)'][0] == '2D' and views['Diagnostics'][0] == 'TextLog'
    assert views['Gap (mm)'] == ('TimeSeries', '/gap')
    assert S_PLANE == 'monitor/eigenvalues'
    # the live bridge's file too
    live = tmp_path / 'live_layout.rrd'
    _live_bridge_to_rrd(ros_env, maglev_cmd, live, 200)
    assert set(_blueprint_views(live)) == set(VIEWS)


def test_bad_view_rate_is_one_line_exit_2(tmp_path, log, maglev_cmd):
    out = tmp_path / 'bad.rrd'
    r = subprocess.run(
        maglev_cmd + ['view', str(log), '--rrd', str(out), '--view-rate', '-1'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "'--view-rate'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()


@pytest.mark.parametrize('case', ['missing', 'truncated', 'not_mcap', 'zero_length'])
def test_bad_log_is_one_line_exit_2_and_nothing_written(tmp_path, log, maglev_cmd, case):
    src = tmp_path / f'{case}.mcap'
    if case == 'truncated':
        src.write_bytes(log.read_bytes()[: len(log.read_bytes()) // 2])
    elif case == 'not_mcap':
        src.write_bytes(b'this is not an mcap file\n' * 10)
    elif case == 'zero_length':
        src.write_bytes(b'')
    out = tmp_path / 'out' / 'bad.rrd'
    r = subprocess.run(
        maglev_cmd + ['view', str(src), '--rrd', str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and 'Traceback' not in r.stderr
    assert not out.exists()
    assert not out.parent.exists() or not list(out.parent.iterdir())  # no partial file either


def test_wall_time_beside_the_stamps(tmp_path, log):
    from maglev_ros.io.rerun_view import convert_mcap

    out = tmp_path / 'wall.rrd'
    convert_mcap(log, out, view_rate=0.0)
    logged = sorted(
        m.log_time for m in mcap_io.McapRecordingReader(log).messages([T.PLANT_STATE])
    )
    walls = []
    for chunk in RrdReader(out).stream():
        if chunk.entity_path == '/plant/gap' and not chunk.is_static:
            assert 'wall_time' in chunk.timeline_names and 'sim_time' in chunk.timeline_names
            walls += chunk.to_record_batch().column('wall_time').cast('int64').to_pylist()
    assert sorted(walls) == logged  # the MCAP log time of every sample
