"""A scene frame (ll_viz.core.scene) as visualization_msgs/MarkerArray, every marker in odom, and
its transforms as Foxglove's FrameTransforms in JSON (the Foxglove schema that needs no ROS
package: tf2_msgs is not installable here, docs/viewing.md)."""

from __future__ import annotations

import json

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


def _color(rgba) -> ColorRGBA:
    r, g, b, a = (float(v) for v in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _point(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def marker_array(frame: Frame, odom_frame: str, module_diameter: float) -> MarkerArray:
    stamp = ns_stamp(frame.stamp_ns)
    out = []

    def marker(ns: str, mid: int, kind: int) -> Marker:
        m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD, lifetime=Duration(), frame_locked=False)
        m.header.stamp, m.header.frame_id = stamp, odom_frame
        m.pose.orientation.w = 1.0
        return m

    hull = marker(HULL, 0, Marker.CYLINDER)
    hull.pose.position = _point(frame.hull_position)
    q = frame.hull_orientation
    hull.pose.orientation.x, hull.pose.orientation.y, hull.pose.orientation.z, hull.pose.orientation.w = q
    hull.scale.x, hull.scale.y, hull.scale.z = frame.hull_size
    hull.color = _color(HULL_RGBA)
    out.append(hull)

    mods = marker(MODULES, 0, Marker.SPHERE_LIST)
    mods.scale.x = mods.scale.y = mods.scale.z = module_diameter
    mods.points = [_point(p) for p in frame.module_positions]
    mods.colors = [_color(c) for c in frame.module_rgba]
    mods.color = _color((1.0, 1.0, 1.0, 1.0))
    out.append(mods)

    shown = {a.name: a for a in frame.arrows}
    for mid, name in enumerate(("estimated", "true")):
        a = marker(WRENCH, mid, Marker.ARROW)
        if name in shown:
            arrow = shown[name]
            a.points = [_point(arrow.start), _point(arrow.end)]
            a.scale.x, a.scale.y, a.scale.z = 0.02, 0.04, 0.06  # shaft and head diameter, head length [m]
            a.color = _color(arrow.rgba)
        else:
            a.action = Marker.DELETE
        out.append(a)

    for mid, (pts, rgba) in enumerate(((frame.travelled, TRAVELLED_RGBA), (frame.reference, REFERENCE_RGBA))):
        line = marker(PATH, mid, Marker.LINE_STRIP)
        line.scale.x = 0.01
        line.points = [_point(p) for p in pts]
        line.color = _color(rgba)
        if len(line.points) < 2:
            line.action = Marker.DELETE
        out.append(line)
    flow = marker(FLOW, 0, Marker.LINE_LIST)  # one segment per grid point: from it, along the water's velocity
    flow.scale.x = 0.005
    flow.color = _color(FLOW_RGBA)
    flow.points = [_point(p) for pair in zip(frame.flow_start, frame.flow_end) for p in pair]
    if not flow.points:
        flow.action = Marker.DELETE
    out.append(flow)
    return MarkerArray(markers=out)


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
