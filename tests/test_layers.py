"""
The layers: everything outside ``maglev_ros.ros`` imports without ROS (no rclpy).

The model, the testbed logic, the monitor, the file formats, the parameter schema, the runner and
the CLI must work on a machine without a ROS install (``maglev analyze`` needs no ROS), and the
nodes must stay thin wrappers. Each module is imported in a fresh interpreter in which rclpy and
the ROS message packages cannot be imported, so a module that imports one at load time fails
here, not on a user's machine. Importing rclpy lazily inside a function (the ``replay`` and
``analyze log`` commands do) is fine: that runs only when the function is called.

Modules are found with ``pkgutil.walk_packages``, so a new module is covered without editing this
file. Wall time: about 10-20 s in all (each module in a new interpreter).
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import maglev_ros
import pytest

ROS_ONLY_PACKAGE = 'maglev_ros.ros'

# rclpy and what a ROS install brings with it; none of these may load with a pure module
ROS_PACKAGES = (
    'rclpy',
    'rcl_interfaces',
    'rosidl_parser',
    'rosidl_runtime_py',
    'builtin_interfaces',
    'std_msgs',
    'sensor_msgs',
    'geometry_msgs',
    'diagnostic_msgs',
    'rosgraph_msgs',
)

# Runs in the child: a meta-path finder placed first refuses every ROS package (ImportError, as on
# a machine without ROS) and records the attempt, so even a guarded ``try: import rclpy`` shows.
IMPORT_WITHOUT_ROS = r"""
import importlib, json, sys

blocked, attempts = tuple(sys.argv[2].split(',')), []

class RefuseRos:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in blocked:
            attempts.append(name)
            raise ModuleNotFoundError(f'{name} is blocked: this module must not need ROS',
                                      name=name)
        return None

sys.meta_path.insert(0, RefuseRos())
try:
    importlib.import_module(sys.argv[1])
    error = None
except Exception as exc:
    error = f'{type(exc).__name__}: {exc}'
loaded = sorted(m for m in sys.modules if m.split('.')[0] in blocked)
print(json.dumps({'error': error, 'attempts': attempts, 'loaded': loaded}))
"""


def _modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages(maglev_ros.__path__, 'maglev_ros.'))


def _is_ros_layer(name: str) -> bool:
    return name == ROS_ONLY_PACKAGE or name.startswith(ROS_ONLY_PACKAGE + '.')


PURE_MODULES = [m for m in _modules() if not _is_ros_layer(m)]
ROS_MODULES = [m for m in _modules() if _is_ros_layer(m)]


def _run(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-c', code, *args], capture_output=True, text=True, timeout=120
    )


def test_discovery_finds_every_layer():
    # guards against walk_packages silently finding nothing (then every parametrised test vanishes)
    for package in (
        'maglev_ros.model',
        'maglev_ros.testbed',
        'maglev_ros.monitor',
        'maglev_ros.io',
        'maglev_ros.commands',
    ):
        assert any(m.startswith(package + '.') for m in PURE_MODULES), package
    for module in (
        'maglev_ros.params',
        'maglev_ros.runner',
        'maglev_ros.cli',
        'maglev_ros.model.physics',
        'maglev_ros.io.topics',
    ):
        assert module in PURE_MODULES
    assert 'maglev_ros.ros.nodes.plant_node' in ROS_MODULES
    assert not any(_is_ros_layer(m) for m in PURE_MODULES)


@pytest.mark.parametrize('module', PURE_MODULES)
def test_pure_module_imports_without_ros(module):
    proc = _run(IMPORT_WITHOUT_ROS, module, ','.join(ROS_PACKAGES))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report['error'] is None, f'{module} does not import without ROS: {report["error"]}'
    assert report['attempts'] == [], f'{module} tried to import {report["attempts"]} at load time'
    assert report['loaded'] == [], f'{module} loaded {report["loaded"]}'


def test_block_refuses_rclpy():
    # the check above is only worth something if the block really stops rclpy in the child
    proc = _run(IMPORT_WITHOUT_ROS, 'rclpy', ','.join(ROS_PACKAGES))
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report['error'] and 'ModuleNotFoundError' in report['error']
    assert report['attempts'] == ['rclpy'] and report['loaded'] == []


def test_ros_modules_import_with_rclpy():
    # sanity: the ROS layer does load where rclpy is installed, and it is where rclpy is used
    code = (
        'import importlib, sys\n'
        'for name in sys.argv[1:]:\n'
        '    importlib.import_module(name)\n'
        "print('rclpy' in sys.modules)\n"
    )
    proc = _run(code, *ROS_MODULES)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == 'True'
