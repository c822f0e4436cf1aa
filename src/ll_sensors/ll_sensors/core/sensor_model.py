"""Differential-pressure sensor model of one lateral-line module, vectorised over all modules.

A module reads p_port - p_ref (Pa). The model adds a fixed per-module bias (the residual of the
in-water zero calibration), white noise, quantizes to the output resolution and clips at the
full-scale range. Seeded: the same seed gives the same bias and noise sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ll_description.core.physics import sensor_variance
from ll_description.core.vehicle import SensorSpec

STATUS_OK = 0
STATUS_SATURATED = 1  # reading clipped at +-full_scale
STATUS_INVALID = 2  # no valid reading (NaN/inf input, dead module)


def check_readings(values: np.ndarray | list[float], n: int, what: str = "readings") -> np.ndarray:
    """Return values as a float64 array of length n, or raise ValueError naming what is wrong."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size != n:
        raise ValueError(f"{what}: expected {n} modules, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"{what}: non-finite value at module index {np.flatnonzero(bad).tolist()}")
    return arr


@dataclass
class Measurement:
    readings: np.ndarray  # (n,) Pa
    variance: np.ndarray  # (n,) Pa^2
    status: np.ndarray  # (n,) STATUS_*


class DifferentialPressureSensors:
    """n differential-pressure modules with the spec of the vehicle YAML."""

    def __init__(self, spec: SensorSpec, n: int, seed: int = 0) -> None:
        self.spec = spec
        self.n = n
        # Two independent streams: the biases do not change when the noise sequence length does.
        bias_rng, self._noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        self.bias = bias_rng.normal(0.0, spec.bias_std, n) if spec.bias_std > 0 else np.zeros(n)
        self._variance = np.full(n, sensor_variance(spec))

    def measure(self, true_differential: np.ndarray) -> Measurement:
        """Readings for the true port-minus-reference pressures (Pa)."""
        x = check_readings(true_differential, self.n, "true differential pressure") + self.bias
        if self.spec.noise_std > 0:
            x = x + self._noise_rng.normal(0.0, self.spec.noise_std, self.n)
        q = self.spec.resolution
        if q > 0:
            x = np.round(x / q) * q
        fs = self.spec.full_scale
        status = np.where(np.abs(x) >= fs, STATUS_SATURATED, STATUS_OK).astype(np.uint8)
        return Measurement(np.clip(x, -fs, fs), self._variance.copy(), status)
