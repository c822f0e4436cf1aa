"""One run of the letter's scenario (Sec. IV) for the offline loop and the graph runner: what a run
is made of (duration, flow, the sim's, the fusion's and the controller's settings, the vehicle and
its overrides), and which of its fields a batch of runs may differ in."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ll_control.core.controllers import ControllerSettings, desired_body_velocity
from ll_control.core.trajectory import SineSway
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_sim.core.dynamics import DynamicsOptions
from ll_sim.core.simulator import AttitudeMotion, SimConfig


@lru_cache(maxsize=8)
def _load_vehicle(path: str | None) -> Vehicle:
    return load_vehicle(path)  # frozen: one parse serves every run of a study


@dataclass
class Scenario:
    """One run of the letter's scenario (Sec. IV); every default is the letter's or DESIGN.md's."""

    duration: float = 60.0
    control_period: float = 0.01
    substeps: int = 1
    seed: int = 1
    axial_fit: str = "quadratic"
    start: str = "rest"  # 'rest': at eta_d(0), at rest; 'on_trajectory': nu(0) = nu_d(0)
    flow: str = "double_gyre"
    flow_params: dict = field(default_factory=dict)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    trajectory: SineSway = field(default_factory=SineSway)
    n_sections: int = 20
    vehicle_path: str | None = None
    sensor_overrides: dict = field(default_factory=dict)  # e.g. {"noise_std": 0.0}
    vehicle_overrides: dict = field(default_factory=dict)  # e.g. {"crossflow_drag_factor": 0.5}
    initial_override: tuple[float, ...] | None = None  # [x, y, psi, u, v, r] instead of `start`
    attitude: AttitudeMotion = field(default_factory=AttitudeMotion)  # prescribed roll and pitch
    dead_modules: tuple[int, ...] = ()  # indices (0..17, the YAML's order) of modules that give no reading

    def with_(self, **kw) -> Scenario:
        return replace(self, **kw)

    def vehicle(self) -> Vehicle:
        v = _load_vehicle(self.vehicle_path)
        if self.vehicle_overrides:
            v = replace(v, **self.vehicle_overrides)
        if self.sensor_overrides:
            v = replace(v, sensor=replace(v.sensor, **self.sensor_overrides))
        return v

    def initial_state(self) -> tuple[float, ...]:
        if self.initial_override is not None:
            return tuple(float(x) for x in self.initial_override)
        ref = self.trajectory(0.0)
        if self.start == "rest":
            nu = (0.0, 0.0, 0.0)
        elif self.start == "on_trajectory":
            nu = tuple(desired_body_velocity(ref)[0])
        else:
            raise ValueError(f"start must be 'rest' or 'on_trajectory', got '{self.start}'")
        return (*map(float, ref.eta), *map(float, nu))

    def dead_mask(self, n: int) -> np.ndarray:
        mask = np.zeros(n, bool)
        idx = list(self.dead_modules)
        if any(not (0 <= i < n) for i in idx):
            raise ValueError(f"dead_modules must be indices 0..{n - 1}, got {self.dead_modules}")
        mask[idx] = True
        return mask

    def sim_config(self) -> SimConfig:
        return SimConfig(
            control_period=self.control_period,
            substeps=self.substeps,
            seed=self.seed,
            initial_state=self.initial_state(),
            dynamics=DynamicsOptions(n_sections=self.n_sections),
            attitude=self.attitude,
            dead=self.dead_mask(self.vehicle().n_modules) if self.dead_modules else None,
        )


# What a batch's runs may differ in (the rest is one value for the whole batch).
PER_RUN = ("seed", "flow_params", "sensor_overrides", "initial_override", "dead_modules", "trajectory")


def batch_key(sc: Scenario) -> tuple:
    """The fields a batch shares: runs with equal keys can advance together."""
    return (
        sc.duration,
        sc.control_period,
        sc.substeps,
        sc.axial_fit,
        sc.start,
        sc.flow,
        repr(sc.controller),
        sc.trajectory.half_period,
        sc.trajectory.heading,
        sc.n_sections,
        sc.vehicle_path,
        repr(sorted(sc.vehicle_overrides.items())),
        sc.attitude,
    )


def steps(scenario: Scenario) -> int:
    return int(round(scenario.duration / scenario.control_period))
