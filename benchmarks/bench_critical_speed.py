#!/usr/bin/env python3
"""
Benchmark: parameter sets per second of the vectorised critical-speed computation.

Measures, in one run and on the same random parameter sets (gains, lift coefficient, mass, head
wind drawn around the study's values):

* the vectorised closed-form critical speeds A and B
  (:func:`maglev_ros.model.physics.critical_speed_A`
  and ``_B`` on arrays), target >= 1e6 parameter sets/s;
* a plain-Python scalar loop (``math`` module, same formulas and existence conditions) as the
  baseline, checked to give the same numbers;
* the vectorised continuous closed-loop eigenvalues (:func:`closed_loop_eigenvalues`) and the
  sampled loop's multipliers (:func:`maglev_ros.model.sampled.sampled_eigenvalues`, batched
  ``expm``).

Prints the figures and writes them into the ``## Critical-speed computation`` section of
``docs/benchmarks.md`` (the section is replaced, other sections are kept).

Usage: ``.venv/bin/python benchmarks/bench_critical_speed.py [--sets N] [--no-docs]``
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import platform
import sys
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from _doc_section import update_section  # noqa: E402
from maglev_ros.model import physics as ph  # noqa: E402
from maglev_ros.model import sampled as sp  # noqa: E402
import numpy as np  # noqa: E402

HEADING = '## Critical-speed computation'


def random_sets(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        'kp': rng.uniform(1.2e4, 3.0e4, n),
        'kd': rng.uniform(300.0, 1000.0, n),
        'ka': rng.uniform(30.0, 100.0, n),
        'lift_coefficient': rng.choice([-1.0, 1.0], n) * rng.uniform(0.005, 0.08, n),
        'mass': rng.uniform(1.5e4, 3.0e4, n),
        'wind_speed': rng.uniform(0.0, 20.0, n),
    }


def scalar_critical_speeds(
    kp,
    kd,
    ka,
    cl,
    m,
    u,
    g=9.8,
    n_turns=320.0,
    area=2.0,
    r=10.0,
    gap=0.01,
    mu0=4e-7 * math.pi,
    rho=1.225,
    av=10.0,
):
    """Plain-Python closed form (docs/model.md section 4), None where never reached."""
    l0 = mu0 * area * n_turns**2 / (2.0 * gap)
    gain = 0.5 * cl * rho * av
    weight = m * g
    out = []
    for load, ok in (
        (
            mu0
            * area
            * n_turns**2
            * m**2
            * (kp - r * kd / l0) ** 2
            / (4.0 * (m * r + ka * kd) ** 2),
            kp - r * kd / l0 > 0 and cl < 0,
        ),
        (mu0 * area * n_turns**2 * kp**2 / (4.0 * r**2), kp > 0 and cl > 0),
    ):
        v = None
        if ok and gain != 0.0:
            radicand = (load - weight) / gain
            if radicand > 0:
                v = math.sqrt(radicand) - u
                if v < 0:
                    v = None
        out.append(v)
    return out


def best_of(repeats: int, fn) -> tuple[float, object]:
    best, result = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument(
        '--sets', type=int, default=1_000_000, help='parameter sets of the vectorised runs'
    )
    ap.add_argument(
        '--scalar-sets', type=int, default=100_000, help='parameter sets of the scalar baseline'
    )
    ap.add_argument('--repeats', type=int, default=3, help='best of this many runs')
    ap.add_argument('--no-docs', action='store_true', help='do not update docs/benchmarks.md')
    args = ap.parse_args(argv)

    arrays = random_sets(args.sets)
    p = ph.MaglevParams(**arrays)

    def vectorised():
        return ph.critical_speed_A(p), ph.critical_speed_B(p)

    t_vec, ((va, ra), (vb, rb)) = best_of(args.repeats, vectorised)

    ns = min(args.scalar_sets, args.sets)
    cols = [
        arrays[k][:ns].tolist()
        for k in ('kp', 'kd', 'ka', 'lift_coefficient', 'mass', 'wind_speed')
    ]

    def scalar():
        return [scalar_critical_speeds(*row) for row in zip(*cols)]

    t_sca, sca = best_of(args.repeats, scalar)
    # same numbers, same "never reached"
    for j in range(0, ns, max(1, ns // 5000)):
        a, b = sca[j]
        assert (a is None) == (not ra[j]) and (b is None) == (not rb[j]), j
        assert (
            a is None or abs(a - va[j]) <= 1e-9 * a and (b is None or abs(b - vb[j]) <= 1e-9 * b)
        ), j

    ne = min(200_000, args.sets)
    pe = ph.MaglevParams(**{k: v[:ne] for k, v in arrays.items()})
    speeds = np.linspace(0.0, 200.0, ne)
    t_eig, _ = best_of(args.repeats, lambda: ph.closed_loop_eigenvalues(pe, speeds))
    nsmp = min(20_000, args.sets)
    ps = ph.MaglevParams(**{k: v[:nsmp] for k, v in arrays.items()})
    t_smp, _ = best_of(args.repeats, lambda: sp.sampled_eigenvalues(ps, speeds[:nsmp], 1000.0, 1))

    rate_vec, rate_sca = args.sets / t_vec, ns / t_sca
    rate_eig, rate_smp = ne / t_eig, nsmp / t_smp
    rows = [
        ('closed-form v_A and v_B, vectorised (NumPy)', args.sets, t_vec, rate_vec),
        ('closed-form v_A and v_B, plain-Python loop (math)', ns, t_sca, rate_sca),
        ('continuous closed-loop eigenvalues, vectorised', ne, t_eig, rate_eig),
        ('sampled-loop multipliers (1 kHz, d = 1, batched expm)', nsmp, t_smp, rate_smp),
    ]
    machine = (
        f'{platform.machine()}, {os.cpu_count()} CPU(s) shared, Python '
        f'{platform.python_version()}, NumPy {np.__version__}'
    )
    lines = [
        f'| computation | parameter sets | best of {args.repeats}, s | sets/s |',
        '|---|---|---|---|',
    ]
    lines += [f'| {name} | {n:,} | {t:.4f} | {r:,.0f} |' for name, n, t, r in rows]
    verdict = (
        f'Vectorised speed-up over the scalar loop: {rate_vec / rate_sca:.0f}x; target >= 1e6 '
        f"sets/s {'met' if rate_vec >= 1e6 else 'NOT met'} ({rate_vec:.3g}/s)."
    )
    print(f'machine: {machine}')
    for name, n, t, r in rows:
        print(f'{name:<56} {n:>9,} sets  {t:8.4f} s  {r:>14,.0f} sets/s')
    print(verdict)

    if not args.no_docs:
        section = '\n'.join(
            [
                HEADING,
                '',
                '`benchmarks/bench_critical_speed.py` (random gains, lift coefficient, mass and '
                "head wind around the study's values; the scalar loop is checked to give the same "
                f'numbers). Last run {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())} on '
                f'{machine}:',
                '',
                *lines,
                '',
                verdict,
                '',
            ]
        )
        update_section(HEADING, section)
        print(f'updated {REPO / "docs" / "benchmarks.md"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
