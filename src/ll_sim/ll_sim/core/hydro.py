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

import math

import numpy as np

from ll_description.core.physics import white_cd_v_abs_v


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
    R = 0.5 * diameter
    k = drag_factor * rho / math.pi
    cd_v_abs_v = white_cd_v_abs_v(V, diameter, nu_water)
    a1 = -(added_mass_per_length / (math.pi * R)) * dVdt - k * cd_v_abs_v
    a2 = k * abs(cd_v_abs_v)  # C_D(Re) V^2, from the same product
    return a1, a2


def dynamic_pressure(alpha: np.ndarray, a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """p - p_inf of eq. 17 from its Fourier coefficients."""
    return a1 * np.cos(alpha) + a2 * (np.cos(2.0 * alpha) - 0.5)


def gauss_sections(length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre stations and weights on [-L/2, L/2] for the axial integrals of eq. 12/14."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * length * x, 0.5 * length * w
