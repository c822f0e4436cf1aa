"""Differential-pressure sensor model of one lateral-line module, vectorised over all modules.

A module reads p_port - p_ref (Pa). The model adds a fixed per-module bias (the residual of the
in-water zero calibration), white noise, quantizes to the output resolution and clips at the
full-scale range. Seeded: the same seed gives the same bias and noise sequence. The noise is
numpy's (each vehicle's own Generator stream); the per-sample arithmetic is one compiled kernel
(`_measure_rows`, numba).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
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


@numba.njit(cache=True)
def _measure_rows(true, bias, std, z, q, fs, dead, any_dead, readings, status):
    """readings = clip(q rint((true + bias + std z) / q), -fs, fs) per row (no quantisation where
    q = 0), status SATURATED where |x| >= fs, dead modules NaN and INVALID. Returns False, writing
    nothing further, at a non-finite true value."""
    N, n = true.shape
    for i in range(N):
        for k in range(n):
            if not np.isfinite(true[i, k]):
                return False
    for i in range(N):
        qi, fsi = q[i], fs[i]
        for k in range(n):
            x = true[i, k] + bias[i, k]
            x = x + std[i] * z[i, k]  # normal(0, noise_std), one stream per vehicle
            if qi > 0:
                x = np.rint(x / qi) * qi
            status[i, k] = STATUS_SATURATED if abs(x) >= fsi else STATUS_OK
            readings[i, k] = min(max(x, -fsi), fsi)
            if any_dead and dead[i, k]:
                readings[i, k] = np.nan
                status[i, k] = STATUS_INVALID
    return True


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
        self._std, self._q1, self._fs1 = (np.ascontiguousarray(a[:, 0]) for a in (self._noise_std, self._q, self._fs))
        # Load (or compile) the kernel now, not at the first sample: a measurement into scratch arrays.
        scratch = np.zeros((N, n))
        _measure_rows(
            scratch, self._bias, self._std, self._noise[:, 0], self._q1, self._fs1, self._dead, self._any_dead,
            scratch, np.empty((N, n), np.uint8),
        )  # fmt: skip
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

    def standard_noise_rows(self, count: int) -> np.ndarray:
        """The standard normals of the next `count` samples of a single vehicle, (count, n): what
        `count` calls of measure would draw (the compiled offline loop draws a run's at once)."""
        if not self.single:
            raise ValueError("standard_noise_rows: a single vehicle's sensors only")
        out = np.empty((count, self.n))
        i = 0
        while i < count:
            if self._next == self.block and count - i >= self.block:  # whole blocks straight from the stream
                whole = (count - i) // self.block * self.block
                self._noise_rng[0].standard_normal(out=out[i : i + whole])
                i += whole
                continue
            take = min(self.block - self._next, count - i) if self._next < self.block else 0
            if take == 0:
                out[i] = self._standard_noise()[0]  # refills the block
                i += 1
                continue
            out[i : i + take] = self._noise[0, self._next : self._next + take]
            self._next += take
            i += take
        return out

    def measure(self, true_differential: np.ndarray) -> Measurement:
        """Readings for the true port-minus-reference pressures (Pa), (n,) or (N, n)."""
        true = np.asarray(true_differential, dtype=float)
        shape = (self.n,) if self.single else (self.batch, self.n)
        if true.shape != shape:
            raise ValueError(f"true differential pressure: expected shape {shape}, got {true.shape}")
        readings = np.empty((self.batch, self.n))
        status = np.empty((self.batch, self.n), np.uint8)
        z = self._standard_noise()
        if not _measure_rows(
            true.reshape(self.batch, self.n),
            self._bias,
            self._std,
            z,
            self._q1,
            self._fs1,
            self._dead,
            self._any_dead,
            readings,
            status,
        ):
            self._next -= 1  # the sample drew nothing
            check_readings(true.ravel(), true.size, "true differential pressure")  # raises, naming the module
        m = Measurement(readings, self._variance, status)  # read-only: the spec's, the same each sample
        return Measurement(m.readings[0], m.variance[0], m.status[0]) if self.single else m
