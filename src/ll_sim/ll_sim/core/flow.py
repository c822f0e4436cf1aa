"""Background flows in the odom frame, in a registry (FLOWS): the letter's time-dependent double
gyre (eq. 18), a Karman vortex street, a uniform current and still water. Each returns the velocity
and its first derivatives, which the hull model needs for the rate of change of the relative flow
seen by a moving section (eq. 17).

A flow is one frozen dataclass plus one FLOWS entry: its fields (with `flow_field` metadata: a
description and a range) are its parameters, and the sim node declares `<flow>.<field>` from them.

A batch of N vehicles (scripts/study) evaluates points of shape (P, N). Vehicles whose flows differ
only in their parameters share one flow whose fields are (N,) arrays (stack_flows): the same
arithmetic, broadcast, for a class marked `batchable`.

The uniform current and the double gyre are also compiled (numba): `flow_kernel` names the
kernel and its parameters, and the sim's RK4 (ll_sim.core.dynamics) calls `along_kernel` at each
station inside its compiled loop; DoubleGyre.along and DoubleGyre.sample are the kernels over
arrays (along_kernel and sample_kernel, both on one _gyre_velocity), so the formula is written
once. Other flows are called from Python at each RK4 stage."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar, NamedTuple, Protocol

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.elementary import sincos
from ll_description.core.kernels import kernel_array
from ll_description.core.settings import setting, specs

# The compiled flows (along_kernel's `kind`); EXTERNAL: evaluated in Python (flow.along).
EXTERNAL, UNIFORM, GYRE = -1, 0, 1
N_KERNEL_PARAMS = 4


@numba.njit(cache=True, inline="always")
def time_terms(kind, p, t):
    """What a compiled flow's along_kernel needs of the time t, computed once per instant (GYRE:
    a(t) = eps sin(omega t + phase) and its rate, eq. 18)."""
    if kind == UNIFORM:
        return 0.0, 0.0
    wt = p[2] * t + p[3]
    return p[1] * math.sin(wt), p[1] * p[2] * math.cos(wt)


@numba.njit(cache=True, inline="always")
def _gyre_velocity(p, tt, x, y):
    """The double gyre's velocity at (x, y) (eq. 18: f = a x^2 + b x, a = eps sin(omega t + phase),
    b = 1 - 2a; u = -pi A sin(pi f) cos(pi y), v = pi A cos(pi f) sin(pi y) df/dx) and the terms
    its derivatives reuse: (u, v, a, a_t, b_t, f_x, sin pi f, cos pi f, sin pi y, cos pi y, pi A)."""
    pi = math.pi
    a, a_t = tt
    b = 1.0 - 2.0 * a
    b_t = -2.0 * a_t
    f_x = 2.0 * a * x + b
    pf = pi * ((a * x + b) * x)
    py = pi * y
    sf, cf = sincos(pf)
    sy, cy = sincos(py)
    piA = pi * p[0]
    u = -piA * sf * cy
    v = piA * cf * sy * f_x
    return u, v, a, a_t, b_t, f_x, sf, cf, sy, cy, piA


@numba.njit(cache=True, inline="always")
def along_kernel(kind, p, tt, x, y, xd, yd):
    """(u, v, du/dt, dv/dt) of a compiled flow at one point (x, y) moving with (xd, yd): the
    local plus convective rates, as Flow.along. p: the flow's N_KERNEL_PARAMS parameters
    (UNIFORM: u0, v0; GYRE: A, epsilon, omega, phase of eq. 18); tt: time_terms(kind, p, t)."""
    if kind == UNIFORM:
        return p[0], p[1], 0.0, 0.0
    u, v, a, a_t, b_t, f_x, sf, cf, sy, cy, piA = _gyre_velocity(p, tt, x, y)
    pi = math.pi
    g = (a_t * x + b_t) * x + f_x * xd  # f_t + f_x xd: rate of f along the path
    cfcy = cf * cy
    sfsy = sf * sy
    du = (pi * piA) * (sfsy * yd - cfcy * g)
    dv = piA * (sy * (cf * (2.0 * a_t * x + b_t + 2.0 * a * xd)) - pi * (sfsy * f_x * g) + pi * (cfcy * f_x * yd))
    return u, v, du, dv


@numba.njit(cache=True, inline="always")
def sample_kernel(kind, p, tt, x, y):
    """A compiled flow's velocity and its first derivatives at one point (x, y), as Flow.sample:
    (u, v, u_x, u_y, u_t, v_x, v_y, v_t); u and v are along_kernel's, bit for bit."""
    if kind == UNIFORM:
        return p[0], p[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    u, v, a, a_t, b_t, f_x, sf, cf, sy, cy, piA = _gyre_velocity(p, tt, x, y)
    pi = math.pi
    pi2A = pi * piA
    f_t = (a_t * x + b_t) * x
    f_xt = 2.0 * a_t * x + b_t
    u_x = -pi2A * cf * f_x * cy
    u_y = pi2A * sf * sy
    u_t = -pi2A * cf * f_t * cy
    v_x = piA * sy * (cf * (2.0 * a) - pi * sf * f_x * f_x)
    v_y = pi2A * cf * cy * f_x
    v_t = piA * sy * (cf * f_xt - pi * sf * f_t * f_x)
    return u, v, u_x, u_y, u_t, v_x, v_y, v_t


@numba.njit(cache=True)
def _along_points(kind, p, x, y, xd, yd, t, u, v, du, dv):
    """along_kernel at every point (flat arrays); p (n_points, N_KERNEL_PARAMS)."""
    for k in range(x.shape[0]):
        tt = time_terms(kind, p[k], t)
        u[k], v[k], du[k], dv[k] = along_kernel(kind, p[k], tt, x[k], y[k], xd[k], yd[k])


def _flat_points(params: np.ndarray, *arrays):
    """The kernels' view of arrays of one broadcast shape: (shape, the arrays flat, the parameters
    one row per point); params (K,) or, a stacked flow, (N, K) against points (P, N)."""
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    shape = np.broadcast_shapes(*(a.shape for a in arrays), params.shape[:-1])
    flat = [kernel_array(a, shape).ravel() for a in arrays]
    return shape, flat, kernel_array(params, shape + params.shape[-1:]).reshape(-1, params.shape[-1])


def _along_compiled(kind: int, params: np.ndarray, x, y, xd, yd, t: float):
    """along_kernel over arrays of one broadcast shape (_flat_points)."""
    shape, flat, p = _flat_points(params, x, y, xd, yd)
    out = [np.empty(flat[0].size) for _ in range(4)]
    _along_points(kind, p, *flat, float(t), *out)
    return tuple(o.reshape(shape) for o in out)


@numba.njit(cache=True)
def _sample_points(kind, p, x, y, t, out):
    """sample_kernel at every point (flat arrays) into out (8, n_points); p (n_points, N_KERNEL_PARAMS)."""
    for k in range(x.shape[0]):
        tt = time_terms(kind, p[k], t)
        (out[0, k], out[1, k], out[2, k], out[3, k], out[4, k], out[5, k], out[6, k], out[7, k]) = sample_kernel(
            kind, p[k], tt, x[k], y[k]
        )


def _sample_compiled(kind: int, params: np.ndarray, x, y, t: float) -> FlowSample:
    """sample_kernel over arrays of one broadcast shape (_flat_points)."""
    shape, (fx, fy), p = _flat_points(params, x, y)
    out = np.empty((8, fx.size))
    _sample_points(kind, p, fx, fy, float(t), out)
    return FlowSample(*(row.reshape(shape) for row in out))


def flow_kernel(flow) -> tuple[int, np.ndarray]:
    """(kind, parameters) of a compiled flow: parameters (N_KERNEL_PARAMS,), or (N, ...) for a
    stacked flow; (EXTERNAL, zeros) for any other flow."""
    fn = getattr(flow, "kernel_parameters", None)
    if fn is None:
        return EXTERNAL, np.zeros(N_KERNEL_PARAMS)
    return fn()


class FlowSample(NamedTuple):
    """Velocity [m/s] and its derivatives at points (arrays of one shape)."""

    u: np.ndarray
    v: np.ndarray
    u_x: np.ndarray
    u_y: np.ndarray
    u_t: np.ndarray
    v_x: np.ndarray
    v_y: np.ndarray
    v_t: np.ndarray


def flow_field(default: float, doc: str, lo: float | None = None, hi: float | None = None) -> Any:
    """A flow parameter: a setting (ll_description.core.settings) with its default, what it means
    (with its unit) and its inclusive range."""
    return setting(default, doc, lo=lo, hi=hi)


def sample_grid(flow, x: float, y: float, t: float, n: int, extent: float):
    """The flow's (u, v) on an n x n grid of half-width `extent` [m] centred on (x, y), for a viewer:
    (X, Y, U, V), each (n * n,). A gridded flow's count of points outside its grid is left as it was
    (these are not the hull's points); a point its policy refuses raises as in a run."""
    g = np.linspace(-extent, extent, n)
    X, Y = np.meshgrid(x + g, y + g)
    X, Y = X.ravel(), Y.ravel()
    field = getattr(flow, "field", None)
    kept = (field.outside, field.last_outside) if field is not None else None
    try:
        s = flow.sample(X, Y, t)
    finally:
        if kept is not None:
            field.outside, field.last_outside = kept
    return X, Y, np.broadcast_to(s.u, X.shape).astype(float), np.broadcast_to(s.v, X.shape).astype(float)


class Flow(Protocol):
    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample: ...

    def along(
        self, x: np.ndarray, y: np.ndarray, xd: np.ndarray, yd: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, du/dt, dv/dt) at points moving with velocity (xd, yd): the rates are the
        local plus convective change, u_t + u_x xd + u_y yd (what a moving hull section sees)."""
        ...


@dataclass(frozen=True)
class DoubleGyre:
    """phi(x, y, t) = A sin(pi f(x, t)) sin(pi y), f = a(t) x^2 + b(t) x,
    a = eps sin(omega t + phase), b = 1 - 2 a   (eq. 18; A = 0.1 m/s, eps = 0.3, omega = 1 rad/s;
    the phase, 0 in the letter, is ours: the study draws it). u_bg = -d phi / dy, v_bg = d phi / dx
    (letter, Sec. IV-A-3)."""

    A: float = flow_field(0.1, "amplitude A [m/s] (eq. 18)", 0.0, 10.0)
    epsilon: float = flow_field(0.3, "epsilon, the oscillation of the gyres' boundary (eq. 18)", 0.0, 10.0)
    omega: float = flow_field(1.0, "omega [rad/s] (eq. 18)", 0.0, 100.0)
    phase: float = flow_field(0.0, "phase of the oscillation at t = 0 [rad] (0 in the letter)", -10.0, 10.0)

    batchable: ClassVar[bool] = True

    def stream_function(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """phi itself (eq. 18; the tests' oracle of the velocity, its curl)."""
        a = self.epsilon * np.sin(self.omega * t + self.phase)
        f = a * x * x + (1.0 - 2.0 * a) * x
        return self.A * np.sin(math.pi * f) * np.sin(math.pi * y)

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        # the kernel's (sample_kernel): one implementation of eq. 18's velocity for the sim's
        # RK4, the sensors, the viewer's grid and the flow files
        return _sample_compiled(GYRE, self.kernel_parameters()[1], x, y, t)

    def kernel_parameters(self) -> tuple[int, np.ndarray]:
        return GYRE, _stacked(self.A, self.epsilon, self.omega, self.phase)

    def along(self, x, y, xd, yd, t):
        # The same derivatives as sample(), fused for the RK4 hot path (about half the operations).
        return _along_compiled(GYRE, self.kernel_parameters()[1], x, y, xd, yd, t)


def _stacked(*fields) -> np.ndarray:
    """A flow's kernel parameters, padded to N_KERNEL_PARAMS: (K,), or (N, K) when fields are (N,)."""
    cols = list(np.broadcast_arrays(*(np.asarray(f, dtype=float) for f in fields)))
    cols += [np.zeros_like(cols[0])] * (N_KERNEL_PARAMS - len(cols))
    return np.stack(cols, -1)


def _along(f: FlowSample, xd, yd):
    """(u, v, du/dt, dv/dt) along a path with velocity (xd, yd), from a flow's derivatives."""
    return f.u, f.v, f.u_t + f.u_x * xd + f.u_y * yd, f.v_t + f.v_x * xd + f.v_y * yd


@dataclass(frozen=True)
class KarmanStreet:
    """A Karman vortex street: two staggered rows of Lamb-Oseen vortices (circulation -Gamma in the
    row at y_c + h/2, +Gamma at y_c - h/2, spacing a, the lower row shifted by a/2), convected with
    the mean flow U along odom x; the wake a fish's lateral line exists for.

    Stream function (u = -d phi/dy, v = d phi/dx, as eq. 18), with z = x + i y and z_j a vortex of row j:
        phi = -U y + sum_j (Gamma_j / 2 pi) ln|sin(pi (z - z_j) / a)| + sum_jk (Gamma_j / 4 pi) E1(r_jk^2 / r_c^2)
    The first sum is the rows of point vortices in closed form; the E1 terms turn each into a
    Lamb-Oseen vortex, u_theta = Gamma / (2 pi r) (1 - exp(-r^2 / r_c^2)). They fall off as
    exp(-r^2 / r_c^2), so the five vortices nearest a point per row carry them exactly (the next is
    1.5 a away). Velocity and derivatives are analytic; the field is frozen in a frame moving with U,
    so d/dt = -U d/dx."""

    U: float = flow_field(0.1, "mean flow along odom x, which also convects the vortices [m/s]", -10.0, 10.0)
    Gamma: float = flow_field(0.25, "circulation of each vortex [m^2/s] (upper row clockwise)", -100.0, 100.0)
    spacing: float = flow_field(1.2, "distance a between vortices of one row [m]", 1e-3, 1e3)
    row_gap: float = flow_field(
        0.34, "distance h between the two rows [m] (h/a = 0.281: von Karman's stable street)", 0.0, 1e3
    )
    core_radius: float = flow_field(0.08, "Lamb-Oseen core radius r_c [m]", 1e-4, 1e2)
    y_center: float = flow_field(0.0, "odom y of the street's centre line [m]", -1e4, 1e4)
    x_phase: float = flow_field(0.0, "odom x of an upper-row vortex at t = 0 [m]", -1e4, 1e4)

    NEAR: ClassVar[int] = 2  # vortices each side of the nearest one that carry the core term

    def _rows(self, t: float):
        a = self.spacing
        x0 = self.x_phase + self.U * t
        return (
            (self.y_center + 0.5 * self.row_gap, -self.Gamma, x0),
            (self.y_center - 0.5 * self.row_gap, self.Gamma, x0 + 0.5 * a),
        )

    def _offsets(self, x, y, x0, y_row):
        """Offset from the nearest vortex of a row (dx in [-a/2, a/2]) and that vortex's index."""
        a = self.spacing
        dx = np.asarray(x, dtype=float) - x0
        k0 = np.round(dx / a)
        return dx - k0 * a, np.asarray(y, dtype=float) - y_row

    def stream_function(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        from scipy.special import exp1  # E1 only here (tests, plots); the velocity needs none

        a, c = self.spacing, self.core_radius**2
        phi = -self.U * np.asarray(y, dtype=float)
        for y_row, G, x0 in self._rows(t):
            dxn, dy = self._offsets(x, y, x0, y_row)
            wr, wi = math.pi * dxn / a, math.pi * dy / a
            with np.errstate(over="ignore"):
                ln_sin = np.where(
                    np.abs(wi) > 20.0,
                    np.abs(wi) - math.log(2.0),
                    0.5 * np.log(np.sin(wr) ** 2 + np.sinh(np.minimum(np.abs(wi), 20.0)) ** 2),
                )
            phi = phi + G / (2.0 * math.pi) * ln_sin
            for k in range(-self.NEAR, self.NEAR + 1):
                r2 = (dxn - k * a) ** 2 + dy**2
                phi = phi + G / (4.0 * math.pi) * exp1(np.maximum(r2 / c, 1e-300))
        return phi

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        a, c, n = self.spacing, self.core_radius**2, self.NEAR
        shape = np.broadcast(np.asarray(x, dtype=float), np.asarray(y, dtype=float)).shape
        u = np.full(shape, float(self.U))
        v, u_x, u_y, v_x, v_y = (np.zeros(shape) for _ in range(5))
        poles = math.pi * np.arange(-n, n + 1)
        for y_row, G, x0 in self._rows(t):
            dxn, dy = self._offsets(x, y, x0, y_row)
            # Far field: the row of point vortices, (u - i v) = -(i G / 2a) cot(w), w = pi (z - z_j) / a,
            # less its 2n+1 nearest vortices (carried below as Lamb-Oseen vortices).
            w = (math.pi / a) * (dxn + 1j * dy)
            S, dS = _cot_less_poles(w, poles)
            coef = -1j * G / (2.0 * a)
            g, dg = coef * S, coef * dS * (math.pi / a)  # u - i v and its z-derivative
            u, v = u + g.real, v - g.imag
            u_x, v_x, u_y, v_y = u_x + dg.real, v_x - dg.imag, u_y - dg.imag, v_y - dg.real
            K = G / (2.0 * math.pi)
            for k in range(-n, n + 1):
                ex = dxn - k * a
                F, Fp = _lamb_oseen(ex * ex + dy * dy, c)
                u, v = u - K * dy * F, v + K * ex * F
                u_x = u_x - 2.0 * K * dy * ex * Fp
                u_y = u_y - K * (F + 2.0 * dy * dy * Fp)
                v_x = v_x + K * (F + 2.0 * ex * ex * Fp)
                v_y = v_y + 2.0 * K * ex * dy * Fp
        return FlowSample(u, v, u_x, u_y, -self.U * u_x, v_x, v_y, -self.U * v_x)

    def along(self, x, y, xd, yd, t):
        return _along(self.sample(x, y, t), xd, yd)


def _cot_less_poles(w: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """S = cot(w) - sum_p 1/(w - p) over the poles p = k pi (|k| <= n) and dS/dw, without the
    cancellation at w -> 0 (series of cot(w) - 1/w) or the overflow far from the row."""
    others = poles[poles != 0.0]
    rest = sum(1.0 / (w - p) for p in others)
    drest = sum(1.0 / (w - p) ** 2 for p in others)
    small = np.abs(w) < 1e-3
    far = np.abs(w.imag) > 20.0
    ws = np.where(small | far, 0.5, w)  # placeholder where the closed form is not used
    with np.errstate(all="ignore"):
        cot = np.cos(ws) / np.sin(ws)
        csc2 = 1.0 / np.sin(ws) ** 2
    w2 = w * w
    cot_less = np.where(
        small, -w / 3.0 - w * w2 / 45.0 - 2.0 * w * w2 * w2 / 945.0, cot - 1.0 / np.where(small, 1.0, w)
    )
    dcot_less = np.where(
        small, -(1.0 / 3.0 + w2 / 15.0 + 2.0 * w2 * w2 / 189.0), -csc2 + 1.0 / np.where(small, 1.0, w2)
    )
    far_cot = -1j * np.sign(w.imag)
    cot_less = np.where(far, far_cot - 1.0 / np.where(small, 1.0, w), cot_less)
    dcot_less = np.where(far, 1.0 / np.where(small, 1.0, w2), dcot_less)
    return cot_less - rest, dcot_less + drest


def _lamb_oseen(r2: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
    """F = (1 - exp(-r^2/c)) / r^2 and dF/d(r^2), so that u_theta = Gamma r F / (2 pi); series near r = 0."""
    s = r2 / c
    small = s < 1e-3
    r2s = np.where(small, 1.0, r2)
    ss = np.where(small, 1.0, s)
    F = np.where(small, (1.0 - s / 2.0 + s * s / 6.0) / c, -np.expm1(-ss) / r2s)
    Fp = np.where(small, (-0.5 + s / 3.0 - s * s / 8.0) / (c * c), (ss * np.exp(-ss) + np.expm1(-ss)) / (r2s * r2s))
    return F, Fp


@dataclass(frozen=True)
class UniformFlow:
    """A steady uniform current [m/s] in odom."""

    u0: float = flow_field(0.0, "current towards odom x (east) [m/s]", -10.0, 10.0)
    v0: float = flow_field(0.0, "current towards odom y (north) [m/s]", -10.0, 10.0)

    batchable: ClassVar[bool] = True

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        z = np.zeros_like(np.asarray(x, dtype=float))
        return FlowSample(z + self.u0, z + self.v0, z, z, z, z, z, z)

    def kernel_parameters(self) -> tuple[int, np.ndarray]:
        return UNIFORM, _stacked(self.u0, self.v0)

    def along(self, x, y, xd, yd, t):
        z = np.zeros_like(np.asarray(x, dtype=float))
        return z + self.u0, z + self.v0, z, z


@dataclass(frozen=True)
class StillWater(UniformFlow):
    """No background flow (a uniform current of zero, with no parameters of its own)."""

    u0: ClassVar[float] = 0.0
    v0: ClassVar[float] = 0.0


from .gridded import POLICIES, load_field  # noqa: E402 (gridded needs FlowSample above)


@dataclass(frozen=True)
class GriddedFlow:
    """A flow from a data file (an ocean model's NetCDF, a CFD or PIV export): velocity on a grid in
    (t, y, x), read once, evaluated by a tricubic spline with its exact derivatives
    (ll_sim.core.gridded; the formats: ll_sim.flow_files; docs/flows.md)."""

    file: str = setting("", "flow data file: CF NetCDF (.nc) or .npz (docs/flows.md)")
    origin: str = setting("", "odom's origin as 'lat,lon' [deg], for a longitude/latitude grid")
    depth: float = flow_field(0.0, "depth of the level [m, down], for a file with a depth axis", 0.0, 12000.0)
    time_origin: str = setting("", "the file's time at the run's t = 0 (ISO 8601); '': its first time")
    outside: str = setting(
        "error", "outside the grid: error, hold (the nearest edge's value) or uniform (u0, v0)", choices=POLICIES
    )
    u0: float = flow_field(0.0, "outside:=uniform: current towards odom x [m/s]", -10.0, 10.0)
    v0: float = flow_field(0.0, "outside:=uniform: current towards odom y [m/s]", -10.0, 10.0)

    def __post_init__(self) -> None:
        if not self.file:
            raise ValueError("flow 'gridded' needs a file (gridded.file, --flow-file)")
        field = load_field(self.file, self.origin, self.depth, self.time_origin, self.outside, self.u0, self.v0)
        object.__setattr__(self, "field", field)

    def check_span(self, t0: float, t1: float) -> None:
        self.field.check_span(t0, t1)

    def sample(self, x, y, t: float) -> FlowSample:
        return self.field.sample(x, y, t)

    def along(self, x, y, xd, yd, t):
        return _along(self.sample(x, y, t), xd, yd)


# The registry: a flow is one class above plus one entry here.
FLOWS: dict[str, type] = {
    "double_gyre": DoubleGyre,
    "karman_street": KarmanStreet,
    "uniform": UniformFlow,
    "none": StillWater,
    "gridded": GriddedFlow,
}


def stack_flows(flows: list) -> Flow:
    """One flow for a batch of vehicles: the flow itself when all are equal, else (a batchable
    class) the same class with each parameter an (N,) array, entry i vehicle i's (points (P, N))."""
    first = flows[0]
    if all(f == first for f in flows):
        return first
    cls = type(first)
    if not all(type(f) is cls for f in flows) or not getattr(cls, "batchable", False):
        raise ValueError(
            f"a batch's flows must be equal, or all one batchable class (got {sorted({type(f).__name__ for f in flows})})"
        )
    out = object.__new__(cls)
    for f in fields(cls):
        object.__setattr__(out, f.name, np.array([getattr(g, f.name) for g in flows], dtype=float))
    return out


def flow_parameters(name: str) -> list[tuple[str, float | str, str, float | None, float | None]]:
    """(field, default, description, lo, hi) of each parameter of a registered flow (a number, or a
    string: a file name, an origin, a choice)."""
    return [(s.name, s.default, s.setting.description, s.setting.lo, s.setting.hi) for s in specs(FLOWS[name])]


def flow_choices(name: str, field: str) -> tuple[str, ...] | None:
    return next(s.setting.choices for s in specs(FLOWS[name]) if s.name == field)


def make_flow(name: str, **params: float) -> Flow:
    if name not in FLOWS:
        raise ValueError(f"unknown flow '{name}' (expected one of {', '.join(FLOWS)})")
    known = {f[0] for f in flow_parameters(name)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ValueError(f"flow '{name}' has no parameter(s) {unknown} (it has {sorted(known)})")
    return FLOWS[name](**params)
