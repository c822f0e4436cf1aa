"""Tracking controllers of the letter, in discrete time at a fixed control period dt.

Notation (letter Sec. II-C): eta_tilde = eta_d - eta, s = eta_tilde_dot + alpha eta_tilde (the filtered
error; the letter's "s = eta_hat + alpha eta_tilde" is a typo for eta_tilde_dot). Forces are body-frame
[X, Y, N]; the lateral-line wrench tau_ll is the force *acting on* the hull (what ll_fusion
publishes), so the letter's eq. 7, tau_c = tau_hyd_hat + tau_FB with tau_hyd on the left of eq. 6, is
tau_c = tau_FB - tau_ll here.

- RiseLateralLine (rise_ll):  eq. 7-9, Y theta for the rigid-body inertia and Coriolis only.
- RiseBaseline (rise_baseline): the same law without the lateral line; Y theta also adapts added
  mass and linear and quadratic damping (the model of eq. 3).
- PdLateralLine (pd_ll): tau_c = J^T (K_p eta_tilde + K_d eta_tilde_dot) - tau_ll, as in [39].
- PdOnly (pd): the same PD law without the lateral line.

The registry CONTROLLERS is the extension point: a control law is one class (its name, title,
whether it uses the lateral line, `build(vehicle, dt, settings)` and `update`) plus one entry.
The nodes, the graph runner, the report, the bench and the study iterate it.

Y is the regression matrix evaluated on the desired trajectory (nu_d = J(psi_d)^T eta_d_dot and its
derivative), as in RISE-based AUV control [12]: it needs no measured acceleration.

One vehicle ((3,) vectors) or a batch of N ((N, 3), scripts/study) through the same lines: a law's
state (integral, theta) takes the batch's shape at its first update. The per-period arithmetic is
compiled (numba): `_law_rows` runs a period of either law for each row, with the regressors,
nu_d and the tracking error as inline kernels, each written once (the numpy-facing functions
below call them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.frames import wrap_angle
from ll_description.core.kernels import kernel_array
from ll_description.core.physics import axial_drag_constant, crossflow_drag_per_length, white_drag_coefficient
from ll_description.core.settings import CONTROL_PERIOD, group, problems, setting
from ll_description.core.vehicle import Vehicle

from .trajectory import Reference

RIGID, BASELINE = 0, 1  # the regressors (_regressor's kind)
_wrap_angle = numba.njit(cache=True, inline="always")(wrap_angle)  # frames' function, compiled
BASELINE_PARAMETERS = ("m", "I_z", "X_udot", "Y_vdot", "N_rdot", "X_u", "Y_v", "N_r", "X_uu", "Y_vv", "N_rr")


@numba.njit(cache=True, inline="always")
def _desired(psi, r, ex, ey, ep, ax, ay, ap):
    """nu_d = J(psi_d)^T eta_d_dot and nu_d_dot = J^T eta_d_ddot + (dJ^T/dt) eta_d_dot, from
    psi_d, its rate r and eta_d_dot = (ex, ey, ep), eta_d_ddot = (ax, ay, ap) (eq. 1b)."""
    c, s = math.cos(psi), math.sin(psi)
    nu = (c * ex + s * ey, -s * ex + c * ey, ep)
    dnu = (c * ax + s * ay + r * (-s * ex + c * ey), -s * ax + c * ay + r * (-c * ex - s * ey), ap)
    return nu, dnu


@numba.njit(cache=True, inline="always")
def _regressor(kind, nu, nud, Y):
    """Y (3, p) with Y theta = M_RB nu_dot + C_RB(nu) nu, theta = [m, I_z] (RIGID), or
    (M_RB + M_A) nu_dot + (C_RB + C_A)(nu) nu + D_l nu + D_q |nu| nu (eq. 3), theta =
    BASELINE_PARAMETERS, C_A with the letter's C(nu) and the vehicle's own velocity (BASELINE)."""
    u, v, r = nu
    ud, vd, rd = nud
    Y[:] = 0.0
    Y[0, 0], Y[1, 0], Y[2, 1] = ud - v * r, vd + u * r, rd
    if kind == BASELINE:
        Y[0, 2], Y[0, 3], Y[0, 5], Y[0, 8] = ud, -v * r, u, abs(u) * u
        Y[1, 2], Y[1, 3], Y[1, 6], Y[1, 9] = u * r, vd, v, abs(v) * v
        Y[2, 2], Y[2, 3], Y[2, 4], Y[2, 7], Y[2, 10] = -u * v, u * v, rd, r, abs(r) * r


@numba.njit(cache=True, inline="always")
def _error(ed, edd, eta, nu, e, e_dot):
    """eta_tilde = eta_d - eta (its yaw wrapped to [-pi, pi)) and eta_tilde_dot = eta_d_dot - J(psi) nu."""
    for k in range(3):
        e[k] = ed[k] - eta[k]
    e[2] = _wrap_angle(e[2])
    c, s = math.cos(eta[2]), math.sin(eta[2])
    e_dot[0] = edd[0] - (c * nu[0] - s * nu[1])
    e_dot[1] = edd[1] - (s * nu[0] + c * nu[1])
    e_dot[2] = edd[2] - nu[2]


@numba.njit(cache=True)
def _regressor_rows(kind, p, nu, nud):
    Y = np.empty((nu.shape[0], 3, p))
    for i in range(nu.shape[0]):
        _regressor(kind, (nu[i, 0], nu[i, 1], nu[i, 2]), (nud[i, 0], nud[i, 1], nud[i, 2]), Y[i])
    return Y


@numba.njit(cache=True)
def _desired_rows(eta, eta_dot, eta_ddot, nu_d, nu_d_dot):
    for i in range(eta.shape[0]):
        a, b = _desired(
            eta[i, 2], eta_dot[i, 2], eta_dot[i, 0], eta_dot[i, 1], eta_dot[i, 2],
            eta_ddot[i, 0], eta_ddot[i, 1], eta_ddot[i, 2],
        )  # fmt: skip
        nu_d[i, 0], nu_d[i, 1], nu_d[i, 2] = a
        nu_d_dot[i, 0], nu_d_dot[i, 1], nu_d_dot[i, 2] = b


@numba.njit(cache=True)
def _law_rows(rise, kind, ed, edd, eddd, eta, nu, tau_ll, K, theta, integral, tau, e, s):
    """One period of the law for each row: RISE (rise true; eq. 8-9, forward Euler over dt, the
    state theta (N, p) and integral (N, 3) advanced in place) or PD. K: RISE (K_s, alpha, beta,
    Gamma, dt); PD (K_p[3], K_d[3]). tau_ll (N, 3) is subtracted (zeros for a law without it)."""
    _law_rows_work(rise, kind, ed, edd, eddd, eta, nu, tau_ll, K, theta, integral, tau, e, s,
                   np.empty((3, theta.shape[1])), np.empty(3))  # fmt: skip


# Without the runtime's reference counts (no allocation: the scratch is the caller's), as the sim's
# kernels (docs/decisions.md, "Kernels without reference counts").
@numba.njit(cache=True, _nrt=False)
def _law_rows_work(rise, kind, ed, edd, eddd, eta, nu, tau_ll, K, theta, integral, tau, e, s, Y, e_dot):
    """_law_rows with its scratch: Y (3, p) the regressor, e_dot (3,)."""
    p = theta.shape[1]
    for i in range(eta.shape[0]):
        _error(ed[i], edd[i], eta[i], nu[i], e[i], e_dot)
        c, sn = math.cos(eta[i, 2]), math.sin(eta[i, 2])
        if not rise:
            fx = K[0] * e[i, 0] + K[3] * e_dot[0]
            fy = K[1] * e[i, 1] + K[4] * e_dot[1]
            fz = K[2] * e[i, 2] + K[5] * e_dot[2]
            tau[i, 0] = c * fx + sn * fy - tau_ll[i, 0]  # J^T (K_p e + K_d e_dot) - tau_ll
            tau[i, 1] = -sn * fx + c * fy - tau_ll[i, 1]
            tau[i, 2] = fz - tau_ll[i, 2]
            s[i, 0], s[i, 1], s[i, 2] = 0.0, 0.0, 0.0
            continue
        K_s, alpha, beta, Gamma, dt = K[0], K[1], K[2], K[3], K[4]
        for k in range(3):
            s[i, k] = e_dot[k] + alpha * e[i, k]  # s = eta_tilde_dot + alpha eta_tilde
        nud, nudd = _desired(ed[i, 2], edd[i, 2], edd[i, 0], edd[i, 1], edd[i, 2], eddd[i, 0], eddd[i, 1], eddd[i, 2])
        _regressor(kind, nud, nudd, Y)
        gx = K_s * s[i, 0] + integral[i, 0]
        gy = K_s * s[i, 1] + integral[i, 1]
        gz = K_s * s[i, 2] + integral[i, 2]
        g = (c * gx + sn * gy, -sn * gx + c * gy, gz)  # J^T (K_s s + int)
        Js = (c * s[i, 0] + sn * s[i, 1], -sn * s[i, 0] + c * s[i, 1], s[i, 2])  # J^T s
        for k in range(3):
            yt = 0.0
            for q in range(p):
                yt += Y[k, q] * theta[i, q]
            tau[i, k] = yt + g[k] - tau_ll[i, k]  # eq. 8 (tau_c = tau_FB - tau_ll, eq. 7)
        for k in range(3):
            integral[i, k] += dt * (K_s * s[i, k] + beta * np.sign(s[i, k]))
        for q in range(p):
            theta[i, q] += dt * Gamma * (Y[0, q] * Js[0] + Y[1, q] * Js[1] + Y[2, q] * Js[2])  # eq. 9


def _rows(x) -> np.ndarray:
    """x as (N, k) rows for the kernels (a (k,) vector as one row, a view)."""
    a = np.asarray(x, dtype=float)
    return kernel_array(a[None] if a.ndim == 1 else a)


def _as_given(x, *rows: np.ndarray) -> tuple:
    """The kernels' (N, ...) outputs as x was given: one vehicle's (its row), or the batch's rows."""
    return tuple(r[0] for r in rows) if np.ndim(x) == 1 else rows


def desired_body_velocity(ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """nu_d = J(psi_d)^T eta_d_dot and nu_d_dot = J^T eta_d_ddot + (dJ^T/dt) eta_d_dot."""
    eta = _rows(ref.eta)
    nu_d, nu_d_dot = np.empty_like(eta), np.empty_like(eta)
    _desired_rows(eta, _rows(ref.eta_dot), _rows(ref.eta_ddot), nu_d, nu_d_dot)
    return _as_given(ref.eta, nu_d, nu_d_dot)


def _regressor_of(kind: int, p: int, nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    return _as_given(nu, _regressor_rows(kind, p, _rows(nu), _rows(nu_dot)))[0]


def rigid_body_regressor(nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    """Y with Y theta = M_RB nu_dot + C_RB(nu) nu, theta = [m, I_z]."""
    return _regressor_of(RIGID, 2, nu, nu_dot)


def baseline_regressor(nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    """Y with Y theta = (M_RB + M_A) nu_dot + (C_RB + C_A)(nu) nu + D_l nu + D_q |nu| nu (eq. 3),
    theta = BASELINE_PARAMETERS; C_A with the letter's C(nu) and the vehicle's own velocity."""
    return _regressor_of(BASELINE, len(BASELINE_PARAMETERS), nu, nu_dot)


class ControlOutput(NamedTuple):
    tau: np.ndarray  # (3,) requested body wrench [X, Y, N]
    eta_tilde: np.ndarray  # (3,) tracking error
    s: np.ndarray  # (3,) filtered error (zeros for PD)


@numba.njit(cache=True)
def _error_rows(ed, edd, eta, nu, e, e_dot):
    for i in range(eta.shape[0]):
        _error(ed[i], edd[i], eta[i], nu[i], e[i], e_dot[i])


def tracking_error(ref: Reference, eta: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eta_tilde, eta_tilde_dot) as the laws compute them."""
    eta2 = _rows(eta)
    e, e_dot = np.empty_like(eta2), np.empty_like(eta2)
    _error_rows(_rows(ref.eta), _rows(ref.eta_dot), eta2, _rows(nu), e, e_dot)
    return _as_given(eta, e, e_dot)


def _load_law(rise: bool, kind: int, K: np.ndarray, theta: np.ndarray, integral: np.ndarray) -> None:
    """Load (or compile, the first time) the law's kernels at construction, not at the first
    odom: one period at rest through the path update takes (the state is not advanced: _run_law
    works on copies), and the reference's nu_d and the error the controller node records."""
    z = np.zeros(3)
    ref = Reference(z, z, z)
    _run_law(rise, kind, K, theta, integral, ref, z, z, z)
    desired_body_velocity(ref)
    tracking_error(ref, z, z)


def _state_rows(x, N: int) -> np.ndarray:
    """The law's state x (theta or the integral) as N rows, a new array: one vehicle's (k,) as one
    row without numpy's broadcasting machinery (about 3 us a call on the vehicle's path), a
    batch's as given or repeated (np.broadcast_to)."""
    if N == 1 and np.ndim(x) == 1:
        return np.array(x, ndmin=2)
    return np.array(np.broadcast_to(x, (N, np.shape(x)[-1])))


def _run_law(rise: bool, kind: int, K: np.ndarray, theta, integral, ref: Reference, eta, nu, tau_ll):
    """One period of the compiled law: (tau, e, s, theta, integral), the state as (N, .) rows."""
    eta2 = _rows(eta)
    N = eta2.shape[0]
    th, it = _state_rows(theta, N), _state_rows(integral, N)  # new arrays: the state is advanced in place
    tl = np.zeros((N, 3)) if tau_ll is None else kernel_array(tau_ll, (N, 3))
    tau, e, s = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
    _law_rows(
        rise, kind, _rows(ref.eta), _rows(ref.eta_dot), _rows(ref.eta_ddot), eta2, _rows(nu), tl, K, th, it, tau, e, s
    )
    return _as_given(eta, tau, e, s, th, it)


@dataclass
class RiseGains:
    K_s: float = setting(25.0, "RISE gain K_s (eq. 8)", lo=1e-6, hi=1e6)
    alpha: float = setting(1.0, "RISE filtered-error gain alpha (s = e_dot + alpha e)", lo=1e-6, hi=1e6)
    beta: float = setting(1.0, "RISE sign gain beta (eq. 8)", lo=0.0, hi=1e6)
    Gamma: float = setting(1.0, "adaptation gain Gamma (eq. 9)", lo=0.0, hi=1e6)

    def validate(self) -> None:
        """Each gain within its declared bounds (K_s, alpha > 0; beta, Gamma >= 0)."""
        if bad := problems(self):
            raise ValueError(f"RISE gains: {'; '.join(bad)}")


class RiseController:
    """tau_FB = Y theta_hat + J^T [K_s s + int (K_s s + beta sgn(s)) dt]        (eq. 8)
    theta_hat_dot = Gamma Y^T J^T s                                             (eq. 9)"""

    name = "rise"
    title = "RISE"
    uses_lateral_line = True
    parameter_names: tuple[str, ...] = ()  # names of theta's entries (for a hand-over between laws)

    def __init__(self, dt: float, gains: RiseGains, regressor: int, theta0: np.ndarray) -> None:
        if not dt > 0:
            raise ValueError(f"control period must be > 0 s, got {dt}")
        gains.validate()
        if regressor not in (RIGID, BASELINE):
            raise ValueError(f"unknown regressor {regressor!r} (RIGID or BASELINE)")
        self.dt, self.gains, self.regressor = dt, gains, regressor
        self.theta = np.array(theta0, dtype=float)
        self.integral = np.zeros(3)
        self._K = np.array([gains.K_s, gains.alpha, gains.beta, gains.Gamma, dt])
        _load_law(True, regressor, self._K, self.theta, self.integral)

    def update(self, ref: Reference, eta: np.ndarray, nu: np.ndarray, tau_ll: np.ndarray | None) -> ControlOutput:
        if self.uses_lateral_line and tau_ll is None:
            raise ValueError(f"{self.name} needs the lateral-line wrench")
        tau, e, s, theta, integral = _run_law(
            True,
            self.regressor,
            self._K,
            self.theta,
            self.integral,
            ref,
            eta,
            nu,
            tau_ll if self.uses_lateral_line else None,
        )
        # The integral and the adaptation advanced (forward Euler over this period), as new arrays.
        self.theta, self.integral = theta, integral
        return ControlOutput(tau, e, s)


@dataclass
class PdGains:
    """The gains of [39] are not known here. Default: critically damped at a closed-loop natural
    frequency of 0.5 rad/s on the rigid body (K_p = M_RB w^2, K_d = 2 M_RB w), a station keeper's
    bandwidth; see pd_gains_for_bandwidth and the assumption study (docs/reproduction.md) of how the result moves with w."""

    K_p: tuple[float, float, float] = setting(
        (4.0, 4.0, 0.5675),
        "PD proportional gains [x, y, psi]",
        "N/m, N/m, N m/rad",
        lo=0.0,
        hi=1e6,
        length=3,
        param="kp",
    )
    K_d: tuple[float, float, float] = setting(
        (16.0, 16.0, 2.27),
        "PD derivative gains [x, y, psi]",
        "N s/m, N s/m, N m s/rad",
        lo=0.0,
        hi=1e6,
        length=3,
        param="kd",
    )

    def validate(self) -> None:
        """3 gains each, each within its declared bounds."""
        if bad := problems(self):
            raise ValueError(f"PD gains: {'; '.join(bad)}")


def pd_gains_for_bandwidth(vehicle: Vehicle, omega_n: float, zeta: float = 1.0) -> PdGains:
    """K_p = M_RB omega_n^2, K_d = 2 zeta M_RB omega_n, per axis [x, y, psi]."""
    if not (omega_n > 0 and zeta > 0):
        raise ValueError("omega_n and zeta must be > 0")
    m = (vehicle.mass, vehicle.mass, vehicle.inertia_z)
    return PdGains(tuple(mi * omega_n**2 for mi in m), tuple(2 * zeta * mi * omega_n for mi in m))


class PdController:
    """tau_c = J^T (K_p eta_tilde + K_d eta_tilde_dot) [- tau_ll]: no state to hand over."""

    name = "pd"
    title = "PD"
    uses_lateral_line = False
    parameter_names: tuple[str, ...] = ()

    def __init__(self, gains: PdGains) -> None:
        gains.validate()
        self.K_p, self.K_d = np.array(gains.K_p), np.array(gains.K_d)
        self._K = np.concatenate([self.K_p, self.K_d])
        self._none = np.zeros((1, 1))
        _load_law(False, RIGID, self._K, self._none, self._none)

    def update(self, ref: Reference, eta: np.ndarray, nu: np.ndarray, tau_ll: np.ndarray | None) -> ControlOutput:
        if self.uses_lateral_line and tau_ll is None:
            raise ValueError(f"{self.name} needs the lateral-line wrench")
        tau, e, s, _, _ = _run_law(
            False, RIGID, self._K, self._none, self._none, ref, eta, nu, tau_ll if self.uses_lateral_line else None
        )
        return ControlOutput(tau, e, s)

    @classmethod
    def build(cls, vehicle: Vehicle, dt: float, settings: ControllerSettings) -> PdController:
        return cls(settings.pd)


@dataclass
class ControllerSettings:
    """The control laws' settings (controller_node's parameters, the run configuration's keys)."""

    control_period: float = CONTROL_PERIOD.field(0.01)  # the discrete law's dt
    rise: RiseGains = group(RiseGains)
    pd: PdGains = group(PdGains, "pd_")
    baseline_nominal_damping: bool = setting(
        True, "baseline: start the quadratic damping estimates at the textbook drag (false: at zero)"
    )
    nominal_speed: float = setting(
        math.pi / 10, "baseline: speed for the a-priori drag coefficient (the peak of eta_d)", "m/s", lo=1e-3, hi=10.0
    )

    def validate(self) -> None:
        """Every setting within its declared bounds (the gains' groups included)."""
        if bad := problems(self):
            raise ValueError(f"controller settings: {'; '.join(bad)}")


def nominal_damping(vehicle: Vehicle, speed: float) -> np.ndarray:
    """A-priori quadratic damping [X_uu, Y_vv, N_rr] from the textbook models the sim also uses:
    surge 1/2 rho C_x pi R^2; sway k 1/2 rho D L C_D(Re) (eq. 13) and yaw its strip integral
    k 1/2 rho D C_D int |x|^3 dx = k 1/2 rho D C_D (L/2)^4 / 2, with C_D at Re = speed D / nu."""
    v = vehicle
    if not speed > 0:
        raise ValueError(f"nominal_speed must be > 0 m/s, got {speed}")
    k = crossflow_drag_per_length(v) * float(white_drag_coefficient(speed * v.diameter / v.nu_water))
    return np.array([axial_drag_constant(v), k * v.length, k * (0.5 * v.length) ** 4 / 2.0])


class RiseLateralLine(RiseController):
    """rise_ll: eq. 7-9; Y theta learns the rigid body's inertia and Coriolis terms, theta = [m, I_z]."""

    name = "rise_ll"
    title = "(a) RISE + lateral line"
    uses_lateral_line = True
    parameter_names = ("m", "I_z")

    @classmethod
    def build(cls, vehicle: Vehicle, dt: float, settings: ControllerSettings) -> RiseLateralLine:
        return cls(dt, settings.rise, RIGID, np.array([vehicle.mass, vehicle.inertia_z]))


class RiseBaseline(RiseController):
    """rise_baseline: the same law without the lateral line; theta also adapts added mass and
    linear and quadratic damping (eq. 3)."""

    name = "rise_baseline"
    title = "(b) baseline RISE"
    uses_lateral_line = False
    parameter_names = BASELINE_PARAMETERS

    @classmethod
    def build(cls, vehicle: Vehicle, dt: float, settings: ControllerSettings) -> RiseBaseline:
        # Initial estimates: the letter's inertia and added mass ([43]), no linear damping, and the
        # quadratic damping of the textbook drag models: the best a-priori model short of a lateral line.
        theta0 = np.concatenate(
            [
                [vehicle.mass, vehicle.inertia_z, vehicle.X_udot, vehicle.Y_vdot, vehicle.N_rdot, 0.0, 0.0, 0.0],
                nominal_damping(vehicle, settings.nominal_speed),
            ]
        )
        if not settings.baseline_nominal_damping:
            theta0[8:] = 0.0
        return cls(dt, settings.rise, BASELINE, theta0)


class PdLateralLine(PdController):
    """pd_ll: PD feedback with the lateral line's wrench cancelled, as in [39]."""

    name = "pd_ll"
    title = "(c) PD + lateral line"
    uses_lateral_line = True


class PdOnly(PdController):
    """pd: the same PD feedback without the lateral line, the corner the letter leaves out: how
    much of pd_ll's result is the lateral line's."""

    name = "pd"
    title = "(d) PD, no lateral line"
    uses_lateral_line = False


# The registry: a control law is one class above plus one entry here.
CONTROLLERS: dict[str, type] = {c.name: c for c in (RiseLateralLine, RiseBaseline, PdLateralLine, PdOnly)}


def make_controller(
    name: str, vehicle: Vehicle, dt: float, settings: ControllerSettings | None = None
) -> RiseController | PdController:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller '{name}' (expected one of {', '.join(CONTROLLERS)})")
    settings = settings or ControllerSettings()
    settings.validate()
    return CONTROLLERS[name].build(vehicle, dt, settings)
