"""run_summary: oscillation fits and the stability verdict on synthetic signals (no ROS; < 1 s)."""

from __future__ import annotations

import math

from maglev_ros.testbed.run_summary import envelope_growth, fit_oscillation, GAP_BAND, verdict
import numpy as np
import pytest

T = np.arange(14000) / 1000.0


@pytest.mark.parametrize(
    'sigma,omega', [(-0.18, 6.32), (-0.0126, 6.404), (0.0128, 6.417), (0.0, 6.3)]
)
def test_fit_recovers_damped_pair(sigma, omega):
    # plus a fast real root and an offset, as in a run
    z = 4e-4 * np.exp(sigma * T) * np.cos(omega * T + 0.3) + 2e-4 * np.exp(-4.9 * T) + 1e-6
    fit = fit_oscillation(T, z, t_start=2.0)
    assert fit['sigma'] == pytest.approx(sigma, abs=2e-4)
    assert fit['omega'] == pytest.approx(omega, rel=1e-4)
    assert envelope_growth(T, z - 1e-6, 2.0) == pytest.approx(sigma, abs=5e-3)


def test_fit_without_oscillation_is_nan():
    fit = fit_oscillation(T, 1e-4 * np.exp(0.24 * T), t_start=1.0)
    assert math.isnan(fit['sigma'])


def test_verdict():
    grow = 0.01 + 5e-4 * np.exp(0.0128 * T) * np.cos(6.4 * T)
    decay = 0.01 + 5e-4 * np.exp(-0.0126 * T) * np.cos(6.4 * T)
    assert verdict(T, decay, 0.01, {})['stable'] is True
    v = verdict(T, grow, 0.01, {})
    assert v['stable'] is False and 'grows' in v['reason']
    assert verdict(T, decay, 0.01, {'rail_contact': 3})['stable'] is False
    runaway = 0.01 + 1e-4 * np.exp(0.3 * T)
    v = verdict(T, runaway, 0.01, {})
    assert v['stable'] is False and v['max_gap_deviation'] > GAP_BAND
    short = T[:3000]
    assert verdict(short, decay[:3000], 0.01, {})['envelope_growth'] < 0  # 3 s runs get a rate too


def test_verdict_uses_the_rate_at_the_end():
    # decays for 10 s, then grows slowly (a ramp past the critical speed): the second-half envelope
    # still shrinks, the last 3 s decide
    rate = np.where(T < 10.0, -0.08, 0.03)
    amp = 5e-4 * np.exp(np.cumsum(rate) / 1000.0)
    v = verdict(T, 0.01 + amp * np.cos(6.4 * T), 0.01, {})
    assert v['envelope_growth'] < 0 < v['final_growth_rate']
    assert v['stable'] is False and 'end of the run' in v['reason']
