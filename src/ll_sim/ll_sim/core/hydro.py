"""Hull pressure model of the letter (eq. 13-17) on a cylinder of diameter D and length L.

Sign conventions (ours, stated once): V(xi) is the sway component (base_link y) of the velocity of
the water relative to the hull section at axial station xi; the port azimuth alpha is measured
from +y towards +z. With these, eq. 17 reads

    p(alpha, xi) = p_inf - [ (1/2) rho D (m_a/m) dV/dt + (rho/pi) C_D V|V| ] cos(alpha)
                   + (rho/pi) C_D V^2 [cos(2 alpha) - 1/2]

so the upstream side (alpha = 0 when water comes from port, V < 0) carries the stagnation
pressure, and the force on the hull, -R * integral(p n dalpha) per unit length, points downstream.
In Fourier terms: a1 = -[(1/2) rho D (m_a/m) dV/dt + (rho/pi) C_D V|V|], a2 = (rho/pi) C_D V^2.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.kernels import ufunc
from ll_description.core.physics import white_cd_v_abs_v_k, white_k

# Each formula once, compiled: numpy arrays broadcast through the ufuncs (pressure_modes,
# dynamic_pressure) and the simulator's kernel calls the same scalar lines (modes, pressure_at).


@numba.njit(cache=True, inline="always")
def modes(V, dVdt, rho, diameter, k_white, added_mass_per_length, drag_factor):
    """(a1, a2) of eq. 17 at one station (pressure_modes; k_white = physics.white_k(D, nu))."""
    k = drag_factor * rho / math.pi
    cd_v_abs_v = white_cd_v_abs_v_k(V, k_white)
    a1 = -(added_mass_per_length / (math.pi * (0.5 * diameter))) * dVdt - k * cd_v_abs_v
    return a1, k * abs(cd_v_abs_v)  # a2 = C_D(Re) V^2, from the same product


@numba.njit(cache=True, inline="always")
def azimuth_terms(alpha):
    """Eq. 17's factors at azimuth alpha, (cos alpha, cos 2 alpha - 1/2): a port's, computed once."""
    return math.cos(alpha), math.cos(2.0 * alpha) - 0.5


@numba.njit(cache=True, inline="always")
def pressure_from_terms(c1, c2, a1, a2):
    """p - p_inf of eq. 17 from its Fourier coefficients and the azimuth's terms (azimuth_terms)."""
    return a1 * c1 + a2 * c2


@numba.njit(cache=True, inline="always")
def pressure_at(alpha, a1, a2):
    """p - p_inf of eq. 17 at azimuth alpha from its Fourier coefficients."""
    c1, c2 = azimuth_terms(alpha)
    return pressure_from_terms(c1, c2, a1, a2)


@numba.njit(cache=True)
def azimuth_table(alpha, out):
    """azimuth_terms of each azimuth (n,) into out (n, 2): the sim's ports, once."""
    for m in range(alpha.shape[0]):
        out[m, 0], out[m, 1] = azimuth_terms(alpha[m])


@ufunc  # compiled at the first call, not at import
def _a1(V, dVdt, rho, diameter, nu_water, mu, drag_factor):
    return modes(V, dVdt, rho, diameter, white_k(diameter, nu_water), mu, drag_factor)[0]


@ufunc  # compiled at the first call, not at import
def _a2(V, dVdt, rho, diameter, nu_water, mu, drag_factor):
    return modes(V, dVdt, rho, diameter, white_k(diameter, nu_water), mu, drag_factor)[1]


def pressure_modes(
    V: np.ndarray,
    dVdt: np.ndarray,
    rho: float,
    diameter: float,
    nu_water: float,
    added_mass_per_length: float,
    drag_factor: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Fourier coefficients (a1, a2) of the dynamic hull pressure at stations with relative sway
    flow V and its rate dVdt (eq. 17). The added-mass term (1/2) rho D (m_a/m) dV/dt is written with
    the per-length added mass mu = m_a / L: (1/2) rho D (m_a/m) = mu / (pi R) under neutral buoyancy.
    drag_factor k scales the drag terms (rho/pi) C_D (k = 1: eq. 16/17 as printed)."""
    args = (V, dVdt, rho, diameter, nu_water, added_mass_per_length, drag_factor)
    return _a1(*args), _a2(*args)


@ufunc  # compiled at the first call, not at import (a node's start)
def dynamic_pressure(alpha, a1, a2):
    """p - p_inf of eq. 17 from its Fourier coefficients (a ufunc: arrays broadcast)."""
    return pressure_at(alpha, a1, a2)


def gauss_sections(length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre stations and weights on [-L/2, L/2] for the axial integrals of eq. 12/14."""
    x, w = _legendre(int(n))
    return 0.5 * length * x, 0.5 * length * w


@functools.lru_cache(maxsize=32)
def _legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """numpy's Gauss-Legendre nodes and weights on [-1, 1] (read-only: shared by every caller)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = w.flags.writeable = False
    return x, w
