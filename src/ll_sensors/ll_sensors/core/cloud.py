"""The layout of `lateral_line/pressure` (sensor_msgs/PointCloud2): one point per module.

Fields (DESIGN.md): x, y, z (port position in base_link, m), differential_pressure (Pa, float64),
variance (Pa^2), module_id (uint16), plus status (uint8: 0 ok, 1 saturated, 2 invalid) so a
hardware driver can flag a module it knows is bad. No ROS: the nodes copy these bytes into and out
of the message, and a cloud from any producer is read by field name, offset and type. The
per-module checks of match_modules are one compiled kernel (_match_rows, numba), which the fusion
runs on every sample (ModuleMatcher loads it when built); ModuleMatcher.read runs it on a cloud of
the documented layout where its bytes lie.
"""

from __future__ import annotations

import math
import sys
from functools import lru_cache
from types import SimpleNamespace
from typing import NamedTuple, Sequence

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_NUMPY = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4", FLOAT32: "f4", FLOAT64: "f8"}

FIELDS: tuple[tuple[str, int, int], ...] = (  # (name, offset, datatype), count 1 each
    ("x", 0, FLOAT64),
    ("y", 8, FLOAT64),
    ("z", 16, FLOAT64),
    ("differential_pressure", 24, FLOAT64),
    ("variance", 32, FLOAT64),
    ("module_id", 40, UINT16),
    ("status", 42, UINT8),
)
POINT_STEP = 48
DTYPE = np.dtype(
    {
        "names": [f[0] for f in FIELDS],
        "formats": [_NUMPY[f[2]] for f in FIELDS],
        "offsets": [f[1] for f in FIELDS],
        "itemsize": POINT_STEP,
    }
)
REQUIRED = ("x", "y", "z", "differential_pressure", "module_id")


class CloudError(ValueError):
    """A pressure cloud that cannot be read: the message says what is wrong."""


class PressureCloud(NamedTuple):
    positions: np.ndarray  # (n, 3) m
    differential_pressure: np.ndarray  # (n,) Pa
    variance: np.ndarray  # (n,) Pa^2 (NaN where the producer gave none)
    module_id: np.ndarray  # (n,) uint16
    status: np.ndarray  # (n,) uint8


def pack(
    positions: np.ndarray,
    differential_pressure: np.ndarray,
    variance: np.ndarray,
    module_id: np.ndarray,
    status: np.ndarray | None = None,
) -> bytes:
    n = len(differential_pressure)
    arr = np.zeros(n, dtype=DTYPE)
    pos = np.asarray(positions, dtype=float).reshape(n, 3)
    arr["x"], arr["y"], arr["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
    arr["differential_pressure"] = differential_pressure
    arr["variance"] = variance
    arr["module_id"] = module_id
    arr["status"] = 0 if status is None else status
    return arr.tobytes()


class Packer:
    """pack() for a stream whose positions, variances and module ids stay as given: each cloud
    writes only its readings and status into the kept points (the same bytes as pack())."""

    def __init__(self, positions: np.ndarray, variance: np.ndarray, module_id: np.ndarray) -> None:
        n = len(module_id)
        self._arr = np.frombuffer(pack(positions, np.zeros(n), variance, module_id), dtype=DTYPE).copy()

    def __call__(self, differential_pressure: np.ndarray, status: np.ndarray | None = None) -> bytes:
        arr = self._arr
        arr["differential_pressure"] = differential_pressure
        arr["status"] = 0 if status is None else status
        return arr.tobytes()


@lru_cache(maxsize=16)
def _layout(fields: tuple, point_step: int, is_bigendian: bool) -> tuple[np.dtype, dict]:
    """The numpy dtype of a point and {name: (offset, datatype)}, or CloudError naming what is
    wrong with the field list; checked once per layout (a stream's clouds all share one)."""
    by_name = {}
    spans = []  # (start, end, name): no two fields may share a byte
    for name, offset, datatype, count in fields:
        if name in by_name:
            raise CloudError(f"pressure cloud: field '{name}' declared twice")
        if datatype not in _NUMPY:
            raise CloudError(f"pressure cloud: field '{name}' has unknown datatype {datatype}")
        if count != 1:
            raise CloudError(f"pressure cloud: field '{name}' has count {count}, expected 1")
        size = np.dtype(_NUMPY[datatype]).itemsize
        if offset < 0 or offset + size > point_step:
            raise CloudError(f"pressure cloud: field '{name}' at offset {offset} does not fit point_step {point_step}")
        for start, end, other in spans:
            if offset < end and start < offset + size:
                raise CloudError(
                    f"pressure cloud: fields '{other}' and '{name}' overlap (bytes {offset}..{offset + size})"
                )
        spans.append((offset, offset + size, name))
        by_name[name] = (offset, datatype)
    missing = [f for f in REQUIRED if f not in by_name]
    if missing:
        raise CloudError(f"pressure cloud: missing field(s) {missing}")
    for name in ("x", "y", "z", "differential_pressure", "variance"):
        if name in by_name and by_name[name][1] not in (FLOAT32, FLOAT64):
            raise CloudError(f"pressure cloud: field '{name}' must be float32 or float64")
    if by_name["module_id"][1] not in (UINT8, UINT16, UINT32, INT32):
        raise CloudError("pressure cloud: field 'module_id' must be an unsigned integer")
    if "status" in by_name and by_name["status"][1] not in (INT8, UINT8, INT16, UINT16, INT32, UINT32):
        raise CloudError("pressure cloud: field 'status' must be an integer")
    end = ">" if is_bigendian else "<"
    dt = np.dtype(
        {
            "names": list(by_name),
            "formats": [end + _NUMPY[d] for _, d in by_name.values()],
            "offsets": [o for o, _ in by_name.values()],
            "itemsize": point_step,
        }
    )
    return dt, by_name


def unpack(
    fields: Sequence[tuple[str, int, int, int]],
    point_step: int,
    width: int,
    height: int,
    is_bigendian: bool,
    data: bytes | bytearray | memoryview,
) -> PressureCloud:
    """Read a cloud given its PointField list as (name, offset, datatype, count) tuples."""
    n = int(width) * int(height)
    dt, by_name = _layout(tuple(tuple(f) for f in fields), int(point_step), bool(is_bigendian))
    if len(data) != n * point_step:
        raise CloudError(f"pressure cloud: {len(data)} data bytes for {n} points of {point_step} bytes")
    arr = np.frombuffer(bytes(data), dtype=dt, count=n)
    col = lambda name: arr[name].astype(float) if name in by_name else np.full(n, np.nan)
    pos = np.column_stack([col("x"), col("y"), col("z")])
    # an integer wider than its documented type must hold a value of that type, not be wrapped into one
    for name, hi, documented in (("module_id", 65535, UINT16), ("status", 255, UINT8)):
        if name in by_name and by_name[name][1] != documented:
            values = arr[name].astype(np.int64)
            bad = (values < 0) | (values > hi)
            if bad.any():
                raise CloudError(f"pressure cloud: {name} {int(values[bad][0])} is out of range 0..{hi}")
    status = arr["status"].astype(np.uint8) if "status" in by_name else np.zeros(n, np.uint8)
    return PressureCloud(pos, col("differential_pressure"), col("variance"), arr["module_id"].astype(np.uint16), status)


def unpack_msg(msg) -> PressureCloud:
    """unpack() for a sensor_msgs/PointCloud2 object of any library (rclpy's, rosbags') by its fields."""
    return unpack(
        [(f.name, f.offset, f.datatype, f.count) for f in msg.fields],
        msg.point_step,
        msg.width,
        msg.height,
        msg.is_bigendian,
        msg.data,
    )


# Why a module's reading is left out (match_modules(..., with_faults=True)); 0: it is used.
FAULTS = {
    1: "saturated",
    2: "invalid",
    3: "unknown_status",
    4: "non_finite",
    5: "beyond_full_scale",
    6: "bad_position",
    7: "bad_variance",
}


@numba.njit(cache=True)
def _match_rows(positions, dp, var, status, order, ports, tolerance, full_scale, readings, variance, fault):
    """match_modules' per-module part: point k is the vehicle's module order[k]. Into the vehicle's
    order: its reading, its variance and its FAULTS code (the first reason that applies, in the
    order of the tests below: the most specific last, so that it wins; full_scale NaN: not
    checked; a NaN variance is one not given, valid). Returns the first point whose finite port
    position is more than `tolerance` from the vehicle's on any axis, or -1 (every point read)."""
    for k in range(order.shape[0]):
        j = order[k]
        x, y, z = positions[k, 0], positions[k, 1], positions[k, 2]
        finite = math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
        if finite and max(abs(x - ports[j, 0]), abs(y - ports[j, 1]), abs(z - ports[j, 2])) > tolerance:
            return k
        r, v, s = dp[k], var[k], status[k]
        readings[j], variance[j] = r, v
        f = 0
        if math.isinf(v) or v <= 0.0:
            f = 7  # bad_variance
        if not finite:
            f = 6  # bad_position
        if abs(r) >= full_scale:
            f = 5  # beyond_full_scale
        if not math.isfinite(r):
            f = 4  # non_finite
        if s > 2:
            f = 3  # unknown_status
        if s == 2:
            f = 2  # invalid
        if s == 1:
            f = 1  # saturated
        fault[j] = f
    return -1


_DOCUMENTED = tuple((name, offset, datatype, 1) for name, offset, datatype in FIELDS)  # a message's field list


class PointField(NamedTuple):
    """A sensor_msgs/PointField of a view (immutable: one tuple of them, VIEW_FIELDS, is every view's)."""

    name: str
    offset: int
    datatype: int
    count: int


VIEW_FIELDS = tuple(PointField(*f) for f in _DOCUMENTED)  # shared by views


def _in_place_layout() -> tuple[int, int, int, int, int] | None:
    """Where ModuleMatcher.read finds each field in a point read as float64 words (FIELDS): the
    words of x (y and z the next two), differential_pressure and variance, module_id's uint16 word
    and status's byte; None if FIELDS does not allow that read (then every cloud takes the general path)."""
    at = {name: (offset, datatype) for name, offset, datatype in FIELDS}
    words = [at[k] for k in ("x", "y", "z", "differential_pressure", "variance")]
    if (
        POINT_STEP % 8
        or any(d != FLOAT64 or o % 8 for o, d in words)
        or [o for o, _ in words[:3]] != [words[0][0] + 8 * k for k in range(3)]
        or at["module_id"][1] != UINT16
        or at["module_id"][0] % 2
        or at["status"][1] != UINT8
    ):
        return None
    x, dp, var = words[0][0] // 8, words[3][0] // 8, words[4][0] // 8
    return x, dp, var, at["module_id"][0] // 2, at["status"][0]


_IN_PLACE = _in_place_layout()
_X, _DP, _VAR, _ID_WORD, _STATUS_BYTE = _IN_PLACE or (0, 0, 0, 0, 0)


def view(data, n: int, stamp=None, frame_id: str = "", is_dense: bool = True) -> SimpleNamespace:
    """A sensor_msgs/PointCloud2 of this layout as a view of its fields (nested SimpleNamespaces, the
    form ll_common.cdr's decoders give a subscriber): n points, data their bytes (pack's)."""
    return SimpleNamespace(
        header=SimpleNamespace(stamp=stamp, frame_id=frame_id),
        height=1,
        width=n,
        fields=VIEW_FIELDS,
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * n,
        data=data,
        is_dense=is_dense,
    )


@numba.njit(cache=True)
def _read_rows(f, ids, status, vehicle_ids, order, ports, tolerance, full_scale, readings, variance, fault):
    """_match_rows on a cloud of the documented layout read in place: f (n, POINT_STEP / 8) the
    points' float64 words (x, y, z at _X, differential_pressure at _DP, variance at _VAR: from
    FIELDS), ids and status the points' module_id and status. Returns -2 when the ids are not the
    vehicle's in its order (the caller then takes match_modules' general path), else _match_rows' result."""
    for k in range(ids.shape[0]):
        if ids[k] != vehicle_ids[k]:
            return -2
    return _match_rows(
        f[:, _X : _X + 3], f[:, _DP], f[:, _VAR], status, order, ports, tolerance, full_scale, readings, variance, fault
    )


class ModuleMatcher:
    """match_modules(..., with_faults=True) for one vehicle's modules, with its kernels loaded when
    built (a node's per-frame path never waits for numba's first call)."""

    def __init__(self, module_ids: np.ndarray, port_positions: np.ndarray, tolerance: float, full_scale: float) -> None:
        self.module_ids = np.asarray(module_ids)
        self.ports = np.ascontiguousarray(port_positions, dtype=float)
        self.tolerance, self.full_scale = float(tolerance), float(full_scale)
        n = self.n = len(self.module_ids)
        self._ids = self.module_ids.astype(np.uint16)
        self._order = np.arange(n, dtype=np.int64)
        self._fast = (
            _IN_PLACE is not None
            and sys.byteorder == "little"
            and bool(np.all((self.module_ids >= 0) & (self.module_ids <= 65535)))
        )
        self._known: tuple | None = None  # the field list _documented knows by identity
        warm = view(pack(self.ports, np.zeros(n), np.ones(n), self._ids), n)
        # Both paths' kernels loaded; read's for a read-only buffer (the bytes of a decoded take or of
        # a handed-over view) and a writable one (an rclpy message's array, as a typed publisher's
        # cloud is handed over with LL_RAW_PUBLISH=0): two signatures.
        self.read(warm), self.read(view(bytearray(warm.data), n)), self(unpack_msg(warm))

    def __call__(self, cloud: PressureCloud):
        """(readings, variances, valid, FAULTS codes) in the vehicle's order; CloudError as match_modules."""
        return match_modules(cloud, self.module_ids, self.ports, self.tolerance, self.full_scale, with_faults=True)

    def read(self, msg):
        """self(unpack_msg(msg)), the same arrays or the same CloudError, for a sensor_msgs/PointCloud2
        object of any library; a cloud of the documented layout (FIELDS, POINT_STEP, little endian)
        whose points are the vehicle's modules in its order (what the sim and the driver publish) is
        read in place by one kernel, without unpack's copies (docs/decisions.md, "The cloud read in
        place"); any other cloud, or one that kernel finds a fault of, takes the general path."""
        n, data = self.n, msg.data
        if (
            self._fast
            and msg.point_step == POINT_STEP
            and not msg.is_bigendian
            and msg.width * msg.height == n
            and len(data) == n * POINT_STEP
            and self._documented(msg.fields)
        ):
            f = np.frombuffer(data, np.float64).reshape(n, POINT_STEP // 8)
            if f.flags.aligned:
                readings, variance, fault = np.empty(n), np.empty(n), np.empty(n, np.uint8)
                ids = np.frombuffer(data, np.uint16).reshape(n, POINT_STEP // 2)[:, _ID_WORD]
                status = np.frombuffer(data, np.uint8).reshape(n, POINT_STEP)[:, _STATUS_BYTE]
                j = _read_rows(
                    f, ids, status, self._ids, self._order, self.ports, self.tolerance, self.full_scale,
                    readings, variance, fault,
                )  # fmt: skip
                if j == -1:
                    return readings, variance, fault == 0, fault
        return self(unpack_msg(msg))

    def _documented(self, fields) -> bool:
        """Whether a message's field list is FIELDS (_DOCUMENTED). The last immutable list found so
        (a tuple of tuples, as VIEW_FIELDS and ll_common.cdr's decoded fields) is known by identity."""
        if fields is self._known:
            return True
        if tuple((f.name, f.offset, f.datatype, f.count) for f in fields) != _DOCUMENTED:
            return False
        if (
            type(fields) is tuple
            and all(isinstance(f, tuple) for f in fields)
            and all(
                type(f.name) is str and type(f.offset) is int and type(f.datatype) is int and type(f.count) is int
                for f in fields
            )
        ):
            self._known = fields
        return True


def match_modules(
    cloud: PressureCloud,
    module_ids: np.ndarray,
    port_positions: np.ndarray,
    tolerance: float = 1e-3,
    full_scale: float | None = None,
    with_faults: bool = False,
):
    """Readings, variances and a validity mask in the order of the vehicle's modules (and, with
    with_faults, the FAULTS code of each module: 0 where it is valid).

    Raises CloudError when the cloud's modules are not the vehicle's (not one point per module,
    unknown or repeated ids, a finite port position that disagrees with the geometry YAML by more
    than `tolerance` m). A module is not valid, as the sensor model defines its limits, when its
    status is not 0 (1 saturated, 2 invalid, anything else unknown), its reading is non-finite or
    (given full_scale) at or beyond full scale, its port position is non-finite, or its variance
    is given but not a positive finite number (NaN: not given): a producer reports a dead module that way, it does not leave
    the point out, and the fusion fits without it."""
    n = len(module_ids)
    if len(cloud.module_id) != n:
        raise CloudError(f"pressure cloud: expected {n} points (one per module), got {len(cloud.module_id)}")
    ids = np.asarray(cloud.module_id, dtype=np.int64)
    vehicle_ids = np.asarray(module_ids, dtype=np.int64)
    if np.array_equal(ids, vehicle_ids):  # the usual case: the vehicle's own order
        order = np.arange(n)
    else:
        sorter = np.argsort(vehicle_ids)
        pos_in_sorted = np.searchsorted(vehicle_ids, ids, sorter=sorter)
        pos_in_sorted = np.clip(pos_in_sorted, 0, n - 1)
        order = sorter[pos_in_sorted]  # vehicle index of each point
        unknown = vehicle_ids[order] != ids
        if unknown.any():
            raise CloudError(f"pressure cloud: unknown module_id {int(ids[np.flatnonzero(unknown)[0]])}")
        counts = np.bincount(order, minlength=n)
        if counts.max() > 1:
            raise CloudError(f"pressure cloud: module_id {int(vehicle_ids[int(np.argmax(counts))])} appears twice")
    positions = np.asarray(cloud.positions, dtype=float)
    ports = np.asarray(port_positions, dtype=float)
    readings, variance, fault = np.empty(n), np.empty(n), np.empty(n, np.uint8)
    j = _match_rows(
        positions,
        np.asarray(cloud.differential_pressure, dtype=float),
        np.asarray(cloud.variance, dtype=float),
        np.asarray(cloud.status, dtype=np.uint8),
        np.asarray(order, dtype=np.int64),
        ports,
        float(tolerance),
        math.nan if full_scale is None else float(full_scale),
        readings,
        variance,
        fault,
    )
    if j >= 0:
        raise CloudError(
            f"pressure cloud: module {int(ids[j])} at {positions[j].round(4).tolist()} m, "
            f"the vehicle YAML has it at {ports[order[j]].round(4).tolist()} m"
        )
    valid = fault == 0
    return (readings, variance, valid, fault) if with_faults else (readings, variance, valid)
