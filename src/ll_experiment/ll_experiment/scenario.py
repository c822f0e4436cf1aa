"""One run of the letter's scenario (Sec. IV) for the offline loop and the graph runner: what a run
is made of (duration, flow, the sim's, the fusion's and the controller's settings, the vehicle and
its overrides), and which of its fields a batch of runs may differ in."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import lru_cache

import numpy as np

from ll_control.core.controllers import ControllerSettings, desired_body_velocity
from ll_control.core.trajectory import TRAJECTORY, SineSway
from ll_description.core import settings
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_fusion.core.fusion import FusionSettings
from ll_sim.core.flow import flow_parameters
from ll_sim.core.simulator import SimConfig


@lru_cache(maxsize=8)
def _load_vehicle(path: str | None) -> Vehicle:
    return load_vehicle(path)  # frozen: one parse serves every run of a study


# The settings groups of a run, each a core dataclass (its fields declared once, with default, unit
# and bounds: ll_description.core.settings), with the prefix of its keys among the node's parameters.
GROUPS = {"sim": "", "fusion": "", "controller": "", "trajectory": TRAJECTORY}
NODES = {"sim": "sim_node", "fusion": "fusion_node", "controller": "controller_node", "trajectory": "controller_node"}


@dataclass
class Scenario:
    """One run of the letter's scenario (Sec. IV); every default is the letter's or DESIGN.md's.

    What the nodes take as parameters sits in the core settings dataclasses (`sim`, `fusion`,
    `controller`, `trajectory`); `with_` sets any of their settings by its parameter name
    (`with_(substeps=2, K_s=30.0, trajectory_amplitude=0.5)`), so a setting added to a core
    dataclass is a key here too. The other fields are the offline loop's own."""

    duration: float = 60.0
    flow: str = "double_gyre"
    flow_params: dict = field(default_factory=dict)
    sim: SimConfig = field(default_factory=SimConfig)
    fusion: FusionSettings = field(default_factory=FusionSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    trajectory: SineSway = field(default_factory=SineSway)
    start: str = "rest"  # 'rest': at eta_d(0), at rest; 'on_trajectory': nu(0) = nu_d(0)
    vehicle_path: str | None = None
    sensor_overrides: dict = field(default_factory=dict)  # e.g. {"noise_std": 0.0}
    vehicle_overrides: dict = field(default_factory=dict)  # e.g. {"crossflow_drag_factor": 0.5}
    initial_override: tuple[float, ...] | None = None  # [x, y, psi, u, v, r] instead of `start`
    dead_modules: tuple[int, ...] = ()  # indices (0..17, the YAML's order) of modules that give no reading

    def __post_init__(self) -> None:
        if self.sim.control_period != self.controller.control_period:
            raise ValueError(
                f"control_period: the sim's {self.sim.control_period} s and the controller's "
                f"{self.controller.control_period} s differ (set it with with_(control_period=...))"
            )

    def with_(self, **kw) -> Scenario:
        """A copy with fields of the scenario, settings of its groups by parameter name, or a group's
        nested settings object by its field name (`attitude=AttitudeMotion(...)`) replaced."""
        own = {f.name for f in fields(self)}
        changes = {k: v for k, v in kw.items() if k in own}
        rest = {k: v for k, v in kw.items() if k not in own}
        if "initial_state" in rest:
            raise ValueError("initial_state follows from `start` and the trajectory: give start= or initial_override=")
        used: set[str] = set()
        for name, prefix in GROUPS.items():  # a key two groups share (control_period) goes to both
            obj = changes.get(name, getattr(self, name))
            nested = {k: v for k, v in rest.items() if not prefix and k in {f.name for f in fields(obj)}}
            mine = {k: v for k, v in rest.items() if k in settings.names(obj, prefix)}
            if nested or mine:
                changes[name] = settings.with_values(replace(obj, **nested), mine, prefix)
            used |= set(nested) | set(mine)
        if set(rest) - used:
            raise ValueError(f"unknown scenario key(s) {sorted(set(rest) - used)}")
        return replace(self, **changes)

    # the settings the loop, the batch key and the tools read most
    control_period = property(lambda self: self.sim.control_period)
    substeps = property(lambda self: self.sim.substeps)
    seed = property(lambda self: self.sim.seed)
    n_sections = property(lambda self: self.sim.dynamics.n_sections)
    attitude = property(lambda self: self.sim.attitude)
    axial_fit = property(lambda self: self.fusion.axial_fit)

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
        return replace(
            self.sim,
            initial_state=self.initial_state(),
            dead=self.dead_mask(self.vehicle().n_modules) if self.dead_modules else None,
        )


def run_configuration(sc: Scenario, controller: str) -> dict[str, dict]:
    """The node parameters of a scenario's settings, by node name: every setting of its groups (the
    sim's initial state as the scenario starts it), the flow, the duration and the control law."""
    out: dict[str, dict] = {"sim_node": {}, "fusion_node": {}, "controller_node": {"controller": controller}}
    out["sim_node"].update(flow=sc.flow, duration=float(sc.duration))
    flow = {
        name: (str if isinstance(default, str) else float)(sc.flow_params.get(name, default))
        for name, default, *_ in flow_parameters(sc.flow)
    }
    if flow:
        out["sim_node"][sc.flow] = flow
    for name, prefix in GROUPS.items():
        obj = sc.sim_config() if name == "sim" else getattr(sc, name)
        out[NODES[name]].update(settings.flatten(obj, prefix))
    return out


# What a batch's runs may differ in (the rest is one value for the whole batch).
PER_RUN = ("seed", "flow_params", "sensor_overrides", "initial_override", "dead_modules", "trajectory")
BATCHED_SETTINGS = ("seed", "initial_state", TRAJECTORY + "amplitude")  # the settings of PER_RUN


def batch_key(sc: Scenario) -> tuple:
    """The fields a batch shares: runs with equal keys can advance together. Every setting of the
    groups counts but those a batch gives each run (its seed, initial state, trajectory amplitude),
    so a setting added to a core dataclass separates batches by itself."""
    shared = {}
    for name, prefix in GROUPS.items():
        shared.update(settings.flatten(getattr(sc, name), prefix))
    for key in BATCHED_SETTINGS:
        del shared[key]
    return (
        sc.duration,
        sc.start,
        sc.flow,
        sc.vehicle_path,
        repr(sorted(sc.vehicle_overrides.items())),
        repr(sorted(shared.items())),
    )


def steps(scenario: Scenario) -> int:
    return int(round(scenario.duration / scenario.control_period))
