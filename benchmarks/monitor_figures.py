"""
Accuracy figures and plots of the monitor's estimators on synthetic runs (docs/monitor.md).

Runs the synthetic closed loop (``tests/helpers/synthetic_loop.py``: the testbed's lockstep
loop -- nonlinear plant, sampled control law at 1 kHz, Dryden gusts 1 m/s rms) along ramps
through v_A,eff and v_B for several seeds, re-runs the monitor offline, and prints the errors
against the analytic sampled-loop values: model-based pair, data-driven pair (real part,
frequency), real root, data-only critical-speed prediction at 0.9 of the critical speed, first
WARN / ERROR; the same with realistic sensors against that loop's own analytic eigenvalues. Writes
PNGs to ``--out`` (default out/monitor).

Usage: ``python benchmarks/monitor_figures.py [--out DIR] [--seeds N]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'tests'))  # the synthetic loop is a test helper

from helpers.synthetic_loop import (  # noqa: E402
    monitor_offline,
    ramp_profile,
    realistic_loop_eigenvalues,
    simulate,
)
from maglev_ros.commands.analyze_log import plot  # noqa: E402
from maglev_ros.model import sampled  # noqa: E402
from maglev_ros.model.physics import MaglevParams  # noqa: E402
from maglev_ros.monitor.monitor import ERROR, MonitorConfig, WARN  # noqa: E402
from maglev_ros.params import KMH  # noqa: E402
import numpy as np  # noqa: E402


def analytic(p, v):
    s = sampled.s_plane(sampled.sampled_eigenvalues(p, v, 1000.0, 0), 1000.0)
    return s[np.argmax(s.imag)], s[np.abs(s.imag) < 1e-9].real.max()


def run(p, v_crit, rate_kmh_s, seed, mode='ideal'):
    dur = 0.35 * v_crit / (rate_kmh_s / KMH)
    log = simulate(
        p, dur, ramp_profile(0.70 * v_crit, rate_kmh_s / KMH), seed=seed, sensor_mode=mode
    )
    reps = monitor_offline(MonitorConfig(params=p), log)
    return log, reps


def first(reps, level):
    return next((r.margins['speed'] for r in reps if r.critical.level >= level), math.nan)


def q(x):
    x = np.abs(np.asarray(x))
    return f'median {np.median(x):.4g}, p90 {np.quantile(x, 0.9):.4g}'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--out', default='out/monitor')
    ap.add_argument('--seeds', type=int, default=3)
    a = ap.parse_args(argv)
    out = Path(a.out)
    pa, pb = MaglevParams(lift_coefficient=-0.03), MaglevParams(lift_coefficient=0.03)
    va = sampled.sampled_critical_speeds(pa, 1000.0).A.speed
    vb = sampled.sampled_critical_speeds(pb, 1000.0).B.speed
    print(f'v_A,eff = {va * KMH:.2f} km/h, v_B = {vb * KMH:.2f} km/h')
    acc = {
        k: []
        for k in (
            'm_re',
            'd_re',
            'd_f',
            'pred_a',
            'warn_a',
            'err_a',
            'b_root',
            'pred_b',
            'warn_b',
            'err_b',
            'r_re',
            'r_f',
            'warn_r',
            'cover_a',
        )
    }
    for seed in range(a.seeds):
        log, reps = run(pa, va, 10.0, seed)
        for r in reps[20:]:
            if r.margins['speed'] < va:
                acc['m_re'].append(
                    r.eigenvalues['model_pair_real'] - analytic(pa, r.margins['speed'])[0].real
                )
            if r.data.valid and r.data.speed < va:
                pair = analytic(pa, r.data.speed)[0]
                acc['d_re'].append(r.data.pair.real - pair.real)
                acc['d_f'].append(r.data.pair.imag / pair.imag - 1)
        r9 = min(reps, key=lambda r: abs(r.margins['speed'] - 0.9 * va))
        acc['pred_a'].append(r9.prediction.speed / va - 1)
        acc['cover_a'].append(r9.prediction.low <= va <= r9.prediction.high)
        acc['warn_a'].append(first(reps, WARN) / va)
        acc['err_a'].append(first(reps, ERROR) / va)
        if seed == 0:
            print(
                'wrote',
                plot(
                    reps,
                    out / 'synthetic_ramp_A.png',
                    'synthetic ramp through A, ideal sensors, gusts',
                ),
            )
        log, reps = run(pb, vb, 20.0, seed)
        for r in reps:
            # the real root is identified over the window's latest part, at that part's speed
            if r.data.valid and 0.75 * vb < r.data.root_speed < 0.97 * vb:
                acc['b_root'].append(r.data.real_root - analytic(pb, r.data.root_speed)[1])
        r9 = min(reps, key=lambda r: abs(r.margins['speed'] - 0.9 * vb))
        acc['pred_b'].append(r9.prediction.speed / vb - 1)
        acc['warn_b'].append(first(reps, WARN) / vb)
        acc['err_b'].append(first(reps, ERROR) / vb)
        if seed == 0:
            print(
                'wrote',
                plot(
                    reps,
                    out / 'synthetic_ramp_B.png',
                    'synthetic ramp through B, ideal sensors, gusts',
                ),
            )
        # realistic sensors: compare with that loop's own eigenvalues
        log = simulate(
            pa, 24.0, ramp_profile(330 / KMH, 10 / KMH), seed=seed, sensor_mode='realistic'
        )
        reps = monitor_offline(MonitorConfig(params=pa), log)
        for r in reps:
            if r.data.valid:
                s = realistic_loop_eigenvalues(pa, r.data.speed)
                pair = s[np.argmax(np.where(np.abs(s.imag) < 100, s.imag, -np.inf))]
                acc['r_re'].append(r.data.pair.real - pair.real)
                acc['r_f'].append(r.data.pair.imag / pair.imag - 1)
        acc['warn_r'].append(first(reps, WARN) * KMH)
        if seed == 0:
            print(
                'wrote',
                plot(
                    reps,
                    out / 'synthetic_ramp_A_realistic.png',
                    'synthetic ramp, realistic sensors ' '(loop v_A 548.1 km/h; model 668.7)',
                ),
            )
    print(
        f'{a.seeds} seeds; ramp A 0.70-1.05 v_A,eff at 10 km/h/s, ramp B 0.70-1.05 v_B at 20 '
        'km/h/s'
    )
    print(f"model-based pair real part along ramp A (1/s): {q(acc['m_re'])}")
    print(f"data-driven pair real part, ramp A (1/s): {q(acc['d_re'])}")
    print(f"data-driven pair frequency, ramp A (relative): {q(acc['d_f'])}")
    print(
        'data-only prediction of v_A,eff at 0.9 v_A,eff: errors '
        f"{[f'{100 * x:+.2f} %' for x in acc['pred_a']]}, 90 % interval covers the true value in "
        f"{sum(acc['cover_a'])} of {a.seeds}"
    )
    print(
        f"first WARN / ERROR (fraction of v_A,eff): {np.round(acc['warn_a'], 3)} / "
        f"{np.round(acc['err_a'], 3)}"
    )
    print(f"data-driven real root, ramp B 0.75-0.97 v_B (1/s): {q(acc['b_root'])}")
    print(
        f"data-only prediction of v_B at 0.9 v_B: {[f'{100 * x:+.2f} %' for x in acc['pred_b']]}"
    )
    print(
        f"first WARN / ERROR (fraction of v_B): {np.round(acc['warn_b'], 3)} / "
        f"{np.round(acc['err_b'], 3)}"
    )
    print(
        f"realistic sensors, data-driven pair real part vs that loop (1/s): {q(acc['r_re'])}; "
        f"frequency {q(acc['r_f'])}"
    )
    print(f"realistic sensors, first WARN (km/h; loop v_A 548.1): {np.round(acc['warn_r'], 1)}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
