"""Helpers of the testbed integration tests: run the real graph through the `maglev run` CLI."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

from _ros_env import ros_env
from maglev_ros.io import topics as T
import numpy as np

BIN = Path(sys.executable).parent
MAGLEV = (
    [str(BIN / 'maglev')]
    if (BIN / 'maglev').exists()
    else [sys.executable, '-m', 'maglev_ros.cli']
)


RECORDED_OUTPUTS = [
    T.CLOCK,
    T.PLANT_STATE,
    T.AERO_STATE,
    T.SENSOR_MEASUREMENT,
    T.CONTROLLER_COMMAND,
    T.MONITOR_EIGENVALUES,
    T.MONITOR_MARGINS,
]
"""The loop topics and the monitor's outputs: what a deterministic run must reproduce byte for byte
(the sample bags, the fault campaign)."""


def private_env() -> dict[str, str]:
    """SHM only, a private domain held until exit (the ros_env fixture's, at module scope)."""
    return ros_env()


class Run:
    """Result of one `maglev run`: exit status, the summary JSON, the plant's step log, stderr."""

    def __init__(self, rc: int, summary: dict, log: dict | None, stdout: str, stderr: str):
        self.rc, self.summary, self.log, self.stdout, self.stderr = (
            rc,
            summary,
            log,
            stdout,
            stderr,
        )

    def z(self, nominal: float = 0.01) -> np.ndarray:
        return self.log['gap'] - nominal


def run_graph(
    env: dict[str, str],
    workdir: Path,
    name: str,
    sets: list[str],
    duration: float,
    mode: str = 'lockstep',
    extra: list[str] = (),
    timeout: float = 300.0,
) -> Run:
    """`maglev run --duration D --mode M --set ... --summary-json`, with the plant's state log."""
    workdir.mkdir(parents=True, exist_ok=True)
    log_path = workdir / f'{name}.npz'
    summary_path = workdir / f'{name}.json'
    cmd = [
        *MAGLEV,
        'run',
        '--duration',
        str(duration),
        '--mode',
        mode,
        '--quiet',
        '--no-monitor',
        '--no-record',
        '--summary-json',
        str(summary_path),
        '--set',
        f'state_log_path={log_path}',
        *extra,
    ]
    for s in sets:
        cmd += ['--set', s]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    log = dict(np.load(log_path)) if log_path.exists() else None
    return Run(proc.returncode, summary, log, proc.stdout, proc.stderr)


# A short lockstep run that exercises every random source and the whole loop (ramp, gusts,
# realistic sensors), compared bit for bit between layouts and dispatch loops.
LOG_KEYS = ('t', 'gap', 'gap_rate', 'current', 'voltage', 'lift', 'speed', 'command')
SCENARIO = [
    'speed_profile=ramp',
    'ramp_start_kmh=400',
    'ramp_end_kmh=450',
    'ramp_rate_kmh_s=50',
    'gusts=true',
    'sensor_mode=realistic',
    'seed=7',
]
