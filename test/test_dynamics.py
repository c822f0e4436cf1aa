"""Eq. 6 with RK4: energy, the exact added-mass solve, convergence, kinematics."""

import math

import numpy as np
import pytest

from ll_sim.core.dynamics import DynamicsOptions, VehicleDynamics
from ll_sim.core.flow import DoubleGyre, UniformFlow
from ll_sim.core.simulator import SimConfig, Simulator


def integrate(dyn, state, tau, h, T):
    t = 0.0
    for _ in range(int(round(T / h))):
        state = dyn.rk4_step(t, state, tau, h)
        t += h
    return state


def test_energy_is_conserved_with_no_forces(vehicle):
    """A rigid body in vacuum (eq. 1): C_RB is skew, so the kinetic energy stays put."""
    dyn = VehicleDynamics(vehicle, UniformFlow(), DynamicsOptions(hydrodynamics=False))
    s0 = np.array([0.0, 0.0, 0.3, 0.4, -0.2, 0.8])
    s1 = integrate(dyn, s0, np.zeros(3), 0.01, 20.0)
    assert dyn.kinetic_energy(s1) == pytest.approx(dyn.kinetic_energy(s0), rel=1e-9)


def test_still_water_dissipates_and_added_mass_coriolis_does_no_work(vehicle):
    dyn = VehicleDynamics(vehicle, UniformFlow())
    s = np.array([0.0, 0.0, 0.3, 0.4, -0.2, 0.8])
    energies = []
    for k in range(500):
        energies.append(dyn.kinetic_energy(s))
        s = dyn.rk4_step(0.01 * k, s, np.zeros(3), 0.01)
    assert np.all(np.diff(energies) < 0)


def test_added_mass_is_in_the_mass_matrix(vehicle):
    """From rest in still water a sway force F accelerates the hull at exactly F / (m + Y_vdot),
    and the pressure the hull feels is the added-mass reaction -Y_vdot * v_dot."""
    dyn = VehicleDynamics(vehicle, UniformFlow())
    d = dyn.derivative(0.0, np.zeros(6), np.array([0.0, 5.0, 0.0]))
    assert d.nu_dot[1] == pytest.approx(5.0 / (vehicle.mass + vehicle.Y_vdot), rel=1e-12)
    assert d.tau_hyd[1] == pytest.approx(-vehicle.Y_vdot * d.nu_dot[1], rel=1e-12)
    d = dyn.derivative(0.0, np.zeros(6), np.array([0.0, 0.0, 1.0]))
    assert d.nu_dot[2] == pytest.approx(1.0 / (vehicle.inertia_z + vehicle.Y_vdot * vehicle.length**2 / 12), rel=1e-9)
    d = dyn.derivative(0.0, np.zeros(6), np.array([3.0, 0.0, 0.0]))
    assert d.nu_dot[0] == pytest.approx(3.0 / (vehicle.mass + vehicle.X_udot), rel=1e-12)


def test_rk4_is_fourth_order(vehicle):
    """On a smooth problem (a uniform current that never reverses relative to the hull, so no
    |V| kink) halving the step cuts the error by about 2^4."""
    dyn = VehicleDynamics(vehicle, UniformFlow(u0=0.4, v0=0.1))
    s0 = np.array([0.3, 0.0, math.pi / 2, 0.0, 0.0, 0.3])
    tau = np.array([1.0, 2.0, 0.5])
    ref = integrate(dyn, s0, tau, 0.0025, 4.0)
    e1 = np.abs(integrate(dyn, s0, tau, 0.1, 4.0) - ref).max()
    e2 = np.abs(integrate(dyn, s0, tau, 0.05, 4.0) - ref).max()
    assert 14 < e1 / e2 < 20


def test_kinematics_eq_1b(vehicle):
    """Heading north, a body sway velocity to port (+v) moves the vehicle west (-x in odom)."""
    dyn = VehicleDynamics(vehicle, UniformFlow(), DynamicsOptions(hydrodynamics=False))
    d = dyn.derivative(0.0, np.array([0, 0, math.pi / 2, 0.0, 0.5, 0.0]), np.zeros(3))
    np.testing.assert_allclose(d.state_dot[:3], [-0.5, 0.0, 0.0], atol=1e-15)


def test_simulator_clock_and_thrust_limits(vehicle):
    sim = Simulator(vehicle, DoubleGyre(), SimConfig(control_period=0.01))
    sim.set_thrust(np.array([50.0, 50.0, -5.0, 0.0, 0.0]))
    np.testing.assert_allclose(sim.tau_c(), [10.0, 10.0, 3.0])  # clipped to +-10 N / [0, 10] N
    for _ in range(3):
        sim.step()
    assert sim.t_ns == 30_000_000
    with pytest.raises(ValueError, match="thrust"):
        sim.set_thrust(np.array([np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="initial_state"):
        Simulator(vehicle, DoubleGyre(), SimConfig(initial_state=(0, 0, 0)))


def test_substeps_converge(vehicle):
    """The sample is the same to ~1e-9 whether a 10 ms period is one RK4 step or four."""
    out = []
    for n in (1, 4):
        sim = Simulator(vehicle, DoubleGyre(), SimConfig(substeps=n, initial_state=(0, 0, math.pi / 2, 0, 0.3, 0)))
        sim.set_thrust(np.array([0.0, 4.0, 0.0, 0.0, 2.0]))
        for _ in range(200):
            sim.step()
        out.append(sim.sample().state)
    np.testing.assert_allclose(out[0], out[1], atol=1e-9)


def test_substeps_refine_a_coarse_step_at_fourth_order(vehicle):
    """The sim's `substeps` divide its control period: with a 0.2 s period, the error against a fine
    reference falls by about 2^4 = 16 per halving (RK4, Richardson; measured 19.9 and 18.0). The
    cross current keeps the relative sway flow one-signed along the hull, where White's law (its
    |V|^(1/3) term) is smooth. A sim that ignored `substeps` gives one state for 1, 2 and 4."""

    def run(n):
        cfg = SimConfig(control_period=0.2, substeps=n, initial_state=(0.0, 0.0, 1.2, 0.3, 0.1, 0.1))
        sim = Simulator(vehicle, UniformFlow(u0=0.3), cfg)
        sim.set_thrust(np.array([2.0, 0.0, 0.0, 0.0, 0.0]))
        for _ in range(10):
            sim.step()
        return sim.state.copy()

    ref = run(128)
    e1, e2, e4 = (np.abs(run(n) - ref).max() for n in (1, 2, 4))
    assert e1 > 1e-6  # the coarse step is visibly off the reference
    assert 12.0 < e1 / e2 < 24.0 and 12.0 < e2 / e4 < 24.0, (e1, e2, e4)


def test_a_free_body_in_an_ideal_fluid_keeps_its_linear_impulse(vehicle):
    """Still water, no drag (Kirchhoff's equations): the hydrodynamic branch's Coriolis terms must
    leave the inertial linear impulse R(psi) [(m + X_udot) u, (m + Y_vdot) v] constant while the
    hull spins and the Munk moment turns it. With no added mass either, the inertial velocity is
    constant and the path a straight line. A flipped rigid-body Coriolis sign rotates the impulse
    at 2 r and fails both by metres."""
    from dataclasses import replace

    ideal = replace(vehicle, crossflow_drag_factor=0.0, surge_drag_coefficient=0.0)
    s0 = np.array([0.0, 0.0, 0.3, 0.4, -0.2, 0.8])
    for veh in (ideal, replace(ideal, X_udot=0.0, Y_vdot=0.0)):
        dyn = VehicleDynamics(veh, UniformFlow())
        M = dyn.M

        def impulse(s, M=M):
            c, sn = math.cos(s[2]), math.sin(s[2])
            pb = M[:2, :2] @ s[3:5]
            return np.array([c * pb[0] - sn * pb[1], sn * pb[0] + c * pb[1]])

        s = s0.copy()
        for k in range(1000):
            s = dyn.rk4_step(0.01 * k, s, np.zeros(3), 0.01)
        np.testing.assert_allclose(impulse(s), impulse(s0), atol=1e-9)
    # no added mass: a straight line at the initial inertial velocity
    c, sn = math.cos(0.3), math.sin(0.3)
    v_inertial = np.array([c * 0.4 + sn * 0.2, sn * 0.4 - c * 0.2])
    np.testing.assert_allclose(s[:2], 10.0 * v_inertial, atol=1e-8)


@pytest.mark.parametrize("psi, r", [(0.7, 0.3), (-2.0, -0.5), (math.pi / 2, 0.0)])
def test_galilean_invariance_in_a_uniform_current(vehicle, psi, r):
    """A hull turning at r in place in a uniform current W feels what the same hull feels turning
    at r while it translates at -W through still water: the thrust that keeps each on its path is
    the same. (At rest in the current: nu_dot = 0. Translating: its body velocity -R^T W turns,
    nu_dot = [r v, -r u, 0].) This holds only if the hull forces, the water's acceleration in the
    rotating frame and the added-mass Coriolis and Munk terms all take relative velocities."""
    from ll_sim.core.flow import StillWater

    W = np.array([0.12, -0.2])
    c, s = math.cos(psi), math.sin(psi)
    u_rel, v_rel = -(c * W[0] + s * W[1]), -(-s * W[0] + c * W[1])
    moving = VehicleDynamics(vehicle, StillWater())
    at_rest = VehicleDynamics(vehicle, UniformFlow(*W))
    rhs_moving = moving.state_forces(0.0, np.array([1.0, 2.0, psi, u_rel, v_rel, r]))[0]
    rhs_at_rest = at_rest.state_forces(0.0, np.array([1.0, 2.0, psi, 0.0, 0.0, r]))[0]
    tau_moving = moving.M @ np.array([r * v_rel, -r * u_rel, 0.0]) - rhs_moving
    tau_at_rest = -rhs_at_rest
    np.testing.assert_allclose(tau_moving, tau_at_rest, rtol=1e-12, atol=1e-12)
    assert np.abs(tau_at_rest).max() > 0.1  # not a case where everything vanishes


class _AcceleratingWater:
    """Uniform water whose odom velocity grows as a t (a test flow with the interface of flow.py)."""

    def __init__(self, ax: float, ay: float) -> None:
        self.a = (ax, ay)

    def along(self, x, y, xd, yd, t):
        z = np.zeros_like(np.asarray(x, dtype=float))
        return z + self.a[0] * t, z + self.a[1] * t, z + self.a[0], z + self.a[1]


def test_a_hull_at_rest_in_uniformly_accelerating_water_feels_its_added_mass_times_the_acceleration(vehicle):
    """At t = 0 the water is still (no drag) and accelerating at a: the hull's hydrodynamic force
    is the added mass times the water's acceleration in base_link, X_udot a_x' in surge and
    Y_vdot a_y' in sway (eq. 17's added-mass term integrated over the hull), and no yaw moment on
    the symmetric hull; the same as the hull accelerating at -a through still water."""
    ax, ay, psi = 0.3, -0.2, 0.7
    c, s = math.cos(psi), math.sin(psi)
    dyn = VehicleDynamics(vehicle, _AcceleratingWater(ax, ay))
    hyd = dyn.state_forces(0.0, np.array([0.0, 0.0, psi, 0.0, 0.0, 0.0]))[1]
    a_body = np.array([c * ax + s * ay, -s * ax + c * ay])
    np.testing.assert_allclose(hyd, [vehicle.X_udot * a_body[0], vehicle.Y_vdot * a_body[1], 0.0], atol=1e-12)
    # the hull accelerating at -a_body in still water: the added-mass reaction -M_A nu_dot is the same
    np.testing.assert_allclose(-dyn.M_A @ np.array([-a_body[0], -a_body[1], 0.0]), hyd, atol=1e-12)


@pytest.mark.parametrize("u, current", [(0.5, 0.0), (-0.3, 0.0), (0.2, 0.5)])
def test_surge_drag_is_the_axial_drag_of_the_relative_speed(vehicle, u, current):
    """Heading along odom x in a current along x: the surge force is -(1/2) rho C_x pi R^2
    u_r |u_r| with u_r = u - current (the axial model; C_x from the vehicle YAML)."""
    dyn = VehicleDynamics(vehicle, UniformFlow(current, 0.0))
    hyd = dyn.state_forces(0.0, np.array([0.0, 0.0, 0.0, u, 0.0, 0.0]))[1]
    u_r = u - current
    k = 0.5 * vehicle.rho * vehicle.surge_drag_coefficient * math.pi * vehicle.radius**2
    assert hyd[0] == pytest.approx(-k * u_r * abs(u_r), rel=1e-12, abs=1e-15)
    assert hyd[1] == pytest.approx(0.0, abs=1e-12) and hyd[2] == pytest.approx(0.0, abs=1e-12)


def test_the_default_quadrature_is_the_documented_20_point_rule():
    assert DynamicsOptions().n_sections == 20  # docs/study.md, "Hull sections"


def test_the_added_mass_coriolis_and_munk_terms_do_no_work_in_still_water(vehicle):
    """In still water the inertial (Coriolis, added-mass Coriolis and Munk) part of the forces,
    rhs minus the hull's hydrodynamic forces, is perpendicular to nu for every state: it does no
    work. Any other Munk coefficient than Y_vdot - X_udot, or the wrong sign, would."""
    from ll_sim.core.flow import StillWater

    dyn = VehicleDynamics(vehicle, StillWater())
    rng = np.random.default_rng(5)
    for _ in range(20):
        state = np.concatenate([rng.normal(size=3), rng.normal(0, 0.5, 3)])
        rhs, hyd = dyn.state_forces(0.0, state)
        nu = state[3:]
        inertial = rhs - hyd
        assert abs(nu @ inertial) < 1e-12 * (1 + np.abs(inertial).max())
        assert np.abs(inertial).max() > 1e-3


def test_kinetic_energy_is_half_nu_m_nu(vehicle):
    dyn = VehicleDynamics(vehicle, UniformFlow())
    u = 0.4
    assert dyn.kinetic_energy(np.array([0, 0, 0, u, 0, 0])) == pytest.approx(
        0.5 * (vehicle.mass + vehicle.X_udot) * u * u
    )
    assert dyn.kinetic_energy(np.array([0, 0, 0, 0, 0, 0.3])) == pytest.approx(0.5 * dyn.M[2, 2] * 0.09)


@pytest.mark.parametrize("substeps", [1, 3])
def test_a_step_that_reuses_the_samples_hull_forces_is_the_step_that_evaluates_them(vehicle, substeps):
    """rk4_step's forces0 (the sim's sample at this instant) replaces the first stage's hull
    evaluation with the same numbers, bit for bit, one vehicle and a batch."""
    dyn = VehicleDynamics(vehicle, DoubleGyre(), DynamicsOptions(n_sections=8))
    for state in (np.array([0.3, 0.2, 0.7, 0.25, -0.05, 0.1]), np.array([[0.3, 0.2, 0.7, 0.25, -0.05, 0.1],
                                                                          [1.1, -0.4, -2.0, 0.1, 0.2, -0.3]])):  # fmt: skip
        tau = np.array([3.0, -1.0, 0.4])
        forces = dyn.state_forces(1.3, state)
        fresh = dyn.rk4_step(1.3, state, tau, 0.01, substeps=substeps)
        reused = dyn.rk4_step(1.3, state, tau, 0.01, forces, substeps=substeps)
        np.testing.assert_array_equal(reused, fresh)
        # and it is used: other forces give another step
        other = dyn.rk4_step(1.3, state, tau, 0.01, (forces[0] + 1.0, forces[1]), substeps=substeps)
        assert not np.array_equal(other, fresh)


def test_the_sim_reuses_its_samples_forces_only_where_the_step_starts(vehicle):
    """Simulator.step starts from the last sample's hull forces only if the sample was taken at the
    same instant and state: a state set between the two is stepped from its own forces."""
    cfg = SimConfig(initial_state=(0.3, 0.2, 0.7, 0.25, -0.05, 0.1), dynamics=DynamicsOptions(n_sections=8))
    moved = np.array([0.5, -0.1, 0.2, 0.1, 0.1, -0.2])
    a, b = Simulator(vehicle, DoubleGyre(), cfg), Simulator(vehicle, DoubleGyre(), cfg)
    a.sample()
    a.state = moved.copy()
    a.step()
    b.state = moved.copy()
    b.step()  # no sample: its first stage evaluated
    np.testing.assert_array_equal(a.state, b.state)
    c = Simulator(vehicle, DoubleGyre(), cfg)
    c.sample()
    c.state[:] = moved  # in place, too
    c.step()
    np.testing.assert_array_equal(c.state, b.state)


class _PythonGyre:
    """The double gyre evaluated in Python (no kernel_parameters: flow_kernel calls it EXTERNAL)."""

    def __init__(self, gyre):
        self._gyre = gyre

    def along(self, x, y, xd, yd, t):
        return self._gyre.along(x, y, xd, yd, t)

    def sample(self, x, y, t):
        return self._gyre.sample(x, y, t)


@pytest.mark.parametrize("substeps", [1, 3])
@pytest.mark.parametrize("batch", [False, True])
def test_a_flow_evaluated_in_python_steps_as_the_compiled_flow(vehicle, substeps, batch):
    """rk4_step's Python RK4 (a flow outside the kernels: data files, a user's flow) is the
    kernels' RK4 of the same flow: each stage's time and state, the weights 1 2 2 1 / 6, each
    substep from where the last one ended, forces0 in the first stage of the first substep only.
    A time-varying gyre (eps = 0.8, omega = 3 rad/s) so a wrong stage time shows."""
    gyre = DoubleGyre(epsilon=0.8, omega=3.0)
    compiled = VehicleDynamics(vehicle, gyre, DynamicsOptions(n_sections=8))
    python = VehicleDynamics(vehicle, _PythonGyre(gyre), DynamicsOptions(n_sections=8))
    assert compiled.compiled_flow and not python.compiled_flow
    rng = np.random.default_rng(7)
    tau = np.array([4.0, -2.5, 0.7])
    for _ in range(5):
        state = rng.uniform([-1, -0.5, -3, -0.3, -0.3, -0.5], [2, 0.5, 3, 0.5, 0.3, 0.5], (3 if batch else 1, 6))
        state = state if batch else state[0]
        t, h = rng.uniform(0.0, 10.0), 0.05  # a coarse step: the stages' differences are large
        want = compiled.rk4_step(t, state, tau, h, substeps=substeps)
        got = python.rk4_step(t, state, tau, h, substeps=substeps)
        assert got.shape == state.shape
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        assert np.abs(got - state).max() > 1e-3  # it moved: the comparison is not of two copies of state
        # forces0 is this instant's hull forces: the same step; other forces: another step, the
        # kernels' other step (used in the first stage only)
        forces = python.state_forces(t, state)
        np.testing.assert_allclose(python.rk4_step(t, state, tau, h, forces, substeps), want, rtol=1e-12, atol=1e-12)
        other = (forces[0] + 0.5, forces[1])
        np.testing.assert_allclose(
            python.rk4_step(t, state, tau, h, other, substeps),
            compiled.rk4_step(t, state, tau, h, other, substeps),
            rtol=1e-12,
            atol=1e-12,
        )
