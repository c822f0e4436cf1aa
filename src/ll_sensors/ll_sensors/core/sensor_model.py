"""Differential-pressure sensor model of one lateral-line module, vectorised over all modules.

A module reads p_port - p_ref (Pa). The model adds a fixed per-module bias (the residual of the
in-water zero calibration), white noise, quantizes to the output resolution and clips at the
full-scale range. Seeded: the same seed gives the same bias and noise sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ll_description.core.physics import sensor_variance
from ll_description.core.vehicle import SensorSpec

STATUS_OK = 0
STATUS_SATURATED = 1  # reading clipped at +-full_scale (measure relies on OK = 0, SATURATED = 1)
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
    """n differential-pressure modules with the spec of the vehicle YAML.

    One vehicle (seed an int: readings of shape (n,)) or a batch (seed a sequence of N ints, spec one
    SensorSpec or N of them: readings (N, n)). Vehicle i's bias and noise come from its own seed
    only, so a run reads the same alone or anywhere in a batch. The noise is drawn `block` samples
    at a time from each vehicle's stream (a block of normals is the same sequence as the samples
    drawn one by one). dead: (n,) or (N, n) flags of modules that give no reading (NaN, STATUS_INVALID)."""

    def __init__(
        self,
        spec: SensorSpec | Sequence[SensorSpec],
        n: int,
        seed: int | Sequence[int] = 0,
        dead: np.ndarray | None = None,
        block: int = 64,
    ) -> None:
        self.single = np.ndim(seed) == 0
        seeds = [int(seed)] if self.single else [int(x) for x in seed]
        N = len(seeds)
        specs = [spec] * N if isinstance(spec, SensorSpec) else list(spec)
        if len(specs) != N:
            raise ValueError(f"sensor specs: expected {N} (one per seed), got {len(specs)}")
        self.spec = specs[0] if self.single else specs
        self.n, self.batch, self.block = n, N, int(block)
        col = lambda name: np.array([getattr(sp, name) for sp in specs], dtype=float)[:, None]  # noqa: E731
        self._noise_std, self._q, self._fs = col("noise_std"), col("resolution"), col("full_scale")
        self._quantized = bool(np.all(self._q > 0))  # else per vehicle: those with a step of 0 are not
        # Two independent streams per vehicle: the biases do not change when the noise sequence length does.
        self._noise_rng = []
        bias = np.zeros((N, n))
        for i, (sd, sp) in enumerate(zip(seeds, specs)):
            bias_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(sd).spawn(2))
            self._noise_rng.append(noise_rng)
            if sp.bias_std > 0:
                bias[i] = bias_rng.normal(0.0, sp.bias_std, n)
        self._bias = bias
        self._variance = np.repeat(np.array([sensor_variance(sp) for sp in specs], dtype=float)[:, None], n, 1)
        self._dead = np.zeros((N, n), bool) if dead is None else np.broadcast_to(np.asarray(dead, bool), (N, n)).copy()
        self._any_dead = bool(self._dead.any())
        self._variance.flags.writeable = False
        self._noise = np.empty((N, self.block, n))  # refilled in place: no new memory per block
        self._next = self.block

    @property
    def bias(self) -> np.ndarray:
        return self._bias[0] if self.single else self._bias

    def _standard_noise(self) -> np.ndarray:
        """The next (N, n) standard normals, vehicle i's from its own stream."""
        if self._next == self.block:
            for rng, rows in zip(self._noise_rng, self._noise):
                rng.standard_normal(out=rows)
            self._next = 0
        z = self._noise[:, self._next]
        self._next += 1
        return z

    def measure(self, true_differential: np.ndarray) -> Measurement:
        """Readings for the true port-minus-reference pressures (Pa), (n,) or (N, n)."""
        true = np.asarray(true_differential, dtype=float)
        shape = (self.n,) if self.single else (self.batch, self.n)
        if true.shape != shape:
            raise ValueError(f"true differential pressure: expected shape {shape}, got {true.shape}")
        check_readings(true.ravel(), true.size, "true differential pressure")
        x = true.reshape(self.batch, self.n) + self._bias
        x = x + self._noise_std * self._standard_noise()  # normal(0, noise_std), one stream per vehicle
        q = self._q
        if self._quantized:
            x = np.round(x / q) * q
        else:
            x = np.where(q > 0, np.round(x / np.where(q > 0, q, 1.0)) * q, x)
        fs = self._fs
        status = (np.abs(x) >= fs).view(np.uint8)  # STATUS_SATURATED (1) or STATUS_OK (0)
        readings = np.clip(x, -fs, fs, out=x)
        if self._any_dead:
            readings[self._dead] = np.nan
            status[self._dead] = STATUS_INVALID
        m = Measurement(readings, self._variance, status)  # read-only: the spec's, the same each sample
        return Measurement(m.readings[0], m.variance[0], m.status[0]) if self.single else m
