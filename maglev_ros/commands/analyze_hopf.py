"""
``maglev analyze hopf``: past critical speed A -- limit cycle or crash (docs/analysis.md).

For the study's continuous loop and for the sampled loop of the configuration (``control_rate``,
``control_delay_steps``): the type of the Hopf bifurcation, the limit-cycle amplitude against
speed predicted from the cubic coefficient, the amplitude measured in the simulated nonlinear
loop, and the speed above which the oscillation reaches the rail. The computation is
:mod:`maglev_ros.model.hopf`; this module only reports it (text, ``--json``, ``--png``).

How the prediction is made, for both loops alike: ``sigma(a) = alpha(v) + beta*a^2`` for the
growth rate of an oscillation of amplitude ``a`` (the normal form), ``alpha(v)`` from the
linearised loop's eigenvalues (continuous) or multipliers (sampled), ``beta`` from the first
Lyapunov coefficient (continuous) or fitted to the growth of small oscillations just past
``v_A`` in the simulated loop (sampled, where no closed-form coefficient is computed); the cycle
is ``a = sqrt(-alpha(v)/beta)``.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Callable, Mapping, Sequence

from maglev_ros.model import hopf
from maglev_ros.model import physics as ph
from maglev_ros.params import ConfigError
import numpy as np

__all__ = ['RATIOS', 'LIFT_CASES', 'hopf_report', 'format_hopf', 'write_hopf_figure']

RATIOS = (1.0025, 1.005, 1.0075, 1.01, 1.02)
"""Speeds of the table, as ``v / v_A`` of the loop in question."""

LIFT_CASES = tuple((-cl, ka) for ka in (50.0, 60.0) for cl in (0.01, 0.02, 0.03, 0.04, 0.05, 0.06))
"""(C_L, ka) of the study's Table 2 (upward lift), for the normal form across C_L."""

KMH = 3.6


def _kmh(v: float | None) -> float | None:
    return None if v is None else v * KMH


def _loop_report(
    p: ph.MaglevParams,
    control_rate: float | None,
    delay_steps: int,
    ratios: Sequence[float],
    duration: float,
    touch: bool,
    say: Callable[[str], None],
) -> dict[str, Any]:
    name = (
        'continuous' if control_rate is None else f'sampled {control_rate:g} Hz, d={delay_steps}'
    )
    va = hopf.effective_critical_speed_A(p, control_rate, delay_steps)
    if va is None:
        raise ConfigError(f'{name} loop: critical speed A is never reached with these parameters')
    out: dict[str, Any] = {'critical_speed_A_kmh': va * KMH}
    # beta: normal form (continuous) or the growth of small oscillations at the first ratio
    first = hopf.orbit_amplitude(
        p, ratios[0] * va, control_rate=control_rate, delay_steps=delay_steps, duration=duration
    )
    alpha_fit, beta_fit = hopf.growth_curvature(first.growth)
    out['growth_curvature_fit'] = beta_fit
    if control_rate is None:
        nf = hopf.hopf_normal_form(p)
        beta = nf.c1.real / (2.0 * nf.gap_share * float(p.nominal_gap)) ** 2
        out.update(
            first_lyapunov_coefficient=nf.first_lyapunov_coefficient,
            cubic_coefficient=[nf.c1.real, nf.c1.imag],
            omega_rad_s=nf.omega,
            growth_curvature=beta,
        )
    else:
        beta = beta_fit
        out['growth_curvature'] = beta
    out['hopf_type'] = 'supercritical' if beta < 0 else 'subcritical'
    dv = 1e-3 * va
    slope = float(
        (
            hopf.linear_growth_rate(p, va + dv, control_rate, delay_steps)
            - hopf.linear_growth_rate(p, va - dv, control_rate, delay_steps)
        )
        / (2 * dv)
    )
    out['growth_slope_per_m_s'] = slope
    out['amplitude_coefficient_m'] = math.sqrt(slope * va / -beta) if beta < 0 else None
    rows = []
    for j, ratio in enumerate(ratios):
        orbit = first if j == 0 else hopf.orbit_amplitude(
            p, ratio * va, control_rate=control_rate, delay_steps=delay_steps, duration=duration
        )
        alpha = float(hopf.linear_growth_rate(p, ratio * va, control_rate, delay_steps))
        predicted = math.sqrt(-alpha / beta) if beta < 0 and alpha > 0 else None
        rows.append(
            {
                'ratio': ratio,
                'speed_kmh': ratio * va * KMH,
                'linear_growth_rate': alpha,
                'predicted_amplitude_m': predicted,
                'simulated': orbit.kind,
                'simulated_amplitude_m': orbit.amplitude,
            }
        )
        say(
            f'  {name}: {ratio:.3f} v_A = {ratio * va * KMH:.1f} km/h: '
            + (f'cycle {orbit.amplitude * 1e3:.2f} mm' if orbit.amplitude else orbit.kind)
        )
    out['rows'] = rows
    reach = float(p.nominal_gap) - ph.PlantLimits().contact_gap
    coef = out['amplitude_coefficient_m']
    # where the predicted cycle reaches the rail: reach = coef*sqrt(v/v_A - 1)
    out['predicted_touch_speed_kmh'] = va * (1.0 + (reach / coef) ** 2) * KMH if coef else None
    cycles = [(r['ratio'], r['simulated_amplitude_m']) for r in rows if r['simulated'] == 'cycle']
    near = [c for c in cycles if c[0] <= 1.0101]
    out['simulated_amplitude_coefficient_m'] = (
        hopf.amplitude_coefficient_fit(*zip(*near)) if near else None
    )
    if touch:

        def progress(ratio, orbit):
            say(f'  {name}: touch search {ratio:.4f} v_A: {orbit.kind}')

        lo, hi = hopf.touch_speed(
            p, va, control_rate=control_rate, delay_steps=delay_steps, progress=progress,
            duration=duration,
        )
        out['touch_speed_kmh'] = [_kmh(lo), _kmh(hi)]
    return out


def hopf_report(
    values: Mapping[str, Any],
    *,
    ratios: Sequence[float] = RATIOS,
    duration: float = 30.0,
    touch: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """
    Compute the ``maglev analyze hopf`` report of one parameter set, as a JSON-ready dict.

    Keys: ``hopf_type``, ``first_lyapunov_coefficient``, ``amplitude_coefficient_m`` (the study's
    continuous loop), ``sampled_hopf_type``, ``sampled_amplitude_coefficient_m`` (the loop at
    ``control_rate`` with ``control_delay_steps``), and ``continuous`` / ``sampled`` with the
    details (critical speed, growth curvature, the table rows, the touch bracket), and
    ``across_lift`` (the normal form for the study's C_L and ka).
    """
    say = progress or (lambda text: None)
    p = ph.MaglevParams.from_mapping(values)
    rate = float(values['control_rate'])
    delay = int(values['control_delay_steps'])
    if ph.critical_speeds(p)['A'].speed is None:
        raise ConfigError(
            'critical speed A is never reached with these parameters (it needs upward lift, '
            'lift_coefficient < 0, and kp > R*kd/L0): there is no Hopf bifurcation to analyse'
        )
    cont = _loop_report(p, None, 0, ratios, duration, touch, say)
    samp = _loop_report(p, rate, delay, ratios, duration, touch, say)
    across = []
    for cl, ka in LIFT_CASES:
        q = p.with_(lift_coefficient=cl, ka=ka)
        try:
            nf = hopf.hopf_normal_form(q)
        except ValueError:
            continue
        across.append(
            {
                'lift_coefficient': cl,
                'ka': ka,
                'critical_speed_A_kmh': nf.speed * KMH,
                'first_lyapunov_coefficient': nf.first_lyapunov_coefficient,
                'hopf_type': nf.hopf_type,
                'amplitude_coefficient_m': nf.amplitude_coefficient,
            }
        )
    past_b = _past_b(p, rate, delay, say)
    return {
        'hopf_type': cont['hopf_type'],
        'first_lyapunov_coefficient': cont['first_lyapunov_coefficient'],
        'amplitude_coefficient_m': cont['amplitude_coefficient_m'],
        'sampled_hopf_type': samp['hopf_type'],
        'sampled_amplitude_coefficient_m': samp['amplitude_coefficient_m'],
        'control_rate': rate,
        'control_delay_steps': delay,
        'contact_distance_m': float(p.nominal_gap) - ph.PlantLimits().contact_gap,
        'continuous': cont,
        'sampled': samp,
        'across_lift': across,
        'past_B': past_b,
    }


B_RATIOS = (1.01, 1.05, 1.2)
B_OFFSET = 5e-4


def _past_b(p: ph.MaglevParams, rate: float, delay: int, say) -> dict[str, Any] | None:
    """Simulate the static bifurcation with the lift mirrored downward: runaways from +-0.5 mm."""
    q = p.with_(lift_coefficient=abs(float(p.lift_coefficient)))
    vb = ph.critical_speeds(q)['B'].speed
    if vb is None:
        return None
    rows = []
    for name, control_rate in (('continuous', None), ('sampled', rate)):
        for ratio in B_RATIOS:
            r = hopf.runaway(
                q, ratio * vb, [-B_OFFSET, B_OFFSET], control_rate=control_rate,
                delay_steps=delay if control_rate else 0, duration=200.0,
            )
            rows.append(
                {
                    'loop': name,
                    'ratio': ratio,
                    'speed_kmh': ratio * vb * KMH,
                    'growth_rate': r.growth_rate,
                    'rail_time_s': None if math.isnan(r.time[0]) else float(r.time[0]),
                    'rail_limit': r.limit[0],
                    'stop_time_s': None if math.isnan(r.time[1]) else float(r.time[1]),
                    'stop_limit': r.limit[1],
                    'predicted_rail_time_s': float(r.predicted_time[0]),
                    'predicted_stop_time_s': float(r.predicted_time[1]),
                }
            )
            say(f'  past B, {name}: {ratio:g} v_B: real root {r.growth_rate:+.3f} 1/s')
    return {
        'lift_coefficient': float(q.lift_coefficient),
        'critical_speed_B_kmh': vb * KMH,
        'offset_m': B_OFFSET,
        'rows': rows,
    }


def _mm(x: float | None) -> str:
    return '-' if x is None else f'{x * 1e3:.2f}'


def format_hopf(report: Mapping[str, Any]) -> str:
    """Format the report as text: types and coefficients, the amplitude table, touch speeds."""
    c, s = report['continuous'], report['sampled']
    lines = [
        'continuous loop (the study): critical speed A '
        f"{c['critical_speed_A_kmh']:.2f} km/h, pair at +-{c['omega_rad_s']:.3f}j",
        f"  first Lyapunov coefficient l1 = {c['first_lyapunov_coefficient']:+.5f} "
        f"(c1 = {c['cubic_coefficient'][0]:+.5f}{c['cubic_coefficient'][1]:+.5f}j): "
        f"{c['hopf_type']}",
        f"  amplitude ~ {c['amplitude_coefficient_m'] * 1e3:.1f} mm * sqrt(v/v_A - 1)"
        if c['amplitude_coefficient_m']
        else '  no small stable cycle',
        f"sampled loop ({report['control_rate']:g} Hz, d = {report['control_delay_steps']}): "
        f"critical speed A {s['critical_speed_A_kmh']:.2f} km/h",
        '  growth of small oscillations sigma = alpha + beta*a^2, beta = '

        f"{s['growth_curvature']:.1f} 1/(s m^2) (continuous: {c['growth_curvature']:.1f} by the "
        f"normal form, {c['growth_curvature_fit']:.1f} simulated): {s['hopf_type']}",
        f"  amplitude ~ {s['amplitude_coefficient_m'] * 1e3:.1f} mm * sqrt(v/v_A - 1)"
        if s['amplitude_coefficient_m']
        else '  no small stable cycle',
        '',
        'limit cycle: peak gap deviation |Z - delta0|, mm (rail contact at '
        f"{report['contact_distance_m'] * 1e3:.1f} mm)",
        f"{'loop':<12} {'v/v_A':>7} {'km/h':>8} {'predicted':>10} {'simulated':>10}  note",
    ]
    for name, part in (('continuous', c), ('sampled', s)):
        for r in part['rows']:
            pred, sim = r['predicted_amplitude_m'], r['simulated_amplitude_m']
            note = ''
            if pred and sim:
                note = f'{(pred / sim - 1) * 100:+.1f} %'
            elif r['simulated'] != 'cycle':
                note = f"simulated: {r['simulated']}"
            lines.append(
                f"{name:<12} {r['ratio']:>7.4f} {r['speed_kmh']:>8.1f} {_mm(pred):>10} "
                f'{_mm(sim):>10}  {note}'
            )
    for name, part in (('continuous', c), ('sampled', s)):
        if 'touch_speed_kmh' not in part:
            continue
        lo, hi = part['touch_speed_kmh']
        if lo is None:
            text = 'already at the lowest speed tried'
        elif hi is None:
            text = f'not below {lo:.1f} km/h'
        else:
            text = (
                f'between {lo:.1f} and {hi:.1f} km/h '
                f"({lo / part['critical_speed_A_kmh']:.4f}-{hi / part['critical_speed_A_kmh']:.4f}"
                ' v_A)'
            )
        pred = part.get('predicted_touch_speed_kmh')
        if pred:
            text += f' (predicted: {pred:.1f} km/h)'
        lines.append(f'{name} loop: the oscillation reaches the rail {text}')
    b = report.get('past_B')
    if b:
        lines += [
            '',
            f"past critical speed B (C_L = {b['lift_coefficient']:+g}, v_B = "
            f"{b['critical_speed_B_kmh']:.1f} km/h; sampled loop: the same v_B): from "
            f"{b['offset_m'] * 1e3:g} mm smaller / larger gap",
            f"{'loop':<12} {'v/v_B':>6} {'km/h':>8} {'root 1/s':>9}  {'to the rail, s':>16}  "
            f"{'to the stop, s':>16}  (linear: ln(distance/offset)/root)",
        ]

        def when(t, pred):
            return ('-' if t is None else f'{t:.2f}') + f' ({pred:.2f})'

        for r in b['rows']:
            lines.append(
                f"{r['loop']:<12} {r['ratio']:>6.2f} {r['speed_kmh']:>8.1f} "
                f"{r['growth_rate']:>+9.3f}  "
                f"{when(r['rail_time_s'], r['predicted_rail_time_s']):>16}  "
                f"{when(r['stop_time_s'], r['predicted_stop_time_s']):>16}"
            )
    lines += ['', 'normal form across the study cases (continuous loop):']
    lines.append(f"{'C_L':>6} {'ka':>4} {'v_A km/h':>9} {'l1':>9}  type           mm*sqrt")
    for r in report['across_lift']:
        coef = r['amplitude_coefficient_m']
        lines.append(
            f"{r['lift_coefficient']:>6.2f} {r['ka']:>4g} {r['critical_speed_A_kmh']:>9.1f} "
            f"{r['first_lyapunov_coefficient']:>+9.5f}  {r['hopf_type']:<14} "
            + ('-' if coef is None else f'{coef * 1e3:.1f}')
        )
    return '\n'.join(lines)


def write_hopf_figure(report: Mapping[str, Any], path) -> None:
    """Plot cycle amplitude against speed: prediction (lines), simulation (points), both loops."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for name, part, colour in (
        ('continuous', report['continuous'], 'tab:blue'),
        ('sampled', report['sampled'], 'tab:orange'),
    ):
        va = part['critical_speed_A_kmh']
        coef = part['amplitude_coefficient_m']
        top = max(r['ratio'] for r in part['rows'])
        ratio = np.linspace(1.0, top, 200)
        if coef:
            ax.plot(
                va * ratio,
                coef * np.sqrt(ratio - 1) * 1e3,
                color=colour,
                label=f'{name}: predicted, {coef * 1e3:.1f} mm * sqrt(v/v_A - 1)',
            )
        pts = [
            (r['speed_kmh'], r['simulated_amplitude_m'])
            for r in part['rows']
            if r['simulated_amplitude_m']
        ]
        if pts:
            x, y = zip(*pts)
            ax.plot(x, np.array(y) * 1e3, 'o', color=colour, label=f'{name}: simulated cycle')
        ax.axvline(va, color=colour, lw=0.8, ls=':')
        lo, hi = part.get('touch_speed_kmh') or (None, None)
        if lo and hi:
            ax.axvspan(lo, hi, color=colour, alpha=0.2)
    ax.axhline(
        report['contact_distance_m'] * 1e3, color='k', ls='--', lw=1, label='rail contact'
    )
    ax.set_xlabel('speed (km/h)')
    ax.set_ylabel('peak gap deviation |Z - delta0| (mm)')
    ax.set_title('Limit cycle past critical speed A (dotted: v_A; band: reaches the rail)')
    ax.set_ylim(0, report['contact_distance_m'] * 1e3 * 1.15)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args) -> int:
    """Run for parsed ``args`` (``values``, ``json``, ``png``, ``no_touch``); exit status."""
    import json

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    quiet = args.quiet
    report = hopf_report(args.values, touch=not args.no_touch, progress=None if quiet else say)
    if args.png:
        write_hopf_figure(report, args.png)
    print(json.dumps(report, indent=2, allow_nan=False) if args.json else format_hopf(report))
    return 0
