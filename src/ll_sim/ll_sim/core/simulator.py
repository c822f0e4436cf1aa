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
from functools import partial

import numpy as np

from ll_description.core.batch import stack_last
from ll_description.core.frames import up_in_body
from ll_description.core.settings import CONTROL_PERIOD, group, setting
from ll_description.core.vehicle import SensorSpec, Vehicle
from ll_sensors.core.sensor_model import DifferentialPressureSensors, Measurement

from .dynamics import DynamicsOptions, VehicleDynamics
from .flow import Flow, stack_flows
from .hydro import dynamic_pressure, pressure_modes

NS = 1_000_000_000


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
        self.B = vehicle.thruster_matrix()
        self.lower, self.upper = vehicle.thruster_limits()
        self.period_ns = period_ns(cfg.control_period)
        state0 = np.asarray(cfg.initial_state, dtype=float)
        if state0.shape != lead + (6,) or not np.all(np.isfinite(state0)):
            raise ValueError(
                f"initial_state must be {lead + (6,)} finite numbers [x, y, psi, u, v, r], got {cfg.initial_state}"
            )
        self.state = state0.copy()
        self.t_ns = 0
        self.thrust = np.zeros(lead + (self.B.shape[1],))
        self._forces: tuple[int, tuple[np.ndarray, np.ndarray]] | None = None
        # Lateral-line geometry: ports and reference as stations + azimuths.
        self._port_xi = np.append(vehicle.module_x, vehicle.reference_x)
        # The ports sit at a few axial stations (5 here): the flow is evaluated there once each.
        self._stations, self._port_station = np.unique(self._port_xi, return_inverse=True)
        self._port_alpha = np.append(vehicle.module_azimuth, vehicle.reference_azimuth)
        # Hydrostatic: p = p_atm + rho g (depth - z), z the port height above base_link's origin in
        # the water frame; for a level vehicle, its z in base_link.
        R = vehicle.radius
        self._port_body = np.column_stack([self._port_xi, R * np.cos(self._port_alpha), R * np.sin(self._port_alpha)])
        self._p_static = self.static_pressure(0.0, 0.0)

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9

    def tau_c(self) -> np.ndarray:
        """Body wrench [X, Y, N] of the thrust held now (the sim enforces the thruster limits)."""
        return np.clip(self.thrust, self.lower, self.upper) @ self.B.T

    def static_pressure(self, roll: float, pitch: float) -> np.ndarray:
        """p_atm + rho g depth at the 18 ports and (last) the reference port for this attitude [Pa]."""
        veh = self.vehicle
        if roll == 0.0 and pitch == 0.0:
            z = veh.radius * np.sin(self._port_alpha)
        else:
            z = self._port_body @ up_in_body(roll, pitch)
        return veh.p_atm + veh.rho * veh.g * (veh.depth - z)

    def port_pressures(
        self, V: np.ndarray, dWy: np.ndarray, nu_dot: np.ndarray, attitude: tuple[float, float] = (0.0, 0.0)
    ) -> np.ndarray:
        """Absolute pressure at the 18 ports and (last) the reference port [Pa] (eq. 17 + hydrostatic),
        from section_flow's (V, dWy) at the ports' axial stations (self._stations), the vehicle's
        acceleration and attitude. The modes a1, a2 belong to a station; each port takes its own's."""
        col = partial(self.dynamics.at_stations, state=nu_dot)
        dVdt = dWy - nu_dot[..., 1] - nu_dot[..., 2] * col(self._stations)
        veh = self.vehicle
        a1, a2 = pressure_modes(
            V, dVdt, veh.rho, veh.diameter, veh.nu_water, self.dynamics.mu, veh.crossflow_drag_factor
        )
        static = self._p_static if attitude == (0.0, 0.0) else self.static_pressure(*attitude)
        at_port = self._port_station
        return col(static) + dynamic_pressure(col(self._port_alpha), a1[at_port], a2[at_port])

    def sample(self) -> Sample:
        t = self.t
        forces, (V_s, dWy_s) = self.dynamics.state_forces(t, self.state, self._stations)
        self._forces = (self.t_ns, forces)  # the next RK4 step starts from this (t, state)
        d = self.dynamics.derivative(t, self.state, self.tau_c(), forces)
        att, rate = self.config.attitude(t) if not self.config.attitude.level else ((0.0, 0.0), (0.0, 0.0))
        p = self.port_pressures(V_s, dWy_s, d.nu_dot, att)
        diff = (p[:-1] - p[-1]).T  # (18,) or, a batch, (N, 18)
        X, Y, N = (d.tau_hyd[..., k] for k in range(3))
        z = np.zeros_like(X)
        wrench = stack_last(X, Y, z, z, z, N)
        return Sample(self.t_ns, self.state.copy(), d.nu_dot, diff, self.sensors.measure(diff), wrench, att, rate)

    def set_thrust(self, thrust: np.ndarray) -> None:
        u = np.asarray(thrust, dtype=float)
        if u.shape != self.thrust.shape or not np.all(np.isfinite(u)):
            raise ValueError(f"thrust must be {self.thrust.shape} finite values in N, got {thrust!r}")
        self.thrust = u.copy()

    def step(self) -> None:
        """Advance one control period with the thrust held (zero-order hold)."""
        n = self.config.substeps
        tau = self.tau_c()
        h = self.period_ns * 1e-9 / n
        t0 = self.t
        cached = self._forces
        forces0 = cached[1] if cached is not None and cached[0] == self.t_ns else None
        self._forces = None
        for j in range(n):
            self.state = self.dynamics.rk4_step(t0 + j * h, self.state, tau, h, forces0)
            forces0 = None
        self.t_ns += self.period_ns
