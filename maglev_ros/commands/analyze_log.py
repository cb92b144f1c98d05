"""
``maglev analyze log PATH``: re-run the monitor's estimation offline on a recorded run.

Reads a ROS 2 MCAP log (:mod:`maglev_ros.io.mcap_io`) -- or an ``.npz`` of aligned arrays ``t, gap,
current, speed, wind_speed, lift`` (optional ``voltage, gap_acceleration``), e.g. synthetic data
-- takes the parameters from the log's ``maglev_run`` metadata (overridable with ``--set``),
runs :func:`maglev_ros.monitor.monitor.run_offline` (the same code as the live monitor node), and
reports the first WARN and ERROR of the ``critical_speed`` flag (stamp and speed), the
model-based and data-only critical speeds, and the flags the live monitor recorded (if any).
Writes ``<out>/<name>_eigenvalues.png``: real parts of the pair and of the real root vs speed,
model-based (sampled loop; continuous for reference) and data-driven with +-2 sigma bars.

Examples::

    maglev analyze log bags/ramp_A.mcap
    maglev analyze log runs/ramp.mcap --out out/logs --json
    maglev analyze log runs/ramp.mcap --set warn_margin=0.15 --set monitor_estimate_lift=true
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

from maglev_ros import params
from maglev_ros.diagnostic_levels import LEVEL_NAMES
from maglev_ros.io import topics as T
from maglev_ros.monitor.fields import CRITICAL_SPEED_STATUS
from maglev_ros.monitor.monitor import MonitorConfig, run_offline
from maglev_ros.params import KMH
import numpy as np


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='maglev analyze log',
        description=__doc__.strip().splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.strip().splitlines()[2:]),
    )
    p.add_argument('path', metavar='PATH', help='recorded run (.mcap) or arrays (.npz)')
    p.add_argument(
        '--out', metavar='DIR', default='out/logs', help='directory of the PNG (default: out/logs)'
    )
    p.add_argument(
        '--set',
        dest='sets',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='override a parameter of the log (SI units; repeatable)',
    )
    p.add_argument('--json', action='store_true', help='print the report as one JSON object')
    p.add_argument('--no-plot', action='store_true', help='do not write the PNG')
    return p


# --- reading ------------------------------------------------------------------------------------


def _log_parameters(metadata: dict) -> dict:
    import yaml

    text = metadata.get('maglev_run', {}).get('parameters_yaml')
    if not text:
        return {}
    try:
        doc = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return {}
    out = {}
    for section in doc.values():
        body = (section or {}).get('ros__parameters', {}) if isinstance(section, dict) else {}
        for k, v in body.items():
            if k in params.SCHEMA:
                try:
                    out[k] = params.validate_value(k, v)
                except params.ConfigError:
                    pass
    return out


def read_mcap(path: str) -> tuple[dict, dict, list, str]:
    """Arrays on the sensor stamps, the log's parameters, live-monitor flags, read report."""
    from diagnostic_msgs.msg import DiagnosticArray
    from maglev_ros.io import mcap_io
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    try:
        reader = mcap_io.McapRecordingReader(path)
        wanted = (
            T.SENSOR_MEASUREMENT,
            T.AERO_STATE,
            T.CONTROLLER_COMMAND,
            T.DIAGNOSTICS,
            T.PLANT_TIMING,
        )
        rows = {t: [] for t in wanted}
        for m in reader.messages(wanted):
            rows[m.topic].append(m)
    except mcap_io.McapError as exc:
        raise params.ConfigError(f"log '{path}' cannot be read: {exc}") from None

    def channels(msgs, names):
        out = {}
        for m in msgs:
            try:
                js = deserialize_message(m.data, JointState)
            except Exception:
                continue
            d = dict(zip(js.name, js.position))
            stamp = js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec
            out[stamp] = tuple(float(d.get(n, math.nan)) for n in names)
        return out

    sensor = channels(rows[T.SENSOR_MEASUREMENT], ('gap', 'current', 'gap_acceleration'))
    aero = channels(rows[T.AERO_STATE], ('speed', 'wind_speed', 'lift'))
    command = channels(rows[T.CONTROLLER_COMMAND], ('voltage',))
    if not sensor:
        raise params.ConfigError(f"log '{path}' has no {T.SENSOR_MEASUREMENT} messages")
    stamps = np.array(sorted(sensor), dtype=np.int64)
    nan3 = (math.nan,) * 3
    s = np.array([sensor[k] for k in stamps])
    a = np.array([aero.get(k, nan3) for k in stamps])
    c = np.array([command.get(k, (math.nan,))[0] for k in stamps])
    arrays = {
        't': stamps * 1e-9,
        'gap': s[:, 0],
        'current': s[:, 1],
        'gap_acceleration': s[:, 2],
        'speed': a[:, 0],
        'wind_speed': a[:, 1],
        'lift': a[:, 2],
        'voltage': c,
    }
    timing = channels(rows[T.PLANT_TIMING], ('command_delay_steps',))
    if timing:  # the loop's measured command delay (recordings made before it existed have none)
        ts = np.array(sorted(timing), dtype=np.int64)
        arrays['timing_t'] = ts * 1e-9
        arrays['timing_delay_steps'] = np.array([timing[k][0] for k in ts])
    live = []
    for m in rows[T.DIAGNOSTICS]:
        try:
            arr = deserialize_message(m.data, DiagnosticArray)
        except Exception:
            continue
        st = arr.header.stamp.sec + 1e-9 * arr.header.stamp.nanosec
        for status in arr.status:
            if status.name == CRITICAL_SPEED_STATUS:
                level = (
                    status.level[0]
                    if isinstance(status.level, (bytes, bytearray))
                    else int(status.level)
                )
                kv = {x.key: x.value for x in status.values}
                live.append((st, int(level), status.message, kv.get('speed_kmh')))
    return arrays, _log_parameters(reader.metadata), live, reader.report.summary()


def read_npz(path: str) -> dict:
    try:
        z = np.load(path)
    except (OSError, ValueError) as exc:
        raise params.ConfigError(f"log '{path}' cannot be read: {exc}") from None
    need = ('t', 'gap', 'current', 'speed', 'wind_speed', 'lift')
    missing = [k for k in need if k not in z]
    if missing:
        raise params.ConfigError(
            f"log '{path}' lacks arrays {', '.join(missing)} (need {', '.join(need)})"
        )
    return {k: np.asarray(z[k], dtype=float) for k in z.files}


# --- analysis -----------------------------------------------------------------------------------


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def analyze(arrays: dict, values: dict):
    """Run the monitor offline; returns ``(reports, summary dict)``."""
    cfg = MonitorConfig.from_mapping(values)
    reps = run_offline(
        cfg,
        arrays['t'],
        arrays['gap'],
        arrays['current'],
        arrays['speed'],
        arrays['wind_speed'],
        arrays['lift'],
        arrays.get('voltage'),
        arrays.get('gap_acceleration'),
        timing=(
            (arrays['timing_t'], arrays['timing_delay_steps']) if 'timing_t' in arrays else None
        ),
    )
    first = {}
    for r in reps:
        for lv in (1, 2):
            if r.critical.level >= lv and lv not in first:
                first[lv] = {
                    'stamp_s': r.stamp,
                    'speed_kmh': _num(r.margins['speed'] * KMH),
                    'message': r.critical.message,
                }
    last = reps[-1] if reps else None
    m = last.margins if last else {}
    valid = [r for r in reps if r.data.valid]
    summary = {
        'updates': len(reps),
        'duration_s': float(arrays['t'][-1] - arrays['t'][0]) if len(arrays['t']) else 0.0,
        'first_warn': first.get(1),
        'first_error': first.get(2),
        'final_level': LEVEL_NAMES[last.critical.level] if last else None,
        'final_message': last.critical.message if last else None,
        'critical_speed_A_kmh': _num(m.get('critical_speed_A', math.nan) * KMH),
        'critical_speed_B_kmh': _num(m.get('critical_speed_B', math.nan) * KMH),
        'continuous_critical_speed_A_kmh': _num(
            m.get('continuous_critical_speed_A', math.nan) * KMH
        ),
        'continuous_critical_speed_B_kmh': _num(
            m.get('continuous_critical_speed_B', math.nan) * KMH
        ),
        'lift_coefficient': _num(m.get('lift_coefficient', math.nan)),
        'loop_delay_steps': _num(m.get('loop_delay_steps', math.nan)),
        'data_driven_estimates': len(valid),
        'data_prediction': None,
        'inputs_invalid': {
            k.split()[0]: int(v)
            for k, v in (last.inputs.values.items() if last else ())
            if k.endswith(' invalid')
        },
    }
    preds = [r for r in reps if r.prediction.kind is not None]
    if preds:
        p = preds[-1].prediction
        summary['data_prediction'] = {
            'kind': p.kind,
            'speed_kmh': _num(p.speed * KMH),
            'low_kmh': _num(p.low * KMH),
            'high_kmh': _num(p.high * KMH),
            'at_speed_kmh': _num(preds[-1].margins['speed'] * KMH),
        }
    return reps, summary


def plot(reps, path: Path, title: str) -> Path:
    """PNG of the eigenvalues' real parts (and the pair's frequency) vs speed."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    v = np.array([r.margins['speed'] * KMH for r in reps])
    e = {k: np.array([r.eigenvalues[k] for r in reps]) for k in reps[0].eigenvalues}
    dv = np.array([r.data.speed * KMH if r.data.valid else math.nan for r in reps])
    lv = np.array([r.critical.level for r in reps])
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for ax, (key_m, key_c, key_d, key_s, label) in zip(
        axes[:2],
        (
            (
                'model_pair_real',
                'model_continuous_pair_real',
                'data_pair_real',
                'data_pair_real_std',
                'complex pair, Re (1/s)',
            ),
            (
                'model_real_root',
                'model_continuous_real_root',
                'data_real_root',
                'data_real_root_std',
                'real root (1/s)',
            ),
        ),
    ):
        ax.plot(v, e[key_m], 'C0-', label='model, sampled loop (rate, delay)')
        ax.plot(v, e[key_c], 'C0:', label='model, continuous (study)')
        ok = np.isfinite(e[key_d]) & np.isfinite(dv)
        if ok.any():
            ax.errorbar(
                dv[ok],
                e[key_d][ok],
                yerr=2 * np.nan_to_num(e[key_s][ok]),
                fmt='.',
                color='C1',
                ms=3,
                elinewidth=0.5,
                label='data-driven (ARMAX, +-2 sigma), at window speed',
            )
        ax.axhline(0.0, color='k', lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc='lower left')
    ax = axes[2]
    ax.plot(v, e['model_pair_imag'] / (2 * math.pi), 'C0-', label='model, sampled loop')
    ok = np.isfinite(e['data_pair_imag']) & np.isfinite(dv)
    if ok.any():
        ax.plot(
            dv[ok],
            e['data_pair_imag'][ok] / (2 * math.pi),
            '.',
            color='C1',
            ms=3,
            label='data-driven',
        )
    ax.set_ylabel('pair frequency (Hz)')
    ax.set_xlabel('vehicle speed (km/h)')
    ax.grid(alpha=0.3)
    for a in axes:
        for level, color in ((1, 'gold'), (2, 'red')):
            on = lv >= level
            if on.any():
                a.axvspan(v[np.argmax(on)], np.nanmax(v), color=color, alpha=0.12, lw=0)
    axes[0].set_title(title + ' (shaded: WARN, ERROR)', fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _text(summary: dict, live: list, read: str) -> str:
    lines = [read] if read else []
    fmt = lambda x: 'never reached' if x is None else f'{x:.1f} km/h'  # noqa: E731
    lines.append(
        f"critical speeds (sampled loop): A {fmt(summary['critical_speed_A_kmh'])}, B "
        f"{fmt(summary['critical_speed_B_kmh'])}; continuous (study): A "
        f"{fmt(summary['continuous_critical_speed_A_kmh'])}, B "
        f"{fmt(summary['continuous_critical_speed_B_kmh'])}"
    )
    for key, name in (('first_warn', 'WARN'), ('first_error', 'ERROR')):
        f = summary[key]
        lines.append(
            f'first {name}: '
            + (
                'none'
                if f is None
                else f"t = {f['stamp_s']:.2f} s at {f['speed_kmh']:.1f} km/h: {f['message']}"
            )
        )
    p = summary['data_prediction']
    lines.append(
        'data-only prediction: '
        + (
            'none'
            if p is None
            else f"{p['kind']} at {p['speed_kmh']:.1f} km/h "
            f"[{p['low_kmh']:.1f}, {p['high_kmh']:.1f}] (at {p['at_speed_kmh']:.1f} km/h)"
        )
    )
    lines.append(
        f"data-driven estimates: {summary['data_driven_estimates']} of {summary['updates']} "
        'updates'
        + ('' if summary['data_driven_estimates'] else ' (no excitation? gusts off)')
    )
    if live:
        for name, lv in (('WARN', 1), ('ERROR', 2)):
            hit = next((x for x in live if x[1] >= lv), None)
            lines.append(
                f'live monitor first {name}: '
                + ('none' if hit is None else f't = {hit[0]:.2f} s at {hit[3]} km/h: {hit[2]}')
            )
    return '\n'.join(lines)


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    path = Path(args.path)
    if not path.exists():
        raise params.ConfigError(f"log '{path}' not found")
    live, read = [], ''
    if path.suffix == '.npz':
        arrays, log_values = read_npz(str(path)), {}
    else:
        arrays, log_values, live, read = read_mcap(str(path))
    values = params.defaults()
    values.update(log_values)
    for text in args.sets:
        k, v = params.parse_assignment(text)
        values[k] = v
    reps, summary = analyze(arrays, values)
    if not reps:
        raise params.ConfigError(f"log '{path}' is too short for one monitor update")
    summary['log'] = str(path)
    summary['read'] = read
    summary['live_first'] = (
        {
            name: next(
                (
                    {
                        'stamp_s': x[0],
                        'speed_kmh': _num(float(x[3])) if x[3] else None,
                        'message': x[2],
                    }
                    for x in live
                    if x[1] >= lv
                ),
                None,
            )
            for name, lv in (('warn', 1), ('error', 2))
        }
        if live
        else None
    )
    if not args.no_plot:
        png = plot(
            reps,
            Path(args.out) / f'{path.stem}_eigenvalues.png',
            f'{path.name}: eigenvalues vs speed',
        )
        summary['png'] = str(png)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_text(summary, live, read))
        if 'png' in summary:
            print(f"wrote {summary['png']}")
    sys.stdout.flush()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
