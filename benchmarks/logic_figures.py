"""
Print the figures quoted in docs/logic.md.

Gust statistics, estimator lag, v_A,eff of the loop that runs, estimator noise, hold-safe roots.
Run: .venv/bin/python benchmarks/logic_figures.py (about 15 s).
"""

import math

from maglev_ros.model.physics import (
    equilibrium,
    gap_acceleration,
    lift_force,
    MaglevParams,
    PlantLimits,
    rk4_step,
    state_space,
)
from maglev_ros.testbed.aero import DrydenGust
from maglev_ros.testbed.control import estimator_frequency_response, GapController, LoopModel
from maglev_ros.testbed.sensor_model import SensorModel
import numpy as np

p = MaglevParams()
print('## Dryden')
for sigma, L, V, dt in [(1.0, 200.0, 100.0, 0.001), (1.0, 20.0, 200.0, 0.01)]:
    tau = L / V
    n = int(2500 * tau / dt)
    g = DrydenGust(sigma, L, 7, dt)
    x = np.fromiter((g.sample(V) for _ in range(n)), float, n)
    x -= x.mean()
    lag = int(round(tau / dt))
    r = np.dot(x[:-lag], x[lag:]) / np.dot(x, x)
    print(
        f'sigma={sigma} L={L} V={V} dt={dt} n={n}: std {x.std():.4f}, rho1 '
        f'{np.dot(x[:-1],x[1:])/np.dot(x,x):.6f} (exp {math.exp(-V*dt/L):.6f}), tau_est '
        f'{-lag*dt/math.log(r):.4f} (L/V {tau})'
    )
print('## estimator frequency response (1 kHz)')
for v, fc in [
    ('complementary', 200),
    ('complementary', 20),
    ('complementary', 5),
    ('difference', 200),
    ('lowpass', 200),
    ('lowpass', 50),
]:
    row = []
    for f in [1.0, 6.4 / (2 * math.pi), 10.0, 50.0, 200.0]:
        h = estimator_frequency_response(f, 1000.0, fc, v)
        row.append(
            f'{f:.2f}Hz: gain {abs(h):.6f} lag {-np.angle(h):.3g} rad '
            f'({-np.angle(h)/(2*math.pi*f)*1e6:.3g} us)'
        )
    print(v, fc, ' | '.join(row))
print('## v_A,eff (km/h), C_L=-0.03 ka=50')
rows = [
    ('ideal (measured gap rate), d=0', LoopModel()),
    ('ideal, d=1', LoopModel(delay_steps=1)),
    ('complementary 200 Hz, L=0', LoopModel(velocity='complementary')),
    ('complementary 20 Hz, L=0', LoopModel(velocity='complementary', cutoff_hz=20)),
    ('complementary 5 Hz, L=0', LoopModel(velocity='complementary', cutoff_hz=5)),
    ('complementary 1 Hz, L=0', LoopModel(velocity='complementary', cutoff_hz=1)),
    ('measured rate, L=1', LoopModel(latency_steps=1)),
    (
        'complementary 200 Hz, L=1 (realistic default)',
        LoopModel(velocity='complementary', latency_steps=1),
    ),
    ('complementary 200 Hz, L=2', LoopModel(velocity='complementary', latency_steps=2)),
    (
        'complementary 200 Hz, L=1, d=1',
        LoopModel(velocity='complementary', latency_steps=1, delay_steps=1),
    ),
    ('backward difference, L=0', LoopModel(velocity='difference')),
    ('low-passed difference 200 Hz, L=0', LoopModel(velocity='lowpass', cutoff_hz=200)),
    ('low-passed difference 50 Hz, L=0', LoopModel(velocity='lowpass', cutoff_hz=50)),
    (
        'low-passed difference 200 Hz, L=1',
        LoopModel(velocity='lowpass', cutoff_hz=200, latency_steps=1),
    ),
] + [
    (f'integral gain {gi} V/(m s)', LoopModel(integral_gain=gi))
    for gi in (20, 50, 100, 200, 500, 1000, 2000)
]
for name, lm in rows:
    cs = lm.critical_speeds(p)
    print(f'{name}: {cs.A.speed_kmh:.2f}  ({(cs.A.speed_kmh/668.659-1)*100:+.2f} % vs 668.66)')
pB = p.with_(lift_coefficient=0.03)
print(
    'B, realistic:',
    LoopModel(velocity='complementary', latency_steps=1).critical_speeds(pB).B.speed_kmh,
)
print('## pair at 300 km/h')
for name, lm in [
    ('ideal', LoopModel()),
    ('realistic L=1', LoopModel(velocity='complementary', latency_steps=1)),
]:
    print(name, lm.suspension_pair(p, 300 / 3.6))
print('## hold_safe: open-loop roots at v=0')
a, b, k = state_space(p, equilibrium(p, 0.0).current)
print('voltage held:', np.linalg.eigvals(a))
kc = a[1, 0]
print('current held: +-', math.sqrt(kc))
print('## estimator noise in the nonlinear loop, 300 km/h, default realistic sensor, 10 s')


def run(cfg, speed_kmh=300.0, seconds=10.0):
    c = dict(cfg)
    q = MaglevParams.from_mapping(c)
    ctl = GapController.from_config(c)
    sen = SensorModel.from_config(c)
    lim = PlantLimits()
    lift = float(lift_force(q, speed_kmh / 3.6))
    st = (0.01, 0.0, float(equilibrium(q, lift=lift).current))
    out = np.empty((int(seconds * 1000), 4))
    for k in range(len(out)):
        acc = gap_acceleration(q, st[0], st[2], lift)
        volt, bias = ctl.command(sen.measure(k, st[0], st[1], st[2], acc), lift, 1e-3)
        out[k] = (st[0] - 0.01, st[1], ctl.estimator.value, volt - bias)
        st, _ = rk4_step(q, lim, st, volt, lift, 1e-3, 1)
    return out[2000:]


for fc in (200, 50, 20, 5):
    x = run({'sensor_mode': 'realistic', 'velocity_filter_cutoff': fc})
    print(
        f'f_c {fc} Hz: gap std {x[:, 0].std():.3g} m, rate error std '
        f'{(x[:, 2] - x[:, 1]).std():.3g} m/s, feedback voltage std {x[:, 3].std():.3g} V'
    )
print('## latency compensation (latency_compensation=true)')
for L in (1, 2, 3):
    for comp in (0, L):
        lm = LoopModel(velocity='complementary', latency_steps=L, prediction_steps=comp)
        print(
            f'L={L} prediction_steps={comp}: v_A,eff {lm.critical_speeds(p).A.speed_kmh:.2f} km/h'
        )
for comp in (False, True):
    x = run({'sensor_mode': 'realistic', 'latency_compensation': comp})
    print(
        f'noise, compensation {comp}: gap std {x[:, 0].std():.3g} m, feedback voltage std '
        f'{x[:, 3].std():.3g} V'
    )
print('## fractional command delay (ideal sensing, 1 kHz)')
for dl in (0.0, 0.0001, 0.00025, 0.0005, 0.00075, 0.001, 0.0015, 0.002):
    print(
        f'delay {dl * 1e3:.2f} ms: v_A,eff '
        f'{LoopModel.with_delay(dl, 1000.0).critical_speeds(p).A.speed_kmh:.2f} km/h'
    )
