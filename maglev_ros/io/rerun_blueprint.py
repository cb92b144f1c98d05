"""
The testbed's rerun layout (rerun-sdk 0.41 blueprint), sent with every stream and ``.rrd``.

It tells the story the testbed exists for, left column top to bottom: the gap against its
nominal value, rail contact and lower stop; the speed against the critical speeds (sampled loop
and the study's continuous value) and the data-only prediction with its interval; the real parts
of the pair (model sampled, model continuous, data with +-2 sigma, the zero line); current and
voltage. Right column: the s-plane (model pair, continuous pair, data pair with its +-2 sigma
box, the imaginary axis, a trail of past data estimates coloured by speed), the real root (model,
data; it goes to zero at B), the monitor's level (0 OK, 1 WARN, 2 ERROR) and the diagnostics as
a text log. The timeline is the message stamps
(simulated time in lockstep), ``sim_time``.

Entity paths, units and colours are defined here once (:data:`SERIES`), used by
:class:`maglev_ros.io.rerun_view.RerunView` to log and style the series, and by the tests to
check the views. Colours follow matplotlib's default cycle, as the project's PNG figures do.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ['Series', 'SERIES', 'VIEWS', 'S_PLANE', 'STATUS', 'FLAGS', 'blueprint', 'COLOURS']

COLOURS = {
    'blue': (31, 119, 180),
    'orange': (255, 127, 14),
    'green': (44, 160, 44),
    'red': (214, 39, 40),
    'purple': (148, 103, 189),
    'grey': (127, 127, 127),
    'white': (235, 235, 235),
}


class Series(NamedTuple):
    """One plotted line: entity path, legend name (with units), colour, line width."""

    path: str
    name: str
    colour: str
    width: float = 1.5


SERIES = (
    Series('gap/gap_mm', 'gap Z (mm)', 'blue', 2.0),
    Series('gap/nominal_mm', 'nominal gap (mm)', 'grey', 1.0),
    Series('gap/rail_contact_mm', 'rail contact (mm)', 'red', 1.0),
    Series('gap/lower_stop_mm', 'lower stop (mm)', 'purple', 1.0),
    Series('speed/speed_kmh', 'speed (km/h)', 'white', 2.0),
    Series('speed/critical_A_sampled_kmh', 'critical speed A, sampled loop (km/h)', 'blue'),
    Series('speed/critical_A_continuous_kmh', 'critical speed A, continuous (km/h)', 'green'),
    Series('speed/critical_B_sampled_kmh', 'critical speed B, sampled loop (km/h)', 'purple'),
    Series('speed/critical_B_continuous_kmh', 'critical speed B, continuous (km/h)', 'grey'),
    Series('speed/data_prediction_kmh', 'critical speed from data (km/h)', 'orange', 2.0),
    Series('speed/data_prediction_low_kmh', 'data prediction, 5 % (km/h)', 'orange', 0.8),
    Series('speed/data_prediction_high_kmh', 'data prediction, 95 % (km/h)', 'orange', 0.8),
    Series('real_parts/pair/sampled_model', 'pair, sampled model (1/s)', 'blue', 2.0),
    Series('real_parts/pair/continuous_model', 'pair, continuous model (1/s)', 'green'),
    Series('real_parts/pair/data', 'pair, data (1/s)', 'orange', 2.0),
    Series('real_parts/pair/data_plus_2sigma', 'pair, data + 2 sigma (1/s)', 'orange', 0.6),
    Series('real_parts/pair/data_minus_2sigma', 'pair, data - 2 sigma (1/s)', 'orange', 0.6),
    Series('real_parts/root/sampled_model', 'real root, sampled model (1/s)', 'purple'),
    Series('real_parts/root/data', 'real root, data (1/s)', 'red'),
    Series('real_parts/pair/zero', 'stability boundary (0 1/s)', 'grey', 1.0),
    Series('electrical/current_A', 'coil current (A)', 'blue'),
    Series('electrical/voltage_V', 'coil voltage (V)', 'orange'),
    Series('status/level', 'monitor level: 0 OK, 1 WARN, 2 ERROR', 'red', 2.0),
)
"""Every styled series of the layout."""

S_PLANE = 'monitor/eigenvalues'
"""Origin of the s-plane view (points: ``model``, ``continuous``, ``data``, ``data_2sigma``,
``trail``; lines: ``axes``)."""
S_PLANE_RE = (-6.0, 1.0)
S_PLANE_IM = (-8.0, 8.0)
"""1/s: what the s-plane view shows at first (zoom and pan at will)."""
STATUS = 'status'
FLAGS = 'monitor/flags'

VIEWS = {
    'Gap (mm)': 'gap',
    'Speed and critical speeds (km/h)': 'speed',
    'Real part of the oscillatory pair (1/s)': 'real_parts/pair',
    'Current (A) and voltage (V)': 'electrical',
    's-plane (1/s)': S_PLANE,
    'Real root (1/s)': 'real_parts/root',
    'Monitor level': STATUS,
    'Diagnostics': FLAGS,
}
"""View name -> origin entity of the layout (the tests check the ``.rrd`` against it)."""


def blueprint(timeline: str = 'sim_time'):
    """
    Return the layout as a ``rerun.blueprint.Blueprint``.

    Parameters
    ----------
    timeline : str
        The timeline the time panel shows first (the stamps).

    """
    import rerun.blueprint as rrb

    names = list(VIEWS)
    left = rrb.Vertical(
        *[rrb.TimeSeriesView(name=n, origin=f'/{VIEWS[n]}') for n in names[:4]],
        row_shares=[3, 3, 3, 2],
    )
    right = rrb.Vertical(
        rrb.Spatial2DView(
            name=names[4],
            origin=f'/{S_PLANE}',
            # the pair near the imaginary axis and the real roots: where the story happens
            visual_bounds=rrb.VisualBounds2D(x_range=S_PLANE_RE, y_range=S_PLANE_IM),
        ),
        rrb.TimeSeriesView(name=names[5], origin=f'/{VIEWS[names[5]]}'),
        rrb.TimeSeriesView(name=names[6], origin=f'/{STATUS}'),
        rrb.TextLogView(name=names[7], origin=f'/{FLAGS}'),
        row_shares=[5, 2, 2, 3],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=timeline, state='collapsed'),
        collapse_panels=True,
    )
