"""Shared test fixtures.

Every ROS process a test starts gets ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` (no UDP, no multicast)
and its own ``ROS_DOMAIN_ID``, so tests never see each other's graphs (or a user's).
"""
from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path

import pytest

# before numpy is imported by any test module: thread oversubscription of OpenBLAS makes the
# batched matrix exponentials of the sampled analysis ~30x slower on a loaded 2-core machine
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent

# domain ids 1..200, spread by pid so that concurrent pytest runs on one machine do not collide
_domains = itertools.count((os.getpid() * 37) % 200)


def next_domain_id() -> int:
    return 1 + next(_domains) % 200


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for a child ROS process: SHM transport only, a private domain id."""
    env = dict(os.environ)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'SHM'
    env['ROS_DOMAIN_ID'] = str(next_domain_id())
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


@pytest.fixture
def maglev_cmd() -> list[str]:
    """The installed ``maglev`` console script (same venv as the tests)."""
    exe = BIN / 'maglev'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'maglev_ros.cli']
