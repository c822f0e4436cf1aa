"""A scene frame (ll_viz.core.scene) as visualization_msgs/MarkerArray, every marker in odom, and
its transforms as Foxglove's FrameTransforms in JSON (the Foxglove schema that needs no ROS
package: tf2_msgs is not installable here, docs/viewing.md)."""

from __future__ import annotations

import json
from types import SimpleNamespace as _V

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ll_common.time_checks import ns_stamp
from ll_viz.core.scene import (
    FLOW,
    FLOW_RGBA,
    HULL,
    HULL_RGBA,
    MODULES,
    PATH,
    REFERENCE_RGBA,
    TRAVELLED_RGBA,
    WRENCH,
    Frame,
    Transform,
)

_NONE3 = np.zeros((0, 3))
_NONE4 = np.zeros((0, 4), np.float32)


def _marker(stamp, odom_frame: str, ns: str, mid: int, kind: int) -> _V:
    """A Marker's fields as a view (ll_common.cdr encodes it; _message makes the rclpy message):
    points and colors (k, 3) float64 and (k, 4) float32 arrays, the other fields Marker's defaults."""
    return _V(
        header=_V(stamp=stamp, frame_id=odom_frame),
        ns=ns,
        id=mid,
        type=kind,
        action=Marker.ADD,
        pose=_V(position=_V(x=0.0, y=0.0, z=0.0), orientation=_V(x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=_V(x=0.0, y=0.0, z=0.0),
        color=_V(r=0.0, g=0.0, b=0.0, a=0.0),
        lifetime=_V(sec=0, nanosec=0),
        frame_locked=False,
        points=_NONE3,
        colors=_NONE4,
        texture_resource="",
        texture=_V(header=_V(stamp=_V(sec=0, nanosec=0), frame_id=""), format="", data=b""),
        uv_coordinates=np.zeros((0, 2), np.float32),
        text="",
        mesh_resource="",
        mesh_file=_V(filename="", data=b""),
        mesh_use_embedded_materials=False,
    )


def _rgba(rgba) -> _V:
    r, g, b, a = (float(v) for v in rgba)
    return _V(r=r, g=g, b=b, a=a)


def _points(p) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(p, dtype=float).reshape(-1, 3))


def scene_markers(frame: Frame, odom_frame: str, module_diameter: float) -> _V:
    """The scene as a MarkerArray view (`markers`, each marker's fields by name; its points and
    colours arrays): what live_view publishes, as bytes (ll_common.cdr.marker_array), and what
    marker_array() makes the rclpy message of. Every marker in odom."""
    stamp = ns_stamp(frame.stamp_ns)
    out = []

    def marker(ns: str, mid: int, kind: int) -> _V:
        return _marker(stamp, odom_frame, ns, mid, kind)

    hull = marker(HULL, 0, Marker.CYLINDER)
    x, y, z = (float(v) for v in frame.hull_position)
    qx, qy, qz, qw = (float(v) for v in frame.hull_orientation)
    hull.pose = _V(position=_V(x=x, y=y, z=z), orientation=_V(x=qx, y=qy, z=qz, w=qw))
    sx, sy, sz = (float(v) for v in frame.hull_size)
    hull.scale = _V(x=sx, y=sy, z=sz)
    hull.color = _rgba(HULL_RGBA)
    out.append(hull)

    mods = marker(MODULES, 0, Marker.SPHERE_LIST)
    d = float(module_diameter)
    mods.scale = _V(x=d, y=d, z=d)
    mods.points = _points(frame.module_positions)
    mods.colors = np.ascontiguousarray(np.asarray(frame.module_rgba, dtype=float).reshape(-1, 4), dtype=np.float32)
    mods.color = _rgba((1.0, 1.0, 1.0, 1.0))
    out.append(mods)

    shown = {a.name: a for a in frame.arrows}
    for mid, name in enumerate(("estimated", "true")):
        a = marker(WRENCH, mid, Marker.ARROW)
        if name in shown:
            arrow = shown[name]
            a.points = _points([arrow.start, arrow.end])
            a.scale = _V(x=0.02, y=0.04, z=0.06)  # shaft and head diameter, head length [m]
            a.color = _rgba(arrow.rgba)
        else:
            a.action = Marker.DELETE
        out.append(a)

    for mid, (pts, rgba) in enumerate(((frame.travelled, TRAVELLED_RGBA), (frame.reference, REFERENCE_RGBA))):
        line = marker(PATH, mid, Marker.LINE_STRIP)
        line.scale = _V(x=0.01, y=0.0, z=0.0)
        line.points = _points(pts)
        line.color = _rgba(rgba)
        if len(line.points) < 2:
            line.action = Marker.DELETE
        out.append(line)
    flow = marker(FLOW, 0, Marker.LINE_LIST)  # one segment per grid point: from it, along the water's velocity
    flow.scale = _V(x=0.005, y=0.0, z=0.0)
    flow.color = _rgba(FLOW_RGBA)
    start, end = _points(frame.flow_start), _points(frame.flow_end)
    flow.points = np.stack([start, end], axis=1).reshape(-1, 3) if len(start) else _NONE3
    if not len(flow.points):
        flow.action = Marker.DELETE
    out.append(flow)
    return _V(markers=out)


def _message(v: _V) -> Marker:
    m = Marker(ns=v.ns, id=v.id, type=v.type, action=v.action, lifetime=Duration(), frame_locked=v.frame_locked)
    m.header.stamp, m.header.frame_id = v.header.stamp, v.header.frame_id
    p, q = v.pose.position, v.pose.orientation
    m.pose.position = Point(x=p.x, y=p.y, z=p.z)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = q.x, q.y, q.z, q.w
    m.scale.x, m.scale.y, m.scale.z = v.scale.x, v.scale.y, v.scale.z
    m.color = ColorRGBA(r=v.color.r, g=v.color.g, b=v.color.b, a=v.color.a)
    m.points = [Point(x=x, y=y, z=z) for x, y, z in v.points.tolist()]
    m.colors = [ColorRGBA(r=r, g=g, b=b, a=a) for r, g, b, a in v.colors.tolist()]
    return m


def marker_array(frame: Frame, odom_frame: str, module_diameter: float) -> MarkerArray:
    """scene_markers' view as the rclpy message (a typed publisher, rviz-side tools, the tests)."""
    return MarkerArray(markers=[_message(v) for v in scene_markers(frame, odom_frame, module_diameter).markers])


# Foxglove's FrameTransforms schema, written out as JSON Schema (docs.foxglove.dev: "FrameTransforms").
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
FRAME_TRANSFORMS_SCHEMA = json.dumps(
    {
        "title": "foxglove.FrameTransforms",
        "type": "object",
        "properties": {
            "transforms": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": {
                            "type": "object",
                            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                        },
                        "parent_frame_id": {"type": "string"},
                        "child_frame_id": {"type": "string"},
                        "translation": _VEC,
                        "rotation": _QUAT,
                    },
                },
            }
        },
    }
).encode()


def frame_transforms_json(transforms: list[Transform], stamp_ns: int) -> str:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return json.dumps(
        {
            "transforms": [
                {
                    "timestamp": {"sec": sec, "nsec": nsec},
                    "parent_frame_id": t.parent,
                    "child_frame_id": t.child,
                    "translation": dict(zip("xyz", t.translation)),
                    "rotation": dict(zip("xyzw", t.rotation)),
                }
                for t in transforms
            ]
        }
    )
