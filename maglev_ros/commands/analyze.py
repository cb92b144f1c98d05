"""
``maglev analyze``: critical speeds, the study's tables, figures and (delegated) log analysis.

Sub-commands
------------
``tables``
    The study's Table 2 (critical speed A, upward lift, ka = 50 and 60) and Table 3 (critical
    speed B, downward lift), each cell by the closed form and by an eigenvalue scan, next to the
    study's printed value; then the sampled-data table of docs/model.md section 7.
``critical``
    Critical speeds of one parameter set (``--config``, ``--scenario``, ``--set NAME=VALUE``),
    continuous and for the configured sampled loop (``control_rate``, ``control_delay_steps``);
    ``--json`` prints one JSON object (never NaN: "never reached" is ``null``).
``figures --out DIR``
    PNG plots matching the study's Figs 2-13 plus the sampled-vs-continuous v_A figure.
``hopf``
    Past critical speed A: the type of the Hopf bifurcation, the limit cycle against speed and
    the speed at which it reaches the rail (:mod:`maglev_ros.commands.analyze_hopf`).
``design --target-speed KMH [--margin F] [--lift-coefficient-range A,B]``
    Gains that keep the running loop stable up to a target speed
    (:mod:`maglev_ros.commands.analyze_design`).
``log PATH.mcap ...``
    Offline analysis of a recorded run (:mod:`maglev_ros.commands.analyze_log`).

The kind of a first instability is ``"A"`` (Hopf: the complex pair crosses the imaginary axis,
or for the sampled loop a complex or negative multiplier leaves the unit circle), ``"B"``
(static: the real eigenvalue crosses zero / a positive multiplier crosses +1), ``"hold"``
(the upward lift exceeds the weight before either: beyond ``speed_kmh`` the magnet cannot be
held at the nominal gap at all; 0 when it cannot be held even at rest) or ``null`` (stable up to
the end of the scan, ``--max-speed``). Speeds are m/s inside and km/h at this edge (keys end in
``_kmh``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from typing import Any, Sequence

from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
from maglev_ros.params import ConfigError, load_config, PHYSICS_KEYS, SCHEMA
import numpy as np

__all__ = [
    'main',
    'STUDY_TABLE_A',
    'STUDY_TABLE_B',
    'SPEC_SAMPLED_TABLE',
    'LIFT_COEFFICIENTS',
    'table_rows',
    'sampled_table_rows',
    'printed_vb_formula',
    'critical_report',
    'format_tables',
    'format_critical',
]

LIFT_COEFFICIENTS = (0.01, 0.02, 0.03, 0.04, 0.05, 0.06)
"""|C_L| of the study's tables."""

STUDY_TABLE_A = {
    50.0: (1278.2, 892.5, 721.7, 619.8, 550.3, 499.0),
    60.0: (1821.0, 1276.3, 1035.1, 891.2, 793.1, 720.6),
}
"""The study's Table 2: critical speed A (km/h), upward lift, by ka, for |C_L| = 0.01..0.06."""

STUDY_TABLE_B = (3264.4, 2297.0, 1868.4, 1613.0, 1438.6, 1309.9)
"""The study's Table 3: critical speed B (km/h), downward lift, any ka and kd."""

SPEC_SAMPLED_TABLE = (
    (1000.0, 0, 668.7),
    (1000.0, 1, 548.1),
    (1000.0, 2, 395.0),
    (2000.0, 0, 695.6),
    (10000.0, 0, 716.5),
    (200.0, 0, 397.5),
)
"""docs/model.md section 7: (control rate Hz, extra delay d, v_A km/h) at C_L = -0.03, ka = 50.

The name predates docs/model.md and stays because it is public (``__all__``)."""

DEFAULT_MAX_SPEED_KMH = 10000.0


def _kmh(speed: float | None) -> float | None:
    """m/s -> km/h; None (JSON null) for None or a non-finite value."""
    if speed is None or not math.isfinite(float(speed)):
        return None
    return float(speed) * 3.6


def _finite(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _pairs(values: np.ndarray) -> list[list[float | None]]:
    """Complex numbers as ``[re, im]`` pairs (non-finite parts -> None)."""
    return [[_finite(np.real(z)), _finite(np.imag(z))] for z in np.asarray(values).ravel()]


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------


def table_rows(kind: str, ka_values: Sequence[float] = (50.0, 60.0)) -> list[dict[str, Any]]:
    """
    Rows of Table 2 (``kind='A'``, upward lift) or Table 3 (``kind='B'``, downward lift).

    Returns
    -------
    list of dict
        ``ka``, ``cl`` (signed), ``closed_kmh``, ``scan_kmh``, ``scan_kind``, ``study_kmh``.

    """
    rows = []
    base = ph.MaglevParams()
    for ka in ka_values:
        for j, cl in enumerate(LIFT_COEFFICIENTS):
            signed = -cl if kind == 'A' else cl
            p = base.with_(ka=float(ka), lift_coefficient=signed)
            speed, reached = (ph.critical_speed_A if kind == 'A' else ph.critical_speed_B)(p)
            scan = ph.scan_first_instability(p)
            study = STUDY_TABLE_A[float(ka)][j] if kind == 'A' else STUDY_TABLE_B[j]
            rows.append(
                {
                    'ka': float(ka),
                    'cl': signed,
                    'closed_kmh': _kmh(float(speed)) if bool(reached) else None,
                    'scan_kmh': _kmh(scan.speed),
                    'scan_kind': scan.kind,
                    'study_kmh': study,
                }
            )
    return rows


def printed_vb_formula(p: ph.MaglevParams) -> float | None:
    """
    Critical speed B (m/s) by the study's *printed* Eq. 22, with its extra ``1/delta0^2``.

    Kept only to show the misprint: it is dimensionally wrong and does not give Table 3.
    """
    load = ph.critical_load_B(p) / np.square(p.nominal_gap)
    speed, reached = ph.speed_for_load(p, load)
    return float(speed) if bool(reached) else None


def sampled_table_rows(
    rows: Sequence[tuple[float, int, float | None]] = SPEC_SAMPLED_TABLE + ((100.0, 0, None),),
) -> list[dict[str, Any]]:
    """docs/model.md section 7 at the defaults: sampled v_A and v_B for each (rate, delay)."""
    p = ph.MaglevParams()
    va_cont = _kmh(float(ph.critical_speed_A(p)[0]))
    vb_cont = _kmh(float(ph.critical_speed_B(p.with_(lift_coefficient=-p.lift_coefficient))[0]))
    out = []
    for rate, d, spec in rows:
        a = sp.sampled_critical_speeds(p, rate, d)
        # v_B needs downward lift of the same magnitude (upward lift never reaches B)
        b = sp.sampled_critical_speeds(p.with_(lift_coefficient=-p.lift_coefficient), rate, d)
        va = a.A.speed_kmh
        out.append(
            {
                'rate': rate,
                'delay': d,
                'spec_kmh': spec,
                'va_kmh': va,
                'va_cont_kmh': va_cont,
                'shift_pct': None if va is None else 100.0 * (va - va_cont) / va_cont,
                'vb_kmh': b.B.speed_kmh,
                'vb_cont_kmh': vb_cont,
                'stable_at_rest': a.stable_at_rest,
            }
        )
    return out


def _f(x: float | None, fmt: str = '9.2f') -> str:
    width = int(fmt.split('.')[0].lstrip('+') or 0)
    return format(x, fmt) if x is not None else 'never'.rjust(width)


def format_tables() -> str:
    """Return the whole ``maglev analyze tables`` text."""
    lines: list[str] = []
    head = (
        f"{'ka':>4} {'C_L':>6} {'closed form':>12} {'eig. scan':>10} {'kind':>4} {'study':>8} "
        f"{'closed-study':>12} {'scan-closed':>11}"
    )
    worst = {'A': 0.0, 'B': 0.0}
    scan_worst = 0.0
    for kind, title in (
        ('A', 'Table 2 - critical speed A (Hopf), upward lift (C_L < 0), km/h'),
        (
            'B',
            'Table 3 - critical speed B (static), downward lift (C_L > 0), km/h; '
            'independent of ka and kd',
        ),
    ):
        lines += [title, head, '-' * len(head)]
        for r in table_rows(kind):
            diff = None if r['closed_kmh'] is None else r['closed_kmh'] - r['study_kmh']
            sdiff = (
                None
                if None in (r['closed_kmh'], r['scan_kmh'])
                else r['scan_kmh'] - r['closed_kmh']
            )
            worst[kind] = max(worst[kind], abs(diff or 0.0))
            scan_worst = max(scan_worst, abs(sdiff or 0.0))
            lines.append(
                f"{r['ka']:4.0f} {r['cl']:+6.2f} {_f(r['closed_kmh'], '12.2f')} "
                f"{_f(r['scan_kmh'], '10.2f')} {str(r['scan_kind']):>4} {r['study_kmh']:8.1f} "
                f"{_f(diff, '+12.2f')} {_f(sdiff, '+11.4f')}"
            )
        lines.append('')
    lines.append(
        f"max |closed form - study|: A {worst['A']:.3f} km/h, B {worst['B']:.3f} km/h; "
        f'max |eigenvalue scan - closed form| {scan_worst:.5f} km/h'
    )
    p = ph.MaglevParams(lift_coefficient=0.03)
    printed = printed_vb_formula(p)
    lines.append(
        f"Eq. 22 misprint: the study's printed v_B formula (extra 1/delta0^2) gives "
        f"{_f(_kmh(printed), '.0f')} km/h at C_L = +0.03, not its own Table 3 value 1868.4 km/h; "
        f'the corrected formula gives {_kmh(float(ph.critical_speed_B(p)[0])):.2f} km/h.'
    )
    lines.append('')
    lines.append(
        'docs/model.md section 7 - sampled, delayed loop (zero-order hold, d extra samples), '
        'C_L = -0.03, ka = 50; km/h'
    )
    head = (
        f"{'rate Hz':>8} {'d':>2} {'v_A sampled':>11} {'spec':>7} {'diff':>6} {'v_A cont.':>9} "
        f"{'shift %':>8} {'v_B sampled':>11} {'v_B cont.':>9}"
    )
    lines += [head, '-' * len(head)]
    for r in sampled_table_rows():
        va = r['va_kmh']
        if not r['stable_at_rest']:
            lines.append(f"{r['rate']:8.0f} {r['delay']:2d} {'unstable at rest':>34}")
            continue
        diff = None if None in (va, r['spec_kmh']) else va - r['spec_kmh']
        lines.append(
            f"{r['rate']:8.0f} {r['delay']:2d} {_f(va, '11.1f')} {_f(r['spec_kmh'], '7.1f')} "
            f"{_f(diff, '+6.1f')} {r['va_cont_kmh']:9.1f} {_f(r['shift_pct'], '+8.1f')} "
            f"{_f(r['vb_kmh'], '11.1f')} {r['vb_cont_kmh']:9.1f}"
        )
    lines.append('(v_B with downward lift C_L = +0.03: a delay has no effect at lambda = 0.)')
    return '\n'.join(lines)


# ---------------------------------------------------------------------------------------------
# critical
# ---------------------------------------------------------------------------------------------


def _instability(ins: ph.Instability) -> dict[str, Any]:
    return {'kind': ins.kind, 'speed_kmh': _kmh(ins.speed)}


def critical_report(
    values: dict[str, Any], max_speed_kmh: float = DEFAULT_MAX_SPEED_KMH
) -> dict[str, Any]:
    """
    Everything ``maglev analyze critical`` reports for one validated parameter set.

    Parameters
    ----------
    values : dict
        Validated parameters (:func:`maglev_ros.params.load_config`).
    max_speed_kmh : float
        End of the eigenvalue scans.

    Returns
    -------
    dict
        JSON-ready (no NaN): see the module docstring and docs/analysis.md for the keys.

    """
    p = ph.MaglevParams.from_mapping(values)
    rate = float(values['control_rate'])
    delay = int(values['control_delay_steps'])
    vmax = max_speed_kmh / 3.6
    crit = ph.critical_speeds(p)
    first = ph.scan_first_instability(p, max_speed=vmax)
    samp = sp.sampled_critical_speeds(p, rate, delay, max_speed=vmax)
    sfirst = sp.sampled_first_instability(p, rate, delay, max_speed=vmax)
    eq = ph.equilibrium(p, 0.0)
    exists = bool(eq.exists)
    hold = ph.max_holdable_speed(p)
    report: dict[str, Any] = {
        'critical_speed_A_kmh': crit['A'].speed_kmh,
        'critical_speed_B_kmh': crit['B'].speed_kmh,
        'first_instability': _instability(first),
        'sampled_critical_speed_A_kmh': samp.A.speed_kmh,
        'sampled_critical_speed_B_kmh': samp.B.speed_kmh,
        'sampled_first_instability': _instability(sfirst),
        'sampled_stable_at_rest': samp.stable_at_rest,
        'control_rate': rate,
        'control_delay_steps': delay,
        'max_holdable_speed_kmh': _kmh(hold),
        'scan_max_speed_kmh': max_speed_kmh,
        'critical_load_A_N': _finite(crit['A'].load),
        'critical_load_B_N': _finite(crit['B'].load),
        'operating_point_at_rest': {
            'exists': exists,
            'load_N': _finite(eq.load),
            'current_A': _finite(eq.current) if exists else None,
            'voltage_V': _finite(eq.voltage) if exists else None,
            'inductance_H': _finite(ph.inductance(p)),
        },
        'eigenvalues_at_rest': _pairs(ph.closed_loop_eigenvalues(p, 0.0)) if exists else None,
        'sampled_multipliers_at_rest': (
            _pairs(sp.sampled_eigenvalues(p, 0.0, rate, delay)) if exists else None
        ),
        'sampled_eigenvalues_at_rest_s_plane': (
            _pairs(sp.s_plane(sp.sampled_eigenvalues(p, 0.0, rate, delay), rate))
            if exists
            else None
        ),
        'routh_hurwitz_at_rest': (
            {k: _finite(v) for k, v in ph.routh_hurwitz_margins(p, 0.0).items()}
            if exists
            else None
        ),
        'eigenvalues_at_critical_speed_A': (
            _pairs(ph.closed_loop_eigenvalues(p, crit['A'].speed))
            if crit['A'].speed is not None
            else None
        ),
        'parameters': {k: values[k] for k in PHYSICS_KEYS},
        'units': {k: SCHEMA[k].unit for k in PHYSICS_KEYS},
    }
    return report


def _line(label: str, kmh: float | None, note: str = 'never reached') -> str:
    return f"  {label:<34} {f'{kmh:9.2f} km/h' if kmh is not None else note}"


def _ins_text(ins: dict[str, Any]) -> str:
    kind, v = ins['kind'], ins['speed_kmh']
    if kind is None:
        return 'stable over the whole scan'
    if kind == 'hold':
        return f'none before the lift exceeds the weight at {v:.2f} km/h (magnet cannot be held)'
    return (
        f"type {kind} ({'Hopf, oscillatory' if kind == 'A' else 'static, divergent'}) "
        f'at {v:.2f} km/h'
    )


def format_critical(r: dict[str, Any]) -> str:
    """Human-readable form of :func:`critical_report`."""
    par = r['parameters']
    op = r['operating_point_at_rest']
    lines = [
        f"parameters: C_L = {par['lift_coefficient']:+g}, kp = {par['kp']:g}, kd = {par['kd']:g}, "
        f"ka = {par['ka']:g}, m = {par['mass']:g} kg, U = {par['wind_speed']:g} m/s",
        'continuous loop (the study):',
        _line('critical speed A (closed form)', r['critical_speed_A_kmh']),
        _line('critical speed B (closed form)', r['critical_speed_B_kmh']),
        f"  first instability (eigen scan)     {_ins_text(r['first_instability'])}",
        f"sampled loop at {r['control_rate']:g} Hz, {r['control_delay_steps']} extra sample(s) of "
        'delay (zero-order hold):',
        _line('critical speed A', r['sampled_critical_speed_A_kmh']),
        _line('critical speed B', r['sampled_critical_speed_B_kmh']),
        f"  first instability                  {_ins_text(r['sampled_first_instability'])}",
    ]
    if r['max_holdable_speed_kmh'] is not None:
        lines.append(_line('lift exceeds weight beyond', r['max_holdable_speed_kmh']))
    if op['exists']:
        eig = ', '.join(f'{re:+.3f}{im:+.3f}j' for re, im in r['eigenvalues_at_rest'])
        lines += [
            f"at rest: I0 = {op['current_A']:.3f} A, V0 = {op['voltage_V']:.2f} V, L0 = "
            f"{op['inductance_H']:.3f} H",
            f'  continuous eigenvalues (1/s): {eig}',
        ]
    else:
        lines.append(f"at rest: no equilibrium (weight + lift = {op['load_N']:.1f} N <= 0)")
    return '\n'.join(lines)


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are ConfigErrors (one line, exit 2 via maglev_ros.cli)."""

    def error(self, message: str):  # noqa: D102 - argparse hook
        raise ConfigError(f'{message} (see: {self.prog} --help)')


def _add_config_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--config``, ``--scenario`` and ``--set`` (one parameter set, as ``maglev run``)."""
    parser.add_argument(
        '--config', metavar='FILE', help='ROS parameter file (default: msg_config/params.yaml)'
    )
    parser.add_argument(
        '--scenario', metavar='FILE', help='scenario parameter file (layered over --config)'
    )
    parser.add_argument(
        '--set',
        dest='overrides',
        metavar='NAME=VALUE',
        action='append',
        default=[],
        help='override one parameter (repeatable)',
    )


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog='maglev analyze',
        description="Critical speeds, the study's tables, figures and (delegated) log analysis.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
        '  maglev analyze tables\n  maglev analyze critical --set lift_coefficient=-0.05 --set '
        'control_delay_steps=1 --json\n  maglev analyze figures --out out/figures\n  maglev '
        'analyze log runs/run.mcap\n\nSpeeds are reported in km/h; every parameter is SI (see '
        "msg_config/params.yaml).\nRun 'maglev analyze WHAT --help' for the options of one "
        'sub-command.',
    )
    sub = parser.add_subparsers(dest='what', metavar='WHAT', required=True)
    sub.add_parser(
        'tables',
        help="the study's Tables 2 and 3 reproduced, and the sampled-loop table "
        '(docs/model.md section 7)',
        description="Print the study's Tables 2 and 3 (closed form, eigenvalue scan, study, "
        'differences) and the sampled-data table of docs/model.md '
        'section 7.',
    )
    crit = sub.add_parser(
        'critical',
        help='critical speeds of one parameter set (continuous and sampled)',
        description='Critical speeds A (Hopf) and B (static) of one parameter set, closed '
        'form and eigenvalue scan, continuous and for the configured sampled loop.',
        epilog='--set accepts any parameter of maglev_ros/params.py, e.g. kp kd ka '
        'lift_coefficient mass turns pole_area resistance nominal_gap gravity '
        'air_density reference_area wind_speed control_rate control_delay_steps '
        '(SI units; lift_coefficient < 0 is upward lift). A speed that is never '
        'reached is null in --json. First-instability kinds: A (Hopf, oscillatory), '
        'B (static), hold (the lift exceeds the weight first: the magnet cannot be '
        'held beyond that speed), null (stable up to --max-speed).',
    )
    _add_config_options(crit)
    crit.add_argument(
        '--max-speed',
        dest='max_speed_kmh',
        metavar='KMH',
        type=float,
        default=DEFAULT_MAX_SPEED_KMH,
        help='end of the eigenvalue scans, km/h (default %(default)g)',
    )
    crit.add_argument('--json', action='store_true', help='print one JSON object instead of text')
    fig = sub.add_parser(
        'figures',
        help="PNG plots matching the study's Figs 2-13 (+ sampled v_A vs rate)",
        description="Write PNG plots matching the study's Figs 2-13 and a figure of the sampled "
        'critical speed A against the control rate.',
    )
    fig.add_argument(
        '--out', metavar='DIR', required=True, help='output directory (created if missing)'
    )
    hop = sub.add_parser(
        'hopf',
        help='past critical speed A: limit cycle or crash (continuous and sampled loop)',
        description='Type of the Hopf bifurcation at critical speed A (first Lyapunov '
        'coefficient of the continuous loop; growth of small oscillations in the simulated '
        'sampled loop), the limit-cycle amplitude against speed (predicted and simulated) and '
        'the speed above which the oscillation reaches the rail (docs/analysis.md). Takes a '
        'few minutes: progress on stderr.',
    )
    _add_config_options(hop)
    hop.add_argument('--png', metavar='OUT.png', help='write the amplitude-vs-speed figure')
    hop.add_argument(
        '--no-touch', action='store_true', help='skip the search for the touch speed'
    )
    hop.add_argument('--json', action='store_true', help='print one JSON object instead of text')
    hop.add_argument('--quiet', action='store_true', help='no progress lines')
    des = sub.add_parser(
        'design',
        help='gains (kp, kd, ka) that keep the running loop stable up to a target speed',
        description='The region of gains for which the sampled loop (control_rate, '
        'control_delay_steps) stays stable up to TARGET*(1 + MARGIN) for every lift coefficient '
        'in the range, the recommended gains (closest to the configured ones; most damped) '
        'checked by the critical-speed scan, and a PNG of the region (docs/analysis.md).',
    )
    des.add_argument(
        '--target-speed', metavar='KMH', type=float, required=True, help='target speed, km/h'
    )
    des.add_argument(
        '--margin', metavar='F', type=float, default=0.1,
        help='stay stable this fraction beyond the target (default %(default)g)',
    )
    des.add_argument(
        '--lift-coefficient-range', metavar='LOW,HIGH', default=None,
        help='lift coefficients to cover (default: the configured lift_coefficient)',
    )
    _add_config_options(des)
    des.add_argument('--png', metavar='OUT.png', help='write the feasible-region figure')
    des.add_argument('--json', action='store_true', help='print one JSON object instead of text')
    sub.add_parser(
        'log', help='analyse a recorded run: maglev analyze log PATH.mcap ...', add_help=False
    )
    return parser


def _run_log(argv: list[str]) -> int:
    try:
        module = importlib.import_module('maglev_ros.commands.analyze_log')
    except ModuleNotFoundError as exc:
        if exc.name not in ('maglev_ros.commands.analyze_log',):
            raise
        print(
            'maglev analyze log: error: not available yet (maglev_ros.commands.analyze_log is not '
            'installed)',
            file=sys.stderr,
        )
        return 2
    return int(module.main(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``maglev analyze``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == 'log':
        return _run_log(argv[1:])
    args = _build_parser().parse_args(argv)
    if args.what == 'tables':
        print(format_tables())
        return 0
    if args.what == 'critical':
        if not (args.max_speed_kmh > 0 and math.isfinite(args.max_speed_kmh)):
            raise ConfigError(
                f"invalid value for '--max-speed': {args.max_speed_kmh!r}; allowed: a number > 0 "
                '(km/h)'
            )
        values = load_config(args.config, args.scenario, args.overrides)
        report = critical_report(values, args.max_speed_kmh)
        print(
            json.dumps(report, indent=2, allow_nan=False) if args.json else format_critical(report)
        )
        return 0
    if args.what in ('hopf', 'design') and args.png and not str(args.png).endswith('.png'):
        raise ConfigError(
            f"invalid value for '--png': {args.png!r}; allowed: a path ending in .png"
        )
    if args.what == 'design':
        from maglev_ros.commands import analyze_design

        if not (args.target_speed > 0 and math.isfinite(args.target_speed)):
            raise ConfigError(
                f"invalid value for '--target-speed': {args.target_speed!r}; allowed: a number "
                '> 0 (km/h)'
            )
        if not (0 <= args.margin < 10 and math.isfinite(args.margin)):
            raise ConfigError(
                f"invalid value for '--margin': {args.margin!r}; allowed: 0 <= F < 10 (0.1: 10 %)"
            )
        args.values = load_config(args.config, args.scenario, args.overrides)
        cl = float(args.values['lift_coefficient'])
        text = args.lift_coefficient_range
        args.lift_range = analyze_design.parse_range(text) if text else (cl, cl)
        return analyze_design.main(args)
    if args.what == 'hopf':
        from maglev_ros.commands import analyze_hopf

        args.values = load_config(args.config, args.scenario, args.overrides)
        return analyze_hopf.main(args)
    if args.what == 'figures':
        from maglev_ros.model.figures import write_figures

        for path in write_figures(args.out):
            print(path)
        return 0
    raise AssertionError(args.what)  # pragma: no cover - argparse restricts the choices
