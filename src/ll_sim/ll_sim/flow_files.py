"""Flow data files to a Grid (ll_sim.core.gridded) and any flow back to a CF NetCDF file.

Read: NetCDF (CF conventions) through xarray, engine chosen by xarray (h5netcdf for NetCDF4/HDF5,
scipy for NetCDF3); the velocity found by CF standard_name (eastward_/northward_sea_water_velocity)
or by the common names (HYCOM water_u/water_v, Copernicus uo/vo, plain u/v), its units read from
the attributes and converted to m/s; time decoded as CF time and taken as run seconds from a time
origin (the file's first time unless given); a longitude/latitude grid mapped to odom metres about
a declared origin (pyproj, azimuthal equidistant: a local tangent plane), a metric grid taken as
it is; a depth axis interpolated (linearly) to the chosen depth. Also Gazebo's environment-preload
CSV (read_csv) and a plain .npz (x, y [m], optional t [s], u, v [m/s] of shape (nt, ny, nx) or
(ny, nx)) for CFD and PIV exports.

Refused at load, each with one line naming the place: a file that cannot be read, a variable
missing, an axis that is not monotonic, a unit not known, a fill value or NaN (land) cell, a depth
outside the levels. The time range against the run is checked by the field (check_span).
Pure: no ROS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .core.gridded import Grid

EAST = ("eastward_sea_water_velocity", "eastward_water_velocity", "x_sea_water_velocity", "sea_water_x_velocity")
NORTH = ("northward_sea_water_velocity", "northward_water_velocity", "y_sea_water_velocity", "sea_water_y_velocity")
U_NAMES = ("water_u", "uo", "u", "U", "vx", "u_velocity")
V_NAMES = ("water_v", "vo", "v", "V", "vy", "v_velocity")
UNITS = {  # to m/s
    "m/s": 1.0,
    "m s-1": 1.0,
    "m s^-1": 1.0,
    "m s**-1": 1.0,
    "m.s-1": 1.0,
    "m.s**-1": 1.0,
    "ms-1": 1.0,
    "meter/second": 1.0,
    "meters/second": 1.0,
    "meter second-1": 1.0,
    "cm/s": 0.01,
    "cm s-1": 0.01,
    "cm.s-1": 0.01,
    "centimeter/second": 0.01,
    "mm/s": 0.001,
    "mm s-1": 0.001,
    "knot": 0.514444,
    "knots": 0.514444,
    "kt": 0.514444,
}
LENGTH = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "km": 1000.0, "cm": 0.01}


def _units(attrs, what: str, table: dict[str, float], where: str) -> float:
    unit = str(attrs.get("units", "")).strip()
    if not unit:
        raise ValueError(f"{where}: {what} has no 'units' attribute")
    key = unit if unit in table else unit.lower()
    if key not in table:
        raise ValueError(f"{where}: {what} has units '{unit}', not one of {', '.join(sorted(set(table)))}")
    return table[key]


def _find_variable(ds, standard_names, names, what: str, where: str):
    for v in ds.data_vars.values():
        if v.attrs.get("standard_name") in standard_names:
            return v
    for n in names:
        if n in ds.data_vars:
            return ds[n]
    raise ValueError(
        f"{where}: no {what} velocity (standard_name {' or '.join(standard_names[:2])}, or a variable named "
        f"{', '.join(names)}); variables: {', '.join(map(str, ds.data_vars)) or 'none'}"
    )


def _axis_role(ds, dim: str) -> str:
    """'t', 'z', 'y', 'x', 'lat' or 'lon' for a dimension, from its coordinate's attributes or name."""
    c = ds[dim] if dim in ds.variables else None
    attrs = c.attrs if c is not None else {}
    sn, ax, name = attrs.get("standard_name", ""), str(attrs.get("axis", "")).upper(), dim.lower()
    if sn == "time" or ax == "T" or name in ("time", "t", "ocean_time"):
        return "t"
    if sn in ("depth", "height") or ax == "Z" or name in ("depth", "z", "lev", "level", "deptht"):
        return "z"
    if sn == "latitude" or name in ("lat", "latitude", "nav_lat"):
        return "lat"
    if sn == "longitude" or name in ("lon", "longitude", "nav_lon"):
        return "lon"
    if sn == "projection_y_coordinate" or ax == "Y" or name in ("y", "northing"):
        return "y"
    if sn == "projection_x_coordinate" or ax == "X" or name in ("x", "easting"):
        return "x"
    raise ValueError(f"dimension '{dim}' is not time, depth, y/latitude or x/longitude")


def _origin(origin: str, where: str) -> tuple[float, float]:
    try:
        lat, lon = (float(s) for s in origin.split(","))
    except ValueError:
        raise ValueError(
            f"{where}: a longitude/latitude grid needs the origin of odom as 'lat,lon' in degrees (got '{origin}')"
        ) from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 360.0):
        raise ValueError(f"{where}: origin '{origin}' is not a latitude in [-90, 90] and a longitude")
    return lat, lon


def tangent_plane(lat0: float, lon0: float):
    """(lon, lat) [deg] -> (x east, y north) [m] about the origin: pyproj's azimuthal equidistant
    projection on WGS84 (distances from the origin true)."""
    from pyproj import Transformer

    return Transformer.from_crs(
        "EPSG:4326", f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
    ).transform


def read_netcdf(path: Path, origin: str = "", depth: float = 0.0, time_origin: str = "") -> Grid:
    import xarray as xr

    where = str(path)
    try:
        ds = xr.open_dataset(path)
    except Exception as exc:  # noqa: BLE001 - every reader error becomes one line naming the file
        raise ValueError(f"{where}: cannot read as NetCDF ({type(exc).__name__}: {exc})") from None
    with ds:
        uvar = _find_variable(ds, EAST, U_NAMES, "eastward", where)
        vvar = _find_variable(ds, NORTH, V_NAMES, "northward", where)
        if uvar.dims != vvar.dims:
            raise ValueError(f"{where}: {uvar.name} has dimensions {uvar.dims}, {vvar.name} {vvar.dims}")
        try:
            roles = {_axis_role(ds, d): d for d in uvar.dims}
        except ValueError as exc:
            raise ValueError(f"{where}: {uvar.name}: {exc}") from None
        if len(roles) != len(uvar.dims):
            raise ValueError(f"{where}: {uvar.name}'s dimensions {uvar.dims} name one axis twice")
        horiz = ("lat" in roles or "y" in roles) and ("lon" in roles or "x" in roles)
        if not horiz or ("lat" in roles) != ("lon" in roles):
            raise ValueError(f"{where}: {uvar.name} needs a y and an x axis, both metric or both lon/lat: {uvar.dims}")
        scale_u = _units(uvar.attrs, uvar.name, UNITS, where)
        scale_v = _units(vvar.attrs, vvar.name, UNITS, where)
        u, v = uvar, vvar
        if "z" in roles:
            zdim = roles.pop("z")
            levels = np.asarray(ds[zdim].values, dtype=float)
            if not (levels.min() <= depth <= levels.max()):
                raise ValueError(
                    f"{where}: depth {depth:g} m is outside the levels {levels.min():g} to {levels.max():g} m"
                )
            u = u.interp({zdim: depth}) if len(levels) > 1 else u.isel({zdim: 0})
            v = v.interp({zdim: depth}) if len(levels) > 1 else v.isel({zdim: 0})
        # time: run seconds from the time origin
        if "t" in roles:
            tdim = roles["t"]
            tv = ds[tdim].values
            if np.issubdtype(tv.dtype, np.datetime64):
                t0 = np.datetime64(time_origin) if time_origin else tv[0]
                t = (tv - t0) / np.timedelta64(1, "ns") * 1e-9
            else:
                t = np.asarray(tv, dtype=float) - (float(time_origin) if time_origin else float(tv[0]))
        else:
            tdim, t = None, np.zeros(1)
        ydim = roles.get("y") or roles["lat"]
        xdim = roles.get("x") or roles["lon"]
        order = [d for d in (tdim, ydim, xdim) if d is not None]
        U = np.asarray(u.transpose(*order).values, dtype=float) * scale_u
        V = np.asarray(v.transpose(*order).values, dtype=float) * scale_v
        if tdim is None:
            U, V = U[None], V[None]
        yv = np.asarray(ds[ydim].values, dtype=float)
        xv = np.asarray(ds[xdim].values, dtype=float)
        if "lat" in roles:
            lat0, lon0 = _origin(origin, where)
            fwd = tangent_plane(lat0, lon0)
            lon = np.where(xv - lon0 > 180.0, xv - 360.0, xv)  # 0..360 longitudes about the origin
            x = np.asarray(fwd(lon, np.full_like(lon, lat0))[0])
            y = np.asarray(fwd(np.full_like(yv, lon0), yv)[1])
            names = ("latitude", "longitude")
        else:
            y = yv * _units(ds[ydim].attrs, ydim, LENGTH, where) if "units" in ds[ydim].attrs else yv
            x = xv * _units(ds[xdim].attrs, xdim, LENGTH, where) if "units" in ds[xdim].attrs else xv
            names = ("y", "x")
        return _grid(t, y, x, U, V, where, (tdim or "time", *names), (np.atleast_1d(t), yv, xv))


def _grid(t, y, x, U, V, where, names, shown) -> Grid:
    """Flip decreasing axes, refuse land (NaN or fill) cells naming the first, build the Grid."""
    for axis, a in ((0, t), (1, y), (2, x)):
        if len(a) > 1 and np.all(np.diff(a) < 0):
            sl = [slice(None)] * 3
            sl[axis] = slice(None, None, -1)
            U, V = U[tuple(sl)], V[tuple(sl)]
            if axis == 0:
                t = t[::-1]
            elif axis == 1:
                y, shown = y[::-1], (shown[0], shown[1][::-1], shown[2])
            else:
                x, shown = x[::-1], (shown[0], shown[1], shown[2][::-1])
    bad = ~(np.isfinite(U) & np.isfinite(V))
    if bad.any():
        k, j, i = (int(q) for q in np.argwhere(bad)[0])
        raise ValueError(
            f"{where}: {int(bad.sum())} land or missing cell(s) (NaN or fill value), the first at "
            f"{names[0]} {shown[0][k]:g}, {names[1]} {shown[1][j]:g}, {names[2]} {shown[2][i]:g} "
            f"(index [{k}, {j}, {i}]): cut the grid to water, or fill it"
        )
    return Grid(t, y, x, U, V, where)


def read_npz(path: Path) -> Grid:
    where = str(path)
    try:
        data = np.load(path)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"{where}: cannot read as .npz ({type(exc).__name__}: {exc})") from None
    with data:
        missing = [k for k in ("x", "y", "u", "v") if k not in data.files]
        if missing:
            raise ValueError(f"{where}: missing array(s) {', '.join(missing)} (it has {', '.join(data.files)})")
        x, y = np.asarray(data["x"], float), np.asarray(data["y"], float)
        t = np.asarray(data["t"], float) if "t" in data.files else np.zeros(1)
        U, V = np.asarray(data["u"], float), np.asarray(data["v"], float)
    if U.ndim == 2:
        U, V = U[None], V[None]
    return _grid(t, y, x, U, V, where, ("t", "y", "x"), (t, y, x))


CSV_TIME = ("timestamp", "time", "t")
CSV_SUFFIX = {"_meter_per_sec": 1.0, "_m_per_s": 1.0, "_m_s": 1.0, "_cm_per_sec": 0.01, "_cm_per_s": 0.01, "": 1.0}


def _csv_column(names: list[str], standard: tuple[str, ...], plain: tuple[str, ...], what: str, where: str):
    """(column, scale to m/s): a CF standard name with an optional unit suffix
    (eastward_sea_water_velocity_meter_per_sec, as Gazebo's ocean-current worlds), or a plain name (m/s)."""
    for n in names:
        for sn in standard:
            if n.startswith(sn) and n[len(sn) :] in CSV_SUFFIX:
                return n, CSV_SUFFIX[n[len(sn) :]]
    for n in names:
        if n in plain:
            return n, 1.0
    raise ValueError(
        f"{where}: no {what} velocity column ({standard[0]}[_meter_per_sec] or {', '.join(plain)}); "
        f"columns: {', '.join(names)}"
    )


def read_csv(path: Path, origin: str = "", depth: float = 0.0, time_origin: str = "") -> Grid:
    """Gazebo's environment-preload CSV (gz-sim EnvironmentPreload): a header row, then one row per
    point of a full grid, in any order: a time column [s] (timestamp, time or t), x, y, z [m] (z up,
    so the level is taken at z = -depth) or latitude, longitude [deg] (and altitude or z), and the
    velocity columns."""
    where = str(path)
    try:
        with open(path, newline="") as fh:
            header = [h.strip() for h in fh.readline().split(",")]
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{where}: cannot read as CSV ({type(exc).__name__}: {exc})") from None
    if data.shape[1] != len(header):
        raise ValueError(f"{where}: {len(header)} column names but {data.shape[1]} values per row")
    col = {h: data[:, i] for i, h in enumerate(header)}
    low = {h.lower(): h for h in header}
    tname = next((low[n] for n in CSV_TIME if n in low), None)
    spherical = "latitude" in low and "longitude" in low
    yname, xname = (low["latitude"], low["longitude"]) if spherical else (low.get("y"), low.get("x"))
    if xname is None or yname is None:
        raise ValueError(f"{where}: no x and y (or latitude and longitude) columns; columns: {', '.join(header)}")
    zname = next((low[n] for n in ("z", "altitude") if n in low), None)
    uname, su = _csv_column(header, EAST, U_NAMES, "eastward", where)
    vname, sv = _csv_column(header, NORTH, V_NAMES, "northward", where)
    axes = [np.unique(col[n]) if n else np.zeros(1) for n in (tname, zname, yname, xname)]
    shape = tuple(len(a) for a in axes)
    if data.shape[0] != int(np.prod(shape)):
        raise ValueError(
            f"{where}: {data.shape[0]} rows do not make a full grid of {' x '.join(map(str, shape))} "
            "(time, z, y, x) points: every combination once"
        )
    idx = tuple(
        np.searchsorted(a, col[n]) if n else np.zeros(data.shape[0], int)
        for a, n in zip(axes, (tname, zname, yname, xname))
    )
    seen = np.zeros(shape, dtype=bool)
    seen[idx] = True
    if not seen.all():
        k = tuple(int(q) for q in np.argwhere(~seen)[0])
        raise ValueError(f"{where}: the point {k} (time, z, y, x indices) is missing and another repeated")
    U = np.empty(shape)
    V = np.empty(shape)
    U[idx], V[idx] = col[uname] * su, col[vname] * sv
    t, z, yv, xv = axes
    if len(z) > 1:
        level = -depth
        if not (z[0] <= level <= z[-1]):
            raise ValueError(
                f"{where}: depth {depth:g} m (z = {level:g} m) is outside the levels z {z[0]:g} to {z[-1]:g} m"
            )
        j = min(int(np.searchsorted(z, level, side="right")) - 1, len(z) - 2)
        w = (level - z[j]) / (z[j + 1] - z[j])
        U, V = (1 - w) * U[:, j] + w * U[:, j + 1], (1 - w) * V[:, j] + w * V[:, j + 1]
    else:
        U, V = U[:, 0], V[:, 0]
    t = t - (float(time_origin) if time_origin else t[0])
    if spherical:
        lat0, lon0 = _origin(origin, where)
        fwd = tangent_plane(lat0, lon0)
        x = np.asarray(fwd(xv, np.full_like(xv, lat0))[0])
        y = np.asarray(fwd(np.full_like(yv, lon0), yv)[1])
        names = ("time", "latitude", "longitude")
    else:
        x, y, names = xv, yv, ("time", "y", "x")
    return _grid(t, y, x, U, V, where, names, (t, yv, xv))


def read_flow_file(path: str | Path, origin: str = "", depth: float = 0.0, time_origin: str = "") -> Grid:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"flow file '{path}' does not exist")
    if path.suffix == ".npz":
        return read_npz(path)
    if path.suffix in (".nc", ".nc4", ".netcdf", ".cdf"):
        return read_netcdf(path, origin, depth, time_origin)
    if path.suffix == ".csv":
        return read_csv(path, origin, depth, time_origin)
    raise ValueError(f"flow file '{path}': unknown format '{path.suffix}' (.nc NetCDF, .csv Gazebo, .npz)")


def write_netcdf(flow, path: str | Path, x, y, t, time_origin: str = "2000-01-01T00:00:00") -> Path:
    """Any flow (sample(x, y, t)) on the grid x, y [m] at times t [s] to a CF-1.8 NetCDF file: u, v
    as eastward/northward_sea_water_velocity [m s-1] on (time, y, x) with projection_x/y
    coordinates in metres; times as 'seconds since time_origin'."""
    import xarray as xr

    x, y, t = (np.asarray(a, dtype=float) for a in (x, y, t))
    X, Y = np.meshgrid(x, y)
    U = np.empty((len(t), len(y), len(x)))
    V = np.empty_like(U)
    for k, tk in enumerate(t):
        s = flow.sample(X, Y, float(tk))
        U[k], V[k] = s.u, s.v
    vel = {"units": "m s-1", "coordinates": "time y x"}
    ds = xr.Dataset(
        {
            "u": (("time", "y", "x"), U, {"standard_name": "eastward_sea_water_velocity", **vel}),
            "v": (("time", "y", "x"), V, {"standard_name": "northward_sea_water_velocity", **vel}),
        },
        coords={
            "time": ("time", t, {"standard_name": "time", "units": f"seconds since {time_origin}", "axis": "T"}),
            "y": ("y", y, {"standard_name": "projection_y_coordinate", "units": "m", "axis": "Y"}),
            "x": ("x", x, {"standard_name": "projection_x_coordinate", "units": "m", "axis": "X"}),
        },
        attrs={
            "Conventions": "CF-1.8",
            "title": f"{type(flow).__name__} on a grid",
            "source": "CephaloBot ll_sim.flow_files.write_netcdf",
            "comment": "x east, y north of the odom origin (REP-103)",
        },
    )
    path = Path(path)
    for name in ("u", "v", "x", "y", "time"):
        ds[name].encoding.update({"dtype": "float64", "_FillValue": None})
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def degrees_per_metre(lat0: float) -> tuple[float, float]:
    """(lon, lat) degrees per metre at a latitude on WGS84 (the prime-vertical and meridional radii
    of curvature): the tests' lon/lat files, independent of pyproj."""
    a, f = 6378137.0, 1.0 / 298.257223563
    e2 = f * (2.0 - f)
    s2 = math.sin(math.radians(lat0)) ** 2
    n = a / math.sqrt(1.0 - e2 * s2)
    m = a * (1.0 - e2) / (1.0 - e2 * s2) ** 1.5
    return 180.0 / (math.pi * n * math.cos(math.radians(lat0))), 180.0 / (math.pi * m)
