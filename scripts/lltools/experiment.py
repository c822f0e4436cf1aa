"""The letter's experiment as one Python loop over the cores (no ROS): sim -> sensors -> fusion ->
controller -> allocation -> sim, in the same order and with the same arithmetic as the node graph."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from . import paths  # noqa: F401  (source paths for the cores)
from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import CONTROLLERS, ControllerSettings, desired_body_velocity, make_controller
from ll_control.core.trajectory import SineSway
from ll_fusion.core.fusion import LateralLineFusion
from ll_description.core.frames import through_message
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_sim.core.dynamics import DynamicsOptions
from ll_sim.core.flow import make_flow
from ll_sim.core.simulator import SimConfig, Simulator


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

    def with_(self, **kw) -> Scenario:
        return replace(self, **kw)

    def vehicle(self) -> Vehicle:
        v = load_vehicle(self.vehicle_path)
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

    def sim_config(self) -> SimConfig:
        return SimConfig(
            control_period=self.control_period,
            substeps=self.substeps,
            seed=self.seed,
            initial_state=self.initial_state(),
            dynamics=DynamicsOptions(n_sections=self.n_sections),
        )


RECORD_FIELDS = (
    "t",
    "eta",
    "nu",
    "eta_d",
    "nu_d",
    "true_wrench",
    "ll_wrench",
    "tau_request",
    "tau_applied",
    "thrust",
    "readings",
)


def steps(scenario: Scenario) -> int:
    return int(round(scenario.duration / scenario.control_period))


def run_offline(
    controller: str, scenario: Scenario | None = None, progress: Callable[[int, int], None] | None = None
) -> dict[str, np.ndarray]:
    """Run one controller; returns the time series (one row per control period, t = 0 .. duration)."""
    sc = scenario or Scenario()
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller '{controller}' (expected one of {', '.join(CONTROLLERS)})")
    vehicle = sc.vehicle()
    sim = Simulator(vehicle, make_flow(sc.flow, **sc.flow_params), sc.sim_config())
    fusion = LateralLineFusion(vehicle, sc.axial_fit)
    ctrl = make_controller(controller, vehicle, sc.control_period, sc.controller)
    alloc = ThrusterAllocator(vehicle.thruster_matrix(), *vehicle.thruster_limits())
    n = steps(sc)
    rec = {k: [] for k in RECORD_FIELDS}
    for k in range(n + 1):
        smp = sim.sample()
        t = smp.t
        eta = through_message(smp.state[:3])
        nu = smp.state[3:].copy()
        ll = fusion.estimate(smp.measurement.readings).wrench
        ll_planar = np.array([ll[0], ll[1], ll[5]])
        ref = sc.trajectory(t)
        out = ctrl.update(ref, eta, nu, ll_planar if ctrl.uses_lateral_line else None)
        a = alloc.solve(out.tau)
        for key, val in (
            ("t", t),
            ("eta", smp.state[:3]),
            ("nu", nu),
            ("eta_d", ref.eta),
            ("nu_d", desired_body_velocity(ref)[0]),
            ("true_wrench", smp.true_wrench),
            ("ll_wrench", ll),
            ("tau_request", out.tau),
            ("tau_applied", a.achieved),
            ("thrust", a.thrust),
            ("readings", smp.measurement.readings),
        ):
            rec[key].append(val)
        if k < n:
            sim.set_thrust(a.thrust)
            sim.step()
        if progress is not None and (k % max(1, n // 4) == 0 or k == n):
            progress(k, n)
    return {k: np.asarray(v) for k, v in rec.items()}


def position_metrics(rec: dict[str, np.ndarray]) -> dict[str, float]:
    """The letter's "mean position error" is undefined there: we report the mean and RMS of the
    planar error norm |eta_d - eta|_xy and the signed mean of the x error (DESIGN.md)."""
    e = rec["eta_d"][:, :2] - rec["eta"][:, :2]
    norm = np.hypot(e[:, 0], e[:, 1])
    return {
        "mean_error_m": float(norm.mean()),
        "rms_error_m": float(math.sqrt(np.mean(norm**2))),
        "signed_mean_x_error_m": float(e[:, 0].mean()),
        "max_error_m": float(norm.max()),
        "max_abs_thrust_N": float(np.abs(rec["thrust"]).max()),
        "saturated_fraction": float(np.mean(np.abs(rec["tau_request"] - rec["tau_applied"]).max(axis=1) > 1e-6)),
    }


def lateral_line_metrics(rec: dict[str, np.ndarray]) -> dict[str, float]:
    """Sway force of the lateral line against the truth (letter Fig. 5). The relative error is
    max|F_y - F_y_hat| / max|F_y| (the letter's 0.78 N and 5.2 % imply a peak |F_y| of 15 N)."""
    F = rec["true_wrench"][:, 1]
    Fh = rec["ll_wrench"][:, 1]
    err = F - Fh
    peak = float(np.abs(F).max())
    return {
        "max_abs_error_N": float(np.abs(err).max()),
        "rms_error_N": float(math.sqrt(np.mean(err**2))),
        "max_rel_error": float(np.abs(err).max() / peak) if peak > 0 else float("nan"),
        "peak_force_N": peak,
        "max_abs_yaw_error_Nm": float(np.abs(rec["true_wrench"][:, 5] - rec["ll_wrench"][:, 5]).max()),
    }
