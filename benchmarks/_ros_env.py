"""
Environment of the ROS processes a benchmark or a test starts: SHM transport, a private domain.

The one copy: ``tests/conftest.py`` imports this module (it imports nothing from the tests, so
a benchmark runs from a checkout without the test tree on its path).

A domain id is claimed with an flock on a file in the temp directory and held until
:func:`release_domain_id` or until the process exits: concurrent benchmark and test runs on one
machine never share a graph (a shared domain mixes their messages, and a benchmark would time the
other run's traffic too). Picking the id from the pid alone let two runs meet on one id.

UDP is only ever used inside a network namespace that holds nothing but loopback
(:func:`loopback_netns`): the processes there cannot reach, or be reached from, any network.
"""

from __future__ import annotations

import fcntl
import itertools
import os
from pathlib import Path
import shutil
import subprocess
import tempfile

__all__ = ['claim_domain_id', 'release_domain_id', 'ros_env', 'loopback_netns', 'netns_available']

_DOMAINS = 200  # ids 1..200
_LOCK_DIR = Path(tempfile.gettempdir()) / 'maglev_ros_test_domains'
_held: dict[int, int] = {}  # domain id -> fd of its lock, kept open until released or exit
_claims = itertools.count()


def claim_domain_id() -> int:
    """Claim a domain id no other test or benchmark process of this machine holds."""
    _LOCK_DIR.mkdir(exist_ok=True)
    # spread the start by pid and by claim, so that processes rarely try the same ids first;
    # the lock decides
    start = (os.getpid() * 37 + next(_claims)) % _DOMAINS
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
    raise RuntimeError(f'all {_DOMAINS} ROS domain ids are in use ({_LOCK_DIR})')


def release_domain_id(domain: int) -> None:
    """Give back a domain id of :func:`claim_domain_id` (others may use it from now on)."""
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)


def ros_env(domain: int | None = None) -> dict[str, str]:
    """
    Environment of a child ROS process.

    SHM only (whatever the caller's environment says), the given or a freshly claimed domain id,
    unbuffered output, one BLAS thread.
    """
    env = dict(os.environ)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'SHM'
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    env.pop('ROS_STATIC_PEERS', None)
    env['ROS_DOMAIN_ID'] = str(claim_domain_id() if domain is None else domain)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    return env


# Run as root by `unshare -n`: bring up lo, refuse to go on unless lo is the only link, and only
# then switch the transport to UDPv4 with localhost-only discovery.
_NETNS_SCRIPT = (
    'ip link set lo up || exit 97; '
    '[ "$(ip -o link | wc -l)" -eq 1 ] '
    '|| { echo "netns: not loopback only" >&2; exit 97; }; '
    'export FASTDDS_BUILTIN_TRANSPORTS=UDPv4 '
    'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; '
    'exec "$@"'
)


def loopback_netns(cmd: list[str]) -> list[str]:
    """
    ``cmd`` wrapped to run over UDPv4 in a fresh network namespace holding only loopback.

    The caller's environment stays SHM (:func:`ros_env`); the UDP settings exist only inside.
    """
    return ['unshare', '-n', 'sh', '-c', _NETNS_SCRIPT, 'sh', *cmd]


def netns_available() -> str | None:
    """None if :func:`loopback_netns` works here, else why not (not root, no unshare, ...)."""
    if os.geteuid() != 0:
        return 'needs root (unshare -n)'
    if shutil.which('unshare') is None or shutil.which('ip') is None:
        return 'unshare or ip (iproute2) not installed'
    probe = subprocess.run(loopback_netns(['ip', '-o', 'link']), capture_output=True, text=True)
    if probe.returncode != 0:
        return f'unshare -n failed: {probe.stderr.strip()[:200]}'
    return None
