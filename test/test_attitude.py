"""Attitude: the frames helpers, the attitude buffer, the head the sim and the fusion remove for a
rolled and pitched hull, and the covariance of the level fallback. Analytic cases only."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ll_description.core.frames import (
    body_rates,
    quaternion_to_roll_pitch,
    quaternion_to_yaw,
    rpy_to_quaternion,
    up_in_body,
    yaw_to_quaternion,
)
from ll_fusion.core.attitude import AttitudeBuffer
from ll_fusion.core.fusion import LateralLineFusion
from ll_sim.core.flow import make_flow
from ll_sim.core.simulator import AttitudeMotion, SimConfig, Simulator

ROLL, PITCH = math.radians(10.0), math.radians(5.0)


def rotation(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_rpy_quaternion_is_zyx_and_level_is_the_yaw_quaternion_bit_for_bit():
    for psi in (0.0, 0.3, -2.9, 3.1):
        assert rpy_to_quaternion(0.0, 0.0, psi) == yaw_to_quaternion(psi)
    r, p, y = 0.2, -0.1, 1.3
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    q = rpy_to_quaternion(r, p, y)
    np.testing.assert_allclose(rotation(q), Rz @ Ry @ Rx, atol=1e-15)
    assert quaternion_to_roll_pitch(*q) == pytest.approx((r, p), abs=1e-15)
    assert quaternion_to_yaw(*q) == pytest.approx(y, abs=1e-15)
    # the world's up axis in base_link is the third row of R (R maps base_link to odom)
    np.testing.assert_allclose(up_in_body(r, p), rotation(q)[2], atol=1e-15)
    # roll and pitch do not depend on the world frame's yaw reference (REP-145)
    assert quaternion_to_roll_pitch(*rpy_to_quaternion(r, p, -2.0)) == pytest.approx((r, p), abs=1e-15)


def test_body_rates_are_what_a_gyro_measures():
    """omega_body = skew^-1(R^T dR/dt), by central differences of the rotation."""
    r0, p0, y0, dr, dp, dy = 0.2, -0.1, 1.3, 0.7, -0.4, 0.25
    h = 1e-6
    R = lambda t: rotation(rpy_to_quaternion(r0 + dr * t, p0 + dp * t, y0 + dy * t))
    S = R(0.0).T @ (R(h) - R(-h)) / (2 * h)
    np.testing.assert_allclose(body_rates(r0, p0, dr, dp, dy), [S[2, 1], S[0, 2], S[1, 0]], atol=1e-8)


def test_attitude_buffer_matches_interpolates_and_says_when_to_wait():
    b = AttitudeBuffer(capacity=4)
    assert b.lookup(0, 10).attitude is None
    b.add(100, 0.1, 0.0)
    b.add(200, 0.3, -0.2)
    assert b.lookup(200, 0).attitude == (0.3, -0.2)  # exact stamp, whatever the tolerance
    assert b.lookup(150, 50).attitude == pytest.approx((0.2, -0.1))  # between two within tolerance
    assert b.lookup(150, 49).attitude is None  # neither within tolerance
    assert b.lookup(180, 30).attitude == (0.3, -0.2)  # only the later one within tolerance
    look = b.lookup(220, 30)  # newer than the newest, within tolerance: usable, a newer one would be better
    assert look.attitude == (0.3, -0.2) and look.pending
    assert b.lookup(250, 30).attitude is None and not b.lookup(250, 30).pending
    assert not b.lookup(120, 30).pending
    with pytest.raises(ValueError, match="not after"):
        b.add(200, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        b.add(300, math.nan, 0.0)
    b.add(300, 3.1, 0.0)
    b.add(400, -3.1, 0.0)  # roll through +-pi: interpolated the short way
    assert abs(b.lookup(350, 100).attitude[0]) == pytest.approx(math.pi, abs=1e-12)
    b.add(500, 0.0, 0.0)
    assert len(b) == 4 and b.lookup(100, 0).attitude is None  # capacity: the oldest is gone
    b.clear()
    assert len(b) == 0 and b.newest_ns is None


def test_the_sims_head_is_the_one_the_fusion_removes_for_any_attitude(vehicle):
    f = LateralLineFusion(vehicle)
    sim = Simulator(vehicle, make_flow("none"))
    rng = np.random.default_rng(4)
    for roll, pitch in [(0.0, 0.0), (ROLL, PITCH), *rng.uniform(-0.5, 0.5, (5, 2))]:
        p = sim.static_pressure(roll, pitch)
        np.testing.assert_allclose(p[:-1] - p[-1], f.hydrostatic_head(roll, pitch), rtol=0, atol=1e-9)


def test_a_rolled_hull_in_still_water_the_level_head_leaves_the_buoyancys_sway_component(vehicle):
    """Still water, the hull rolled by phi and pitched by theta: the head's integral is the buoyancy
    B = rho g pi R^2 L along the world's up axis. Removed for the attitude: nothing is left.
    Removed as if level: B sin(phi) cos(theta) of sway and B (cos phi cos theta - 1) of heave
    (2 degrees of roll: 5.5 N, the issue's figure)."""
    f = LateralLineFusion(vehicle)
    B = vehicle.rho * vehicle.g * math.pi * vehicle.radius**2 * vehicle.length
    for roll, pitch in ((ROLL, PITCH), (math.radians(2.0), 0.0), (-0.3, 0.2)):
        head = f.hydrostatic_head(roll, pitch)
        right = f.estimate(head, attitude=(roll, pitch)).wrench
        np.testing.assert_allclose(right, 0.0, atol=1e-9)
        wrong = f.estimate(head).wrench  # level
        assert wrong[1] == pytest.approx(B * math.sin(roll) * math.cos(pitch), rel=1e-9)
        assert wrong[2] == pytest.approx(B * (math.cos(roll) * math.cos(pitch) - 1.0), rel=1e-6)
    assert f.estimate(f.hydrostatic_head(math.radians(2.0), 0.0)).wrench[1] == pytest.approx(5.5, abs=0.1)
    with pytest.raises(ValueError, match="finite"):
        f.estimate(f.hydrostatic, attitude=(math.nan, 0.0))


def test_the_level_fallback_covariance_is_the_head_error_at_the_tilt_bound(vehicle):
    """attitude=None: sway variance (B sin s)^2 from roll, heave 2 (B (1 - cos s))^2 from both axes,
    on top of the noise; a roll of s puts an error of exactly one sway sigma into the estimate."""
    B = vehicle.rho * vehicle.g * math.pi * vehicle.radius**2 * vehicle.length
    for s in (math.radians(10.0), math.radians(3.0)):
        f = LateralLineFusion(vehicle, tilt_std=s, model_error=False)
        noise = f.estimate(f.hydrostatic).covariance
        cov = f.estimate(f.hydrostatic, attitude=None).covariance
        assert cov[1, 1] - noise[1, 1] == pytest.approx((B * math.sin(s)) ** 2, rel=1e-9)
        assert cov[2, 2] - noise[2, 2] == pytest.approx(2 * (B * (1 - math.cos(s))) ** 2, rel=1e-6)
        err = f.estimate(f.hydrostatic_head(s, 0.0), attitude=None).wrench[1]
        assert err**2 == pytest.approx(cov[1, 1] - noise[1, 1], rel=1e-9)
    with pytest.raises(ValueError, match="tilt_std"):
        LateralLineFusion(vehicle, tilt_std=-0.1)


def test_prescribed_attitude_motion_and_its_validation():
    m = AttitudeMotion(ROLL, 1.0, PITCH, 0.2)
    (r, p), (dr, dp) = m(0.25)
    assert r == pytest.approx(ROLL) and dr == pytest.approx(0.0, abs=1e-12)  # a quarter period of 1 Hz
    assert p == pytest.approx(PITCH * math.sin(2 * math.pi * 0.05))
    assert dp == pytest.approx(PITCH * 2 * math.pi * 0.2 * math.cos(2 * math.pi * 0.05))
    assert AttitudeMotion().level and not m.level
    for bad in ({"roll_amplitude": 2.0}, {"pitch_frequency": -1.0}, {"roll_frequency": math.inf}):
        with pytest.raises(ValueError):
            AttitudeMotion(**bad)


def test_a_rolling_sim_samples_publish_the_attitude_and_only_the_head_changes(vehicle):
    """Same run rolled and level: the true wrench and state are the same (planar dynamics), the
    readings differ by the head of the attitude, exactly what the fusion removes."""
    att = AttitudeMotion(ROLL, 1.0, PITCH, 0.2)
    level = Simulator(vehicle, make_flow("double_gyre"), SimConfig(seed=3))
    rolled = Simulator(vehicle, make_flow("double_gyre"), SimConfig(seed=3, attitude=att))
    f = LateralLineFusion(vehicle)
    for _ in range(30):
        a, b = level.sample(), rolled.sample()
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.true_wrench, b.true_wrench)
        assert b.attitude == att(b.t)[0] and b.attitude_rate == att(b.t)[1]
        np.testing.assert_allclose(
            b.true_differential - a.true_differential,
            f.hydrostatic_head(*b.attitude) - f.hydrostatic,
            atol=1e-9,
        )
        level.step()
        rolled.step()
