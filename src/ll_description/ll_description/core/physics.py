"""The physical formulas that more than one package uses, each written once (DESIGN.md, docs/decisions.md
"Assumptions"): White's cross-flow drag law, the hull's drag constants and the variance of one
lateral-line reading. The sim integrates them, the baseline controller linearises them, the sensor
model and the module driver report them."""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from .elementary import cbrt
from .kernels import ufunc
from .vehicle import SensorSpec, Vehicle


def white_drag_coefficient(Re: np.ndarray | float) -> np.ndarray:
    """White's correlation for a cylinder in cross-flow, C_D = 1 + 10 Re^(-2/3) (1 < Re < 2e5)."""
    return 1.0 + 10.0 * np.asarray(Re, dtype=float) ** (-2.0 / 3.0)


@numba.njit(cache=True, inline="always")
def white_k(diameter, nu_water):
    """10 (nu/D)^(2/3), the viscous part of white_cd_v_abs_v (a constant of the hull)."""
    return 10.0 * (nu_water / diameter) ** (2.0 / 3.0)


@numba.njit(cache=True, inline="always")
def white_cd_v_abs_v_k(V, k):
    """white_cd_v_abs_v with its constant k = white_k(D, nu) computed once (the sim's kernels)."""
    a = abs(V)
    return V * (a + k * cbrt(a))


@ufunc  # compiled at the first call, not at import (a node's start)
def white_cd_v_abs_v(V, diameter, nu_water):
    """C_D(Re) * V * |V| with Re = |V| D / nu, written as V|V| + 10 (nu/D)^(2/3) V |V|^(1/3): the
    same law, finite (and zero) at V = 0. A compiled ufunc over numpy arrays; the sim's kernels
    (ll_sim.core.dynamics) call the same two lines, so the law is written once."""
    return white_cd_v_abs_v_k(V, white_k(diameter, nu_water))


@numba.njit(cache=True, inline="always")
def thrust_wrench(B, u, out):
    """out = B u: the body wrench [X, Y, N] of the thrusts u [N] (B: the vehicle's thruster matrix).
    One definition for the sim's plant (Simulator.tau_c) and the allocator's achieved wrench."""
    m, n = B.shape
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += B[i, j] * u[j]
        out[i] = s


def crossflow_drag_per_length(vehicle: Vehicle) -> float:
    """k (1/2) rho D [kg/m^2]: times C_D V|V| the cross-flow drag per unit hull length (eq. 13/16;
    k = crossflow_drag_factor, 0.5 for eq. 14 as printed)."""
    return vehicle.crossflow_drag_factor * vehicle.rho * vehicle.radius


def axial_drag_constant(vehicle: Vehicle) -> float:
    """(1/2) rho C_x pi R^2 [kg/m]: times U|U| the axial (surge) drag of the hull."""
    return 0.5 * vehicle.rho * vehicle.surge_drag_coefficient * math.pi * vehicle.radius**2


def sensor_variance(spec: SensorSpec, resolution: np.ndarray | float | None = None) -> np.ndarray | float:
    """Variance of one reading [Pa^2]: white noise, quantization (q^2 / 12) and the residual bias
    after the in-water zero. `resolution` overrides the spec's step (e.g. per calibrated channel)."""
    q = spec.resolution if resolution is None else resolution
    return spec.noise_std**2 + q * q / 12.0 + spec.bias_std**2
