"""
Shared test fixtures.

Every ROS process a test starts gets ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` (no UDP, no multicast)
and its own ``ROS_DOMAIN_ID``, so tests never see each other's graphs (or a user's).
"""

from __future__ import annotations

import fcntl
import itertools
import os
from pathlib import Path
import sys
import tempfile

import pytest

# before numpy is imported by any test module: thread oversubscription of OpenBLAS makes the
# batched matrix exponentials of the sampled analysis ~30x slower on a loaded 2-core machine
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent

# Domain ids 1..200, each claimed with an flock on a file in the temp directory for as long as
# it is used, so that concurrent pytest runs on one machine (developers, helpers, a local CI run)
# never share a graph: a shared domain mixes their messages. The start is spread by pid.
_DOMAINS = 200
_LOCK_DIR = Path(tempfile.gettempdir()) / 'maglev_ros_test_domains'
_start = itertools.count((os.getpid() * 37) % _DOMAINS)
_held: dict[int, int] = {}  # domain id -> fd of its lock


def claim_domain_id() -> int:
    """Claim a domain id no other test process of this machine holds (until release or exit)."""
    _LOCK_DIR.mkdir(exist_ok=True)
    start = next(_start)
    for i in range(_DOMAINS):
        domain = 1 + (start + i) % _DOMAINS
        if domain in _held:
            continue
        fd = os.open(_LOCK_DIR / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        _held[domain] = fd
        return domain
    raise RuntimeError(f'all {_DOMAINS} test ROS domain ids are in use ({_LOCK_DIR})')


def release_domain_id(domain: int) -> None:
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)


def next_domain_id() -> int:
    """Return a private domain id held for the rest of this process (module-scoped fixtures)."""
    return claim_domain_id()


@pytest.fixture
def ros_env():
    """Environment for a child ROS process: SHM transport only, a private domain id."""
    domain = claim_domain_id()
    env = dict(os.environ)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'SHM'
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('PYTHONUNBUFFERED', '1')
    try:
        yield env
    finally:
        release_domain_id(domain)


@pytest.fixture
def maglev_cmd() -> list[str]:
    """Return the installed ``maglev`` console script (same venv as the tests)."""
    exe = BIN / 'maglev'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'maglev_ros.cli']
