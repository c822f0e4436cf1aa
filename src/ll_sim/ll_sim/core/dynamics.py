"""3-DOF vehicle dynamics of eq. 6 with the hull pressure of eq. 17, integrated with RK4.

    M_RB nu_dot + C_RB(nu) nu = tau_c + tau_hyd + tau_dist          (eq. 6, forces acting on the hull)

tau_hyd is the integral of the eq. 17 pressure over the hull (sway, yaw) plus the axial model
(surge, which the lateral line does not sense). Its added-mass part depends on the vehicle's own
acceleration, -mu (v_dot + r_dot xi) per unit length, so it is moved to the left-hand side: the
mass matrix becomes M = M_RB + M_A with M_A = diag(X_udot, Y_vdot, Y_vdot L^2 / 12) exactly
(the strip integral of eq. 17), and nu_dot is solved for, not iterated. tau_dist holds the
added-mass Coriolis terms of the letter's C(nu) (with relative velocities), which no pressure
term of eq. 17 represents.

The arithmetic is compiled (numba, one kernel per formula, `_hull_one` the hull integrals): one
vehicle and a batch run the same per-vehicle code, a batch looping it over its rows. A compiled
flow (ll_sim.core.flow.flow_kernel: the uniform current, the double gyre) is evaluated inside the
kernels, so a whole RK4 step is one call (`_rk4`); any other flow is evaluated in Python at each
stage (its `along`) and handed to the same hull kernel.

A state is (6,) for one vehicle or (N, 6) for a batch (scripts/study). Values at stations along
the hull are (P,) for one vehicle, (P, N) for a batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.elementary import sincos
from ll_description.core.kernels import kernel_array
from ll_description.core.physics import axial_drag_constant, crossflow_drag_per_length, white_cd_v_abs_v_k, white_k
from ll_description.core.settings import setting
from ll_description.core.vehicle import Vehicle

from .flow import EXTERNAL, Flow, along_kernel, flow_kernel, time_terms
from .hydro import gauss_sections


class Derivative(NamedTuple):
    state_dot: np.ndarray  # (6,)
    nu_dot: np.ndarray  # (3,) [u_dot, v_dot, r_dot]
    tau_hyd: np.ndarray  # (3,) hydrodynamic [X, Y, N] acting on the hull, added mass included


@dataclass
class DynamicsOptions:
    n_sections: int = setting(20, "Gauss points along the hull for the force integrals (eq. 12/14)", lo=2, hi=400)
    hydrodynamics: bool = True  # False: a rigid body in vacuum (eq. 1)


# The kernels' constants, one float array (index: meaning).
(
    C_MASS,  # m [kg]
    C_IZ,  # I_z [kg m^2]
    C_XU,  # X_udot [kg]
    C_YV,  # Y_vdot [kg]
    C_MU,  # mu = Y_vdot / L, sway added mass per length [kg/m]
    C_RHOR,  # k (1/2) rho D [kg/m^2], times C_D V|V| the drag per length (eq. 13/16)
    C_AX,  # (1/2) rho C_x pi R^2 [kg/m], times U|U| the axial drag
    C_K,  # 10 (nu/D)^(2/3), the viscous part of White's drag law (physics.white_k)
    C_L,  # hull length [m]
    C_HYDRO,  # 1: the water acts; 0: a rigid body in vacuum (eq. 1)
    N_CONSTS,
) = range(11)


@numba.njit(cache=True, inline="always")
def _station_point(x, y, c, s, xd, yd, r, xi):
    """Odom position and velocity of the hull's station xi (base_link x) of a vehicle at (x, y),
    heading (c, s) = (cos psi, sin psi), moving at (xd, yd) and turning at r."""
    xic, xis = xi * c, xi * s
    return x + xic, y + xis, xd - r * xis, yd + r * xic


@numba.njit(cache=True, inline="always")
def _sway_flow(c, s, v, r, xi, uf, vf, du, dv):
    """Relative sway flow V = W_y - v - r xi and the rate dWy of the water's sway component along
    the section's path, in base_link (rotating at r), from the water's odom velocity (uf, vf) and
    its rate (du, dv) along that path (flow.along)."""
    Wx = c * uf + s * vf
    return (c * vf - s * uf) - (v + r * xi), c * dv - s * du - r * Wx


@numba.njit(cache=True, inline="always")
def _hull_one(s6, xi, w, n, uf, vf, du, dv, C, rhs, hyd, Vx, dWx, drag):
    """One vehicle at state s6 with the water (uf, vf, du, dv) at its stations xi (the first n the
    Gauss points with weights w, the rest extra stations): the acceleration-free right-hand side
    of M nu_dot = tau_c + rhs into rhs (3,), the hull integrals' wrench [X, Y, N] into hyd (3,), and
    the relative sway flow and its rate at the extra stations into Vx, dWx. drag: scratch (>= n,)."""
    psi, u, v, r = s6[2], s6[3], s6[4], s6[5]
    m = C[C_MASS]
    if C[C_HYDRO] == 0.0:
        rhs[0], rhs[1], rhs[2] = m * v * r, -m * u * r, 0.0
        hyd[:] = 0.0
        Vx[:] = 0.0
        dWx[:] = 0.0
        return
    s, c = sincos(psi)
    # Gauss quadrature over -L/2..L/2 of [w, w xi] times the water's values and the drag (eq. 12/14).
    # The drag law at every Gauss point first, in a loop of its own: LLVM vectorises it (no sum in
    # it; the sums below keep their order, so the bits are the scalar loop's).
    k_white = C[C_K]
    for j in range(n):
        V, _ = _sway_flow(c, s, v, r, xi[j], uf[j], vf[j], du[j], dv[j])
        drag[j] = white_cd_v_abs_v_k(V, k_white)
    Iu = Ixu = Iv = Ixv = Idu = Ixdu = Idv = Ixdv = Id = Ixd = 0.0
    for j in range(n):
        wj, wxj = w[j], w[j] * xi[j]
        Iu += wj * uf[j]
        Ixu += wxj * uf[j]
        Iv += wj * vf[j]
        Ixv += wxj * vf[j]
        Idu += wj * du[j]
        Ixdu += wxj * du[j]
        Idv += wj * dv[j]
        Ixdv += wxj * dv[j]
        Id += wj * drag[j]
        Ixd += wxj * drag[j]
    for j in range(n, xi.shape[0]):
        Vx[j - n], dWx[j - n] = _sway_flow(c, s, v, r, xi[j], uf[j], vf[j], du[j], dv[j])
    Wx_int, Wx_xint = c * Iu + s * Iv, c * Ixu + s * Ixv
    Wy_int = c * Iv - s * Iu
    # Per length: rhoR C_D V|V| (eq. 14 with (1/2) rho D) + mu dWy/dt (added mass of the water's motion, eq. 17).
    mu = C[C_MU]
    Y_s = C[C_RHOR] * Id + mu * (c * Idv - s * Idu - r * Wx_int)
    N_s = C[C_RHOR] * Ixd + mu * (c * Ixdv - s * Ixdu - r * Wx_xint)
    inv_L = 1.0 / C[C_L]
    wx_mean = Wx_int * inv_L  # mean axial water velocity
    wy_mean = Wy_int * inv_L  # mean sway water velocity
    dWx_mean = (c * Idu + s * Idv + r * Wy_int) * inv_L
    U_rel = wx_mean - u
    X_s = C[C_AX] * U_rel * abs(U_rel) + C[C_XU] * dWx_mean
    # tau_dist: added-mass Coriolis of the letter's C(nu), C_A(nu_r) nu_r with Fossen's relative
    # velocities (so that the hull feels only its motion relative to the water: Galilean
    # invariance in a uniform current, test_dynamics); the rigid-body part uses nu itself.
    u_r, v_r = u - wx_mean, v - wy_mean
    Xu, Yv = C[C_XU], C[C_YV]
    rhs[0] = X_s + m * v * r + Yv * v_r * r
    rhs[1] = Y_s - m * u * r - Xu * u_r * r
    rhs[2] = N_s - (Yv - Xu) * u_r * v_r
    hyd[0], hyd[1], hyd[2] = X_s, Y_s, N_s


@numba.njit(cache=True, inline="always")
def _water(t, s6, xi, kind, fp, uf, vf, du, dv):
    """A compiled flow's (u, v, du/dt, dv/dt) at the stations xi of a vehicle at state s6."""
    x, y, psi, u, v, r = s6[0], s6[1], s6[2], s6[3], s6[4], s6[5]
    s, c = sincos(psi)
    xd, yd = c * u - s * v, s * u + c * v
    # The flow's parameters read once, into scalars: read from fp in the loop, they could alias
    # the stores into uf .. dv (slices of the caller's one scratch array), which kept LLVM from
    # vectorising the loop (the same bits; a quarter of _rk4_work's time, docs/decisions.md).
    p = (fp[0], fp[1], fp[2], fp[3])  # N_KERNEL_PARAMS (a kernel reading p[4] fails to compile)
    tt = time_terms(kind, p, t)
    for j in range(xi.shape[0]):
        px, py, pxd, pyd = _station_point(x, y, c, s, xd, yd, r, xi[j])
        uf[j], vf[j], du[j], dv[j] = along_kernel(kind, p, tt, px, py, pxd, pyd)


@numba.njit(cache=True)
def _points(S, xi, X, Y, XD, YD):
    """Odom position and velocity (P, N) of the stations xi of each vehicle (rows of S), for a
    flow evaluated in Python."""
    for i in range(S.shape[0]):
        x, y, psi, u, v, r = S[i, 0], S[i, 1], S[i, 2], S[i, 3], S[i, 4], S[i, 5]
        s, c = sincos(psi)
        xd, yd = c * u - s * v, s * u + c * v
        for j in range(xi.shape[0]):
            X[j, i], Y[j, i], XD[j, i], YD[j, i] = _station_point(x, y, c, s, xd, yd, r, xi[j])


@numba.njit(cache=True, inline="always")
def _row_water(t, S, i, xi, kind, FP, ext, uf, vf, du, dv):
    """The water at row i's stations: the compiled flow `kind` with the row's parameters FP[i],
    or, kind EXTERNAL, copied from ext (4, P, N) (a flow evaluated in Python)."""
    if kind == EXTERNAL:
        for j in range(xi.shape[0]):
            uf[j], vf[j], du[j], dv[j] = ext[0, j, i], ext[1, j, i], ext[2, j, i], ext[3, j, i]
    else:
        _water(t, S[i], xi, kind, FP[i], uf, vf, du, dv)


@numba.njit(cache=True, inline="always")
def _with_added_mass(hyd, nu_dot, M_A, tau_hyd):
    """tau_hyd = hyd - M_A nu_dot: the hydrodynamic wrench with the added mass of eq. 17."""
    for k in range(3):
        tau_hyd[k] = hyd[k] - (M_A[k, 0] * nu_dot[0] + M_A[k, 1] * nu_dot[1] + M_A[k, 2] * nu_dot[2])


@numba.njit(cache=True)
def _state_forces(t, S, xi, w, n, kind, FP, ext, C, rhs, hyd, Vx, dWx):
    """_hull_one for each row of S (N, 6): the water from the compiled flow `kind` with the row's
    parameters FP[i], or, kind EXTERNAL, from ext (4, P, N) (a flow evaluated in Python)."""
    P = xi.shape[0]
    uf, vf, du, dv, drag = np.empty(P), np.empty(P), np.empty(P), np.empty(P), np.empty(n)
    for i in range(S.shape[0]):
        _row_water(t, S, i, xi, kind, FP, ext, uf, vf, du, dv)
        _hull_one(S[i], xi, w, n, uf, vf, du, dv, C, rhs[i], hyd[i], Vx[:, i], dWx[:, i], drag)


@numba.njit(cache=True, inline="always")
def _derivative_one(s6, rhs, tau, M_inv, sdot, nu_dot):
    """State derivative of one vehicle: nu_dot = M^-1 (rhs + tau_c) (eq. 6), eta_dot = J(psi) nu."""
    for k in range(3):
        nu_dot[k] = M_inv[k, 0] * (rhs[0] + tau[0]) + M_inv[k, 1] * (rhs[1] + tau[1]) + M_inv[k, 2] * (rhs[2] + tau[2])
    psi, u, v, r = s6[2], s6[3], s6[4], s6[5]
    s, c = sincos(psi)
    sdot[0], sdot[1], sdot[2] = c * u - s * v, s * u + c * v, r
    sdot[3], sdot[4], sdot[5] = nu_dot[0], nu_dot[1], nu_dot[2]


@numba.njit(cache=True)
def _derivative(S, rhs, hyd, tau, M_inv, M_A, sdot, nu_dot, tau_hyd):
    """_derivative_one for each row, and the hydrodynamic wrench with the added mass,
    tau_hyd = hyd - M_A nu_dot."""
    for i in range(S.shape[0]):
        _derivative_one(S[i], rhs[i], tau[i], M_inv, sdot[i], nu_dot[i])
        _with_added_mass(hyd[i], nu_dot[i], M_A, tau_hyd[i])


@numba.njit(cache=True, inline="always")
def _stage(t, s6, src, a, xi, w, kind, fp, tau, C, M_inv, y, uf, vf, du, dv, drag, rhs, hyd, none, nu_dot, k):
    """One RK4 stage: k = f(t, s6 + a src) (a = 0, src = s6: f at s6 itself, y = s6 bit for bit, -0.0 kept)."""
    for q in range(6):
        y[q] = s6[q] + a * src[q]
    _water(t, y, xi, kind, fp, uf, vf, du, dv)
    _hull_one(y, xi, w, xi.shape[0], uf, vf, du, dv, C, rhs, hyd, none, none, drag)
    _derivative_one(y, rhs, tau, M_inv, k, nu_dot)


@numba.njit(cache=True, inline="always")
def rk4_work_size(n_stations):
    """The length of _rk4_work's scratch array for a hull of n_stations stations."""
    return 5 * n_stations + 9 + 6 * 6


# Compiled without the runtime's reference counts (numba's private `_nrt=False`: no allocation in
# it, every array its caller's). With them, each array argument of the inlined helpers costs two
# atomic operations per call, which were a quarter of a study run's time (docs/decisions.md,
# "Kernels without reference counts"); the arithmetic is the same, bit for bit (test_dynamics).
# numpy's error model: a division is IEEE's, with no test for a zero divisor and no exception path
# (Python's model has both), so the loops over the stations vectorise; no division here is by zero.
@numba.njit(cache=True, _nrt=False, error_model="numpy")
def _rk4_work(t, S, tau, h, substeps, xi, w, kind, FP, C, M_inv, rhs0, out, work):
    """_rk4 with its scratch arrays in work, (rk4_work_size(xi.size),): one allocation per caller."""
    n = xi.shape[0]
    uf, vf, du, dv = work[0:n], work[n : 2 * n], work[2 * n : 3 * n], work[3 * n : 4 * n]
    drag = work[4 * n : 5 * n]
    b = 5 * n
    rhs, hyd, nu_dot, none = work[b : b + 3], work[b + 3 : b + 6], work[b + 6 : b + 9], work[b:b]
    b += 9
    k1, k2, k3, k4, y = (
        work[b : b + 6],
        work[b + 6 : b + 12],
        work[b + 12 : b + 18],
        work[b + 18 : b + 24],
        work[b + 24 : b + 30],
    )
    s6 = work[b + 30 : b + 36]
    have0 = rhs0.shape[0] == S.shape[0]
    for i in range(S.shape[0]):
        for q in range(6):
            s6[q] = S[i, q]
        fp, ti = FP[i], tau[i]
        for j in range(substeps):
            t0 = t + j * h
            # fmt: off
            if j == 0 and have0:  # f(t, s6) from the right-hand side already evaluated there
                _derivative_one(s6, rhs0[i], ti, M_inv, k1, nu_dot)
            else:
                _stage(t0, s6, s6, 0.0, xi, w, kind, fp, ti, C, M_inv, y, uf, vf, du, dv, drag, rhs, hyd, none, nu_dot, k1)
            _stage(t0 + 0.5 * h, s6, k1, 0.5 * h, xi, w, kind, fp, ti, C, M_inv, y, uf, vf, du, dv, drag, rhs, hyd, none, nu_dot, k2)
            _stage(t0 + 0.5 * h, s6, k2, 0.5 * h, xi, w, kind, fp, ti, C, M_inv, y, uf, vf, du, dv, drag, rhs, hyd, none, nu_dot, k3)
            _stage(t0 + h, s6, k3, h, xi, w, kind, fp, ti, C, M_inv, y, uf, vf, du, dv, drag, rhs, hyd, none, nu_dot, k4)
            # fmt: on
            for q in range(6):
                s6[q] = s6[q] + (h / 6.0) * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
        for q in range(6):
            out[i, q] = s6[q]


@numba.njit(cache=True)
def _rk4(t, S, tau, h, substeps, xi, w, kind, FP, C, M_inv, rhs0, out):
    """`substeps` classical Runge-Kutta steps of length h from t with tau_c held (zero-order hold),
    each row of S (N, 6) on its own, the flow compiled; the result into out (N, 6). rhs0 (N, 3):
    the rows' _hull_one right-hand side at (t, S) if the caller has it (the sim's sample at this
    instant: the first stage then reuses it, the same numbers), or (0, 3) to evaluate it here."""
    _rk4_work(t, S, tau, h, substeps, xi, w, kind, FP, C, M_inv, rhs0, out, np.empty(rk4_work_size(xi.shape[0])))


_NO_RHS = np.empty((0, 3))  # _rk4's rhs0 when the caller has none


class VehicleDynamics:
    def __init__(self, vehicle: Vehicle, flow: Flow, options: DynamicsOptions | None = None) -> None:
        self.vehicle = vehicle
        self.flow = flow
        self.options = options or DynamicsOptions()
        v = vehicle
        self.xi, self.w = gauss_sections(v.length, self.options.n_sections)
        self.mu = v.Y_vdot / v.length  # sway added mass per unit length [kg/m]
        m = v.mass
        if self.options.hydrodynamics:
            w_xi = self.w * self.xi
            s1 = float(self.mu * w_xi.sum())  # 0 for a symmetric hull
            s2 = float(self.mu * np.dot(w_xi, self.xi))  # Y_vdot L^2 / 12
            M = np.array([[m + v.X_udot, 0.0, 0.0], [0.0, m + self.mu * v.length, s1], [0.0, s1, v.inertia_z + s2]])
        else:
            M = np.diag([m, m, v.inertia_z])
        self.M = M
        self.M_A = M - np.diag([m, m, v.inertia_z])
        self.M_inv = np.linalg.inv(M)
        C = np.zeros(N_CONSTS)
        C[C_MASS], C[C_IZ], C[C_XU], C[C_YV], C[C_MU] = m, v.inertia_z, v.X_udot, v.Y_vdot, self.mu
        C[C_RHOR], C[C_AX] = crossflow_drag_per_length(v), axial_drag_constant(v)
        C[C_K], C[C_L] = white_k(v.diameter, v.nu_water), v.length
        C[C_HYDRO] = 1.0 if self.options.hydrodynamics else 0.0
        self._C = C
        self._kind, params = flow_kernel(flow)
        self._params = np.atleast_2d(params)  # (1, K), or (N, K) for a stacked flow

    @property
    def compiled_flow(self) -> bool:
        """Whether the flow runs inside the kernels (a whole RK4 step is one call)."""
        return self._kind != EXTERNAL

    def _rows(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state as (N, 6) rows, and each row's flow parameters (N, K)."""
        S = kernel_array(np.atleast_2d(np.asarray(state, dtype=float)))
        params = self._params
        if params.shape[0] != S.shape[0]:
            params = kernel_array(params, (S.shape[0], params.shape[1]))
        return S, params

    def _water_outside(self, t: float, S: np.ndarray, xi: np.ndarray, one: bool) -> np.ndarray:
        """(4, P, N) water of a Python flow at the stations of each row (points (P,) for one vehicle)."""
        P, N = xi.size, S.shape[0]
        pts = [np.empty((P, N)) for _ in range(4)]
        _points(S, xi, *pts)
        if one:
            pts = [p[:, 0] for p in pts]
        vals = self.flow.along(*pts, t)
        return np.ascontiguousarray(
            np.stack([np.broadcast_to(np.asarray(a, dtype=float), (P,) if one else (P, N)) for a in vals]).reshape(
                4, P, N
            )
        )

    def _forces(self, t: float, state: np.ndarray, xi: np.ndarray, n: int, C: np.ndarray | None = None):
        """_state_forces at xi (the first n the Gauss points) with the constants C (self's by default)."""
        one = np.ndim(state) == 1
        S, params = self._rows(state)
        N, P = S.shape[0], xi.size
        ext = self._water_outside(t, S, xi, one) if self._kind == EXTERNAL else np.empty((4, 0, 0))
        rhs, hyd = np.empty((N, 3)), np.empty((N, 3))
        Vx, dWx = np.empty((P - n, N)), np.empty((P - n, N))
        w = self.w if n else np.empty(0)
        C = self._C if C is None else C
        _state_forces(float(t), S, xi, w, n, self._kind, params, ext, C, rhs, hyd, Vx, dWx)
        if one:
            return (rhs[0], hyd[0]), (Vx[:, 0], dWx[:, 0])
        return (rhs, hyd), (Vx, dWx)

    def section_flow(self, t: float, state: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(V, dWy) at stations xi: V = W_y - v - r xi, the water's sway velocity relative to the
        hull section, and dWy, the rate of change of the water's sway component as the section moves
        through the field (in the rotating base_link), so that dV/dt = dWy - v_dot - r_dot xi."""
        C = self._C
        if C[C_HYDRO] == 0.0:  # the water is there even when it does not act (a copy: self is not touched)
            C = C.copy()
            C[C_HYDRO] = 1.0
        return self._forces(t, state, np.asarray(xi, dtype=float), 0, C)[1]

    def state_forces(self, t: float, state: np.ndarray, extra_xi: np.ndarray | None = None):
        """The right-hand side of M nu_dot = tau_c + rhs that depends on (t, state) only, and the
        acceleration-free part of the hydrodynamic wrench [X, Y, N] (the hull integrals), each
        state.shape[:-1] + (3,). With extra_xi, also section_flow's (V, dWy) at those stations, from
        the same flow call (zero in vacuum)."""
        n = self.xi.size
        xi = self.xi if extra_xi is None else np.concatenate((self.xi, np.asarray(extra_xi, dtype=float)))
        forces, flow = self._forces(t, state, xi, n)
        return forces if extra_xi is None else (forces, flow)

    def derivative(
        self, t: float, state: np.ndarray, tau_c: np.ndarray, forces: tuple[np.ndarray, np.ndarray] | None = None
    ) -> Derivative:
        """State derivative; `forces` may pass state_forces(t, state) when already computed."""
        rhs, hyd = forces if forces is not None else self.state_forces(t, state)
        one = np.ndim(state) == 1
        S = kernel_array(np.atleast_2d(np.asarray(state, dtype=float)))
        N = S.shape[0]
        tau = kernel_array(tau_c, (N, 3))
        rhs2, hyd2 = (kernel_array(np.reshape(a, (N, 3))) for a in (rhs, hyd))
        sdot, nu_dot, tau_hyd = np.empty((N, 6)), np.empty((N, 3)), np.empty((N, 3))
        _derivative(S, rhs2, hyd2, tau, self.M_inv, self.M_A, sdot, nu_dot, tau_hyd)
        if one:
            return Derivative(sdot[0], nu_dot[0], tau_hyd[0])
        return Derivative(sdot, nu_dot, tau_hyd)

    def rk4_step(
        self,
        t: float,
        state: np.ndarray,
        tau_c: np.ndarray,
        h: float,
        forces0: tuple[np.ndarray, np.ndarray] | None = None,
        substeps: int = 1,
    ) -> np.ndarray:
        """`substeps` classical Runge-Kutta steps of length h with tau_c held (zero-order hold).
        forces0: state_forces(t, state) if the caller has it (its first stage then reuses it: the
        same numbers, one evaluation of the hull fewer)."""
        if self._kind != EXTERNAL:
            S, params = self._rows(state)
            tau = kernel_array(tau_c, (S.shape[0], 3))
            rhs0 = _NO_RHS if forces0 is None else kernel_array(np.reshape(forces0[0], (S.shape[0], 3)))
            out = np.empty_like(S)
            _rk4(
                float(t), S, tau, float(h), int(substeps), self.xi, self.w, self._kind, params, self._C, self.M_inv,
                rhs0, out,
            )  # fmt: skip
            return out[0] if np.ndim(state) == 1 else out
        f = self.derivative
        for j in range(substeps):
            tj = t + j * h
            k1 = f(tj, state, tau_c, forces0 if j == 0 else None).state_dot
            k2 = f(tj + 0.5 * h, state + (0.5 * h) * k1, tau_c).state_dot
            k3 = f(tj + 0.5 * h, state + (0.5 * h) * k2, tau_c).state_dot
            k4 = f(tj + h, state + h * k3, tau_c).state_dot
            state = state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return state

    def kinetic_energy(self, state: np.ndarray):
        nu = state[..., 3:]
        return 0.5 * np.einsum("...i,ij,...j->...", nu, self.M, nu)
