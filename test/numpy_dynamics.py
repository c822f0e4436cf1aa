"""Test oracle: the vehicle dynamics (eq. 6 with the eq. 17 hull) and the double gyre's rates
(eq. 18) as numpy wrote them before the compiled kernels (ll_sim.core.dynamics, ll_sim.core.flow),
kept here only as an independent implementation to compare the kernels against (issue 17: "a
numpy version may remain only inside a test"). Not imported by any package."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ll_description.core.batch import stack_last
from ll_description.core.physics import axial_drag_constant, crossflow_drag_per_length
from ll_description.core.vehicle import Vehicle
from ll_sim.core.dynamics import DynamicsOptions
from ll_sim.core.hydro import gauss_sections


def white_cd_v_abs_v(V, diameter, nu_water):
    k = 10.0 * (nu_water / diameter) ** (2.0 / 3.0)
    a = np.abs(V)
    return V * (a + k * np.cbrt(a))


class NumpyGyre:
    """The double gyre's along() in numpy (eq. 18), from a DoubleGyre's fields (scalars or (N,))."""

    def __init__(self, gyre) -> None:
        self.A, self.epsilon, self.omega, self.phase = (
            np.asarray(getattr(gyre, k), dtype=float) for k in ("A", "epsilon", "omega", "phase")
        )

    def along(self, x, y, xd, yd, t):
        pi = math.pi
        wt = self.omega * t + self.phase
        a, a_t = self.epsilon * np.sin(wt), self.epsilon * self.omega * np.cos(wt)
        b = 1.0 - 2.0 * a
        b_t = -2.0 * a_t
        f_x = 2.0 * a * x + b
        g = (a_t * x + b_t) * x + f_x * xd
        pf, py = pi * ((a * x + b) * x), pi * y
        sf, cf, sy, cy = np.sin(pf), np.cos(pf), np.sin(py), np.cos(py)
        piA = pi * self.A
        u = -piA * sf * cy
        v = piA * cf * sy * f_x
        du = (pi * piA) * (sf * sy * yd - cf * cy * g)
        dv = piA * (
            sy * (cf * (2.0 * a_t * x + b_t + 2.0 * a * xd)) - pi * (sf * sy * f_x * g) + pi * (cf * cy * f_x * yd)
        )
        return u, v, du, dv


class Derivative(NamedTuple):
    state_dot: np.ndarray  # (6,)
    nu_dot: np.ndarray  # (3,) [u_dot, v_dot, r_dot]
    tau_hyd: np.ndarray  # (3,) hydrodynamic [X, Y, N] acting on the hull, added mass included


def _sway_flow(c, s, v, r, xi, uf, vf, du, dv):
    """Relative sway flow V = W_y - v - r xi and the rate dWy of the water's sway component along
    the section's path, in base_link (rotating at r), from the water's odom velocity (uf, vf) and
    its rate (du, dv) along that path (flow.along)."""
    Wx = c * uf + s * vf
    return (c * vf - s * uf) - (v + r * xi), c * dv - s * du - r * Wx


def _same(a):
    return a


def _column(a):
    return a[:, None]


def _unpack(state: np.ndarray):
    """(x, y, psi, u, v, r), the module for their trigonometry, and what makes station values
    broadcast against them. One vehicle: Python floats and math (numpy's per-call overhead would be
    most of the cost), stations (P,). A batch: (N,) rows and np, stations as (P, 1) columns, so that
    values at points are (P, N), the vehicles along the contiguous axis (numpy's inner loops then run
    over N, not over a handful of stations)."""
    if state.ndim == 1:
        return state.tolist(), math, _same
    return state.T, np, _column


class NumpyDynamics:
    def __init__(self, vehicle: Vehicle, flow, options: DynamicsOptions | None = None) -> None:
        self.vehicle = vehicle
        self.flow = flow
        self.options = options or DynamicsOptions()
        v = vehicle
        self.xi, self.w = gauss_sections(v.length, self.options.n_sections)
        self.w_xi = self.w * self.xi
        self._wq = np.column_stack((self.w, self.w_xi))
        self.mu = v.Y_vdot / v.length  # sway added mass per unit length [kg/m]
        # drag per length = k (1/2) rho D C_D V|V| (eq. 13/16; k = crossflow_drag_factor)
        self.rhoR = crossflow_drag_per_length(v)
        self.axial_drag = axial_drag_constant(v)
        m = v.mass
        if self.options.hydrodynamics:
            s1 = float(self.mu * self.w_xi.sum())  # 0 for a symmetric hull
            s2 = float(self.mu * np.dot(self.w_xi, self.xi))  # Y_vdot L^2 / 12
            M = np.array([[m + v.X_udot, 0.0, 0.0], [0.0, m + self.mu * v.length, s1], [0.0, s1, v.inertia_z + s2]])
        else:
            M = np.diag([m, m, v.inertia_z])
        self.M = M
        self.M_A = M - np.diag([m, m, v.inertia_z])
        self.M_inv = np.linalg.inv(M)

    @staticmethod
    def at_stations(values: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Per-station values (P,) shaped to broadcast against values at points for this state."""
        return _unpack(state)[2](values)

    def section_flow(self, t: float, state: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(V, dWy) at stations xi: V = W_y - v - r xi, the water's sway velocity relative to the
        hull section, and dWy, the rate of change of the water's sway component as the section moves
        through the field (in the rotating base_link), so that dV/dt = dWy - v_dot - r_dot xi."""
        (x, y, psi, u, v, r), trig, col = _unpack(state)
        c, s = trig.cos(psi), trig.sin(psi)
        xd, yd = c * u - s * v, s * u + c * v
        xi = col(xi)
        xic, xis = xi * c, xi * s
        return _sway_flow(c, s, v, r, xi, *self.flow.along(x + xic, y + xis, xd - r * xis, yd + r * xic, t))

    def state_forces(self, t: float, state: np.ndarray, extra_xi: np.ndarray | None = None):
        """The right-hand side of M nu_dot = tau_c + rhs that depends on (t, state) only, and the
        acceleration-free part of the hydrodynamic wrench [X, Y, N] (the hull integrals), each
        state.shape[:-1] + (3,). With extra_xi, also section_flow's (V, dWy) at those stations, from
        the same flow call."""
        (x, y, psi, u, v, r), trig, col = _unpack(state)
        veh = self.vehicle
        m = veh.mass
        if not self.options.hydrodynamics:
            rhs = stack_last(m * v * r, -m * u * r, 0.0 * u)
            forces = rhs, np.zeros_like(rhs)
            if extra_xi is None:
                return forces
            zero = np.zeros(extra_xi.shape + state.shape[:-1])
            return forces, (zero, zero)
        c, s = trig.cos(psi), trig.sin(psi)
        xd, yd = c * u - s * v, s * u + c * v
        n = self.xi.size
        xi = col(self.xi if extra_xi is None else np.concatenate((self.xi, extra_xi)))
        xic, xis = xi * c, xi * s
        uf_all, vf_all, du_all, dv_all = self.flow.along(x + xic, y + xis, xd - r * xis, yd + r * xic, t)
        V_all, dWy_all = _sway_flow(c, s, v, r, xi, uf_all, vf_all, du_all, dv_all)  # section_flow's
        V = V_all[:n]
        drag = white_cd_v_abs_v(V, veh.diameter, veh.nu_water)
        # All hull integrals at once: [w, w*xi] . rows (Gauss quadrature over -L/2..L/2).
        rows = np.array([uf_all[:n], vf_all[:n], du_all[:n], dv_all[:n], drag])  # (5, n) or (5, n, N)
        ints = (self._wq.T @ rows.reshape(5, n, -1)).reshape((5, 2) + rows.shape[2:])  # matmul: BLAS
        (Iu, Ixu), (Iv, Ixv), (Idu, Ixdu), (Idv, Ixdv), (Id, Ixd) = ints
        Wx_int, Wx_xint = c * Iu + s * Iv, c * Ixu + s * Ixv
        Wy_int = c * Iv - s * Iu
        # Per length: rhoR C_D V|V| (eq. 14 with (1/2) rho D) + mu dWy/dt (added mass of the water's motion, eq. 17).
        Y_s = self.rhoR * Id + self.mu * (c * Idv - s * Idu - r * Wx_int)
        N_s = self.rhoR * Ixd + self.mu * (c * Ixdv - s * Ixdu - r * Wx_xint)
        inv_L = 1.0 / veh.length
        wx_mean = Wx_int * inv_L  # mean axial water velocity
        wy_mean = Wy_int * inv_L  # mean sway water velocity
        dWx_mean = (c * Idu + s * Idv + r * Wy_int) * inv_L
        U_rel = wx_mean - u
        X_s = self.axial_drag * U_rel * abs(U_rel) + veh.X_udot * dWx_mean
        # tau_dist: added-mass Coriolis of the letter's C(nu), C_A(nu_r) nu_r with Fossen's relative
        # velocities (so that the hull feels only its motion relative to the water: Galilean
        # invariance in a uniform current, test_dynamics); the rigid-body part uses nu itself.
        u_r, v_r = u - wx_mean, v - wy_mean
        rhs = stack_last(
            X_s + m * v * r + veh.Y_vdot * v_r * r,
            Y_s - m * u * r - veh.X_udot * u_r * r,
            N_s - (veh.Y_vdot - veh.X_udot) * u_r * v_r,
        )
        forces = rhs, stack_last(X_s, Y_s, N_s)
        if extra_xi is None:
            return forces
        return forces, (V_all[n:], dWy_all[n:])

    def derivative(
        self, t: float, state: np.ndarray, tau_c: np.ndarray, forces: tuple[np.ndarray, np.ndarray] | None = None
    ) -> Derivative:
        """State derivative; `forces` may pass state_forces(t, state) when already computed."""
        rhs, hyd = forces if forces is not None else self.state_forces(t, state)
        nu_dot = (rhs + tau_c) @ self.M_inv.T
        (_, _, psi, u, v, r), trig, _ = _unpack(state)
        c, s = trig.cos(psi), trig.sin(psi)
        state_dot = np.concatenate([stack_last(c * u - s * v, s * u + c * v, r), nu_dot], -1)
        return Derivative(state_dot, nu_dot, hyd - nu_dot @ self.M_A.T)

    def rk4_step(
        self,
        t: float,
        state: np.ndarray,
        tau_c: np.ndarray,
        h: float,
        forces0: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """One classical Runge-Kutta step of length h with tau_c held (zero-order hold).
        forces0: state_forces(t, state) if the caller has it (saves one evaluation)."""
        f = self.derivative
        k1 = f(t, state, tau_c, forces0).state_dot
        k2 = f(t + 0.5 * h, state + (0.5 * h) * k1, tau_c).state_dot
        k3 = f(t + 0.5 * h, state + (0.5 * h) * k2, tau_c).state_dot
        k4 = f(t + h, state + h * k3, tau_c).state_dot
        return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def kinetic_energy(self, state: np.ndarray):
        nu = state[..., 3:]
        return 0.5 * np.einsum("...i,ij,...j->...", nu, self.M, nu)


def numpy_port_differentials(sim, oracle: NumpyDynamics, tau: np.ndarray) -> np.ndarray:
    """The 18 port-minus-reference pressures of eq. 17 + hydrostatic for a level vehicle at
    sim.state under the body wrench tau, in numpy (the simulator's sample before its kernel)."""
    veh = sim.vehicle
    stations, at_port = np.unique(np.append(veh.module_x, veh.reference_x), return_inverse=True)
    alpha = np.append(veh.module_azimuth, veh.reference_azimuth)
    forces, (V, dWy) = oracle.state_forces(sim.t, sim.state, stations)
    nu_dot = oracle.derivative(sim.t, sim.state, tau, forces).nu_dot
    dVdt = dWy - nu_dot[1] - nu_dot[2] * stations
    k = veh.crossflow_drag_factor * veh.rho / math.pi
    cd = white_cd_v_abs_v(V, veh.diameter, veh.nu_water)
    a1 = -(oracle.mu / (math.pi * veh.radius)) * dVdt - k * cd
    a2 = k * np.abs(cd)
    p = veh.p_atm + veh.rho * veh.g * (veh.depth - veh.radius * np.sin(alpha))
    p = p + a1[at_port] * np.cos(alpha) + a2[at_port] * (np.cos(2.0 * alpha) - 0.5)
    return p[:-1] - p[-1]
