"""
The path a ROS 2 Jazzy user takes: ``colcon build`` the package, source it, run an entry point.

The package sources are copied into ``<tmp>/ws/src/maglev_ros`` first, because the repository
itself must not be crawled (its ``.venv`` holds the ``share/<pkg>/package.xml`` of every ROS
wheel, which colcon would take for packages to build) and must not get build artefacts.
colcon runs with ``--merge-install`` so the executables land in ``install/lib/maglev_ros/``
exactly where ``ros2 run maglev_ros <exe>`` looks.

Environment: the child processes get a minimal environment (``env -i`` style) so that a
developer's sourced ROS underlay (``AMENT_PREFIX_PATH``, ``COLCON_PREFIX_PATH``, ``PYTHONPATH``)
cannot leak in: ``PATH`` starts with the venv's ``bin`` (colcon and the Python that builds and
runs the package: on this machine rclpy and friends come from PyPI wheels in the venv, not from
``/opt/ros/jazzy``), ``HOME`` points into the temporary directory (colcon reads ``~/.colcon``),
the desktop-notification extension is blocked (no display in CI). Sourcing ``install/setup.sh``
then sets ``PYTHONPATH`` and ``AMENT_PREFIX_PATH`` to the workspace, and the test checks that the
installed copy -- not the editable one in the venv -- is what runs, with its ``msg_config``
found through the ament index. No network is needed. Wall time: about 5 s.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
NODES = ('plant', 'aero', 'sensor', 'controller', 'monitor', 'recorder', 'rerun_bridge')


def _env(tmp: Path) -> dict[str, str]:
    env = {
        'PATH': f'{BIN}{os.pathsep}/usr/local/bin{os.pathsep}/usr/bin{os.pathsep}/bin',
        'HOME': str(tmp),
        'LANG': 'C.UTF-8',
        'FASTDDS_BUILTIN_TRANSPORTS': 'SHM',
        'OPENBLAS_NUM_THREADS': '1',
        'COLCON_EXTENSION_BLOCKLIST': 'colcon_core.event_handler.desktop_notification',
    }
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Path:
    colcon = BIN / 'colcon'
    assert colcon.exists(), f'{colcon} missing: colcon-common-extensions is in requirements.txt'
    ws = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(
        REPO,
        ws / 'src' / 'maglev_ros',
        ignore=shutil.ignore_patterns(
            '.venv',
            '.git',
            'build',
            'install',
            'log',
            'out',
            'runs',
            'bags',
            'tests',
            'docs',
            'benchmarks',
            '__pycache__',
            '*.egg-info',
            '.pytest_cache',
            '*.mcap',
            '*.rrd',
        ),
    )
    proc = subprocess.run(
        [
            str(colcon),
            '--log-base',
            str(ws / 'log'),
            'build',
            '--merge-install',
            '--base-paths',
            str(ws / 'src'),
            '--build-base',
            str(ws / 'build'),
            '--install-base',
            str(ws / 'install'),
            '--event-handlers',
            'console_direct-',
        ],
        cwd=ws,
        env=_env(ws),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert 'Summary: 1 package finished' in proc.stdout, proc.stdout[-3000:]
    return ws


def _sourced(ws: Path, command: str) -> subprocess.CompletedProcess:
    script = f'set -e; cd "{ws}"; . install/setup.sh; {command}'
    return subprocess.run(
        ['bash', '-c', script], env=_env(ws), capture_output=True, text=True, timeout=120
    )


def test_entry_points_installed(workspace):
    lib = workspace / 'install' / 'lib' / 'maglev_ros'
    for exe in ('maglev',) + NODES:
        assert (lib / exe).is_file() and os.access(lib / exe, os.X_OK), exe
    share = workspace / 'install' / 'share'
    assert (share / 'maglev_ros' / 'package.xml').is_file()
    assert (share / 'maglev_ros' / 'msg_config' / 'params.yaml').is_file()
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'maglev_ros').is_file()


def test_sourced_entry_point_runs(workspace):
    proc = _sourced(workspace, 'install/lib/maglev_ros/maglev analyze critical --json')
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r['critical_speed_A_kmh'] == pytest.approx(721.7, abs=0.05)
    assert r['sampled_critical_speed_A_kmh'] == pytest.approx(668.7, abs=0.5)


def test_sourced_environment_uses_the_workspace(workspace):
    code = 'import maglev_ros.params as p; print(p.__file__); print(p.config_dir())'
    proc = _sourced(workspace, f'echo "$AMENT_PREFIX_PATH"; python -c "{code}"')
    assert proc.returncode == 0, proc.stderr
    prefix, module, config = proc.stdout.split()
    install = workspace / 'install'
    assert Path(prefix) == install
    assert Path(module).is_relative_to(install / 'lib')  # the colcon-installed copy
    assert Path(config) == install / 'share' / 'maglev_ros' / 'msg_config'
