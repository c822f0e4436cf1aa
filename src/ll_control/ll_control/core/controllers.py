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

One vehicle ((3,) vectors) or a batch of N ((N, 3), scripts/study) through the same lines: every
law works on the last axis; a law's state (integral, theta) takes the batch's shape at its first update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from ll_description.core.batch import matrix
from ll_description.core.frames import J, wrap_angle
from ll_description.core.physics import axial_drag_constant, crossflow_drag_per_length, white_drag_coefficient
from ll_description.core.settings import CONTROL_PERIOD, group, setting
from ll_description.core.vehicle import Vehicle

from .trajectory import Reference


def _mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x over the last axes (batched; matmul, several times cheaper than einsum at one vehicle)."""
    return (A @ x[..., None])[..., 0]


def _mtv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A^T x over the last axes (batched)."""
    return (x[..., None, :] @ A)[..., 0, :]


def desired_body_velocity(ref: Reference) -> tuple[np.ndarray, np.ndarray]:
    """nu_d = J(psi_d)^T eta_d_dot and nu_d_dot = J^T eta_d_ddot + (dJ^T/dt) eta_d_dot."""
    psi, r = ref.eta[..., 2], ref.eta_dot[..., 2]
    Jm = J(psi)
    c, s, z = np.cos(psi), np.sin(psi), np.zeros_like(psi)
    dJt = r[..., None, None] * matrix([[-s, c, z], [-c, -s, z], [z, z, z]])
    return _mtv(Jm, ref.eta_dot), _mtv(Jm, ref.eta_ddot) + _mv(dJt, ref.eta_dot)


def rigid_body_regressor(nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    """Y with Y theta = M_RB nu_dot + C_RB(nu) nu, theta = [m, I_z]."""
    u, v, r = (nu[..., k] for k in range(3))
    ud, vd, rd = (nu_dot[..., k] for k in range(3))
    z = np.zeros_like(u)
    return matrix([[ud - v * r, z], [vd + u * r, z], [z, rd]])


BASELINE_PARAMETERS = ("m", "I_z", "X_udot", "Y_vdot", "N_rdot", "X_u", "Y_v", "N_r", "X_uu", "Y_vv", "N_rr")


def baseline_regressor(nu: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
    """Y with Y theta = (M_RB + M_A) nu_dot + (C_RB + C_A)(nu) nu + D_l nu + D_q |nu| nu (eq. 3),
    theta = BASELINE_PARAMETERS; C_A with the letter's C(nu) and the vehicle's own velocity."""
    u, v, r = (nu[..., k] for k in range(3))
    ud, vd, rd = (nu_dot[..., k] for k in range(3))
    z = np.zeros_like(u)
    return matrix(
        [
            [ud - v * r, z, ud, -v * r, z, u, z, z, np.abs(u) * u, z, z],
            [vd + u * r, z, u * r, vd, z, z, v, z, z, np.abs(v) * v, z],
            [z, rd, -u * v, u * v, rd, z, z, r, z, z, np.abs(r) * r],
        ]
    )


class ControlOutput(NamedTuple):
    tau: np.ndarray  # (3,) requested body wrench [X, Y, N]
    eta_tilde: np.ndarray  # (3,) tracking error
    s: np.ndarray  # (3,) filtered error (zeros for PD)


def tracking_error(ref: Reference, eta: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e = ref.eta - eta
    e[..., 2] = wrap_angle(e[..., 2])
    return e, ref.eta_dot - _mv(J(eta[..., 2]), nu)


@dataclass
class RiseGains:
    K_s: float = setting(25.0, "RISE gain K_s (eq. 8)", lo=1e-6, hi=1e6)
    alpha: float = setting(1.0, "RISE filtered-error gain alpha (s = e_dot + alpha e)", lo=1e-6, hi=1e6)
    beta: float = setting(1.0, "RISE sign gain beta (eq. 8)", lo=0.0, hi=1e6)
    Gamma: float = setting(1.0, "adaptation gain Gamma (eq. 9)", lo=0.0, hi=1e6)

    def validate(self) -> None:
        for name in ("K_s", "alpha", "beta", "Gamma"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"RISE gain {name} must be finite and >= 0, got {val}")
        if self.K_s <= 0 or self.alpha <= 0:
            raise ValueError("RISE gains K_s and alpha must be > 0")


class RiseController:
    """tau_FB = Y theta_hat + J^T [K_s s + int (K_s s + beta sgn(s)) dt]        (eq. 8)
    theta_hat_dot = Gamma Y^T J^T s                                             (eq. 9)"""

    name = "rise"
    title = "RISE"
    uses_lateral_line = True
    parameter_names: tuple[str, ...] = ()  # names of theta's entries (for a hand-over between laws)

    def __init__(
        self, dt: float, gains: RiseGains, regressor: Callable[[np.ndarray, np.ndarray], np.ndarray], theta0: np.ndarray
    ) -> None:
        if not dt > 0:
            raise ValueError(f"control period must be > 0 s, got {dt}")
        gains.validate()
        self.dt, self.gains, self.regressor = dt, gains, regressor
        self.theta = np.array(theta0, dtype=float)
        self.integral = np.zeros(3)

    def update(self, ref: Reference, eta: np.ndarray, nu: np.ndarray, tau_ll: np.ndarray | None) -> ControlOutput:
        g = self.gains
        e, e_dot = tracking_error(ref, eta, nu)
        s = e_dot + g.alpha * e
        Jm = J(eta[..., 2])
        Y = self.regressor(*desired_body_velocity(ref))
        tau = _mv(Y, self.theta) + _mtv(Jm, g.K_s * s + self.integral)
        if self.uses_lateral_line:
            if tau_ll is None:
                raise ValueError(f"{self.name} needs the lateral-line wrench")
            tau = tau - tau_ll
        # Advance the integral and the adaptation (forward Euler over this period).
        self.integral = self.integral + self.dt * (g.K_s * s + g.beta * np.sign(s))
        self.theta = self.theta + self.dt * g.Gamma * _mtv(Y, _mtv(Jm, s))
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
        for name in ("K_p", "K_d"):
            val = getattr(self, name)
            if len(val) != 3 or not all(math.isfinite(x) and x >= 0 for x in val):
                raise ValueError(f"PD gain {name} must be 3 finite values >= 0, got {val}")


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

    def update(self, ref: Reference, eta: np.ndarray, nu: np.ndarray, tau_ll: np.ndarray | None) -> ControlOutput:
        e, e_dot = tracking_error(ref, eta, nu)
        tau = _mtv(J(eta[..., 2]), self.K_p * e + self.K_d * e_dot)
        if self.uses_lateral_line:
            if tau_ll is None:
                raise ValueError(f"{self.name} needs the lateral-line wrench")
            tau = tau - tau_ll
        return ControlOutput(tau, e, np.zeros_like(e))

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
        return cls(dt, settings.rise, rigid_body_regressor, np.array([vehicle.mass, vehicle.inertia_z]))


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
        return cls(dt, settings.rise, baseline_regressor, theta0)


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
    return CONTROLLERS[name].build(vehicle, dt, settings or ControllerSettings())
