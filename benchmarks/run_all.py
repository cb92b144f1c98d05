#!/usr/bin/env python3
"""
Run every ``benchmarks/bench_*.py`` in turn (``make bench``).

Each prints its figures and updates its own section of ``docs/benchmarks.md``.

Every benchmark runs with ``FASTDDS_BUILTIN_TRANSPORTS=SHM`` and one BLAS thread (the one
exception, ``bench_transport.py``'s UDPv4 runs, happens inside a loopback-only network
namespace, and only as root). Run it on an
otherwise idle machine: the loop benchmarks compare against a ping-pong baseline measured in the
same run, but absolute figures depend on load.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

HERE = Path(__file__).resolve().parent


def main() -> int:
    env = dict(
        os.environ,
        FASTDDS_BUILTIN_TRANSPORTS=os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', 'SHM'),
        OPENBLAS_NUM_THREADS='1',
    )
    failed = []
    scripts = sorted(HERE.glob('bench_*.py'))
    for i, script in enumerate(scripts, 1):
        print(f'=== [{i}/{len(scripts)}] {script.name}', flush=True)
        start = time.monotonic()
        rc = subprocess.call([sys.executable, str(script)], env=env)
        print(f'=== {script.name}: exit {rc} after {time.monotonic() - start:.1f} s', flush=True)
        if rc:
            failed.append(script.name)
    if failed:
        print('failed: ' + ', '.join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
