"""
PNG figures of ``maglev analyze figures`` (matplotlib, Agg backend; no rclpy import).

Figures 2-13 follow the study: the real part of the complex pair and the real eigenvalue
against speed for |C_L| = 0.01 ... 0.06, upward and downward lift, ka = 50 and 60 (Figs 2-9);
critical speed A against kp, kd and ka (Figs 10-12) and critical speed B against kp (Fig 13).
Fig 14 is beyond the study: the sampled loop's critical speed A against the control rate for
0, 1 and 2 extra samples of delay, next to the continuous value (docs/model.md section 7).

Every curve is one vectorised call over speeds (and |C_L|, gains) of
:mod:`maglev_ros.model.physics`.
"""

from __future__ import annotations

import os
from pathlib import Path

from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
from maglev_ros.params import ConfigError
import numpy as np

__all__ = ['write_figures', 'FIGURES']

LIFT = np.array([0.01, 0.02, 0.03, 0.04, 0.05, 0.06])

FIGURES = (
    ('fig02_pair_real_part_upward_ka50.png', 'pair', 'up', 50.0),
    ('fig03_real_root_upward_ka50.png', 'real', 'up', 50.0),
    ('fig04_pair_real_part_upward_ka60.png', 'pair', 'up', 60.0),
    ('fig05_real_root_upward_ka60.png', 'real', 'up', 60.0),
    ('fig06_pair_real_part_downward_ka50.png', 'pair', 'down', 50.0),
    ('fig07_real_root_downward_ka50.png', 'real', 'down', 50.0),
    ('fig08_pair_real_part_downward_ka60.png', 'pair', 'down', 60.0),
    ('fig09_real_root_downward_ka60.png', 'real', 'down', 60.0),
)
"""(file, eigenvalue, lift direction, ka) of the eigenvalue-vs-speed figures 2-9."""


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _eigen_vs_speed(plt, path: Path, which: str, direction: str, ka: float) -> None:
    top = 2000.0 if direction == 'up' else 3500.0
    speeds_kmh = np.linspace(0.0, top, 1401)
    sign = -1.0 if direction == 'up' else 1.0
    p = ph.MaglevParams(ka=ka, lift_coefficient=sign * LIFT[:, None])
    eig = ph.closed_loop_eigenvalues(p, speeds_kmh[None, :] / 3.6)  # one call: (6 C_L, speeds, 3)
    osc, sta = ph.split_eigenvalues(eig)
    y = np.where(
        np.isfinite(osc if which == 'pair' else sta), osc if which == 'pair' else sta, np.nan
    )
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for j, cl in enumerate(LIFT):
        ax.plot(speeds_kmh, y[j], label=f'C_L = {sign * cl:+.2f}')
    ax.axhline(0.0, color='k', lw=0.7)
    kind = 'real part of the complex pair' if which == 'pair' else 'real eigenvalue'
    ax.set_title(f"{kind}, {'upward' if direction == 'up' else 'downward'} lift, ka = {ka:g}")
    ax.set_xlabel('vehicle speed v (km/h)')
    ax.set_ylabel(
        f"{'Re(lambda) of the pair' if which == 'pair' else 'real eigenvalue lambda'} (1/s)"
    )
    _finish(plt, fig, ax, path)


def _finish(plt, fig, ax, path: Path) -> None:
    """Grid, legend, layout; write the PNG and free the figure (the same for every figure)."""
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _speed_vs_gain(plt, path: Path, kind: str, gain: str, values: np.ndarray, unit: str) -> None:
    sign = -1.0 if kind == 'A' else 1.0
    p = ph.MaglevParams(**{gain: values[None, :]}, lift_coefficient=sign * LIFT[:, None])
    speed, reached = (ph.critical_speed_A if kind == 'A' else ph.critical_speed_B)(
        p
    )  # one call: (6, gains)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for j, cl in enumerate(LIFT):
        ax.plot(
            values, np.where(reached[j], speed[j] * 3.6, np.nan), label=f'C_L = {sign * cl:+.2f}'
        )
    ax.set_title(
        f"critical speed {kind} vs {gain} ({'upward' if kind == 'A' else 'downward'} lift)"
    )
    ax.set_xlabel(f'{gain} ({unit})')
    ax.set_ylabel(f'critical speed {kind} (km/h)')
    _finish(plt, fig, ax, path)


def _sampled_vs_rate(plt, path: Path) -> None:
    p = ph.MaglevParams()
    rates = np.geomspace(150.0, 1.0e5, 25)
    va_cont = float(ph.critical_speed_A(p)[0]) * 3.6
    top = 1.05 * va_cont / 3.6  # sampling only lowers v_A here: scan 0 .. 1.05 v_A (5 km/h grid)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for d in (0, 1, 2):
        va = []
        for rate in rates:
            r = sp.sampled_critical_speeds(p, float(rate), d, max_speed=top, points=153)
            va.append(np.nan if r.A.speed is None else r.A.speed_kmh)
        ax.semilogx(rates, va, marker='.', label=f'sampled, d = {d} extra sample(s)')
    ax.axhline(va_cont, color='k', ls='--', lw=1.0, label=f'continuous (study) {va_cont:.1f} km/h')
    ax.axvline(1000.0, color='grey', lw=0.7)
    ax.set_title('critical speed A of the sampled loop (C_L = -0.03, ka = 50)')
    ax.set_xlabel('control rate 1/T (Hz)')
    ax.set_ylabel('critical speed A (km/h)')
    ax.set_ylim(0.0, va_cont * 1.08)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_figures(out: str | os.PathLike) -> list[Path]:
    """
    Write every figure into ``out`` (created if missing) and return the written paths.

    Raises
    ------
    ConfigError
        ``out`` exists and is not a directory, or cannot be created.

    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(
            f"invalid value for '--out': '{out}' exists and is not a directory; allowed: a "
            'directory'
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(
            f"invalid value for '--out': '{out}' cannot be created ({exc.strerror})"
        ) from None
    plt = _pyplot()
    written = []
    for name, which, direction, ka in FIGURES:
        _eigen_vs_speed(plt, out / name, which, direction, ka)
        written.append(out / name)
    # gain ranges around the defaults; where a curve ends the loop is already unstable at rest
    # (e.g. kp > 20.4e3: F_A > m*g) or the boundary is never reached
    sweeps = (
        ('fig10_critical_speed_A_vs_kp.png', 'A', 'kp', np.linspace(10000.0, 21000.0, 441), 'V/m'),
        ('fig11_critical_speed_A_vs_kd.png', 'A', 'kd', np.linspace(450.0, 1000.0, 441), 'V s/m'),
        ('fig12_critical_speed_A_vs_ka.png', 'A', 'ka', np.linspace(45.0, 100.0, 441), 'V s^2/m'),
        ('fig13_critical_speed_B_vs_kp.png', 'B', 'kp', np.linspace(17000.0, 30000.0, 441), 'V/m'),
    )
    for name, kind, gain, values, unit in sweeps:
        _speed_vs_gain(plt, out / name, kind, gain, values, unit)
        written.append(out / name)
    name = 'fig14_sampled_critical_speed_A_vs_control_rate.png'
    _sampled_vs_rate(plt, out / name)
    written.append(out / name)
    return written
