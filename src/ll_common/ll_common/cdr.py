"""The graph's fixed-layout messages, and live_view's scene (a MarkerArray, encoded only),
serialised and read by hand (CDR, little endian, as Fast DDS writes a typed publication), so a
node can publish bytes (rclpy's `publish(bytes)`) and take them (`raw=True`): rclpy's own conversion of a message object costs 15-35 us a publication and 16-59
us a take here, against 2-14 us for these encoders and decoders (docs/decisions.md,
"Hand-serialised messages"). The bytes equal what rclpy's typed publication puts on the wire,
padding included, and a decoded message holds every field the typed take gives, with the same
values (test_cdr checks each type, on a loopback, for random messages); the recorder stores what it
receives, so a bag is the same either way.

A decoder returns a view: nested `SimpleNamespace`s with the message's field names (the stamp a
builtin_interfaces Time, fixed float64 arrays read-only numpy arrays, sequences tuples, a
PointCloud2's fields a tuple of immutable PointField NamedTuples, shared by the messages whose field
lists have the same bytes), which the
nodes read as they read a message; it raises ValueError (or struct.error) on bytes it cannot read
as the type, and NotLittleEndian on another encapsulation than XCDR1 little endian (ll_common.
endpoints then takes rclpy's deserialisation). No rclpy import: an encoder reads a message object's
fields by name (any object with them). The encapsulation is XCDR1 little endian (00 01 00 00);
alignment counts from the byte after it; a string is its length with the NUL, the UTF-8 bytes and a
NUL; a sequence its length, then its elements, each aligned to its own size; padding bytes are zero."""

from __future__ import annotations

import struct
import sys
from types import SimpleNamespace as _V
from typing import Callable, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time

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
    _string(b, h.frame_id)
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


_KNOWN_FIELDS: dict = {}  # id -> (field list, its block): immutable lists encoded before, kept alive here


def _field_block(fields) -> bytes:
    """A PointCloud2's encoded field list. A tuple of immutable fields (a decoded PointField tuple,
    cloud.VIEW_FIELDS) encoded before is known by identity (the dict holds it, so its id is not
    reused); any other list is read field by field."""
    hit = _KNOWN_FIELDS.get(id(fields))
    if hit is not None and hit[0] is fields:
        return hit[1]
    key = tuple((f.name, f.offset, f.datatype, f.count) for f in fields)
    block = _block(("fields", key), lambda: _fields(key))
    if type(fields) is tuple and all(isinstance(f, tuple) for f in fields) and _plain(key):
        if len(_KNOWN_FIELDS) >= 64:
            _KNOWN_FIELDS.clear()
        _KNOWN_FIELDS[id(fields)] = (fields, block)
    return block


def _plain(key: tuple) -> bool:
    """Whether a field list's values are plain str and int (immutable: no object that equals one)."""
    return all(
        type(name) is str and type(offset) is int and type(datatype) is int and type(count) is int
        for name, offset, datatype, count in key
    )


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
    b += _field_block(m.fields)
    b += b"\x01" if m.is_bigendian else b"\x00"
    _pad(b, 4)
    b += _U32X2.pack(m.point_step, m.row_step)
    data = m.data
    b += _U32.pack(len(data))
    b += data
    b += b"\x01" if m.is_dense else b"\x00"
    return bytes(b)


_I32X3 = struct.Struct("<iii")
_D10 = struct.Struct("<10d")
_F4 = struct.Struct("<4f")
_F2 = struct.Struct("<2f")  # visualization_msgs/UVCoordinate


def _u8s(b: bytearray, data) -> None:
    """A uint8 sequence: its length, then its bytes (bytes, array.array('B') or a list of ints)."""
    _pad(b, 4)
    raw = bytes(data)
    b += _U32.pack(len(raw))
    b += raw


def _items(b: bytearray, items, align: int, fmt: struct.Struct, fields: str, dtype) -> None:
    """A sequence of fixed-size structs: (k, len(fields)) numpy array of `dtype` (a view's) as its
    bytes, or objects with those fields (a message's) packed one by one."""
    _pad(b, 4)
    b += _U32.pack(len(items))
    if not len(items):
        return
    _pad(b, align)
    if isinstance(items, np.ndarray):
        a = np.ascontiguousarray(items, dtype=dtype)
        if a.ndim != 2 or a.shape[1] != len(fields):
            raise ValueError(f"a sequence of ({len(fields)},) structs, got an array of shape {items.shape}")
        b += a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
    else:
        for it in items:
            b += fmt.pack(*(getattr(it, f) for f in fields))


def marker(b: bytearray, m) -> None:
    """One visualization_msgs/Marker into b (Jazzy's fields, in order). points and colors may be
    (k, 3) float64 and (k, 4) float32 arrays (ll_viz.markers' view) or sequences of messages."""
    h = m.header
    _pad(b, 4)
    b += _TIME.pack(h.stamp.sec, h.stamp.nanosec)
    _string(b, h.frame_id)
    _string(b, m.ns)
    _pad(b, 4)
    b += _I32X3.pack(m.id, m.type, m.action)
    _pad(b, 8)
    p, q, s = m.pose.position, m.pose.orientation, m.scale
    b += _D10.pack(p.x, p.y, p.z, q.x, q.y, q.z, q.w, s.x, s.y, s.z)
    c = m.color
    b += _F4.pack(c.r, c.g, c.b, c.a)
    b += _TIME.pack(m.lifetime.sec, m.lifetime.nanosec)
    b += b"\x01" if m.frame_locked else b"\x00"
    _items(b, m.points, 8, _D3, "xyz", np.float64)
    _items(b, m.colors, 4, _F4, "rgba", np.float32)
    _string(b, m.texture_resource)
    t = m.texture
    _pad(b, 4)
    b += _TIME.pack(t.header.stamp.sec, t.header.stamp.nanosec)
    _string(b, t.header.frame_id)
    _string(b, t.format)
    _u8s(b, t.data)
    _items(b, m.uv_coordinates, 4, _F2, "uv", np.float32)
    _string(b, m.text)
    _string(b, m.mesh_resource)
    _string(b, m.mesh_file.filename)
    _u8s(b, m.mesh_file.data)
    b += b"\x01" if m.mesh_use_embedded_materials else b"\x00"


def marker_array(m) -> bytes:
    """visualization_msgs/MarkerArray (live_view's scene: a few markers of hundreds of points,
    which rclpy's conversion of Point objects made the viewer's largest cost)."""
    b = bytearray(_ENC)
    b += _U32.pack(len(m.markers))
    for mk in m.markers:
        marker(b, mk)
    return bytes(b)


ENCODERS: dict[str, Callable] = {
    "rosgraph_msgs/msg/Clock": clock,
    "geometry_msgs/msg/WrenchStamped": wrench_stamped,
    "geometry_msgs/msg/AccelWithCovarianceStamped": accel_with_covariance_stamped,
    "nav_msgs/msg/Odometry": odometry,
    "sensor_msgs/msg/Imu": imu,
    "sensor_msgs/msg/JointState": joint_state,
    "sensor_msgs/msg/PointCloud2": point_cloud2,
    "visualization_msgs/msg/MarkerArray": marker_array,
}


# --- decoders ---------------------------------------------------------------------------------


class NotLittleEndian(ValueError):
    """Another encapsulation than XCDR1 little endian (a big-endian or XCDR2 writer)."""


_D85 = struct.Struct("<85d")  # Odometry: position 3, orientation 4, covariance 36, twist 6, covariance 36
_D37 = struct.Struct("<4d9d3d9d3d9d")  # Imu
_U32X3 = struct.Struct("<III")
_U32B = struct.Struct("<IB")


def _at(i: int, n: int) -> int:
    """Offset i moved up to a multiple of n (counted from after the encapsulation)."""
    return i + (-(i - 4) % n)


def _read_string(b: bytes, i: int) -> tuple[str, int]:
    i = _at(i, 4)
    (n,) = _U32.unpack_from(b, i)
    i += 4
    if n == 0:  # a writer that leaves out the NUL of an empty string
        return "", i
    if i + n > len(b) or b[i + n - 1] != 0:
        raise ValueError(f"a string of {n} bytes at {i} overruns the {len(b)}-byte message or lacks its NUL")
    return b[i : i + n - 1].decode(), i + n


def _read_header(b: bytes) -> tuple[_V, int]:
    if b[:2] != b"\x00\x01":
        raise NotLittleEndian(f"encapsulation {bytes(b[:4]).hex()}")
    sec, nanosec = _TIME.unpack_from(b, 4)
    frame_id, i = _read_string(b, 12)
    return _V(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame_id), i


def _array(b: bytes, i: int, n: int) -> np.ndarray:
    """A fixed float64[n] at i (aligned), read-only."""
    return np.frombuffer(b, "<f8", n, i)


def _read_f64s(b: bytes, i: int) -> tuple[tuple, int]:
    i = _at(i, 4)
    (n,) = _U32.unpack_from(b, i)
    i += 4
    if not n:
        return (), i
    i = _at(i, 8)
    if i + 8 * n > len(b):
        raise ValueError(f"a float64 sequence of {n} at {i} overruns the {len(b)}-byte message")
    return struct.unpack_from(f"<{n}d", b, i), i + 8 * n


def _end(b: bytes, i: int, what: str) -> None:
    if i > len(b):
        raise ValueError(f"{what}: {len(b)} bytes, {i} needed")


def wrench_stamped_from(b: bytes) -> _V:
    """geometry_msgs/WrenchStamped."""
    h, i = _read_header(b)
    fx, fy, fz, mx, my, mz = _D6.unpack_from(b, _at(i, 8))
    return _V(header=h, wrench=_V(force=_V(x=fx, y=fy, z=fz), torque=_V(x=mx, y=my, z=mz)))


def odometry_from(b: bytes) -> _V:
    """nav_msgs/Odometry."""
    h, i = _read_header(b)
    child, i = _read_string(b, i)
    i = _at(i, 8)
    v = _D85.unpack_from(b, i)
    pose = _V(
        pose=_V(position=_V(x=v[0], y=v[1], z=v[2]), orientation=_V(x=v[3], y=v[4], z=v[5], w=v[6])),
        covariance=_array(b, i + 56, 36),
    )
    twist = _V(
        twist=_V(linear=_V(x=v[43], y=v[44], z=v[45]), angular=_V(x=v[46], y=v[47], z=v[48])),
        covariance=_array(b, i + 392, 36),
    )
    return _V(header=h, child_frame_id=child, pose=pose, twist=twist)


def imu_from(b: bytes) -> _V:
    """sensor_msgs/Imu."""
    h, i = _read_header(b)
    i = _at(i, 8)
    v = _D37.unpack_from(b, i)
    return _V(
        header=h,
        orientation=_V(x=v[0], y=v[1], z=v[2], w=v[3]),
        orientation_covariance=_array(b, i + 32, 9),
        angular_velocity=_V(x=v[13], y=v[14], z=v[15]),
        angular_velocity_covariance=_array(b, i + 128, 9),
        linear_acceleration=_V(x=v[25], y=v[26], z=v[27]),
        linear_acceleration_covariance=_array(b, i + 224, 9),
    )


def joint_state_from(b: bytes) -> _V:
    """sensor_msgs/JointState."""
    h, i = _read_header(b)
    i = _at(i, 4)
    (n,) = _U32.unpack_from(b, i)
    i += 4
    _end(b, i + 4 * n, "JointState names")  # each name takes at least its length
    names = []
    for _ in range(n):
        s, i = _read_string(b, i)
        names.append(s)
    position, i = _read_f64s(b, i)
    velocity, i = _read_f64s(b, i)
    effort, i = _read_f64s(b, i)
    return _V(header=h, name=tuple(names), position=position, velocity=velocity, effort=effort)


class PointField(NamedTuple):
    """A decoded sensor_msgs/PointField. Immutable, so the messages whose field lists have the same
    bytes share one decoded tuple of them (_point_fields_from), and an encoder or a reader that has
    seen that tuple knows it by identity (point_cloud2, cloud.ModuleMatcher.read)."""

    name: str
    offset: int
    datatype: int
    count: int


_FIELD_LISTS: list = []  # (bytes, decoded tuple) of the field lists decoded last, newest last
_MAX_FIELD_LISTS = 4  # a process reads a few layouts (the pressure cloud, the flow samples)


def _point_fields_from(b: bytes, i: int) -> tuple[tuple[PointField, ...], int]:
    """A PointCloud2's field list (its count, then the fields) from the 4-aligned offset i, and the
    offset after it. A list whose bytes equal one decoded lately is that one's tuple: a 4-aligned
    part of nothing wider than 4 bytes reads the same wherever it lies (_block)."""
    for block, fields in _FIELD_LISTS:
        end = i + len(block)
        if b[i:end] == block:
            return fields, end
    start = i
    (n,) = _U32.unpack_from(b, i)
    i += 4
    _end(b, i + 12 * n, "PointCloud2 fields")  # each field takes at least 12 bytes
    out = []
    for _ in range(n):
        name, i = _read_string(b, i)
        i = _at(i, 4)
        offset, datatype = _U32B.unpack_from(b, i)
        i = _at(i + 5, 4)
        (count,) = _U32.unpack_from(b, i)
        i += 4
        out.append(PointField(name, offset, datatype, count))
    fields = tuple(out)
    if len(_FIELD_LISTS) >= _MAX_FIELD_LISTS:
        del _FIELD_LISTS[0]
    _FIELD_LISTS.append((bytes(b[start:i]), fields))
    return fields, i


def point_cloud2_from(b: bytes) -> _V:
    """sensor_msgs/PointCloud2."""
    h, i = _read_header(b)
    i = _at(i, 4)
    height, width = _U32X2.unpack_from(b, i)
    fields, i = _point_fields_from(b, i + 8)
    _end(b, i + 1, "PointCloud2 is_bigendian")
    is_bigendian = b[i] != 0
    i = _at(i + 1, 4)
    point_step, row_step, n = _U32X3.unpack_from(b, i)
    i += 12
    _end(b, i + n + 1, "PointCloud2 data")
    return _V(
        header=h,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=is_bigendian,
        point_step=point_step,
        row_step=row_step,
        data=b[i : i + n],
        is_dense=b[i + n] != 0,
    )


DECODERS: dict[str, Callable] = {
    "geometry_msgs/msg/WrenchStamped": wrench_stamped_from,
    "nav_msgs/msg/Odometry": odometry_from,
    "sensor_msgs/msg/Imu": imu_from,
    "sensor_msgs/msg/JointState": joint_state_from,
    "sensor_msgs/msg/PointCloud2": point_cloud2_from,
}
