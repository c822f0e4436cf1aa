"""The simulated vehicle: dynamics + lateral-line pressure sampling + sensor model, on an integer
nanosecond clock so that the offline loop and the node graph step through identical times.

Roll and pitch are prescribed (AttitudeMotion, a sine per axis) on top of the planar dynamics, which
stay as they are: the attitude moves the ports up and down, so their hydrostatic head follows it,
and it is published (odom, imu/data); the hull's flow and forces are the planar model's.

One vehicle (the sim node: an int seed, a (6,) state) or a batch of N (scripts/study: N seeds, an
(N, 6) initial state, N flows that stack_flows can join, N sensor specs and dead-module patterns),
through the same lines: every array gains a leading axis of N in a batch."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ll_description.core import kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_description.core.batch import stack_last
from ll_description.core.frames import up_in_body
from ll_description.core.kernels import kernel_array
from ll_description.core.physics import thrust_wrench, white_k
from ll_description.core.settings import CONTROL_PERIOD, group, setting
from ll_description.core.vehicle import SensorSpec, Vehicle
from ll_sensors.core.sensor_model import DifferentialPressureSensors, Measurement

from .dynamics import (
    EXTERNAL,
    DynamicsOptions,
    VehicleDynamics,
    _derivative_one,
    _hull_one,
    _rk4,
    _row_water,
    _with_added_mass,
)
from .flow import UNIFORM, Flow, stack_flows
from .hydro import azimuth_table, modes, pressure_from_terms

NS = 1_000_000_000


@numba.njit(cache=True, inline="always")
def sample_work_size(n_stations, n_extra):
    """The length of _sample_work's scratch array: n_stations stations, n_extra of them the ports'."""
    return 5 * n_stations + 3 * n_extra + 6


@numba.njit(cache=True)
def _sample_ports(
    t, S, tau, xi, w, n, kind, FP, ext, C, M_inv, M_A, station, azimuth, static, H, rhs, hyd, nu_dot, tau_hyd, diff
):
    """One instant of each row of S (N, 6) under the thrust wrench tau (N, 3), in one pass: the
    hull's forces (rhs, hyd: dynamics._hull_one), nu_dot and the hydrodynamic wrench
    tau_hyd = hyd - M_A nu_dot, and the differential pressure of each port (N, n_ports): eq. 17 at
    the port's azimuth (its hydro.azimuth_terms, azimuth (n_ports + 1, 2)) with the modes of its
    axial station (xi[n + station]) plus the static pressure, minus the same at the reference port
    (last). static (1 or N, n_ports + 1) [Pa]; H: rho, D, physics.white_k(D, nu), mu, the
    crossflow drag factor."""
    work = np.empty(sample_work_size(xi.shape[0], xi.shape[0] - n))
    _sample_work(t, S, tau, xi, w, n, kind, FP, ext, C, M_inv, M_A, station, azimuth, static, H, rhs, hyd, nu_dot,
                 tau_hyd, diff, work)  # fmt: skip


# Without the runtime's reference counts and with numpy's error model, as dynamics._rk4_work
# (docs/decisions.md).
@numba.njit(cache=True, _nrt=False, error_model="numpy")
def _sample_work(
    t, S, tau, xi, w, n, kind, FP, ext, C, M_inv, M_A, station, azimuth, static, H, rhs, hyd, nu_dot, tau_hyd, diff,
    work,
):  # fmt: skip
    """_sample_ports with its scratch arrays in work (sample_work_size(xi.size, xi.size - n),)."""
    P = xi.shape[0]
    ns = P - n
    uf, vf, du, dv = work[0:P], work[P : 2 * P], work[2 * P : 3 * P], work[3 * P : 4 * P]
    b = 4 * P
    Vx, dWx, a1, a2 = (
        work[b : b + ns],
        work[b + ns : b + 2 * ns],
        work[b + 2 * ns : b + 3 * ns],
        work[b + 3 * ns : b + 4 * ns],
    )
    sdot = work[b + 4 * ns : b + 4 * ns + 6]
    drag = work[b + 4 * ns + 6 : b + 4 * ns + 6 + n]
    last = azimuth.shape[0] - 1
    for i in range(S.shape[0]):
        _row_water(t, S, i, xi, kind, FP, ext, uf, vf, du, dv)
        _hull_one(S[i], xi, w, n, uf, vf, du, dv, C, rhs[i], hyd[i], Vx, dWx, drag)
        _derivative_one(S[i], rhs[i], tau[i], M_inv, sdot, nu_dot[i])
        _with_added_mass(hyd[i], nu_dot[i], M_A, tau_hyd[i])
        # Scalars read once (as in dynamics._water: in the loop they could alias a1, a2).
        v_dot, r_dot, rho, D, k_white, mu, cross = nu_dot[i, 1], nu_dot[i, 2], H[0], H[1], H[2], H[3], H[4]
        for j in range(ns):
            dVdt = dWx[j] - v_dot - r_dot * xi[n + j]  # dV/dt = dWy - v_dot - r_dot xi
            a1[j], a2[j] = modes(Vx[j], dVdt, rho, D, k_white, mu, cross)
        st = static[i] if static.shape[0] > 1 else static[0]
        j = station[last]
        ref = st[last] + pressure_from_terms(azimuth[last, 0], azimuth[last, 1], a1[j], a2[j])
        for m in range(last):
            j = station[m]
            diff[i, m] = (st[m] + pressure_from_terms(azimuth[m, 0], azimuth[m, 1], a1[j], a2[j])) - ref


@numba.njit(cache=True)
def _held_wrench(thrust, lower, upper, B, out):
    """tau_c of each row of thrust (N, n): the thrusts clipped to their limits (the sim enforces
    them), then B u (physics.thrust_wrench)."""
    _held_wrench_work(thrust, lower, upper, B, out, np.empty(thrust.shape[1]))


@numba.njit(cache=True, _nrt=False)
def _held_wrench_work(thrust, lower, upper, B, out, u):
    """_held_wrench with its scratch u (n,), without the runtime's reference counts."""
    for i in range(thrust.shape[0]):
        for j in range(u.size):
            u[j] = min(max(thrust[i, j], lower[j]), upper[j])
        thrust_wrench(B, u, out[i])


@dataclass
class Sample:
    """Everything the sim publishes at one instant t_ns (arrays with a leading axis N in a batch)."""

    t_ns: int
    state: np.ndarray  # [x, y, psi, u, v, r] (odom pose, base_link twist)
    nu_dot: np.ndarray  # [u_dot, v_dot, r_dot] under the thrust currently held
    true_differential: np.ndarray  # (18,) true p_port - p_ref [Pa]
    measurement: Measurement  # what the modules report
    true_wrench: np.ndarray  # (6,) hydrodynamic [Fx, Fy, Fz, Mx, My, Mz] on the hull, base_link
    attitude: tuple[float, float] = (0.0, 0.0)  # (roll, pitch) [rad], ZYX, of base_link in odom
    attitude_rate: tuple[float, float] = (0.0, 0.0)  # their time derivatives [rad/s]

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class AttitudeMotion:
    """Prescribed roll(t) = roll_amplitude sin(2 pi roll_frequency t), pitch(t) likewise [rad, Hz]."""

    roll_amplitude: float = setting(
        0.0, "prescribed roll(t) = roll_amplitude sin(2 pi roll_frequency t): amplitude", "rad", lo=-1.5, hi=1.5
    )
    roll_frequency: float = setting(0.0, "prescribed roll(t): frequency", "Hz", lo=0.0, hi=50.0)
    pitch_amplitude: float = setting(
        0.0, "prescribed pitch(t) = pitch_amplitude sin(2 pi pitch_frequency t): amplitude", "rad", lo=-1.5, hi=1.5
    )
    pitch_frequency: float = setting(0.0, "prescribed pitch(t): frequency", "Hz", lo=0.0, hi=50.0)

    def __post_init__(self) -> None:
        for name in ("roll_amplitude", "pitch_amplitude"):
            a = getattr(self, name)
            if not (math.isfinite(a) and abs(a) < 0.5 * math.pi):
                raise ValueError(f"{name} must be finite and below pi/2 rad in magnitude, got {a}")
        for name in ("roll_frequency", "pitch_frequency"):
            f = getattr(self, name)
            if not (math.isfinite(f) and f >= 0.0):
                raise ValueError(f"{name} must be a finite frequency >= 0 Hz, got {f}")

    @property
    def level(self) -> bool:
        return self.roll_amplitude == 0.0 and self.pitch_amplitude == 0.0

    def __call__(self, t: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """((roll, pitch), (roll_rate, pitch_rate)) at time t [s]."""
        wr, wp = 2.0 * math.pi * self.roll_frequency, 2.0 * math.pi * self.pitch_frequency
        return (
            (self.roll_amplitude * math.sin(wr * t), self.pitch_amplitude * math.sin(wp * t)),
            (self.roll_amplitude * wr * math.cos(wr * t), self.pitch_amplitude * wp * math.cos(wp * t)),
        )


@dataclass
class SimConfig:
    """The simulator's settings (sim_node's parameters, the run configuration's sim keys). The
    batched study gives seed and initial_state one value per vehicle."""

    control_period: float = CONTROL_PERIOD.field(0.01)  # one step() advances this much
    substeps: int = setting(1, "RK4 steps per control period", lo=1, hi=1000)
    seed: int | tuple[int, ...] = setting(1, "sensor bias and noise seed", lo=0, hi=2**31 - 1)  # a tuple of N: a batch
    initial_state: tuple = setting(
        (0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0),
        "[x, y, psi, u, v, r] at t = 0 (odom pose, base_link twist)",
        lo=-1e6,
        hi=1e6,
        length=6,
    )  # (6,), or (N, 6) for a batch
    dynamics: DynamicsOptions = group(DynamicsOptions)
    attitude: AttitudeMotion = group(AttitudeMotion)  # one for the whole batch
    sensors: tuple[SensorSpec, ...] | None = None  # a batch's per-vehicle sensor specs (default: the YAML's)
    dead: np.ndarray | None = None  # (n,) or (N, n) flags of modules that give no reading


def period_ns(period: float) -> int:
    ns = int(round(period * NS))
    if ns <= 0:
        raise ValueError(f"control period must be > 0 s, got {period}")
    return ns


class Simulator:
    def __init__(self, vehicle: Vehicle, flow: Flow | list[Flow], config: SimConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = cfg = config or SimConfig()
        if cfg.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {cfg.substeps}")
        self.batch = None if np.ndim(cfg.seed) == 0 else len(cfg.seed)  # None: one vehicle
        lead = () if self.batch is None else (self.batch,)
        if isinstance(flow, (list, tuple)):
            if len(flow) != (self.batch or 1):
                raise ValueError(f"flows: expected {self.batch or 1} (one per vehicle), got {len(flow)}")
            flow = stack_flows(list(flow))
        self.dynamics = VehicleDynamics(vehicle, flow, cfg.dynamics)
        specs = vehicle.sensor if cfg.sensors is None else cfg.sensors
        self.sensors = DifferentialPressureSensors(specs, vehicle.n_modules, cfg.seed, cfg.dead)
        self.B = np.ascontiguousarray(vehicle.thruster_matrix())
        self.lower, self.upper = (np.ascontiguousarray(a, dtype=float) for a in vehicle.thruster_limits())
        self.period_ns = period_ns(cfg.control_period)
        state0 = np.asarray(cfg.initial_state, dtype=float)
        if state0.shape != lead + (6,) or not np.all(np.isfinite(state0)):
            raise ValueError(
                f"initial_state must be {lead + (6,)} finite numbers [x, y, psi, u, v, r], got {cfg.initial_state}"
            )
        self.state = state0.copy()
        self.t_ns = 0
        self.thrust = np.zeros(lead + (self.B.shape[1],))
        self._forces: tuple[int, np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
        # Lateral-line geometry: ports and reference as stations + azimuths.
        self._port_xi = np.append(vehicle.module_x, vehicle.reference_x)
        # The ports sit at a few axial stations (5 here): the flow is evaluated there once each.
        self._stations, self._port_station = np.unique(self._port_xi, return_inverse=True)
        self._port_alpha = np.append(vehicle.module_azimuth, vehicle.reference_azimuth)
        self._port_azimuth = np.empty((self._port_alpha.size, 2))  # eq. 17's cos alpha, cos 2 alpha - 1/2
        azimuth_table(self._port_alpha, self._port_azimuth)
        # Hydrostatic: p = p_atm + rho g (depth - z), z the port height above base_link's origin in
        # the water frame; for a level vehicle, its z in base_link.
        R = vehicle.radius
        self._port_body = np.column_stack([self._port_xi, R * np.cos(self._port_alpha), R * np.sin(self._port_alpha)])
        self._p_static = self.static_pressure(0.0, 0.0)
        # The sample kernel's inputs: the Gauss stations then the ports' stations, eq. 17's constants.
        self._xi_sample = np.concatenate((self.dynamics.xi, self._stations))
        self._port_station = self._port_station.astype(np.int64)
        self._H = np.array(
            [
                vehicle.rho,
                vehicle.diameter,
                white_k(vehicle.diameter, vehicle.nu_water),
                self.dynamics.mu,
                vehicle.crossflow_drag_factor,
            ]
        )
        self._no_ext = np.empty((4, 0, 0))
        self._tau = self.tau_c()
        self._load_kernels()

    def _load_kernels(self) -> None:
        """Load (or compile, the first time: docs/benchmarks.md) the kernels now, not at the first
        sample: a sample and a step of a vehicle at rest in still water, on scratch arrays (no flow
        is called, no noise drawn)."""
        dyn = self.dynamics
        S, tau, fp = np.zeros((1, 6)), np.zeros((1, 3)), np.zeros((1, dyn._params.shape[1]))
        still = UNIFORM
        out3 = [np.empty((1, 3)) for _ in range(4)]
        _sample_ports(
            0.0, S, tau, self._xi_sample, dyn.w, dyn.xi.size, still, fp, self._no_ext, dyn._C, dyn.M_inv, dyn.M_A,
            self._port_station, self._port_azimuth, np.atleast_2d(self._p_static), self._H, *out3,
            np.empty((1, self.vehicle.n_modules)),
        )  # fmt: skip
        for rhs0 in (np.empty((0, 3)), out3[0]):  # both of _rk4's first stages
            _rk4(0.0, S, tau, 0.01, 1, dyn.xi, dyn.w, still, fp, dyn._C, dyn.M_inv, rhs0, np.empty((1, 6)))

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9

    def tau_c(self) -> np.ndarray:
        """Body wrench [X, Y, N] of the thrust held now (the sim enforces the thruster limits)."""
        T = kernel_array(np.atleast_2d(self.thrust))
        out = np.empty((T.shape[0], 3))
        _held_wrench(T, self.lower, self.upper, self.B, out)
        return out[0] if self.batch is None else out

    def static_pressure(self, roll: float, pitch: float) -> np.ndarray:
        """p_atm + rho g depth at the 18 ports and (last) the reference port for this attitude [Pa]."""
        veh = self.vehicle
        if roll == 0.0 and pitch == 0.0:
            z = veh.radius * np.sin(self._port_alpha)
        else:
            z = self._port_body @ up_in_body(roll, pitch)
        return veh.p_atm + veh.rho * veh.g * (veh.depth - z)

    def sample(self) -> Sample:
        t = self.t
        dyn = self.dynamics
        att, rate = self.config.attitude(t) if not self.config.attitude.level else ((0.0, 0.0), (0.0, 0.0))
        static = self._p_static if att == (0.0, 0.0) else self.static_pressure(*att)
        S, params = dyn._rows(self.state)
        N = S.shape[0]
        xi = self._xi_sample
        ext = dyn._water_outside(t, S, xi, self.batch is None) if dyn._kind == EXTERNAL else self._no_ext
        rhs, hyd, nu_dot, tau_hyd = (np.empty((N, 3)) for _ in range(4))
        diff = np.empty((N, self.vehicle.n_modules))
        tau = kernel_array(self._tau, (N, 3))
        _sample_ports(
            t, S, tau, xi, dyn.w, dyn.xi.size, dyn._kind, params, ext, dyn._C, dyn.M_inv, dyn.M_A,
            self._port_station, self._port_azimuth, np.atleast_2d(static), self._H, rhs, hyd, nu_dot, tau_hyd, diff,
        )  # fmt: skip
        if self.batch is None:
            rhs, hyd, nu_dot, tau_hyd, diff = rhs[0], hyd[0], nu_dot[0], tau_hyd[0], diff[0]
        state = self.state.copy()
        self._forces = (self.t_ns, state, (rhs, hyd))  # the next step's first stage, if it starts here
        X, Y, Nz = (tau_hyd[..., k] for k in range(3))
        z = np.zeros_like(X)
        wrench = stack_last(X, Y, z, z, z, Nz)
        return Sample(self.t_ns, state, nu_dot, diff, self.sensors.measure(diff), wrench, att, rate)

    def set_thrust(self, thrust: np.ndarray) -> None:
        u = np.asarray(thrust, dtype=float)
        if u.shape != self.thrust.shape or not np.all(np.isfinite(u)):
            raise ValueError(f"thrust must be {self.thrust.shape} finite values in N, got {thrust!r}")
        self.thrust = u.copy()
        self._tau = self.tau_c()

    def step(self) -> None:
        """Advance one control period with the thrust held (zero-order hold)."""
        n = self.config.substeps
        tau = self._tau
        h = self.period_ns * 1e-9 / n
        t0 = self.t
        cached = self._forces  # the last sample's hull forces, if taken at this (t, state)
        fresh = cached is not None and cached[0] == self.t_ns and np.array_equal(cached[1], self.state)
        forces0 = cached[2] if fresh else None
        self._forces = None
        self.state = self.dynamics.rk4_step(t0, self.state, tau, h, forces0, substeps=n)
        self.t_ns += self.period_ns
