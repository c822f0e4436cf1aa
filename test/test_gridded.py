"""Flows from data (issue 19): the tricubic interpolant, its convergence, the readers, the edges."""

from __future__ import annotations

import numpy as np
import pytest

from ll_experiment.scenario import Scenario
from ll_sim.core.dynamics import VehicleDynamics
from ll_sim.core.flow import DoubleGyre, make_flow
from ll_sim.core.gridded import Grid, GriddedField
from ll_sim.flow_files import degrees_per_metre, read_flow_file, write_netcdf

FIELDS = ("u", "v", "u_x", "u_y", "u_t", "v_x", "v_y", "v_t")


def _cubic(t, y, x):
    """A field cubic in each variable, and its derivatives: the spline holds it exactly."""
    u = x**3 - 2 * x * y**2 + y**3 * t + t**3
    v = x * y * t + y**2 - 0.5 * x**2 * t**2
    return {
        "u": u,
        "v": v,
        "u_x": 3 * x**2 - 2 * y**2,
        "u_y": -4 * x * y + 3 * y**2 * t,
        "u_t": y**3 + 3 * t**2,
        "v_x": y * t - x * t**2,
        "v_y": x * t + 2 * y,
        "v_t": x * y - x**2 * t,
    }


def _grid_of(fun, t, y, x):
    T, Y, X = np.meshgrid(t, y, x, indexing="ij")
    f = fun(T, Y, X)
    return Grid(t, y, x, f["u"], f["v"])


def test_a_field_cubic_in_x_y_and_t_is_reproduced_with_every_derivative():
    t, y, x = np.linspace(0, 2, 7), np.linspace(-1, 1, 9), np.linspace(0, 3, 11) ** 1.1  # x not evenly spaced
    field = GriddedField(_grid_of(_cubic, t, y, x))
    rng = np.random.default_rng(1)
    xp, yp = rng.uniform(x[0], x[-1], (4, 5)), rng.uniform(-1, 1, (4, 5))  # any shape: a batch's (P, N)
    got = field.sample(xp, yp, 1.37)
    want = _cubic(1.37, yp, xp)
    for k in FIELDS:
        assert getattr(got, k).shape == (4, 5)
        np.testing.assert_allclose(getattr(got, k), want[k], rtol=0, atol=1e-11, err_msg=k)


def test_a_steady_grid_has_no_time_derivative_and_is_the_same_at_every_time():
    y, x = np.linspace(-1, 1, 9), np.linspace(0, 3, 11)
    field = GriddedField(_grid_of(lambda T, Y, X: _cubic(0.0 * T + 0.5, Y, X), np.zeros(1), y, x))
    a, b = field.sample(np.array([1.1]), np.array([0.2]), 0.0), field.sample(np.array([1.1]), np.array([0.2]), 99.0)
    assert a == b or all(np.array_equal(p, q) for p, q in zip(a, b))
    assert a.u_t[0] == 0.0 and a.v_t[0] == 0.0
    np.testing.assert_allclose(a.u, _cubic(0.5, 0.2, 1.1)["u"], atol=1e-12)


def _gyre_file(tmp_path, h, name):
    x = np.arange(-1.6, 1.6 + 1e-9, h)
    y = np.arange(-0.9, 0.9 + 1e-9, h)
    t = np.arange(0.0, 4.0 + 1e-9, 2 * h)
    return write_netcdf(DoubleGyre(), tmp_path / name, x, y, t)


def test_the_double_gyre_read_back_converges_at_the_splines_order(tmp_path):
    """Written with write_netcdf at spacings h, 2h, 4h (time step 2h), read back through the FLOWS
    registry: the values' error falls as h^4, the derivatives' as h^3 (docs/flows.md)."""
    rng = np.random.default_rng(0)
    xp, yp = rng.uniform(-1.2, 1.2, 300), rng.uniform(-0.6, 0.6, 300)
    gyre = DoubleGyre()
    errs, hull_errs = [], []
    vehicle = Scenario().vehicle()
    states = np.column_stack(  # hull poses and velocities inside the grid (the hull is 0.9 m long)
        [rng.uniform(-0.9, 0.9, 50), rng.uniform(-0.35, 0.35, 50), rng.uniform(-np.pi, np.pi, 50)]
        + [rng.uniform(-0.3, 0.3, 50) for _ in range(2)]
        + [rng.uniform(-0.5, 0.5, 50)]
    )

    def hull(flow, t):  # the acceleration-free hydrodynamic wrench [X, Y, N] on the hull (eq. 13-17)
        return VehicleDynamics(vehicle, flow).state_forces(t, states)[1]

    for h in (0.1, 0.05, 0.025):
        flow = make_flow("gridded", file=str(_gyre_file(tmp_path, h, f"gyre_{h}.nc")))
        hull_errs.append(max(np.abs(hull(flow, t) - hull(gyre, t)).max() for t in (0.7, 1.9, 3.1)))
        errs.append(
            [
                max(
                    np.abs(getattr(flow.sample(xp, yp, t), k) - getattr(gyre.sample(xp, yp, t), k)).max()
                    for t in np.linspace(0.5, 3.5, 25)
                )
                for k in FIELDS
            ]
        )
    print("max errors per h:", errs, sep="\n")
    errs = np.array(errs)
    order = np.log2(errs[0] / errs[-1]) / 2  # over the two halvings (one alone is still pre-asymptotic)
    values, derivs = order[:2], order[2:]
    assert np.all((values > 3.7) & (values < 4.4)), order  # h^4
    assert np.all((derivs > 2.8) & (derivs < 4.6)), order  # h^3 in theory; the time derivatives faster here
    assert errs[-1, :2].max() < 1e-4 and errs[-1, 2:].max() < 1e-2, errs[-1]
    hull_order = np.log2(hull_errs[0] / hull_errs[-1]) / 2  # set by the derivatives (dW/dt in eq. 17)
    print("hull wrench max error per h [N, N m]:", hull_errs, "order", hull_order)
    assert 2.8 < hull_order < 4.6, (hull_errs, hull_order)


def _lonlat_dataset(names, unit_scale, unit, lat0=43.1, lon0=5.9, land=False):
    import pandas as pd
    import xarray as xr

    dlon, dlat = degrees_per_metre(lat0)
    lon = lon0 + np.arange(-40.0, 41.0, 10.0) * dlon  # 10 m cells about the origin
    lat = lat0 + np.arange(-30.0, 31.0, 10.0) * dlat
    time = pd.date_range("2026-06-01T00:00:00", periods=4, freq="30s")
    depth = np.array([0.0, 2.0, 5.0])
    shape = (len(time), len(depth), len(lat), len(lon))
    u = np.full(shape, 0.3) / unit_scale
    v = np.full(shape, -0.1) / unit_scale
    u[:, 2] *= 2  # deeper level: a different current
    if land:
        u[1, 1, 2, 3] = np.nan
    uname, vname, std = names
    attrs = lambda sn: ({"standard_name": sn} if std else {}) | {"units": unit}  # noqa: E731
    return xr.Dataset(
        {
            uname: (("time", "depth", "lat", "lon"), u, attrs("eastward_sea_water_velocity")),
            vname: (("time", "depth", "lat", "lon"), v, attrs("northward_sea_water_velocity")),
        },
        coords={
            "time": time,
            "depth": ("depth", depth, {"standard_name": "depth", "units": "m", "positive": "down"}),
            "lat": ("lat", lat, {"standard_name": "latitude", "units": "degrees_north"}),
            "lon": ("lon", lon, {"standard_name": "longitude", "units": "degrees_east"}),
        },
    )


def test_hycom_and_copernicus_style_files_read_with_the_file_and_the_origin_alone(tmp_path):
    hycom = tmp_path / "hycom.nc"
    _lonlat_dataset(("water_u", "water_v", False), 1.0, "m/s").to_netcdf(hycom, engine="h5netcdf")
    cmems = tmp_path / "cmems.nc"
    _lonlat_dataset(("uo", "vo", True), 0.01, "cm s-1").to_netcdf(cmems, engine="h5netcdf")  # cm/s converted
    for path in (hycom, cmems):
        g = read_flow_file(path, origin="43.1,5.9")
        assert g.u.shape == (4, 7, 9)
        np.testing.assert_allclose(g.t, [0.0, 30.0, 60.0, 90.0])
        np.testing.assert_allclose(g.x, np.arange(-40.0, 41.0, 10.0), atol=0.05)  # the tangent plane, metres
        np.testing.assert_allclose(g.y, np.arange(-30.0, 31.0, 10.0), atol=0.05)
        np.testing.assert_allclose(g.u, 0.3, rtol=1e-12)
        np.testing.assert_allclose(g.v, -0.1, rtol=1e-12)
        deeper = read_flow_file(path, origin="43.1,5.9", depth=3.5)  # half way from 2 m to 5 m
        np.testing.assert_allclose(deeper.u, 0.45, rtol=1e-12)
        flow = make_flow("gridded", file=str(path), origin="43.1,5.9")
        s = flow.sample(np.array([0.0, 12.5]), np.array([0.0, -7.0]), 45.0)
        np.testing.assert_allclose(s.u, 0.3, rtol=1e-12)
        np.testing.assert_allclose([s.u_x, s.u_y, s.u_t], 0.0, atol=1e-12)


def test_a_land_cell_is_refused_with_its_place(tmp_path):
    path = tmp_path / "land.nc"
    _lonlat_dataset(("water_u", "water_v", False), 1.0, "m/s", land=True).to_netcdf(path, engine="h5netcdf")
    with pytest.raises(ValueError) as exc:
        read_flow_file(path, origin="43.1,5.9", depth=2.0)
    msg = str(exc.value)
    assert "1 land or missing cell(s)" in msg and "index [1, 2, 3]" in msg and "\n" not in msg
    assert f"latitude {43.1 + (-10.0) * degrees_per_metre(43.1)[1]:g}" in msg


def _bad(tmp_path):
    import xarray as xr

    good = _gyre_file(tmp_path, 0.4, "good.nc")
    out = {}
    data = good.read_bytes()
    (tmp_path / "truncated.nc").write_bytes(data[: len(data) // 2])
    out["truncated"] = (tmp_path / "truncated.nc", "cannot read as NetCDF")
    ds = xr.open_dataset(good).load()
    ds.drop_vars("v").to_netcdf(tmp_path / "no_v.nc", engine="h5netcdf")
    out["variable missing"] = (tmp_path / "no_v.nc", "no northward velocity")
    x = ds["x"].values.copy()
    x[3], x[4] = x[4], x[3]
    ds.assign_coords(x=("x", x, ds["x"].attrs)).to_netcdf(tmp_path / "shuffled.nc", engine="h5netcdf")
    out["not monotonic"] = (tmp_path / "shuffled.nc", "x axis is not strictly increasing at index 4")
    ds["u"].attrs["units"] = "furlongs/fortnight"
    ds.to_netcdf(tmp_path / "unit.nc", engine="h5netcdf")
    out["unit"] = (tmp_path / "unit.nc", "units 'furlongs/fortnight'")
    return out


def test_bad_files_give_one_line_each(tmp_path):
    for what, (path, words) in _bad(tmp_path).items():
        with pytest.raises(ValueError) as exc:
            make_flow("gridded", file=str(path))
        assert words in str(exc.value) and "\n" not in str(exc.value), (what, str(exc.value))
        assert str(path) in str(exc.value), what


def test_a_time_axis_that_does_not_cover_the_run_is_refused_with_both_ranges(tmp_path):
    flow = make_flow("gridded", file=str(_gyre_file(tmp_path, 0.4, "short.nc")))  # 0 to 4 s
    flow.check_span(0.0, 4.0)
    with pytest.raises(ValueError, match=r"the run spans 0 to 60 s, the file's times 0 to 4 s"):
        flow.check_span(0.0, 60.0)
    late = make_flow("gridded", file=str(tmp_path / "short.nc"), time_origin="2000-01-01T00:00:10")
    with pytest.raises(ValueError, match=r"the run spans 0 to 1 s, the file's times -10 to -6 s"):
        late.check_span(0.0, 1.0)


def test_outside_the_grid_each_policy_does_what_it_says(tmp_path):
    path = str(_gyre_file(tmp_path, 0.2, "edge.nc"))  # x -1.6..1.6, y -0.9..0.9
    xs, ys = np.array([0.5, 2.5]), np.array([0.3, 0.3])
    with pytest.raises(ValueError, match=r"x = 2\.5 m, y = 0\.3 m at t = 1 s is outside the grid"):
        make_flow("gridded", file=path).sample(xs, ys, 1.0)
    held = make_flow("gridded", file=path, outside="hold")
    a = held.sample(xs, ys, 1.0)
    assert held.field.outside == 1 and held.field.last_outside == (2.5, 0.3, 1.0)
    edge = held.sample(np.array([held.field.grid.x[-1]]), np.array([0.3]), 1.0)
    assert held.field.outside == 1  # the edge itself is inside
    assert a.u[1] == edge.u[0] and a.v[1] == edge.v[0] and a.u_x[1] == 0.0 and a.u_y[1] == edge.u_y[0]
    assert a.u_x[0] != 0.0
    uni = make_flow("gridded", file=path, outside="uniform", u0=0.2, v0=-0.05)
    b = uni.sample(xs, ys, 1.0)
    assert (b.u[1], b.v[1], b.u_x[1], b.v_t[1]) == (0.2, -0.05, 0.0, 0.0)
    assert b.u[0] == a.u[0]  # inside: the interpolant, whatever the policy
    with pytest.raises(ValueError, match="x = nan m"):  # a NaN position is outside, never a finite guess
        make_flow("gridded", file=path).sample(np.array([np.nan]), np.array([0.3]), 1.0)
    assert np.isnan(held.sample(np.array([np.nan]), np.array([0.3]), 1.0).u[0])


def test_npz_exports_read_as_the_netcdf_of_the_same_grid(tmp_path):
    import xarray as xr

    nc = _gyre_file(tmp_path, 0.2, "g.nc")
    ds = xr.open_dataset(nc)
    t = (ds["time"].values - ds["time"].values[0]) / np.timedelta64(1, "s")
    np.savez(tmp_path / "g.npz", x=ds["x"].values, y=ds["y"].values, t=t, u=ds["u"].values, v=ds["v"].values)
    a, b = read_flow_file(nc), read_flow_file(tmp_path / "g.npz")
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-9)  # CF time through datetime64[ns]
    for k in ("y", "x", "u", "v"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    with pytest.raises(ValueError, match="missing array"):
        np.savez(tmp_path / "bad.npz", x=t)
        read_flow_file(tmp_path / "bad.npz")


def _gazebo_csv(path, t, z, y, x, u, v, names=("x", "y"), shuffle=True):
    """Rows as Gazebo's environment preload reads them: one per (t, z, y, x) point, any order."""
    T, Z, Y, X = np.meshgrid(t, z, y, x, indexing="ij")
    rows = np.column_stack([T.ravel(), X.ravel(), Y.ravel(), Z.ravel(), u.ravel(), v.ravel()])
    if shuffle:
        rows = rows[np.random.default_rng(3).permutation(len(rows))]
    head = f"timestamp,{names[0]},{names[1]},z,eastward_sea_water_velocity_meter_per_sec,northward_sea_water_velocity_meter_per_sec"
    np.savetxt(path, rows, delimiter=",", header=head, comments="", fmt="%.17g")
    return path


def test_a_gazebo_environment_csv_reads_as_the_grid_it_samples(tmp_path):
    t, z, y, x = np.array([100.0, 101.0, 102.0]), np.array([-4.0, 0.0]), np.linspace(-1, 1, 5), np.linspace(0, 2, 6)
    T, Z, Y, X = np.meshgrid(t, z, y, x, indexing="ij")
    u, v = X + Y * T + Z, X * Y - 0.1 * Z
    g = read_flow_file(_gazebo_csv(tmp_path / "env.csv", t, z, y, x, u, v), depth=1.0)  # z = -1: 3/4 up
    np.testing.assert_array_equal(g.t, [0.0, 1.0, 2.0])  # run seconds from the first time
    np.testing.assert_array_equal(g.x, x)
    np.testing.assert_allclose(g.u, 0.25 * u[:, 0] + 0.75 * u[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.v, 0.25 * v[:, 0] + 0.75 * v[:, 1], rtol=0, atol=1e-12)
    surface = read_flow_file(tmp_path / "env.csv", depth=0.0)
    np.testing.assert_array_equal(surface.u, u[:, 1])
    lat0, lon0 = 36.8, -121.79
    dlon, dlat = degrees_per_metre(lat0)
    ll = _gazebo_csv(
        tmp_path / "ll.csv", t, z, lat0 + y * 10 * dlat, lon0 + x * 10 * dlon, u, v, ("longitude", "latitude")
    )
    g2 = read_flow_file(ll, origin=f"{lat0},{lon0}", depth=1.0)
    np.testing.assert_allclose(g2.x, x * 10, atol=1e-3)
    np.testing.assert_allclose(g2.y, y * 10, atol=1e-3)
    np.testing.assert_allclose(g2.u, g.u, rtol=0, atol=1e-12)
    lines = (tmp_path / "env.csv").read_text().splitlines()
    (tmp_path / "short.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ValueError, match="rows do not make a full grid"):
        read_flow_file(tmp_path / "short.csv")
    with pytest.raises(ValueError, match=r"depth 9 m \(z = -9 m\) is outside the levels"):
        read_flow_file(tmp_path / "env.csv", depth=9.0)


def test_scripts_reproduce_takes_a_flow_file_and_refuses_one_that_does_not_cover_the_run(tmp_path):
    import subprocess
    import sys

    path = _gyre_file(tmp_path, 0.1, "gyre.nc")  # 0 to 4 s
    cmd = [sys.executable, "-m", "ll_experiment.reproduce", "--offline", "--no-study", "--controllers", "rise_ll"]
    cmd += ["--flow", "gridded", "--flow-file", str(path)]
    ok = subprocess.run(
        [*cmd, "--duration", "2", "--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=600
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "rise_ll: mean position error" in (tmp_path / "a" / "table.md").read_text()
    bad = subprocess.run(
        [*cmd, "--duration", "10", "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=600
    )
    assert bad.returncode == 1 and "the run spans 0 to 10 s, the file's times 0 to 4 s" in bad.stderr, bad.stderr
    hold = subprocess.run(
        [*cmd, "--duration", "2", "--flow-param", "outside=sideways", "--out", str(tmp_path / "c")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert hold.returncode != 0 and "outside policy 'sideways'" in hold.stderr, hold.stderr
