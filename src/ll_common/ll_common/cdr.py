"""The graph's fixed-layout messages serialised by hand (CDR, little endian, as Fast DDS writes a
typed publication), so a node can publish the bytes (rclpy's `publish(bytes)`): rclpy's own
conversion of a message object costs 15-35 us a publication here against 2-4 us for these
encoders (docs/decisions.md, "Hand-serialised publications"). The bytes equal what rclpy's typed
publication puts on the wire, padding included (test_cdr checks each type, on a loopback, for
random messages); the recorder stores them as received, so a bag is the same either way.

No rclpy import: an encoder reads a message object's fields by name (any object with them), so
this module is a core. The encapsulation is XCDR1 little endian (00 01 00 00); alignment counts
from the byte after it; a string is its length with the NUL, the UTF-8 bytes and a NUL; a sequence
its length, then its elements, each aligned to its own size; padding bytes are zero."""

from __future__ import annotations

import struct
import sys
from typing import Callable

_ENC = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_ZERO = bytes(8)
_D3 = struct.Struct("<3d")
_D4 = struct.Struct("<4d")
_D6 = struct.Struct("<6d")
_U32X2 = struct.Struct("<II")


def _pad(b: bytearray, n: int) -> None:
    """Zeros up to the next multiple of n (counted from after the encapsulation)."""
    k = -(len(b) - 4) % n
    if k:
        b += _ZERO[:k]


def _string(b: bytearray, s: str) -> None:
    _pad(b, 4)
    raw = s.encode()
    b += _U32.pack(len(raw) + 1)
    b += raw
    b += b"\x00"


def _header(h) -> bytearray:
    """A new buffer: the encapsulation and std_msgs/Header (stamp, frame_id)."""
    st = h.stamp
    b = bytearray(_ENC)
    b += _TIME.pack(st.sec, st.nanosec)
    raw = h.frame_id.encode()
    b += _U32.pack(len(raw) + 1)
    b += raw
    b += b"\x00"
    return b


def _f64(b: bytearray, values, n: int | None = None) -> None:
    """float64 values, aligned (a message's numpy array or array.array as its bytes, else packed);
    n: the fixed size of an array (ValueError otherwise), None: a sequence, its length first."""
    if n is None:
        _pad(b, 4)
        b += _U32.pack(len(values))
        if not len(values):
            return
    elif len(values) != n:
        raise ValueError(f"{len(values)} values for a float64[{n}]")
    _pad(b, 8)
    try:
        view = memoryview(values)
    except TypeError:
        view = None
    if view is not None and view.format == "d" and view.c_contiguous and _LITTLE:
        b += view.cast("B")
    else:
        b += struct.pack(f"<{len(values)}d", *values)


_LITTLE = sys.byteorder == "little"
_BLOCKS: dict = {}  # encoded blocks of 4-aligned parts by content (a string sequence, point fields)


def _block(key, make: Callable[[], bytes]) -> bytes:
    """A part that starts 4-aligned and holds nothing wider than 4 bytes encodes the same at any
    4-aligned place: made once per content."""
    out = _BLOCKS.get(key)
    if out is None:
        if len(_BLOCKS) >= 256:
            _BLOCKS.clear()
        out = _BLOCKS[key] = make()
    return out


def _strings(names: tuple) -> bytes:
    b = bytearray(_ENC)
    b += _U32.pack(len(names))
    for s in names:
        _string(b, s)
    return bytes(b[4:])


def _fields(fields: tuple) -> bytes:
    b = bytearray(_ENC)
    b += _U32.pack(len(fields))
    for name, offset, datatype, count in fields:
        _string(b, name)
        _pad(b, 4)
        b += _U32.pack(offset)
        b += bytes((datatype,))
        _pad(b, 4)
        b += _U32.pack(count)
    return bytes(b[4:])


def clock(m) -> bytes:
    """rosgraph_msgs/Clock."""
    c = m.clock
    return _ENC + _TIME.pack(c.sec, c.nanosec)


def wrench_stamped(m) -> bytes:
    """geometry_msgs/WrenchStamped."""
    b = _header(m.header)
    _pad(b, 8)
    f, t = m.wrench.force, m.wrench.torque
    b += _D6.pack(f.x, f.y, f.z, t.x, t.y, t.z)
    return bytes(b)


def accel_with_covariance_stamped(m) -> bytes:
    """geometry_msgs/AccelWithCovarianceStamped."""
    b = _header(m.header)
    _pad(b, 8)
    a = m.accel
    lin, ang = a.accel.linear, a.accel.angular
    b += _D6.pack(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
    _f64(b, a.covariance, 36)
    return bytes(b)


def odometry(m) -> bytes:
    """nav_msgs/Odometry."""
    b = _header(m.header)
    _string(b, m.child_frame_id)
    _pad(b, 8)
    pose, twist = m.pose, m.twist
    p, q = pose.pose.position, pose.pose.orientation
    b += _D3.pack(p.x, p.y, p.z)
    b += _D4.pack(q.x, q.y, q.z, q.w)
    _f64(b, pose.covariance, 36)
    lin, ang = twist.twist.linear, twist.twist.angular
    b += _D6.pack(lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
    _f64(b, twist.covariance, 36)
    return bytes(b)


def imu(m) -> bytes:
    """sensor_msgs/Imu."""
    b = _header(m.header)
    _pad(b, 8)
    q, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
    b += _D4.pack(q.x, q.y, q.z, q.w)
    _f64(b, m.orientation_covariance, 9)
    b += _D3.pack(w.x, w.y, w.z)
    _f64(b, m.angular_velocity_covariance, 9)
    b += _D3.pack(a.x, a.y, a.z)
    _f64(b, m.linear_acceleration_covariance, 9)
    return bytes(b)


def joint_state(m) -> bytes:
    """sensor_msgs/JointState."""
    b = _header(m.header)
    _pad(b, 4)
    names = tuple(m.name)
    b += _block(names, lambda: _strings(names))
    _f64(b, m.position)
    _f64(b, m.velocity)
    _f64(b, m.effort)
    return bytes(b)


def point_cloud2(m) -> bytes:
    """sensor_msgs/PointCloud2."""
    b = _header(m.header)
    _pad(b, 4)
    b += _U32X2.pack(m.height, m.width)
    fields = tuple((f.name, f.offset, f.datatype, f.count) for f in m.fields)
    b += _block(("fields", fields), lambda: _fields(fields))
    b += b"\x01" if m.is_bigendian else b"\x00"
    _pad(b, 4)
    b += _U32X2.pack(m.point_step, m.row_step)
    data = m.data
    b += _U32.pack(len(data))
    b += data
    b += b"\x01" if m.is_dense else b"\x00"
    return bytes(b)


ENCODERS: dict[str, Callable] = {
    "rosgraph_msgs/msg/Clock": clock,
    "geometry_msgs/msg/WrenchStamped": wrench_stamped,
    "geometry_msgs/msg/AccelWithCovarianceStamped": accel_with_covariance_stamped,
    "nav_msgs/msg/Odometry": odometry,
    "sensor_msgs/msg/Imu": imu,
    "sensor_msgs/msg/JointState": joint_state,
    "sensor_msgs/msg/PointCloud2": point_cloud2,
}
