"""The letter's equations pinned one by one, each written out here again by hand from the letter
(not through the code's helpers), so that a changed sign or factor in the code fails a test:
the hull pressure of eq. 17 with its drag mode (the amplitude (rho/pi) C_D V^2 and the cos 2 alpha
term's -1/2 offset) as the simulated modules read it, and the reference trajectory's velocity and
acceleration (Sec. IV-B). Each was seen failing with the line it guards broken (docs/testing.md)."""

import math

import numpy as np
import pytest

from ll_control.core.trajectory import SineSway, StartedAt
from ll_sim.core.flow import UniformFlow
from ll_sim.core.hydro import dynamic_pressure, pressure_modes
from ll_sim.core.simulator import SimConfig, Simulator


def white_cd(V, D, nu):
    """C_D = 1 + 10 Re^(-2/3), Re = |V| D / nu (White, as the letter's eq. 13 uses)."""
    return 1.0 + 10.0 * (abs(V) * D / nu) ** (-2.0 / 3.0)


def eq17(vehicle, alpha, V, dVdt):
    """p - p_inf of eq. 17 at azimuth alpha for relative sway flow V and its rate dVdt, with our
    signs (ll_sim.core.hydro's docstring): a1 = -[(1/2) rho D (m_a/m) dV/dt + k (rho/pi) C_D V|V|],
    a2 = k (rho/pi) C_D V^2, p = a1 cos(alpha) + a2 [cos(2 alpha) - 1/2]; m the displaced mass
    rho pi R^2 L (neutral buoyancy), k the crossflow drag factor."""
    rho, D, L = vehicle.rho, vehicle.diameter, vehicle.length
    m = rho * math.pi * (D / 2) ** 2 * L
    k = vehicle.crossflow_drag_factor
    cd = white_cd(V, D, vehicle.nu_water)
    a1 = -(0.5 * rho * D * (vehicle.Y_vdot / m) * dVdt + k * (rho / math.pi) * cd * V * abs(V))
    a2 = k * (rho / math.pi) * cd * V * V
    return a1 * np.cos(alpha) + a2 * (np.cos(2 * alpha) - 0.5)


@pytest.mark.parametrize("V, dVdt", [(0.3, 0.0), (-0.25, 0.0), (0.2, 0.7), (-0.4, -1.1)])
def test_eq17_at_the_four_quarters_of_the_hull(vehicle, V, dVdt):
    """pressure_modes + dynamic_pressure give eq. 17's value at alpha = 0, pi/2, pi, 3 pi/2 and an
    odd angle: the drag mode's amplitude and its -1/2 offset, the added-mass factor."""
    mu = vehicle.Y_vdot / vehicle.length
    a1, a2 = pressure_modes(
        np.array(V), np.array(dVdt), vehicle.rho, vehicle.diameter, vehicle.nu_water, mu, vehicle.crossflow_drag_factor
    )
    alpha = np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi, 0.4])
    np.testing.assert_allclose(dynamic_pressure(alpha, a1, a2), eq17(vehicle, alpha, V, dVdt), rtol=1e-12)
    # The drag mode alone (dV/dt = 0 and its a1 removed): +a2/2 at the stagnation and rear points,
    # -3 a2/2 at the sides; its azimuthal mean is -a2/2, the offset.
    a2_hand = (
        vehicle.crossflow_drag_factor * vehicle.rho / math.pi * white_cd(V, vehicle.diameter, vehicle.nu_water) * V * V
    )
    assert float(a2) == pytest.approx(a2_hand, rel=1e-12)
    drag_mode = dynamic_pressure(alpha, 0.0 * a1, a2)
    np.testing.assert_allclose(drag_mode[:4], a2_hand * np.array([0.5, -1.5, 0.5, -1.5]), rtol=1e-12)
    ring = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
    assert float(np.mean(dynamic_pressure(ring, 0.0 * a1, a2))) == pytest.approx(-0.5 * a2_hand, rel=1e-12)


@pytest.mark.parametrize("u0, r", [(0.25, 0.0), (-0.15, 0.0), (0.25, 0.4), (-0.1, -0.6)])
def test_the_modules_read_eq17_plus_the_hydrostatic_head(vehicle, u0, r):
    """The simulated vehicle heading north, turning at yaw rate r, in a uniform current u0 towards
    east: water moves towards -y of base_link at u0, so the relative sway flow at station x is
    V = -u0 - r x (the turn makes it vary along the hull, so the drag mode differs between a port's
    station and the reference's, and its -1/2 offset shows in the differential); heading north the
    current's body components do not change with the turn; the hull accelerates under the drag
    (the sim's nu_dot), so dV/dt = -v_dot - r_dot x. Each module
    reads its port's pressure minus the reference port's (eq. 17 at both, plus the water column
    rho g (z_ref - z_port)), noise-free: equal to the hand-written eq. 17 to 1e-9 Pa relative."""
    from dataclasses import replace

    veh = replace(vehicle, sensor=replace(vehicle.sensor, noise_std=0.0, bias_std=0.0, resolution=0.0, full_scale=1e9))
    sim = Simulator(veh, UniformFlow(u0=u0), SimConfig(initial_state=(0.0, 0.0, math.pi / 2, 0.0, 0.0, r)))
    smp = sim.sample()
    v_dot, r_dot = smp.nu_dot[1], smp.nu_dot[2]
    assert abs(v_dot) > 0.01  # the drag accelerates the hull: the added-mass term is in play

    def p(x, alpha):
        z = veh.radius * math.sin(alpha)  # a level vehicle: the port's height above base_link
        return eq17(veh, alpha, -u0 - r * x, -v_dot - r_dot * x) - veh.rho * veh.g * z

    expected = np.array([p(x, a) for x, a in zip(veh.module_x, veh.module_azimuth)]) - p(
        veh.reference_x, veh.reference_azimuth
    )
    np.testing.assert_allclose(smp.true_differential, expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(smp.measurement.readings, expected, rtol=1e-9, atol=1e-9)
    # the drag mode is a visible part of what the modules read (so the comparison above pins it)
    a2 = veh.crossflow_drag_factor * veh.rho / math.pi * white_cd(u0, veh.diameter, veh.nu_water) * u0 * u0
    assert a2 > 1.0


@pytest.mark.parametrize("t", [0.0, 1.3, 2.5, 7.9, 15.0])
def test_the_reference_is_the_letters_sine_with_its_two_derivatives(t):
    """eta_d = [A sin(pi t / T), y0, psi_d] (Sec. IV-B), eta_d' = [A w cos(w t), 0, 0] and
    eta_d'' = [-A w^2 sin(w t), 0, 0] with w = pi / T, written out; and each derivative agrees with
    a central difference of the one above it."""
    A, T, psi, y0 = 0.8, 6.0, 1.2, -0.3
    ref = SineSway(amplitude=A, half_period=T, heading=psi, y_offset=y0)
    w = math.pi / T
    r = ref(t)
    np.testing.assert_allclose(r.eta, [A * math.sin(w * t), y0, psi], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r.eta_dot, [A * w * math.cos(w * t), 0.0, 0.0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(r.eta_ddot, [-A * w * w * math.sin(w * t), 0.0, 0.0], rtol=1e-13, atol=1e-15)
    h = 1e-5
    lo, hi = ref(t - h), ref(t + h)
    np.testing.assert_allclose((hi.eta - lo.eta) / (2 * h), r.eta_dot, atol=1e-8)
    np.testing.assert_allclose((hi.eta_dot - lo.eta_dot) / (2 * h), r.eta_ddot, atol=1e-8)


def test_one_vehicles_reference_is_a_batch_of_ones_row_bit_for_bit():
    """SineSway of scalar settings (the vehicle's path, without the batch's stacking) gives every
    bit of a batch of one's row, the sign of zero included, and plain float64 arrays of shape (3,)."""
    rng = np.random.default_rng(3)
    for k in range(200):
        A, T, psi, y0 = rng.uniform(0, 3), rng.uniform(0.5, 20), rng.uniform(-3, 3), rng.uniform(-2, 2)
        if k % 4 == 0:
            y0, psi = -0.0, -0.0  # 0 + -0: the batch path's +0
        t = float(rng.uniform(-5, 80))
        one = SineSway(amplitude=A, half_period=T, heading=psi, y_offset=y0)(t)
        batch = SineSway(amplitude=np.array([A]), half_period=T, heading=np.array([psi]), y_offset=np.array([y0]))(t)
        for a, b in zip(one, batch):
            assert a.shape == (3,) and a.dtype == np.float64 and a.flags.writeable
            assert a.tobytes() == b[0].tobytes(), (k, a, b[0])


def test_a_reference_started_at_a_stamp_is_the_sine_after_it_and_the_start_pose_held_before():
    """StartedAt(ref, s): eta_d(t - s) from the stamp s on (bit for bit), and before s the start
    pose eta_d(0) with zero derivatives (the vehicle held at the start waits with zero error)."""
    ref = SineSway(amplitude=0.8, half_period=6.0, heading=1.2, y_offset=-0.3)
    s = 1_766_000_000.25  # a wall-clock stamp [s]
    started = StartedAt(ref, s)
    for dt in (0.0, 0.01, 2.5, 59.99):
        a, b = started(s + dt), ref((s + dt) - s)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    before = started(s - 3.0)
    np.testing.assert_array_equal(before.eta, ref(0.0).eta)
    np.testing.assert_array_equal(before.eta_dot, np.zeros(3))
    np.testing.assert_array_equal(before.eta_ddot, np.zeros(3))
    assert StartedAt(ref)(2.5).eta.tolist() == ref(2.5).eta.tolist()  # start 0: the sim's stamps


def test_the_letters_reference_defaults():
    """The letter's A = 1 m, T = 10 s, psi_d = pi/2 (heading north, moving east-west)."""
    r = SineSway()(2.5)
    np.testing.assert_allclose(r.eta, [math.sin(math.pi / 4), 0.0, math.pi / 2], rtol=1e-13)
    np.testing.assert_allclose(r.eta_dot, [0.1 * math.pi * math.cos(math.pi / 4), 0.0, 0.0], rtol=1e-13)
