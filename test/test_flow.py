"""The flows of the registry: the double gyre of eq. 18 and the Karman street are divergence-free,
consistent with their stream functions, and the derivatives the hull model needs are the true
ones; the street also gives the classical answers (its self-induced speed, no flow far away)."""

import math

import numpy as np
import pytest

from ll_sim.core.flow import FLOWS, DoubleGyre, KarmanStreet, StillWater, UniformFlow, flow_parameters, make_flow

RNG = np.random.default_rng(7)
X = RNG.uniform(-1.5, 1.5, 200)
Y = RNG.uniform(-1.0, 1.0, 200)
TIMES = [0.0, 0.7, 2.3, 11.1]
# The letter's gyre, the default street, and a street with other values (a phase, an offset
# centre line, a large core), each sampled where its gradients are steep.
FIELDS = {
    "double_gyre": DoubleGyre(),
    "karman_street": KarmanStreet(),
    "karman_other": KarmanStreet(
        U=-0.2, Gamma=0.6, spacing=0.8, row_gap=0.2, core_radius=0.15, y_center=0.1, x_phase=0.33
    ),
}


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("t", TIMES)
def test_velocity_is_the_curl_of_the_stream_function(t, name):
    g, h = FIELDS[name], 1e-6
    f = g.sample(X, Y, t)
    dphi_dy = (g.stream_function(X, Y + h, t) - g.stream_function(X, Y - h, t)) / (2 * h)
    dphi_dx = (g.stream_function(X + h, Y, t) - g.stream_function(X - h, Y, t)) / (2 * h)
    np.testing.assert_allclose(f.u, -dphi_dy, atol=1e-8)
    np.testing.assert_allclose(f.v, dphi_dx, atol=1e-8)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("t", TIMES)
def test_divergence_free(t, name):
    f = FIELDS[name].sample(X, Y, t)
    np.testing.assert_allclose(f.u_x + f.v_y, 0.0, atol=1e-12)


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("t", TIMES)
def test_derivatives_match_finite_differences(t, name):
    g, h = FIELDS[name], 1e-6
    f = g.sample(X, Y, t)
    for name, (dx, dy, dt) in {"x": (h, 0, 0), "y": (0, h, 0), "t": (0, 0, h)}.items():
        fp, fm = g.sample(X + dx, Y + dy, t + dt), g.sample(X - dx, Y - dy, t - dt)
        np.testing.assert_allclose(getattr(f, f"u_{name}"), (fp.u - fm.u) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(getattr(f, f"v_{name}"), (fp.v - fm.v) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("name", FIELDS)
def test_rate_along_moving_points_is_the_material_rate(name):
    g = FIELDS[name]
    xd, yd = RNG.normal(0, 0.3, X.size), RNG.normal(0, 0.3, X.size)
    for t in TIMES:
        f = g.sample(X, Y, t)
        u, v, du, dv = g.along(X, Y, xd, yd, t)
        if hasattr(g, "kernel_parameters"):  # a compiled flow: one implementation of its velocity
            np.testing.assert_array_equal(u, f.u)
            np.testing.assert_array_equal(v, f.v)
        np.testing.assert_allclose(u, f.u, atol=1e-15)
        np.testing.assert_allclose(v, f.v, atol=1e-15)
        np.testing.assert_allclose(du, f.u_t + f.u_x * xd + f.u_y * yd, atol=1e-13)
        np.testing.assert_allclose(dv, f.v_t + f.v_x * xd + f.v_y * yd, atol=1e-13)


def test_letter_parameters_and_values():
    g = DoubleGyre()
    assert (g.A, g.epsilon, g.omega) == (0.1, 0.3, 1.0)
    # At t = 0, f = x: on y = 0 the flow is u = -pi A sin(pi x), purely along x (Fig. 4).
    f = g.sample(np.array([0.5, -0.5, 0.0]), np.zeros(3), 0.0)
    np.testing.assert_allclose(f.u, [-math.pi * 0.1, math.pi * 0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(f.v, 0.0, atol=1e-15)


def test_karman_street_moves_at_its_classical_self_induced_speed():
    """At a vortex of the upper row the same row's vortices cancel and the lower row (point
    vortices, h apart) induces -(Gamma / 2a) tanh(pi h / a) along x (von Karman): the street
    drifts against the mean flow. The Lamb-Oseen cores change it by exp(-h^2/r_c^2) ~ 1e-8."""
    s = KarmanStreet()
    for t in (0.0, 3.7):
        x_vortex = s.x_phase + s.U * t + 2 * s.spacing
        f = s.sample(np.array([x_vortex]), np.array([s.y_center + s.row_gap / 2]), t)
        expected = s.U - s.Gamma / (2 * s.spacing) * math.tanh(math.pi * s.row_gap / s.spacing)
        assert f.u[0] == pytest.approx(expected, abs=1e-6)
        assert abs(f.v[0]) < 1e-12
    # A vortex is where the street was, convected by U: the field is frozen in the moving frame.
    a, b = s.sample(X, Y, 0.0), s.sample(X + s.U * 2.5, Y, 2.5)
    np.testing.assert_allclose(b.u, a.u, atol=1e-12)
    np.testing.assert_allclose(b.v, a.v, atol=1e-12)


def test_karman_street_far_away_is_the_mean_flow_and_its_cores_are_lamb_oseen():
    s = KarmanStreet()
    far = s.sample(np.array([0.3, -2.0]), np.array([25.0, -40.0]), 1.0)
    np.testing.assert_allclose(far.u, s.U, atol=1e-12)
    np.testing.assert_allclose(far.v, 0.0, atol=1e-12)
    # Circulation around one vortex on a circle of 3 core radii: -Gamma (1 - e^-9) (upper row, clockwise),
    # the other vortices' contributions cancelling on a closed curve.
    th = np.linspace(0.0, 2 * math.pi, 4001)[:-1]
    r = 3 * s.core_radius
    xc, yc = s.x_phase, s.y_center + s.row_gap / 2
    f = s.sample(xc + r * np.cos(th), yc + r * np.sin(th), 0.0)
    circulation = np.sum(-f.u * np.sin(th) + f.v * np.cos(th)) * r * (2 * math.pi / th.size)
    assert circulation == pytest.approx(-s.Gamma * (1 - math.exp(-9.0)), rel=1e-9)
    # The centre of a vortex is regular (no 0/0): solid-body rotation with vorticity -Gamma / (pi r_c^2).
    c = s.sample(np.array([xc]), np.array([yc]), 0.0)
    assert np.all(np.isfinite([c.u, c.v, c.u_x, c.u_y, c.v_x, c.v_y]))
    assert (c.v_x - c.u_y)[0] == pytest.approx(-s.Gamma / (math.pi * s.core_radius**2), rel=1e-6)


def test_uniform_and_registry():
    f = UniformFlow(0.2, -0.1).sample(X, Y, 1.0)
    assert np.all(f.u == 0.2) and np.all(f.v == -0.1) and not f.u_x.any()
    assert isinstance(make_flow("none"), StillWater) and not make_flow("none").sample(X, Y, 0.0).u.any()
    assert set(FLOWS) == {"double_gyre", "karman_street", "uniform", "none", "gridded"}
    assert [p[0] for p in flow_parameters("double_gyre")] == ["A", "epsilon", "omega", "phase"]
    assert flow_parameters("none") == []
    assert make_flow("karman_street", Gamma=0.4).Gamma == 0.4
    with pytest.raises(ValueError, match="unknown flow"):
        make_flow("gyre")
    with pytest.raises(ValueError, match="no parameter"):
        make_flow("double_gyre", a=0.1)
