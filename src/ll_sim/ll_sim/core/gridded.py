"""A flow given as data: velocity (u, v) on a regular (tensor) grid in (t, y, x), odom metres and
run seconds, evaluated by a tricubic interpolant whose derivatives are its own exact derivatives.

The interpolant is the tensor product of not-a-knot cubic splines along x, y and t: C2 in each
variable, values with error O(h^4) and first derivatives O(h^3) on a smooth field (h the spacing;
docs/flows.md has the measured orders). It is written in Hermite form: at load, the splines give
each node its 8 values f, f_x, f_y, f_xy, f_t, f_tx, f_ty, f_txy (the tensor spline is the Hermite
interpolant of its own node derivatives), and the kernel below evaluates the 64-term tricubic
Hermite patch of the cell that holds a point, and its x, y and t derivatives. One kernel for one
vehicle and for a batch (points of any shape; the time is one for all). A grid with one time is a
steady flow (u_t = v_t = 0).

Outside the grid, by policy: 'error' (ValueError naming the point and the grid), 'hold' (the value
at the nearest point of the grid; zero derivative across the edge held) or 'uniform' (u0, v0 and
zero derivatives). `outside` counts the points evaluated outside the grid (the sim's diagnostics).
Pure: numpy, scipy (the splines at load) and numba; no ROS, no file formats (flow_files)."""

from __future__ import annotations

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)

POLICIES = ("error", "hold", "uniform")


def node_derivatives(f: np.ndarray, coords: np.ndarray, axis: int) -> np.ndarray:
    """d f / d coord at the nodes of a not-a-knot cubic spline along `axis` (zero for one node,
    the chord for two, the parabola for three, as scipy's CubicSpline)."""
    if len(coords) < 2:
        return np.zeros_like(f)
    from scipy.interpolate import CubicSpline

    return CubicSpline(coords, f, axis=axis, bc_type="not-a-knot")(coords, 1)


def hermite_coefficients(t: np.ndarray, y: np.ndarray, x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(nt, ny, nx, 8): f, f_x, f_y, f_xy, f_t, f_tx, f_ty, f_txy at each node (index dx + 2 dy + 4 dt)."""
    out = np.empty(f.shape + (8,))
    fx = node_derivatives(f, x, 2)
    for dt, g in ((0, f), (1, node_derivatives(f, t, 0))):
        gx = fx if dt == 0 else node_derivatives(g, x, 2)
        out[..., 4 * dt + 0] = g
        out[..., 4 * dt + 1] = gx
        out[..., 4 * dt + 2] = node_derivatives(g, y, 1)
        out[..., 4 * dt + 3] = node_derivatives(gx, y, 1)
    return out


@numba.njit(cache=True, inline="always")
def _basis(axis, p):
    """Cell, Hermite weights (value and d/dp) of the two end values and two end slopes at p, and
    whether p lies outside the axis (p is clamped to it)."""
    n = axis.shape[0]
    out = not (axis[0] <= p <= axis[n - 1])  # NaN too: refused under outside:=error, NaN under hold
    p = min(max(p, axis[0]), axis[n - 1])
    i = np.searchsorted(axis, p) - 1
    i = min(max(i, 0), n - 2)
    h = axis[i + 1] - axis[i]
    s = (p - axis[i]) / h
    s2 = s * s
    s3 = s2 * s
    w = np.empty(4)  # value weights: f_i, slope_i, f_i+1, slope_i+1
    d = np.empty(4)  # their d/dp
    w[0] = 2.0 * s3 - 3.0 * s2 + 1.0
    w[1] = (s3 - 2.0 * s2 + s) * h
    w[2] = -2.0 * s3 + 3.0 * s2
    w[3] = (s3 - s2) * h
    d[0] = (6.0 * s2 - 6.0 * s) / h
    d[1] = 3.0 * s2 - 4.0 * s + 1.0
    d[2] = (-6.0 * s2 + 6.0 * s) / h
    d[3] = 3.0 * s2 - 2.0 * s
    return i, w, d, out


@numba.njit(cache=True)
def _evaluate(t_axis, y_axis, x_axis, coef, xs, ys, t, policy, u0, v0, out):
    """out (8, P): u, v, u_x, u_y, u_t, v_x, v_y, v_t at points (xs, ys) at time t; coef
    (2, nt, ny, nx, 8). Returns the number of points outside the grid and the first one's index."""
    nt = t_axis.shape[0]
    steady = nt == 1
    if steady:
        k = 0
        wt = np.zeros(4)
        dtw = np.zeros(4)
        wt[0] = 1.0
        t_out = False
    else:
        k, wt, dtw, t_out = _basis(t_axis, t)
    n_out = 0
    first = -1
    for p in range(xs.shape[0]):
        j, wy, dy, y_out = _basis(y_axis, ys[p])
        i, wx, dx, x_out = _basis(x_axis, xs[p])
        if x_out or y_out or t_out:
            n_out += 1
            if first < 0:
                first = p
            if policy == 2:  # uniform
                out[0, p] = u0
                out[1, p] = v0
                for r in range(2, 8):
                    out[r, p] = 0.0
                continue
        # hold (and error, which the caller raises on): clamped, the held direction's rate zero
        if x_out:
            dx[:] = 0.0
        if y_out:
            dy[:] = 0.0
        if t_out:
            dtw[:] = 0.0
        for c in range(2):
            val = 0.0
            fx = 0.0
            fy = 0.0
            ft = 0.0
            for a in range(2):  # time node k + a: value weight wt[2a], slope weight wt[2a + 1]
                if steady and a == 1:
                    break
                for b in range(2):  # y node j + b
                    for e in range(2):  # x node i + e
                        cf = coef[c, k + a, j + b, i + e]
                        for ddt in range(2):
                            if steady and ddt == 1:
                                break
                            for ddy in range(2):
                                for ddx in range(2):
                                    q = cf[ddx + 2 * ddy + 4 * ddt]
                                    bx = wx[2 * e + ddx]
                                    by = wy[2 * b + ddy]
                                    bt = wt[2 * a + ddt]
                                    val += q * bx * by * bt
                                    fx += q * dx[2 * e + ddx] * by * bt
                                    fy += q * bx * dy[2 * b + ddy] * bt
                                    if not steady:
                                        ft += q * bx * by * dtw[2 * a + ddt]
            if c == 0:
                out[0, p] = val
                out[2, p] = fx
                out[3, p] = fy
                out[4, p] = ft
            else:
                out[1, p] = val
                out[5, p] = fx
                out[6, p] = fy
                out[7, p] = ft
    return n_out, first


class OutsideGrid(ValueError):
    """A point outside the grid under outside:=error (the sim node ends its run with an ERROR)."""


class Grid:
    """Velocity on a grid: axes t [s] (run time), y, x [m] (odom), strictly increasing; u, v
    (nt, ny, nx) [m/s], finite. `where` names the source in messages."""

    def __init__(self, t, y, x, u, v, where: str = "the grid") -> None:
        self.t, self.y, self.x = (np.ascontiguousarray(a, dtype=float) for a in (t, y, x))
        self.u, self.v = (np.asarray(a, dtype=float) for a in (u, v))
        self.where = where
        for name, a, least in (("time", self.t, 1), ("y", self.y, 2), ("x", self.x, 2)):
            if a.ndim != 1 or len(a) < least:
                raise ValueError(f"{where}: the {name} axis needs at least {least} value(s), got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{where}: the {name} axis holds a non-finite value")
            steps = np.diff(a)
            if np.any(steps <= 0):
                k = int(np.argmax(steps <= 0))
                raise ValueError(
                    f"{where}: the {name} axis is not strictly increasing at index {k + 1} ({a[k]!r} then {a[k + 1]!r})"
                )
        shape = (len(self.t), len(self.y), len(self.x))
        for name, a in (("u", self.u), ("v", self.v)):
            if a.shape != shape:
                raise ValueError(f"{where}: {name} has shape {a.shape}, the axes (t, y, x) give {shape}")

    def span(self) -> tuple[float, float]:
        return float(self.t[0]), float(self.t[-1])


class GriddedField:
    """The interpolant of a Grid (see the module's docstring); GriddedFlow (flow.py) wraps it."""

    def __init__(self, grid: Grid, policy: str = "error", u0: float = 0.0, v0: float = 0.0) -> None:
        if policy not in POLICIES:
            raise ValueError(f"outside policy '{policy}' is not one of {', '.join(POLICIES)}")
        self.grid = grid
        self.policy, self._policy = policy, POLICIES.index(policy)
        self.u0, self.v0 = float(u0), float(v0)
        g = grid
        self.coef = np.ascontiguousarray(
            np.stack([hermite_coefficients(g.t, g.y, g.x, g.u), hermite_coefficients(g.t, g.y, g.x, g.v)])
        )
        self.outside = 0  # points evaluated outside the grid so far
        self.last_outside: tuple[float, float, float] | None = None

    def check_span(self, t0: float, t1: float) -> None:
        """Refuse a run [t0, t1] (run seconds) that the grid's times do not cover (a steady grid
        covers every run)."""
        if len(self.grid.t) == 1:
            return
        a, b = self.grid.span()
        if t0 < a - 1e-9 or t1 > b + 1e-9:
            raise ValueError(
                f"{self.grid.where}: the run spans {t0:g} to {t1:g} s, the file's times {a:g} to {b:g} s "
                "(run seconds from the time origin)"
            )

    def sample(self, x, y, t: float):
        from .flow import FlowSample  # flow.py registers this module's flow (a cycle at import)

        xb, yb = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = xb.shape
        xs, ys = np.ascontiguousarray(xb).reshape(-1), np.ascontiguousarray(yb).reshape(-1)
        out = np.empty((8, xs.shape[0]))
        g = self.grid
        n_out, first = _evaluate(g.t, g.y, g.x, self.coef, xs, ys, float(t), self._policy, self.u0, self.v0, out)
        if n_out:
            self.outside += n_out
            self.last_outside = (float(xs[first]), float(ys[first]), float(t))
            if self._policy == 0:
                raise OutsideGrid(
                    f"{g.where}: the point x = {xs[first]:.4g} m, y = {ys[first]:.4g} m at t = {float(t):.4g} s is "
                    f"outside the grid (x {g.x[0]:g} to {g.x[-1]:g} m, y {g.y[0]:g} to {g.y[-1]:g} m, "
                    f"t {g.t[0]:g} to {g.t[-1]:g} s); outside:=hold or uniform to go on"
                )
        return FlowSample(*(out[r].reshape(shape) for r in range(8)))


_FIELDS: dict[tuple, GriddedField] = {}


def load_field(file: str, origin: str, depth: float, time_origin: str, outside: str, u0: float, v0: float):
    """The field of a file, read once per process and setting (a batch's vehicles share it); read
    again when the file changed."""
    from pathlib import Path

    from ll_sim.flow_files import read_flow_file  # file formats (xarray, pyproj) outside the core

    p = Path(file)
    key = (str(p.resolve()), p.stat().st_mtime_ns if p.exists() else 0, origin, depth, time_origin, outside, u0, v0)
    if key not in _FIELDS:
        _FIELDS[key] = GriddedField(read_flow_file(p, origin, depth, time_origin), outside, u0, v0)
    return _FIELDS[key]
