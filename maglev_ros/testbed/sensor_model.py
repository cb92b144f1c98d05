"""
Sensor model: what the controller gets from the plant state (no rclpy).

The sensor node is a thin wrapper over :class:`SensorModel`: for each plant state of step ``k``
it calls :meth:`SensorModel.measure` and publishes the returned channels on
``topics.SENSOR_MEASUREMENT`` (stamp of step ``k``).

* ``sensor_mode = ideal``: the exact sampled values, ``gap_rate`` included, no latency
  (``topics.SENSOR_FIELDS_IDEAL``) -- the loop is then exactly docs/model.md section 7's model.
* ``sensor_mode = realistic``: ``gap``, ``gap_acceleration``, ``current``
  (``topics.SENSOR_FIELDS_REALISTIC``; no gap rate) with, per channel, seeded white Gaussian
  noise, a gap bias, quantisation (``res*round(x/res)``, none for ``res = 0``) and a latency of
  ``L = round(sensor_latency*control_rate)`` whole steps: the values delivered at step ``k`` are
  those sampled at step ``k - L`` (before step ``L``: the sample of step 0).

Noise stream: ``numpy.random.Generator(PCG64(SeedSequence(seed, spawn_key=(1,))))`` -- the
``spawn(2)[1]`` child of the run's seed, independent of the gust stream (``PCG64(seed)``). Each
step draws exactly three normals (gap, acceleration, current, in that order), so the noise of
step ``k`` depends on the seed and ``k`` only.
"""

from __future__ import annotations

from collections import deque
import math
from typing import Any, Mapping

from maglev_ros import params
from maglev_ros.io.topics import SENSOR_FIELDS_IDEAL, SENSOR_FIELDS_REALISTIC
import numpy as np

__all__ = ['SensorModel', 'latency_steps', 'quantize', 'SENSOR_SPAWN_KEY']

SENSOR_SPAWN_KEY = (1,)
"""``SeedSequence(seed, spawn_key=SENSOR_SPAWN_KEY)`` seeds the sensor noise."""


def latency_steps(latency: float, control_rate: float) -> int:
    """Latency in whole control steps, ``round(latency*rate)`` with halves rounded up."""
    return int(math.floor(latency * control_rate + 0.5 + 1e-9))


def quantize(x: float, resolution: float) -> float:
    """``resolution*round(x/resolution)`` (``x`` unchanged for ``resolution = 0``)."""
    if resolution <= 0.0:
        return x
    return resolution * round(x / resolution)


class SensorModel:
    """
    Per-step measurement of gap, gap acceleration, current (and gap rate in ideal mode).

    Parameters
    ----------
    mode : {'ideal', 'realistic'}
    control_rate : float, Hz
    latency : float, s
        Realistic mode only; rounded to whole steps.
    gap_noise_std, accel_noise_std, current_noise_std : float
        White-noise standard deviations (m, m/s^2, A).
    gap_bias : float, m
    gap_resolution, accel_resolution, current_resolution : float
        Quantisation steps (0: none).
    seed : int

    Notes
    -----
    Order of operations per channel: ``quantize(true + bias + noise, resolution)``. Steps are
    consumed in order: a repeated step returns the cached measurement; a step further ahead than
    the next one is allowed and the skipped steps are taken as sampled with the current values
    (their noise is drawn, so the noise stream stays aligned with the step index); an older step
    raises ``ValueError``.

    """

    def __init__(
        self,
        mode: str = 'ideal',
        control_rate: float = 1000.0,
        *,
        latency: float = 0.0,
        gap_noise_std: float = 0.0,
        accel_noise_std: float = 0.0,
        current_noise_std: float = 0.0,
        gap_bias: float = 0.0,
        gap_resolution: float = 0.0,
        accel_resolution: float = 0.0,
        current_resolution: float = 0.0,
        seed: int = 0,
    ):
        if mode not in ('ideal', 'realistic'):
            raise ValueError(f"mode must be 'ideal' or 'realistic', got {mode!r}")
        if not (control_rate > 0 and math.isfinite(control_rate)):
            raise ValueError(f'control_rate must be > 0 Hz, got {control_rate!r}')
        self.mode = mode
        self.control_rate = float(control_rate)
        self._latency = latency_steps(latency, control_rate) if mode == 'realistic' else 0
        self._std = (float(gap_noise_std), float(accel_noise_std), float(current_noise_std))
        self._res = (float(gap_resolution), float(accel_resolution), float(current_resolution))
        self._bias = float(gap_bias)
        self._rng = np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=SENSOR_SPAWN_KEY))
        )
        self.reset()

    @classmethod
    def from_config(
        cls, cfg: Mapping[str, Any], control_rate: float | None = None
    ) -> 'SensorModel':
        """Build from a parameter mapping (missing keys take the schema defaults)."""
        c = params.defaults()
        c.update(cfg)
        rate = float(c['control_rate'] if control_rate is None else control_rate)
        return cls(
            params.validate_value('sensor_mode', c['sensor_mode']),
            rate,
            latency=float(c['sensor_latency']),
            gap_noise_std=float(c['gap_noise_std']),
            accel_noise_std=float(c['accel_noise_std']),
            current_noise_std=float(c['current_noise_std']),
            gap_bias=float(c['gap_bias']),
            gap_resolution=float(c['gap_resolution']),
            accel_resolution=float(c['accel_resolution']),
            current_resolution=float(c['current_resolution']),
            seed=int(c['seed']),
        )

    @property
    def latency_steps(self) -> int:
        """Latency ``L`` in whole steps (0 in ideal mode)."""
        return self._latency

    @property
    def fields(self) -> tuple[str, ...]:
        """Channel names of the measurement, in publishing order."""
        return SENSOR_FIELDS_IDEAL if self.mode == 'ideal' else SENSOR_FIELDS_REALISTIC

    def reset(self) -> None:
        """Forget the sample history (the noise stream is not rewound)."""
        self._buffer: deque[tuple[float, float, float]] = deque(maxlen=self._latency + 1)
        self._first: tuple[float, float, float] | None = None
        self._last_step: int | None = None
        self._last_out: dict[str, float] | None = None

    def _sample(self, gap: float, accel: float, current: float) -> tuple[float, float, float]:
        ng, na, nc = self._rng.standard_normal(3)
        sg, sa, sc = self._std
        rg, ra, rc = self._res
        return (
            quantize(gap + self._bias + sg * float(ng), rg),
            quantize(accel + sa * float(na), ra),
            quantize(current + sc * float(nc), rc),
        )

    def measure(
        self, step: int, gap: float, gap_rate: float, current: float, gap_acceleration: float
    ) -> dict[str, float]:
        """
        Measurement delivered at step ``step`` from the plant state sampled at that step.

        Parameters
        ----------
        step : int
            Control step ``k`` (>= 0).
        gap, gap_rate, current, gap_acceleration : float
            Exact plant values at ``t_k`` (m, m/s, A, m/s^2).

        Returns
        -------
        dict
            ``{name: value}`` in the order of :attr:`fields`.

        """
        step = int(step)
        if self.mode == 'ideal':
            return {
                'gap': float(gap),
                'gap_acceleration': float(gap_acceleration),
                'current': float(current),
                'gap_rate': float(gap_rate),
            }
        if self._last_step is not None:
            if step == self._last_step:
                return dict(self._last_out)
            if step < self._last_step:
                raise ValueError(
                    f'sensor step {step} is before the last measured step {self._last_step}: '
                    'steps are consumed in order'
                )
            skipped = step - self._last_step - 1
        else:
            if step < 0:
                raise ValueError(f'sensor step must be >= 0, got {step}')
            skipped = 0
        for _ in range(skipped + 1):
            s = self._sample(float(gap), float(gap_acceleration), float(current))
            if self._first is None:
                self._first = s
            self._buffer.append(s)
        delivered = self._buffer[0] if len(self._buffer) == self._buffer.maxlen else self._first
        self._last_step = step
        self._last_out = {
            'gap': delivered[0],
            'gap_acceleration': delivered[1],
            'current': delivered[2],
        }
        return dict(self._last_out)
