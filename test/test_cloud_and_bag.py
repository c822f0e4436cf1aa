"""The pressure-cloud layout, and bags: round trip, a killed writer, recovery."""

from __future__ import annotations

import os
import signal
import struct

import numpy as np
import pytest

from ll_common import cdr
from ll_recording.bag import BagWriter, iter_raw, leading_stamp_ns, recover
from ll_sensors.core import cloud


def fields():
    return [(n, o, d, 1) for n, o, d in cloud.FIELDS]


def test_cloud_round_trip_and_matching(vehicle):
    pos = vehicle.port_positions()
    dp = np.linspace(-100, 100, 18)
    data = cloud.pack(pos, dp, np.full(18, 2.0), vehicle.module_ids)
    c = cloud.unpack(fields(), cloud.POINT_STEP, 18, 1, False, data)
    np.testing.assert_array_equal(c.differential_pressure, dp)
    r, var, valid = cloud.match_modules(c, vehicle.module_ids, pos)
    np.testing.assert_array_equal(r, dp)
    assert valid.all()
    # the default tolerance is 1 mm: a port 0.9 mm off is the module's, one 1.1 mm off is refused
    for off, ok in ((0.9e-3, True), (1.1e-3, False)):
        moved = pos.copy()
        moved[3, 2] += off
        c2 = cloud.unpack(
            fields(), cloud.POINT_STEP, 18, 1, False, cloud.pack(moved, dp, np.ones(18), vehicle.module_ids)
        )
        if ok:
            assert cloud.match_modules(c2, vehicle.module_ids, pos)[2].all()
        else:
            with pytest.raises(cloud.CloudError, match="the vehicle YAML has it at"):
                cloud.match_modules(c2, vehicle.module_ids, pos)
    # another producer's order and float32 layout are read by name
    order = np.arange(18)[::-1]
    dt = np.dtype(
        {
            "names": ["module_id", "differential_pressure", "x", "y", "z"],
            "formats": ["<u2", "<f4", "<f4", "<f4", "<f4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": 20,
        }
    )
    arr = np.zeros(18, dt)
    arr["module_id"], arr["differential_pressure"] = vehicle.module_ids[order], dp[order]
    arr["x"], arr["y"], arr["z"] = pos[order, 0], pos[order, 1], pos[order, 2]
    f2 = [
        ("module_id", 0, cloud.UINT16, 1),
        ("differential_pressure", 4, cloud.FLOAT32, 1),
        ("x", 8, cloud.FLOAT32, 1),
        ("y", 12, cloud.FLOAT32, 1),
        ("z", 16, cloud.FLOAT32, 1),
    ]
    r2, _, valid2 = cloud.match_modules(cloud.unpack(f2, 20, 18, 1, False, arr.tobytes()), vehicle.module_ids, pos)
    np.testing.assert_allclose(r2, dp, rtol=1e-6)
    assert valid2.all()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda f, d: (f[:3], d), "missing field"),
        (lambda f, d: (f, d[:-5]), "data bytes"),
        (lambda f, d: ([(n, o, 99, c) for n, o, _, c in f], d), "unknown datatype"),
        (lambda f, d: (f, d + bytes(cloud.POINT_STEP)), "912 data bytes for 18 points"),
        (
            lambda f, d: ([(n, 44 if n == "variance" else o, t, c) for n, o, t, c in f], d),
            "'variance' at offset 44 does not fit",
        ),
    ],
)
def test_malformed_clouds_are_refused(vehicle, mutate, message):
    data = cloud.pack(vehicle.port_positions(), np.zeros(18), np.ones(18), vehicle.module_ids)
    f, d = mutate(fields(), data)
    with pytest.raises(cloud.CloudError, match=message):
        cloud.unpack(f, cloud.POINT_STEP, 18, 1, False, d)


def _cloud_with(vehicle, ids_dtype="<u2", status_dtype="u1", ids=None, status=None):
    """Our layout with module_id and status widened to other integer types, holding given values."""
    n, step = 18, 56
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "differential_pressure", "variance", "module_id", "status"],
            "formats": ["<f8"] * 5 + [ids_dtype, status_dtype],
            "offsets": [0, 8, 16, 24, 32, 40, 48],
            "itemsize": step,
        }
    )
    arr = np.zeros(n, dt)
    pos = vehicle.port_positions()
    arr["x"], arr["y"], arr["z"] = pos[:, 0], pos[:, 1], pos[:, 2]
    arr["variance"] = 1.0
    arr["module_id"] = vehicle.module_ids if ids is None else ids
    arr["status"] = 0 if status is None else status
    kinds = {"<u2": cloud.UINT16, "<u4": cloud.UINT32, "<i4": cloud.INT32, "u1": cloud.UINT8, "<u2s": cloud.UINT16}
    f = [(name, dt.fields[name][1], cloud.FLOAT64, 1) for name in dt.names[:5]]
    f += [("module_id", 40, kinds[ids_dtype], 1), ("status", 48, kinds[status_dtype], 1)]
    return f, step, arr.tobytes()


@pytest.mark.parametrize(
    "case, message",
    [
        ("pressure at the variance's offset", r"overlap \(bytes 32\.\.40\)"),
        ("pressure declared twice", "declared twice"),
        ("module_id uint32 holding 65536 + k", "module_id 65536 is out of range"),
        ("status uint16 holding 256", "status 256 is out of range"),
    ],
)
def test_overlapping_repeated_and_out_of_range_fields_are_refused(vehicle, case, message):
    """A cloud is refused, not read into a wrong wrench: two fields on the same bytes, a name given
    twice, an integer that the uint16 module_id or the uint8 status would wrap."""
    f, step, data = _cloud_with(vehicle)
    if case == "pressure at the variance's offset":
        f = [(n, 32 if n == "differential_pressure" else o, d, c) for n, o, d, c in f]
    elif case == "pressure declared twice":
        f = f + [("differential_pressure", 32, cloud.FLOAT64, 1)]
    elif case.startswith("module_id"):
        f, step, data = _cloud_with(vehicle, ids_dtype="<u4", ids=65536 + vehicle.module_ids.astype(np.uint32))
    else:
        status = np.zeros(18, np.uint16)
        status[4] = 256
        f, step, data = _cloud_with(vehicle, status_dtype="<u2", status=status)
        f[-1] = ("status", 48, cloud.UINT16, 1)
    with pytest.raises(cloud.CloudError, match=message):
        cloud.unpack(f, step, 18, 1, False, data)


def test_wider_integer_fields_holding_valid_values_are_read(vehicle):
    f, step, data = _cloud_with(vehicle, ids_dtype="<u4")
    c = cloud.unpack(f, step, 18, 1, False, data)
    assert list(c.module_id) == list(vehicle.module_ids)
    # the largest value of each documented type is read, not refused
    ids, status = vehicle.module_ids.astype(np.uint32), np.zeros(18, np.uint16)
    ids[0], status[4] = 65535, 255
    f, step, data = _cloud_with(vehicle, ids_dtype="<u4", status_dtype="<u2", ids=ids, status=status)
    f[-1] = ("status", 48, cloud.UINT16, 1)
    c = cloud.unpack(f, step, 18, 1, False, data)
    assert c.module_id[0] == 65535 and c.status[4] == 255 and c.status.dtype == np.uint8


def test_a_packer_writes_pack_s_bytes(vehicle):
    """The driver's Packer: the bytes pack() makes of the same cloud, a status of 0 where none is given."""
    rng = np.random.default_rng(4)
    pos, ids, var = vehicle.port_positions(), vehicle.module_ids, rng.uniform(1.0, 4.0, 18)
    packer = cloud.Packer(pos, var, ids)
    for _ in range(20):
        r, status = rng.normal(0.0, 100.0, 18), rng.integers(0, 3, 18).astype(np.uint8)
        assert packer(r, status) == cloud.pack(pos, r, var, ids, status)
        assert packer(r) == cloud.pack(pos, r, var, ids) == cloud.pack(pos, r, var, ids, np.zeros(18, np.uint8))


def test_invalid_modules_are_flagged_not_fatal(vehicle):
    pos = vehicle.port_positions()
    dp = np.zeros(18)
    dp[3] = np.nan
    status = np.zeros(18, np.uint8)
    status[7] = 2
    c = cloud.unpack(
        fields(), cloud.POINT_STEP, 18, 1, False, cloud.pack(pos, dp, np.ones(18), vehicle.module_ids, status)
    )
    _, _, valid = cloud.match_modules(c, vehicle.module_ids, pos)
    assert list(np.flatnonzero(~valid)) == [3, 7]
    ids = vehicle.module_ids.copy()
    ids[5] = 4
    c = cloud.unpack(fields(), cloud.POINT_STEP, 18, 1, False, cloud.pack(pos, np.zeros(18), np.ones(18), ids))
    with pytest.raises(cloud.CloudError, match="appears twice"):
        cloud.match_modules(c, vehicle.module_ids, pos)


def clock_payload(ns: int) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<iI", ns // 10**9, ns % 10**9)


def test_leading_stamp():
    assert leading_stamp_ns(clock_payload(12_345_678_901)) == 12_345_678_901
    assert leading_stamp_ns(b"\x00\x01") is None


def test_bag_round_trip(tmp_path):
    from rosbags.highlevel import AnyReader

    w = BagWriter(tmp_path / "b", chunk_size=2048)
    w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    for k in range(3000):
        w.write("/clock", clock_payload(k * 10**7), k * 10**7)
    w.close()
    with AnyReader([tmp_path / "b"]) as r:
        assert [(c.topic, c.msgcount) for c in r.connections] == [("/clock", 3000)]
        times = [t for _, t, _ in r.messages()]
    assert times == [k * 10**7 for k in range(3000)]
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "b")


def test_a_killed_writer_keeps_every_written_chunk_and_recover_mends_it(tmp_path):
    """SIGKILL in the middle of a recording (a child process writes; we kill it)."""
    import multiprocessing as mp

    def writer(path, q):
        w = BagWriter(path, chunk_size=4096)
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        k = 0
        while True:
            w.write("/clock", clock_payload(k * 10**7), k * 10**7)
            k += 1
            if k % 500 == 0:
                q.put(k)

    q = mp.get_context("fork").Queue()
    p = mp.get_context("fork").Process(target=writer, args=(tmp_path / "k", q))
    p.start()
    written = 0
    while written < 5000:
        written = q.get(timeout=30)
    os.kill(p.pid, signal.SIGKILL)
    p.join()
    got = [t for _, _, t, _ in iter_raw(tmp_path / "k", allow_partial=True)]
    assert len(got) >= 4000 and got == [k * 10**7 for k in range(len(got))]  # a prefix, nothing lost before it
    r = recover(tmp_path / "k")
    assert r.kept == {"/clock": len(got)}
    assert r.lost_chunks <= 1 and r.orphans == 0  # at most the chunk being written when it was killed
    assert r.damaged_copy is not None and r.damaged_copy.is_file()  # the original (unclosed) is kept
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "k"]) as r:
        assert r.connections[0].msgcount == len(got)


def test_match_modules_names_each_reading_beyond_the_sensors_limits(vehicle):
    pos = vehicle.port_positions()
    r = np.full(18, 100.0)
    var = np.ones(18)
    status = np.zeros(18, np.uint8)
    r[0], r[1] = 1e300, np.nan
    status[2], status[3], status[7] = 1, 7, 2
    var[4], var[5] = -1.0, np.nan  # NaN: not given (valid), negative: refused
    p = pos.copy()
    p[6, 1] = np.nan
    c = cloud.PressureCloud(p, r, var, vehicle.module_ids.copy(), status)
    _, _, valid, fault = cloud.match_modules(
        c, vehicle.module_ids, pos, full_scale=vehicle.sensor.full_scale, with_faults=True
    )
    names = {i: cloud.FAULTS[int(fault[i])] for i in np.flatnonzero(fault)}
    assert names == {
        0: "beyond_full_scale",
        1: "non_finite",
        2: "saturated",
        3: "unknown_status",
        4: "bad_variance",
        6: "bad_position",
        7: "invalid",
    }
    assert valid.sum() == 11 and valid[5]


def _numpy_match_modules(c, module_ids, port_positions, tolerance, full_scale):
    """The oracle: match_modules as numpy wrote it before its per-module checks were compiled
    (2026-12-24), with the faults; CloudError as it raised them."""
    n = len(module_ids)
    if len(c.module_id) != n:
        raise cloud.CloudError(f"pressure cloud: expected {n} points (one per module), got {len(c.module_id)}")
    ids = np.asarray(c.module_id, dtype=np.int64)
    vehicle_ids = np.asarray(module_ids, dtype=np.int64)
    if np.array_equal(ids, vehicle_ids):
        order = np.arange(n)
    else:
        sorter = np.argsort(vehicle_ids)
        order = sorter[np.clip(np.searchsorted(vehicle_ids, ids, sorter=sorter), 0, n - 1)]
        unknown = vehicle_ids[order] != ids
        if unknown.any():
            raise cloud.CloudError(f"pressure cloud: unknown module_id {int(ids[np.flatnonzero(unknown)[0]])}")
        counts = np.bincount(order, minlength=n)
        if counts.max() > 1:
            raise cloud.CloudError(
                f"pressure cloud: module_id {int(vehicle_ids[int(np.argmax(counts))])} appears twice"
            )
    pos_finite = np.all(np.isfinite(c.positions), axis=1)
    off = pos_finite & (
        np.abs(np.where(pos_finite[:, None], c.positions, 0.0) - port_positions[order]).max(axis=1) > tolerance
    )
    if off.any():
        j = int(np.flatnonzero(off)[0])
        raise cloud.CloudError(
            f"pressure cloud: module {int(ids[j])} at {c.positions[j].round(4).tolist()} m, "
            f"the vehicle YAML has it at {port_positions[order[j]].round(4).tolist()} m"
        )
    readings, variance, status, positions_ok = np.empty(n), np.empty(n), np.empty(n, np.uint8), np.empty(n, bool)
    readings[order], variance[order], status[order], positions_ok[order] = (
        c.differential_pressure,
        c.variance,
        c.status,
        pos_finite,
    )
    fault = np.zeros(n, np.uint8)
    with np.errstate(invalid="ignore"):
        fault[np.isinf(variance) | (variance <= 0)] = 7
    fault[~positions_ok] = 6
    if full_scale is not None:
        with np.errstate(invalid="ignore"):
            fault[np.abs(readings) >= full_scale] = 5
    fault[~np.isfinite(readings)] = 4
    fault[status > 2] = 3
    fault[status == 2] = 2
    fault[status == 1] = 1
    return readings, variance, fault == 0, fault


def test_the_compiled_module_checks_are_the_numpy_ones_on_random_faulty_clouds(vehicle):
    """match_modules (its per-module checks compiled) against the numpy it replaced, kept above as
    the oracle: 3000 clouds with every kind of fault at random (readings NaN, infinite, at and
    beyond full scale; statuses 0-5; variances NaN, zero, negative, infinite; positions NaN, just
    within, exactly at and just beyond the tolerance on each axis; the points permuted, an id repeated or
    unknown, a point short), with and without full scale. The same arrays bit for bit, or the same
    CloudError message."""
    rng = np.random.default_rng(7)
    ports, ids, fs, tol = vehicle.port_positions(), vehicle.module_ids, vehicle.sensor.full_scale, 2e-3
    matcher = cloud.ModuleMatcher(ids, ports, tol, fs)
    kinds = {"ok": 0, "raised": 0}
    for trial in range(3000):
        n = len(ids)
        r = rng.normal(0.0, 0.3 * fs, n)
        var = rng.uniform(0.5, 5.0, n)
        status = np.zeros(n, np.uint8)
        pos = ports + rng.uniform(-0.9, 0.9, (n, 3)) * tol
        for _ in range(int(rng.integers(0, 6))):
            k = int(rng.integers(n))
            what = int(rng.integers(9))
            if what == 0:
                r[k] = rng.choice([np.nan, np.inf, -np.inf, fs, -fs, 2 * fs, np.nextafter(fs, 0)])
            elif what == 1:
                status[k] = rng.integers(1, 6)
            elif what == 2:
                var[k] = rng.choice([np.nan, 0.0, -1.0, np.inf, -np.inf])
            elif what == 3:
                pos[k, rng.integers(3)] = np.nan
            elif what == 4 and trial % 3 == 0:  # beyond the tolerance: raised (a third of the trials)
                pos[k, rng.integers(3)] = ports[k, rng.integers(3)] + rng.choice([-1, 1]) * tol * 1.001
            elif what == 5:
                pos[k] = ports[k] + tol * rng.choice([-1.0, 1.0], 3)  # at the tolerance: accepted
        t = tol
        if trial % 4 == 1:  # the largest offset exactly at the tolerance: accepted (it is not beyond)
            with np.errstate(invalid="ignore"):
                t = float(np.nanmax(np.abs(pos - ports)))
        order = rng.permutation(n) if trial % 2 else np.arange(n)
        pid = ids[order].astype(np.uint16)
        if trial % 50 == 7:
            pid[int(rng.integers(n))] = pid[(int(rng.integers(n)))]  # repeated (or itself)
        if trial % 50 == 11:
            pid[int(rng.integers(n))] = 9999  # unknown
        m = n - 1 if trial % 100 == 13 else n
        c = cloud.PressureCloud(
            pos[order][:m].copy(), r[order][:m].copy(), var[order][:m].copy(), pid[:m], status[order][:m].copy()
        )
        for full_scale in (fs, None):
            try:
                want = _numpy_match_modules(c, ids, ports, t, full_scale)
            except cloud.CloudError as exc:
                with pytest.raises(cloud.CloudError) as got:
                    cloud.match_modules(c, ids, ports, t, full_scale, with_faults=True)
                assert str(got.value) == str(exc)
                kinds["raised"] += 1
                continue
            got = cloud.match_modules(c, ids, ports, t, full_scale, with_faults=True)
            for a, b in zip(got, want):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)
            if full_scale is not None and t == tol:
                for a, b in zip(matcher(c), want):
                    np.testing.assert_array_equal(a, b)
            kinds["ok"] += 1
    assert kinds["ok"] > 3000 and kinds["raised"] > 800, kinds  # both paths ran, often


class _Msg:
    """A sensor_msgs/PointCloud2 as any library's object: the parts unpack_msg reads."""

    def __init__(self, data, width, fields, point_step=cloud.POINT_STEP, is_bigendian=False, height=1):
        self.data, self.width, self.height, self.point_step, self.is_bigendian = (
            data,
            width,
            height,
            point_step,
            is_bigendian,
        )
        self.fields = [type("PointField", (), dict(name=n, offset=o, datatype=d, count=c))() for n, o, d, c in fields]


def test_a_cloud_read_in_place_is_the_general_paths_arrays_or_its_error(vehicle, monkeypatch):
    """ModuleMatcher.read against ModuleMatcher(unpack_msg(...)) on 2000 random faulty clouds as
    messages: the documented layout in the vehicle's order (read in place, counted by a spy on the
    general path), and what must take the general path (the points permuted or short, an id
    repeated or unknown, a position beyond the tolerance, float32 fields, another point step, extra
    bytes, big endian, the fields in another order, a field renamed). The same arrays, dtypes
    included, or the same CloudError message."""
    rng = np.random.default_rng(11)
    ports, ids, fs, tol = vehicle.port_positions(), vehicle.module_ids, vehicle.sensor.full_scale, 2e-3
    matcher = cloud.ModuleMatcher(ids, ports, tol, fs)
    general = []
    unpack_msg = cloud.unpack_msg
    monkeypatch.setattr(cloud, "unpack_msg", lambda m: general.append(1) or unpack_msg(m))
    doc = fields()
    kinds = {"in place": 0, "general": 0, "raised": 0, "changed": 0}
    for trial in range(2000):
        n = len(ids)
        r, var = rng.normal(0.0, 0.3 * fs, n), rng.uniform(0.5, 5.0, n)
        status, pos = np.zeros(n, np.uint8), ports + rng.uniform(-0.9, 0.9, (n, 3)) * tol
        for _ in range(int(rng.integers(0, 6))):
            k, what = int(rng.integers(n)), int(rng.integers(5))
            if what == 0:
                r[k] = rng.choice([np.nan, np.inf, -np.inf, fs, -fs, np.nextafter(fs, 0)])
            elif what == 1:
                status[k] = rng.integers(1, 6)
            elif what == 2:
                var[k] = rng.choice([np.nan, 0.0, -1.0, np.inf])
            elif what == 3:
                pos[k, rng.integers(3)] = np.nan
            elif trial % 5 == 0:  # beyond the tolerance: the general path raises
                pos[k, rng.integers(3)] = ports[k, rng.integers(3)] + rng.choice([-1, 1]) * tol * 1.001
        order, pid, layout = np.arange(n), ids.astype(np.uint16), doc
        case = trial % 12
        if case == 1:
            order = rng.permutation(n)
            pid = pid[order]
        elif case == 2:
            pid[int(rng.integers(n))] = pid[int(rng.integers(n))]
        elif case == 3:
            pid[int(rng.integers(n))] = 9999
        data = cloud.pack(pos[order], r[order], var[order], pid, status[order])
        width, step, big = n, cloud.POINT_STEP, False
        if case == 4:  # a point short
            width, data = n - 1, data[: (n - 1) * step]
        elif case == 5:  # float32 readings
            arr = np.frombuffer(data, cloud.DTYPE).copy()
            layout = [f if f[0] != "differential_pressure" else (f[0], 44, cloud.FLOAT32, 1) for f in doc]
            buf = np.frombuffer(arr.tobytes(), np.uint8).reshape(n, step).copy()
            buf[:, 44:48] = np.frombuffer(arr["differential_pressure"].astype("<f4").tobytes(), np.uint8).reshape(n, 4)
            data = buf.tobytes()
        elif case == 6:  # another point step
            step = 56
            data = np.hstack([np.frombuffer(data, np.uint8).reshape(n, 48), np.zeros((n, 8), np.uint8)]).tobytes()
        elif case == 7:  # extra bytes
            data = data + b"\0" * 48
        elif case == 8:  # big endian (the flag alone: the general path reads the bytes so)
            big = True
        elif case == 9:  # the fields listed in another order
            layout = doc[::-1]
        elif case == 10:  # a field renamed: the general path reads no variance
            layout = [f if f[0] != "variance" else ("var", *f[1:]) for f in doc]
        elif case == 11 and trial % 24 == 11:  # a width beyond the points the data holds: refused
            width = n + 1
        msg = _Msg(data, width, layout, step, big)
        form = trial % 3  # the field list as rclpy's (a list of mutable objects), a decoder's tuple, a view's
        if form == 1:
            msg.fields = tuple(cdr.PointField(*f) for f in layout)
        elif form == 2:
            msg.fields = cloud.VIEW_FIELDS if layout is doc else tuple(cloud.PointField(*f) for f in layout)
        before = len(general)
        try:
            want = cloud.ModuleMatcher.__call__(matcher, unpack_msg(msg))
        except cloud.CloudError as exc:
            with pytest.raises(cloud.CloudError) as got:
                matcher.read(msg)
            assert str(got.value) == str(exc)
            assert len(general) == before + 1
            kinds["raised"] += 1
            continue
        got = matcher.read(msg)
        assert len(got) == len(want) == 4
        for a, b in zip(got, want):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
        in_place = case == 0 or (case == 11 and width == n) or (case == 2 and len(set(pid.tolist())) == n)
        assert len(general) == before + (0 if in_place else 1), case
        kinds["in place" if in_place else "general"] += 1
        if in_place and form == 0:  # a list read in place, then changed where it lies: read by the change
            msg.fields[4].name = "var"
            for a, b in zip(matcher.read(msg), cloud.ModuleMatcher.__call__(matcher, unpack_msg(msg))):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)
            kinds["changed"] += 1
    assert min(kinds.values()) > 60, kinds  # each path ran, often


def test_the_in_place_reads_offsets_come_from_the_documented_fields(monkeypatch):
    """ModuleMatcher.read's word and byte offsets are FIELDS' (x's word and the next two,
    differential_pressure's, variance's, module_id's uint16 word, status's byte); a layout that a
    read as float64 words cannot serve gives None (every cloud then takes the general path)."""
    assert cloud._in_place_layout() == (0, 3, 4, 20, 42)
    doc = list(cloud.FIELDS)

    def with_(name, offset, datatype):
        return [(n, offset, datatype) if n == name else (n, o, d) for n, o, d in doc]

    moved = [("variance", 24, cloud.FLOAT64), ("differential_pressure", 32, cloud.FLOAT64)]
    monkeypatch.setattr(
        cloud, "FIELDS", tuple(f for f in doc if f[0] not in ("variance", "differential_pressure")) + tuple(moved)
    )
    assert cloud._in_place_layout() == (0, 4, 3, 20, 42)
    for bad in (
        with_("variance", 36, cloud.FLOAT64),  # not on a word
        with_("variance", 32, cloud.FLOAT32),
        with_("y", 16, cloud.FLOAT64),  # x, y, z not consecutive words
        with_("module_id", 41, cloud.UINT16),  # not on a uint16 word
        with_("module_id", 40, cloud.UINT32),
        with_("status", 42, cloud.UINT16),
    ):
        monkeypatch.setattr(cloud, "FIELDS", tuple(bad))
        assert cloud._in_place_layout() is None, bad
    monkeypatch.setattr(cloud, "FIELDS", tuple(doc))
    monkeypatch.setattr(cloud, "POINT_STEP", 44)
    assert cloud._in_place_layout() is None
