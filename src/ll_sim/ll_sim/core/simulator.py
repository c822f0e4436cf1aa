"""The simulated vehicle: dynamics + lateral-line pressure sampling + sensor model, on an integer
nanosecond clock so that the offline loop and the node graph step through identical times."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ll_sensors.core.sensor_model import DifferentialPressureSensors, Measurement
from ll_description.core.vehicle import Vehicle

from .dynamics import DynamicsOptions, VehicleDynamics
from .flow import Flow
from .hydro import dynamic_pressure, pressure_modes

NS = 1_000_000_000


@dataclass
class Sample:
    """Everything the sim publishes at one instant t_ns."""

    t_ns: int
    state: np.ndarray  # [x, y, psi, u, v, r] (odom pose, base_link twist)
    nu_dot: np.ndarray  # [u_dot, v_dot, r_dot] under the thrust currently held
    true_differential: np.ndarray  # (18,) true p_port - p_ref [Pa]
    measurement: Measurement  # what the modules report
    true_wrench: np.ndarray  # (6,) hydrodynamic [Fx, Fy, Fz, Mx, My, Mz] on the hull, base_link

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9


@dataclass
class SimConfig:
    control_period: float = 0.01  # s; one step() advances this much
    substeps: int = 1  # RK4 steps per control period
    seed: int = 1  # sensor bias and noise
    initial_state: tuple[float, ...] = (0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0)
    dynamics: DynamicsOptions = field(default_factory=DynamicsOptions)


def period_ns(period: float) -> int:
    ns = int(round(period * NS))
    if ns <= 0:
        raise ValueError(f"control period must be > 0 s, got {period}")
    return ns


class Simulator:
    def __init__(self, vehicle: Vehicle, flow: Flow, config: SimConfig | None = None) -> None:
        self.vehicle = vehicle
        self.config = config or SimConfig()
        if self.config.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.config.substeps}")
        self.dynamics = VehicleDynamics(vehicle, flow, self.config.dynamics)
        self.sensors = DifferentialPressureSensors(vehicle.sensor, vehicle.n_modules, self.config.seed)
        self.B = vehicle.thruster_matrix()
        self.lower, self.upper = vehicle.thruster_limits()
        self.period_ns = period_ns(self.config.control_period)
        state0 = np.asarray(self.config.initial_state, dtype=float)
        if state0.shape != (6,) or not np.all(np.isfinite(state0)):
            raise ValueError(
                f"initial_state must be 6 finite numbers [x, y, psi, u, v, r], got {self.config.initial_state}"
            )
        self.state = state0.copy()
        self.t_ns = 0
        self.thrust = np.zeros(self.B.shape[1])
        self._forces: tuple[int, tuple[np.ndarray, np.ndarray]] | None = None
        # Lateral-line geometry: ports and reference as stations + azimuths.
        self._port_xi = np.append(vehicle.module_x, vehicle.reference_x)
        self._port_alpha = np.append(vehicle.module_azimuth, vehicle.reference_azimuth)
        # Hydrostatic: p = p_atm + rho g (depth - z), z the port height in base_link (level vehicle).
        z = vehicle.radius * np.sin(self._port_alpha)
        self._p_static = vehicle.p_atm + vehicle.rho * vehicle.g * (vehicle.depth - z)

    @property
    def t(self) -> float:
        return self.t_ns * 1e-9

    def tau_c(self) -> np.ndarray:
        """Body wrench [X, Y, N] of the thrust held now (the sim enforces the thruster limits)."""
        return self.B @ np.clip(self.thrust, self.lower, self.upper)

    def port_pressures(self, V: np.ndarray, dWy: np.ndarray, nu_dot: np.ndarray) -> np.ndarray:
        """Absolute pressure at the 18 ports and (last) the reference port [Pa] (eq. 17 + hydrostatic),
        from section_flow's (V, dWy) at the port stations and the vehicle's acceleration."""
        dVdt = dWy - nu_dot[1] - nu_dot[2] * self._port_xi
        veh = self.vehicle
        a1, a2 = pressure_modes(
            V, dVdt, veh.rho, veh.diameter, veh.nu_water, self.dynamics.mu, veh.crossflow_drag_factor
        )
        return self._p_static + dynamic_pressure(self._port_alpha, a1, a2)

    def sample(self) -> Sample:
        t = self.t
        forces, (V, dWy) = self.dynamics.state_forces(t, self.state, self._port_xi)
        self._forces = (self.t_ns, forces)  # the next RK4 step starts from this (t, state)
        d = self.dynamics.derivative(t, self.state, self.tau_c(), forces)
        p = self.port_pressures(V, dWy, d.nu_dot)
        diff = p[:-1] - p[-1]
        X, Y, N = d.tau_hyd
        wrench = np.array([X, Y, 0.0, 0.0, 0.0, N])
        return Sample(self.t_ns, self.state.copy(), d.nu_dot, diff, self.sensors.measure(diff), wrench)

    def set_thrust(self, thrust: np.ndarray) -> None:
        u = np.asarray(thrust, dtype=float)
        if u.shape != self.thrust.shape or not np.all(np.isfinite(u)):
            raise ValueError(f"thrust must be {self.thrust.size} finite values in N, got {thrust!r}")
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
