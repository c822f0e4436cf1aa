"""The scene as visualization_msgs/MarkerArray (ll_viz.markers): live_view publishes the bytes
ll_common.cdr makes of scene_markers' view (numpy arrays, no rclpy message objects); they are
the bytes of the rclpy message marker_array() makes (whose encoding test_cdr checks against the
typed publication), and rosbags, an independent CDR reader, reads from them what the frame says.
Pure: no ROS process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ll_common import cdr
from ll_viz.core.scene import FLOW, HULL, MODULES, PATH, WRENCH, SceneBuilder, SceneConfig


def _frame(vehicle, k: int, arrows: bool = True, flow: int = 6):
    b = SceneBuilder(vehicle, SceneConfig(path_length=50))
    for j in range(k):
        b.set_pose(10**8 * j + 7, (0.01 * j, -0.2, -1.0), (0.0, 0.0, math.sin(0.1 * j), math.cos(0.1 * j)))
        b.set_reference((0.01 * j, 0.1 * j, -1.1))
    rng = np.random.default_rng(k)
    b.set_pressures(rng.normal(scale=30.0, size=vehicle.n_modules) + b.head, np.arange(vehicle.n_modules) % 5 != 0)
    if arrows:
        b.set_force("estimated", np.array([0.5, -2.0, 0.25]))
        b.set_force("true", np.array([0.4, -2.2, 0.0]))
    if flow:
        b.set_flow(rng.normal(size=(flow, 3)), rng.normal(size=(flow, 2)))
    return b.frame()


@pytest.mark.parametrize("k, arrows, flow", [(1, False, 0), (2, True, 0), (40, True, 6), (3, False, 1)])
def test_the_published_bytes_are_the_messages_and_hold_the_frame(vehicle, k, arrows, flow):
    from rosbags.typesys import Stores, get_typestore

    from ll_viz.markers import marker_array, scene_markers

    f = _frame(vehicle, k, arrows, flow)
    view = scene_markers(f, "odom", 0.02)
    data = cdr.marker_array(view)
    assert data == cdr.marker_array(marker_array(f, "odom", 0.02))  # the view's bytes are the message's
    arr = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, "visualization_msgs/msg/MarkerArray")
    by = {(m.ns, m.id): m for m in arr.markers}
    assert list(by) == [(HULL, 0), (MODULES, 0), (WRENCH, 0), (WRENCH, 1), (PATH, 0), (PATH, 1), (FLOW, 0)]
    for m in arr.markers:
        assert m.header.frame_id == "odom"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(f.stamp_ns, 10**9)
        assert m.texture_resource == m.text == m.mesh_resource == "" and len(m.uv_coordinates) == 0
    ADD, DELETE = 0, 2
    hull = by[(HULL, 0)]
    assert hull.type == 3 and hull.action == ADD  # CYLINDER
    p, q = hull.pose.position, hull.pose.orientation
    assert (p.x, p.y, p.z) == f.hull_position and (q.x, q.y, q.z, q.w) == tuple(f.hull_orientation)
    assert (hull.scale.x, hull.scale.y, hull.scale.z) == f.hull_size
    mods = by[(MODULES, 0)]
    assert mods.type == 7 and (mods.scale.x, mods.scale.y, mods.scale.z) == (0.02, 0.02, 0.02)  # SPHERE_LIST
    np.testing.assert_array_equal([(v.x, v.y, v.z) for v in mods.points], f.module_positions)
    np.testing.assert_array_equal([(c.r, c.g, c.b, c.a) for c in mods.colors], f.module_rgba.astype(np.float32))
    assert {c.r for c in mods.colors} != {1.0}  # coloured by the readings, grey where left out
    shown = {a.name: a for a in f.arrows}
    for mid, name in enumerate(("estimated", "true")):
        a = by[(WRENCH, mid)]
        assert a.type == 0  # ARROW
        if name in shown:
            assert a.action == ADD
            assert [(v.x, v.y, v.z) for v in a.points] == [shown[name].start, shown[name].end]
            assert (a.scale.x, a.scale.y, a.scale.z) == (0.02, 0.04, 0.06)
        else:
            assert a.action == DELETE and len(a.points) == 0
    for mid, pts in enumerate((f.travelled, f.reference)):
        line = by[(PATH, mid)]
        assert line.type == 4 and line.scale.x == 0.01  # LINE_STRIP
        np.testing.assert_array_equal(np.reshape([(v.x, v.y, v.z) for v in line.points], (-1, 3)), pts)
        assert line.action == (ADD if len(pts) >= 2 else DELETE)
    fl = by[(FLOW, 0)]
    assert fl.type == 5 and fl.scale.x == 0.005  # LINE_LIST: a segment per grid point
    got = np.reshape([(v.x, v.y, v.z) for v in fl.points], (-1, 2, 3))
    np.testing.assert_array_equal(got[:, 0], f.flow_start)
    np.testing.assert_array_equal(got[:, 1], f.flow_end)
    assert fl.action == (ADD if flow else DELETE)


def test_an_array_of_the_wrong_shape_is_refused():
    from types import SimpleNamespace

    from ll_viz.markers import _marker

    mk = _marker(SimpleNamespace(sec=0, nanosec=0), "odom", "x", 0, 4)
    mk.points = np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"\(3,\) structs"):
        cdr.marker_array(SimpleNamespace(markers=[mk]))


def test_the_renderer_reads_a_scenes_stamp_from_its_bytes(vehicle):
    """render picks the scenes to draw by the first marker's stamp, read from the CDR bytes without
    decoding the scene: that of rosbags' decoding, -1 for a scene of no marker, None for bytes of
    another encapsulation (then decoded whole)."""
    from types import SimpleNamespace

    from ll_viz.markers import scene_markers
    from ll_viz.render import _first_stamp, decode_scene

    for k in (1, 7):
        f = _frame(vehicle, k)
        data = cdr.marker_array(scene_markers(f, "odom", 0.02))
        st = decode_scene(data).markers[0].header.stamp
        assert _first_stamp(data) == st.sec * 10**9 + st.nanosec == f.stamp_ns
    assert _first_stamp(cdr.marker_array(SimpleNamespace(markers=[]))) == -1
    assert _first_stamp(b"\x00\x00\x00\x00" + bytes(12)) is None  # big-endian CDR
    assert _first_stamp(b"\x00\x01\x00\x00\x01\x00") is None  # cut short
