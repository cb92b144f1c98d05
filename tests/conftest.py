"""
Shared test fixtures.

Every ROS process a test starts gets ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` (no UDP, no multicast)
and its own ``ROS_DOMAIN_ID``, so tests never see each other's graphs (or a user's).
"""

from __future__ import annotations

import os
from pathlib import Path
import sys

# before numpy is imported by any test module: thread oversubscription of OpenBLAS makes the
# batched matrix exponentials of the sampled analysis ~30x slower on a loaded 2-core machine
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent

# The SHM environment and the domain-id claiming (flock files shared by every concurrent test and
# benchmark run of this machine) have one copy, benchmarks/_ros_env.py; appended, so that nothing
# there shadows a test module. Tests take claim_domain_id / release_domain_id from here.
sys.path.append(str(REPO / 'benchmarks'))
from _ros_env import claim_domain_id, release_domain_id  # noqa: E402
from _ros_env import ros_env as child_ros_env  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def ros_env():
    """Environment for a child ROS process: SHM transport only, a private domain id."""
    domain = claim_domain_id()
    try:
        yield child_ros_env(domain)
    finally:
        release_domain_id(domain)


@pytest.fixture
def maglev_cmd() -> list[str]:
    """Return the installed ``maglev`` console script (same venv as the tests)."""
    exe = BIN / 'maglev'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'maglev_ros.cli']
