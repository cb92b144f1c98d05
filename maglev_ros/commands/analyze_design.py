"""
``maglev analyze design``: gains for a target speed (the study's Figs 10-13 as a design tool).

The search is :func:`maglev_ros.model.design.feasible_region`; this module reports it. Two
recommendations: the feasible gains **closest** to the configured ones (the smallest change to a
working controller) among those that still decay at :data:`MIN_DECAY` at the worst operating
point, and the **most damped** on the grid (the fastest worst-case decay; often at
the grid's edge, i.e. large gains: check the voltage they need). Each is checked independently by
the sampled critical-speed scan (:func:`maglev_ros.model.sampled.sampled_critical_speeds`) at both
ends of the lift-coefficient range.
"""

from __future__ import annotations

import json
from typing import Any, Mapping

from maglev_ros.model import design
from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
from maglev_ros.params import ConfigError
import numpy as np

__all__ = ['design_report', 'format_design', 'write_design_figure', 'parse_range']

KMH = 3.6

MIN_DECAY = 0.25
"""1/s: the recommended gains decay at least this fast at the worst operating point (e-folding
4 s; when no feasible gains do, the closest feasible ones are recommended)."""


def parse_range(text: str) -> tuple[float, float]:
    """``'A,B'`` -> ``(A, B)`` with ``A <= B``; ConfigError naming the option otherwise."""
    try:
        low, high = (float(x) for x in str(text).split(','))
    except ValueError:
        raise ConfigError(
            f"invalid value for '--lift-coefficient-range': {text!r}; allowed: LOW,HIGH "
            '(two numbers, e.g. -0.05,0.05)'
        ) from None
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise ConfigError(
            f"invalid value for '--lift-coefficient-range': {text!r}; allowed: LOW,HIGH with "
            'LOW <= HIGH'
        )
    return low, high


def _check(p: ph.MaglevParams, gains, lift_range, rate: float, delay: int) -> dict[str, Any]:
    kp, kd, ka = gains[:3]
    q = p.with_(kp=kp, kd=kd, ka=ka)
    ends = {}
    for name, cl in (('low', lift_range[0]), ('high', lift_range[1])):
        s = sp.sampled_critical_speeds(q.with_(lift_coefficient=cl), rate, delay)
        ends[name] = {
            'lift_coefficient': cl,
            'stable_at_rest': bool(s.stable_at_rest),
            'critical_speed_A_kmh': s.A.speed_kmh,
            'critical_speed_B_kmh': s.B.speed_kmh,
        }
    return {'kp': kp, 'kd': kd, 'ka': ka, 'worst_decay_rate': -gains[3], 'scan': ends}


def design_report(
    values: Mapping[str, Any],
    target_kmh: float,
    margin: float,
    lift_range: tuple[float, float],
) -> tuple[dict[str, Any], design.DesignResult]:
    """
    Feasible region and recommendations for one design question; ConfigError if none exist.

    The error names the constraint that fails: the upward-lift end (critical speed A), the
    downward-lift end (B), both at once, or a lift above the weight.
    """
    p = ph.MaglevParams.from_mapping(values)
    rate = float(values['control_rate'])
    delay = int(values['control_delay_steps'])
    vmax_kmh = target_kmh * (1.0 + margin)
    try:
        res = design.feasible_region(p, target_kmh / KMH, margin, lift_range, rate, delay)
    except design.DesignError as exc:
        raise ConfigError(str(exc)) from None
    low_ok = int((res.low_abscissa < 0).sum())
    high_ok = int((res.high_abscissa < 0).sum())
    count = int(res.feasible.sum())
    total = res.feasible.size
    if not count:
        g = res.grid
        box = (
            f'kp {g.kp[0]:g}-{g.kp[-1]:g}, kd {g.kd[0]:g}-{g.kd[-1]:g}, '
            f'ka {g.ka[0]:g}-{g.ka[-1]:g}'
        )
        if not low_ok:
            why = (
                f'critical speed A: at C_L = {lift_range[0]:g} (upward end) no gains keep the '
                f'loop stable up to {vmax_kmh:.1f} km/h'
            )
        elif not high_ok:
            why = (
                f'critical speed B: at C_L = {lift_range[1]:g} (downward end) no gains keep the '
                f'loop stable up to {vmax_kmh:.1f} km/h'
            )
        else:
            why = (
                f'each end alone can be met ({low_ok} gain sets for A at C_L = {lift_range[0]:g}, '
                f'{high_ok} for B at C_L = {lift_range[1]:g}), but no gains meet both up to '
                f'{vmax_kmh:.1f} km/h'
            )
        raise ConfigError(f'no gains meet the target: {why} ({box}, {rate:g} Hz, d = {delay})')
    closest = res.closest(float(p.kp), float(p.kd), float(p.ka), min_decay=MIN_DECAY)
    best = res.best()
    report = {
        'target_speed_kmh': target_kmh,
        'margin': margin,
        'stable_up_to_kmh': vmax_kmh,
        'lift_coefficient_range': list(lift_range),
        'control_rate': rate,
        'control_delay_steps': delay,
        'loads_n': list(res.loads),
        'currents_a': [float(c) for c in res.currents],
        'grid_points': total,
        'feasible_points': count,
        'feasible_for_A_end': low_ok,
        'feasible_for_B_end': high_ok,
        'configured_gains': {'kp': float(p.kp), 'kd': float(p.kd), 'ka': float(p.ka)},
        'configured_feasible': bool(
            design.worst_abscissa(p, p.kp, p.kd, p.ka, res.currents, rate, delay).max() < 0
        ),
        'recommended': _check(p, closest, lift_range, rate, delay),
        'most_damped': _check(p, best, lift_range, rate, delay),
    }
    return report, res


def _speed(x) -> str:
    return 'never' if x is None else f'{x:.1f}'


def format_design(report: Mapping[str, Any]) -> str:
    """Format the design report as text."""
    lo, hi = report['lift_coefficient_range']
    lines = [
        f"target {report['target_speed_kmh']:.1f} km/h, margin {report['margin'] * 100:g} %: "
        f"stable up to {report['stable_up_to_kmh']:.1f} km/h for C_L in [{lo:g}, {hi:g}] "
        f"(loop at {report['control_rate']:g} Hz, d = {report['control_delay_steps']})",
        f"  loads {report['loads_n'][0]:.0f}-{report['loads_n'][1]:.0f} N, operating currents "
        f"{report['currents_a'][0]:.3f}-{report['currents_a'][-1]:.3f} A",
        f"  feasible: {report['feasible_points']} of {report['grid_points']} gain sets (A end "
        f"alone {report['feasible_for_A_end']}, B end alone {report['feasible_for_B_end']})",
        '  configured gains kp={kp:g} kd={kd:g} ka={ka:g}: '.format(**report['configured_gains'])
        + ('inside the region' if report['configured_feasible'] else 'OUTSIDE the region'),
        '',
        f"{'':<14} {'kp':>8} {'kd':>8} {'ka':>6} {'decay 1/s':>10}  v_A at C_L={lo:g}  "
        f'v_B at C_L={hi:g} (scan, km/h)',
    ]
    for name in ('recommended', 'most_damped'):
        r = report[name]
        lines.append(
            f"{name.replace('_', ' '):<14} {r['kp']:>8.0f} {r['kd']:>8.1f} {r['ka']:>6.1f} "
            f"{r['worst_decay_rate']:>10.2f}  "
            f"{_speed(r['scan']['low']['critical_speed_A_kmh']):>14}  "
            f"{_speed(r['scan']['high']['critical_speed_B_kmh']):>14}"
        )
    lines.append(
        f'recommended: the feasible gains closest to the configured ones that decay at >= '
        f'{MIN_DECAY:g} 1/s at the worst operating point; most damped: the fastest worst-case '
        'decay on the grid (check the voltage it needs).'
    )
    return '\n'.join(lines)


def write_design_figure(report: Mapping[str, Any], res: design.DesignResult, path) -> None:
    """Plot the feasible (kp, kd) region at four values of ka, with the two recommendations."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    g = res.grid
    rec = report['recommended']
    picks = sorted({int(np.argmin(np.abs(g.ka - k))) for k in (0.0, rec['ka'], 100.0, 200.0)})
    fig, axes = plt.subplots(1, len(picks), figsize=(4 * len(picks), 4), sharey=True)
    axes = np.atleast_1d(axes)
    for ax, j in zip(axes, picks):
        code = (res.low_abscissa[:, :, j] < 0).astype(int) + 2 * (res.high_abscissa[:, :, j] < 0)
        ax.pcolormesh(
            g.kd, g.kp, code, cmap=matplotlib.colors.ListedColormap(
                ['#dddddd', '#f4b6b6', '#b6c8f4', '#7fc97f']
            ), vmin=-0.5, vmax=3.5, shading='nearest',
        )
        ax.set_xscale('log')
        ax.set_title(f'ka = {g.ka[j]:g}')
        ax.set_xlabel('kd (V s/m)')
        cg = report['configured_gains']
        if abs(g.ka[j] - rec['ka']) < 1e-9:
            ax.plot(rec['kd'], rec['kp'], 'k*', ms=12, label='recommended')
        if abs(g.ka[j] - cg['ka']) < 0.5 * (g.ka[1] - g.ka[0]):
            ax.plot(cg['kd'], cg['kp'], 'kx', ms=9, label='configured')
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    axes[0].set_ylabel('kp (V/m)')
    lo, hi = report['lift_coefficient_range']
    fig.suptitle(
        f"stable up to {report['stable_up_to_kmh']:.0f} km/h for C_L in [{lo:g}, {hi:g}]: green "
        f'both ends, red A end (C_L={lo:g}) only, blue B end (C_L={hi:g}) only, grey neither',
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(args) -> int:
    """Run for parsed ``args`` (``values``, ``target_speed``, ``margin``, ``lift_range``...)."""
    report, res = design_report(args.values, args.target_speed, args.margin, args.lift_range)
    if args.png:
        write_design_figure(report, res, args.png)
    print(json.dumps(report, indent=2, allow_nan=False) if args.json else format_design(report))
    return 0
