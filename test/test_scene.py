"""The scene of a run (ll_viz.core.scene), checked against the vehicle description and written-out
geometry: where each module sits, its colour, the arrows, the paths, the frames; and the sim's flow
view (ll_sim.core.flow.sample_grid) through its message. Pure: no ROS process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ll_viz.core.scene import SceneBuilder, SceneConfig, Transform, diverging_rgba, frames_reach


def yaw_matrix(psi):
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quaternion(psi):
    return (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2))


def test_the_colour_map_is_blue_white_red_and_clipped():
    rgba = diverging_rgba(np.array([0.0, 50.0, -50.0, 25.0, -25.0, 1e9, -1e9, np.nan]), 50.0)
    np.testing.assert_allclose(
        rgba[:, :3],
        [[1, 1, 1], [1, 0, 0], [0, 0, 1], [1, 0.5, 0.5], [0.5, 0.5, 1], [1, 0, 0], [0, 0, 1], [0.5, 0.5, 0.5]],
        atol=1e-15,
    )
    assert np.all(rgba[:, 3] == 1.0)


@pytest.mark.parametrize(
    "psi, at", [(0.0, (0.0, 0.0, 0.0)), (math.pi / 2, (1.5, -2.0, -0.4)), (2.3, (-3.0, 0.7, -1.0))]
)
def test_the_modules_sit_at_the_vehicle_descriptions_ports_and_every_frame_reaches_odom(vehicle, psi, at):
    b = SceneBuilder(vehicle)
    assert b.frame() is None  # no pose yet: nothing to place
    assert not all(frames_reach(b.transforms(), "odom").values())  # the modules hang from base_link only
    b.set_pose(5, at, yaw_quaternion(psi))
    f = b.frame()
    ports = vehicle.port_positions()
    np.testing.assert_allclose(f.module_positions, np.asarray(at) + ports @ yaw_matrix(psi).T, atol=1e-12)
    reach = frames_reach(f.transforms, "odom")
    assert len(reach) == 1 + vehicle.n_modules and all(reach.values())
    # base_link -> module_<id> is the port's position in the vehicle YAML, the module's own frame
    by_child = {t.child: t for t in f.transforms}
    for mid, port in zip(vehicle.module_ids, ports):
        np.testing.assert_array_equal(by_child[f"module_{mid}"].translation, port)
        assert by_child[f"module_{mid}"].parent == "base_link"
    assert by_child["base_link"].parent == "odom" and by_child["base_link"].translation == tuple(at)
    # the hull's cylinder lies along base_link x: its z axis turned onto the heading
    from ll_description.core.frames import quaternion_matrix

    np.testing.assert_allclose(
        quaternion_matrix(f.hull_orientation)[:, 2], [math.cos(psi), math.sin(psi), 0.0], atol=1e-12
    )
    assert f.hull_size == (vehicle.diameter, vehicle.diameter, vehicle.length)


def test_a_module_is_coloured_by_its_reading_less_the_hydrostatic_head(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(pressure_scale=40.0))
    b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    ports, ref = vehicle.port_positions(), vehicle.reference_position()
    head = vehicle.rho * vehicle.g * (ref[2] - ports[:, 2])  # written out: the level water column
    b.set_pressures(head + 20.0)
    np.testing.assert_allclose(b.frame().module_rgba[:, :3], np.tile([1.0, 0.5, 0.5], (vehicle.n_modules, 1)))
    valid = np.ones(vehicle.n_modules, bool)
    valid[3] = False
    b.set_pressures(head, valid)
    rgba = b.frame().module_rgba
    np.testing.assert_allclose(rgba[3, :3], [0.5, 0.5, 0.5])  # left out: grey
    np.testing.assert_allclose(np.delete(rgba, 3, 0)[:, :3], 1.0)  # the head alone: white
    with pytest.raises(ValueError, match="expected 18 readings"):
        b.set_pressures(np.zeros(12))


def test_the_force_arrows_start_at_the_hull_and_turn_with_it(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(force_scale=0.05))
    b.set_pose(1, (2.0, 1.0, -0.5), yaw_quaternion(math.pi / 2))
    b.set_force("estimated", np.array([0.0, 10.0, 0.0]))  # 10 N to port (base_link +y)
    b.set_force("true", np.array([4.0, 0.0, 0.0]))
    arrows = {a.name: a for a in b.frame().arrows}
    np.testing.assert_allclose(arrows["estimated"].start, (2.0, 1.0, -0.5))
    np.testing.assert_allclose(arrows["estimated"].end, (2.0 - 0.5, 1.0, -0.5), atol=1e-12)  # port = west heading north
    np.testing.assert_allclose(arrows["true"].end, (2.0, 1.0 + 0.2, -0.5), atol=1e-12)
    b.set_force("true", np.array([np.nan, 0.0, 0.0]))  # not drawn rather than drawn wrong
    assert [a.name for a in b.frame().arrows] == ["estimated"]


def test_the_paths_keep_their_last_points(vehicle):
    b = SceneBuilder(vehicle, SceneConfig(path_length=5))
    for k in range(12):
        b.set_pose(k, (float(k), 0.0, -2.0), (0.0, 0.0, 0.0, 1.0))
        b.set_reference((float(k), 1.0, -2.5))
    f = b.frame()
    assert f.travelled[:, 0].tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert f.reference[:, 1].tolist() == [1.0] * 5
    assert f.travelled[:, 2].tolist() == [-2.0] * 5 and f.reference[:, 2].tolist() == [-2.5] * 5
    with pytest.raises(ValueError, match="pose not usable"):
        b.set_pose(13, (np.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def test_the_flow_view_is_the_flows_velocity_on_a_grid_about_the_hull(vehicle):
    """sim/flow: the double gyre's (u, v) at each grid point, as the flow gives it; through the
    message and back, and drawn as segments flow_scale long per m/s."""
    from ll_common.messages import flow_cloud_msg
    from ll_common.time_checks import ns_stamp
    from ll_sim.core.flow import DoubleGyre, sample_grid
    from ll_viz.nodes.live_view import flow_columns

    flow = DoubleGyre()
    X, Y, U, V = sample_grid(flow, 0.3, -0.2, 2.5, 5, 1.0)
    assert X.shape == (25,) and X.min() == pytest.approx(-0.7) and Y.max() == pytest.approx(0.8)
    s = flow.sample(X, Y, 2.5)
    np.testing.assert_array_equal(U, s.u)
    np.testing.assert_array_equal(V, s.v)
    assert np.abs(U).max() > 0.01  # a flow worth drawing
    cols = flow_columns(flow_cloud_msg(ns_stamp(7), "odom", X, Y, -1.0, U, V))
    np.testing.assert_array_equal(cols, np.column_stack([X, Y, np.full(25, -1.0), U, V]))
    b = SceneBuilder(vehicle, SceneConfig(flow_scale=2.0))
    b.set_pose(1, (0.3, -0.2, -1.0), (0.0, 0.0, 0.0, 1.0))
    b.set_flow(cols[:, :3], cols[:, 3:5])
    f = b.frame()
    np.testing.assert_allclose(f.flow_end[:, :2] - f.flow_start[:, :2], 2.0 * np.column_stack([U, V]), atol=1e-15)
    bad = cols.copy()
    bad[:, 3] = np.where(np.arange(25) == 4, np.nan, bad[:, 3])
    b.set_flow(bad[:, :3], bad[:, 3:5])
    assert b.frame().flow_start.shape == (24, 3)  # a NaN velocity is left out, not drawn


def test_the_flow_view_leaves_a_gridded_flows_outside_count_alone(tmp_path):
    """A viewer's grid that reaches past a gridded flow's edge must not count as the hull leaving it."""
    from ll_sim.core.flow import DoubleGyre, make_flow, sample_grid
    from ll_sim.flow_files import write_netcdf

    g = np.linspace(-1.0, 1.0, 21)
    path = write_netcdf(DoubleGyre(), tmp_path / "gyre.nc", g, g, np.linspace(0.0, 3.0, 31))
    flow = make_flow("gridded", file=str(path), outside="hold")
    before = flow.field.outside
    sample_grid(flow, 0.9, 0.9, 1.0, 5, 1.0)  # half the grid is past the edge
    assert flow.field.outside == before


def test_the_scales_and_colours_are_the_documented_ones(vehicle):
    """docs/viewing.md: +-50 Pa full scale, 0.1 m per N, 1 s per m/s, 3 cm modules, 3000 path
    points; the estimated force blue, the true one orange; the hull grey, half transparent."""
    from ll_viz.core import scene

    c = SceneConfig()
    assert (c.pressure_scale, c.force_scale, c.flow_scale, c.module_diameter, c.path_length) == (
        50.0,
        0.1,
        1.0,
        0.03,
        3000,
    )
    assert scene.ESTIMATED_RGBA == (0.1, 0.4, 1.0, 1.0) and scene.TRUE_RGBA == (1.0, 0.55, 0.0, 1.0)
    assert scene.HULL_RGBA == (0.75, 0.75, 0.8, 0.5) and scene.FLOW_RGBA == (0.3, 0.6, 1.0, 0.8)
    assert scene.TRAVELLED_RGBA == (0.2, 0.8, 0.2, 1.0) and scene.REFERENCE_RGBA == (0.9, 0.9, 0.9, 1.0)
    b = SceneBuilder(vehicle)
    b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    b.set_force("estimated", np.ones(3))
    b.set_force("true", np.ones(3))
    assert [a.rgba for a in b.frame().arrows] == [scene.ESTIMATED_RGBA, scene.TRUE_RGBA]


def test_malformed_inputs_are_refused_and_a_pose_is_normalised(vehicle):
    b = SceneBuilder(vehicle)
    with pytest.raises(ValueError, match="expected 18 readings"):
        b.set_pressures(np.zeros(20))
    for points, velocity in (
        (np.zeros((4, 2)), np.zeros((4, 2))),
        (np.zeros((4, 3)), np.zeros((4, 3))),
        (np.zeros((4, 3)), np.zeros((3, 2))),
        (np.zeros(3), np.zeros((1, 2))),
    ):
        with pytest.raises(ValueError, match="do not pair"):
            b.set_flow(points, velocity)
    with pytest.raises(ValueError, match="pose not usable"):
        b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="pose not usable"):
        b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.3))
    b.set_pose(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0))  # a scaled quaternion: normalised
    f = b.frame()
    assert f.transforms[0].rotation == (0.0, 0.0, 0.0, 1.0)
    assert f.flow_start.shape == (0, 3) and f.flow_end.shape == (0, 3)  # no flow view yet: none drawn
    assert all(t.rotation == (0.0, 0.0, 0.0, 1.0) for t in f.transforms[1:])  # the modules: base_link's axes


def test_a_frame_reaches_odom_only_through_odom():
    """A chain that ends in another root (here 'world', which sorts after 'odom') does not reach it."""
    chain = [Transform("world", "a", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
    assert frames_reach(chain, "odom") == {"a": False} and frames_reach(chain, "world") == {"a": True}
