"""The hull pressure model (eq. 13-17) against integrals known without the code."""

import math
from dataclasses import replace

import numpy as np
import pytest

from ll_description.core.physics import white_cd_v_abs_v
from ll_description.core.physics import white_drag_coefficient as drag_coefficient
from ll_sim.core.dynamics import VehicleDynamics
from ll_sim.core.flow import DoubleGyre, UniformFlow
from ll_sim.core.hydro import dynamic_pressure, gauss_sections, pressure_modes
from ll_sim.core.simulator import SimConfig, Simulator


def surface_integral(vehicle, pressure, n_alpha=64, n_x=200):
    """Brute-force -integral p n dS and -integral r x (p n) dS over the cylinder (eq. 4-5, 10),
    midpoint rule in azimuth and Gauss-Legendre along the hull; pressure(alpha, x) -> Pa."""
    R = vehicle.radius
    alpha = (np.arange(n_alpha) + 0.5) * 2 * math.pi / n_alpha
    xs, wx = gauss_sections(vehicle.length, n_x)
    A, Xg = np.meshgrid(alpha, xs)
    dS = R * (2 * math.pi / n_alpha) * wx[:, None]
    p = pressure(A, Xg)
    n = np.stack([np.zeros_like(A), np.cos(A), np.sin(A)])
    r = np.stack([Xg, R * np.cos(A), R * np.sin(A)])
    F = -(p * n * dS).sum(axis=(1, 2))
    M = -(np.cross(r, p * n, axis=0) * dS).sum(axis=(1, 2))
    return np.concatenate([F, M])


def test_white_drag_coefficient():
    assert drag_coefficient(1e3) == pytest.approx(1.1)
    V = np.array([-0.4, 0.0, 1e-9, 0.3])
    Re = np.abs(V) * 0.15 / 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = np.where(V == 0, 0.0, drag_coefficient(Re) * V * np.abs(V))
    np.testing.assert_allclose(white_cd_v_abs_v(V, 0.15, 1e-6), expected, rtol=1e-12, atol=1e-20)


@pytest.mark.parametrize("V", [-0.5, -0.2, 0.1, 0.35])
def test_uniform_relative_flow_gives_eq13_drag(vehicle, V):
    """Steady uniform cross-flow: the surface integral of eq. 16 equals F_y = 1/2 rho V|V| C_D(Re) D L."""
    mu = vehicle.Y_vdot / vehicle.length
    a1, a2 = pressure_modes(np.array(V), np.array(0.0), vehicle.rho, vehicle.diameter, vehicle.nu_water, mu)
    w = surface_integral(vehicle, lambda A, X: 1e5 + dynamic_pressure(A, a1, a2))
    Re = abs(V) * vehicle.diameter / vehicle.nu_water
    eq13 = 0.5 * vehicle.rho * V * abs(V) * drag_coefficient(Re) * vehicle.diameter * vehicle.length
    assert w[1] == pytest.approx(eq13, rel=1e-9)
    np.testing.assert_allclose(w[[0, 2, 3, 4, 5]], 0.0, atol=1e-9)


def test_water_from_port_pushes_the_hull_to_starboard(vehicle):
    """DESIGN.md sign check. Heading north (psi = pi/2), port (+y of base_link) faces west.
    A current towards east comes from port and must push the hull to starboard (-y), and back."""
    at_rest = np.array([0, 0, math.pi / 2, 0, 0, 0.0])
    from_port = VehicleDynamics(vehicle, UniformFlow(u0=+0.3)).derivative(0.0, at_rest, np.zeros(3))
    assert from_port.tau_hyd[1] < -1.0 and from_port.nu_dot[1] < 0
    assert abs(from_port.tau_hyd[2]) < 1e-9  # a uniform current gives no yaw moment
    from_starboard = VehicleDynamics(vehicle, UniformFlow(u0=-0.3)).derivative(0.0, at_rest, np.zeros(3))
    assert from_starboard.tau_hyd[1] == pytest.approx(-from_port.tau_hyd[1])


def test_pressure_integral_equals_eq14_plus_added_mass(vehicle):
    """Non-uniform V(x), dV/dt(x): integral of eq. 17 over the hull = (1/2) rho D int C_D V|V| dx
    (eq. 14, with D as in eq. 13) + (m_a/L) int dV/dt dx; the yaw moment likewise with x."""
    V = lambda x: 0.3 * np.cos(3 * x) - 0.1  # changes sign along the hull
    dV = lambda x: 0.2 + 0.5 * x
    mu = vehicle.Y_vdot / vehicle.length

    def p(A, X):
        a1, a2 = pressure_modes(V(X), dV(X), vehicle.rho, vehicle.diameter, vehicle.nu_water, mu)
        return 2e5 + dynamic_pressure(A, a1, a2)

    w = surface_integral(vehicle, p, n_x=400)
    xs, wx = gauss_sections(vehicle.length, 400)
    per_len = 0.5 * vehicle.rho * vehicle.diameter * white_cd_v_abs_v(
        V(xs), vehicle.diameter, vehicle.nu_water
    ) + mu * dV(xs)
    assert w[1] == pytest.approx(np.dot(wx, per_len), rel=1e-6)
    assert w[5] == pytest.approx(np.dot(wx, xs * per_len), rel=1e-6)
    # The added-mass part alone integrates to m_a dV/dt for a uniform acceleration (eq. 17 under neutral buoyancy).
    a1, _ = pressure_modes(np.array(0.0), np.array(1.0), vehicle.rho, vehicle.diameter, vehicle.nu_water, mu)
    assert -math.pi * vehicle.radius * a1 * vehicle.length == pytest.approx(vehicle.Y_vdot)
    half_rho_D_ma_over_m = 0.5 * vehicle.rho * vehicle.diameter * vehicle.Y_vdot / vehicle.mass
    assert -a1 == pytest.approx(half_rho_D_ma_over_m)


def test_sim_wrench_is_the_surface_integral_of_the_pressure_the_modules_see(vehicle):
    """In the double gyre, moving, the wrench that drives the dynamics equals the brute-force
    integral of the very pressure field the sim samples at the ports."""
    sim = Simulator(vehicle, DoubleGyre(), SimConfig(initial_state=(0.45, 0.05, 1.4, 0.05, -0.25, 0.1)))
    sim.t_ns = 3_300_000_000
    sim.set_thrust(np.array([2.0, 3.0, 0.0, 0.0, 4.0]))
    smp = sim.sample()
    dyn = sim.dynamics

    def p(A, X):
        shape = X.shape
        V, dWy = dyn.section_flow(smp.t, smp.state, X.ravel())
        dVdt = dWy - smp.nu_dot[1] - smp.nu_dot[2] * X.ravel()
        a1, a2 = pressure_modes(V, dVdt, vehicle.rho, vehicle.diameter, vehicle.nu_water, dyn.mu)
        return dynamic_pressure(A, a1.reshape(shape), a2.reshape(shape))

    w = surface_integral(vehicle, p, n_x=400)
    assert smp.true_wrench[1] == pytest.approx(w[1], rel=2e-4, abs=1e-4)
    assert smp.true_wrench[5] == pytest.approx(w[5], rel=2e-4, abs=1e-4)
    assert abs(w[1]) > 0.5


def test_drag_factor_scales_pressure_and_force_together(vehicle):
    half = replace(vehicle, crossflow_drag_factor=0.5)
    state = np.array([0, 0, math.pi / 2, 0, 0.3, 0.0])
    full_f = VehicleDynamics(vehicle, UniformFlow()).state_forces(0.0, state)[1]
    half_f = VehicleDynamics(half, UniformFlow()).state_forces(0.0, state)[1]
    assert half_f[1] == pytest.approx(0.5 * full_f[1])


@pytest.mark.parametrize("factor", [1.0, 0.5, 0.25])
def test_what_the_modules_see_integrates_to_the_sims_force_for_any_drag_factor(vehicle, factor):
    """A uniform cross current on a hull at rest: a1 is the same at every station, so the fusion's
    eq. 12 on the noise-free port pressures the sim reports (not rebuilt from the sim's helpers)
    is exact, and must equal the sim's sway force for every crossflow_drag_factor (eq. 14 as
    printed is 0.5). Ports that left the factor out would read 1/factor times the force."""
    from dataclasses import replace

    from ll_fusion.core.fusion import LateralLineFusion

    veh = replace(
        vehicle,
        crossflow_drag_factor=factor,
        sensor=replace(vehicle.sensor, noise_std=0.0, bias_std=0.0, resolution=0.0, full_scale=1e9),
    )
    sim = Simulator(veh, UniformFlow(u0=0.25), SimConfig(initial_state=(0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0)))
    smp = sim.sample()
    est = LateralLineFusion(veh, "quadratic").estimate(smp.true_differential).wrench
    assert abs(smp.true_wrench[1]) > 0.5
    assert est[1] == pytest.approx(smp.true_wrench[1], rel=1e-9)
    assert est[5] == pytest.approx(smp.true_wrench[5], abs=1e-9)  # yaw: zero by symmetry, both ways


def test_section_flow_of_a_vehicle_in_vacuum_leaves_its_dynamics_in_vacuum_meanwhile(vehicle):
    """section_flow gives the water's sway flow even where the water does not act (vacuum), and
    does so without switching the dynamics' own constants: another thread asking the same
    dynamics for its forces meanwhile gets the vacuum's zero hydrodynamic wrench every time."""
    import sys
    import threading

    from ll_sim.core.dynamics import DynamicsOptions

    dyn = VehicleDynamics(vehicle, DoubleGyre(), DynamicsOptions(hydrodynamics=False))
    state = np.array([0.45, 0.05, 1.4, 0.05, -0.25, 0.1])
    xi = np.linspace(-0.3, 0.3, 5)
    assert np.abs(dyn.section_flow(1.0, state, xi)[0]).max() > 1e-3  # the water is there
    stop, seen = threading.Event(), []

    def sections() -> None:
        while not stop.is_set():
            dyn.section_flow(1.0, state, xi)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)
    t = threading.Thread(target=sections)
    t.start()
    try:
        for _ in range(300):
            seen.append(np.abs(dyn.state_forces(1.0, state)[1]).max())
    finally:
        stop.set()
        t.join()
        sys.setswitchinterval(old)
    assert max(seen) == 0.0
