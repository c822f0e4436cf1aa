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
from ll_description.core.frames import through_attitude_message
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_sim.core.dynamics import DynamicsOptions
from ll_sim.core.flow import make_flow
from ll_sim.core.simulator import AttitudeMotion, SimConfig, Simulator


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
            attitude=self.attitude,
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
    "attitude",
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
        # What the nodes read: yaw from odom's quaternion, roll and pitch from imu/data's.
        roll, pitch, yaw = through_attitude_message(*smp.attitude, float(smp.state[2]))
        eta = np.array([float(smp.state[0]), float(smp.state[1]), yaw])
        nu = smp.state[3:].copy()
        m = smp.measurement
        ll = fusion.estimate(m.readings, variance=m.variance, attitude=(roll, pitch)).wrench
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
            ("attitude", smp.attitude),
        ):
            rec[key].append(val)
        if k < n:
            sim.set_thrust(a.thrust)
            sim.step()
        if progress is not None and (k % max(1, n // 4) == 0 or k == n):
            progress(k, n)
    return {k: np.asarray(v) for k, v in rec.items()}


def position_metrics(rec: dict[str, np.ndarray]) -> dict[str, float | int | None]:
    """The letter's "mean position error" is undefined there: we report the mean and RMS of the
    planar error norm |eta_d - eta|_xy and the signed mean of the x error (DESIGN.md). Over the
    samples that have both a pose and a reference (a partial recording: `coverage` says how many);
    a figure with no sample to stand on is None, with the `reason`."""
    e = rec["eta_d"][:, :2] - rec["eta"][:, :2]
    norm = np.hypot(e[:, 0], e[:, 1])
    ok = np.isfinite(norm)
    n, used = int(norm.size), int(ok.sum())
    out: dict = {"samples": used, "coverage": used / n if n else 0.0}
    keys = ("mean_error_m", "rms_error_m", "signed_mean_x_error_m", "max_error_m")
    if used == 0:
        out.update({k: None for k in keys}, reason="no sample has both a pose and a reference")
    else:
        nm, ex = norm[ok], e[ok, 0]
        out.update(
            mean_error_m=float(nm.mean()),
            rms_error_m=float(math.sqrt(np.mean(nm**2))),
            signed_mean_x_error_m=float(ex.mean()),
            max_error_m=float(nm.max()),
        )
    th = rec["thrust"]
    with_thrust = np.isfinite(th).all(axis=1)
    out["max_abs_thrust_N"] = float(np.abs(th[with_thrust]).max()) if with_thrust.any() else None
    d = np.abs(rec["tau_request"] - rec["tau_applied"])
    with_both = np.isfinite(d).all(axis=1)
    out["saturated_fraction"] = float(np.mean(d[with_both].max(axis=1) > 1e-6)) if with_both.any() else None
    return out


def lateral_line_metrics(rec: dict[str, np.ndarray]) -> dict[str, float | int | None]:
    """Sway force of the lateral line against the truth (letter Fig. 5). The relative error is
    max|F_y - F_y_hat| / max|F_y| (the letter's 0.78 N and 5.2 % imply a peak |F_y| of 15 N).
    Over the samples that have both (a baseline run's bag, a partial recording: `coverage`)."""
    F, Fh = rec["true_wrench"][:, 1], rec["ll_wrench"][:, 1]
    ok = np.isfinite(F) & np.isfinite(Fh)
    n, used = int(F.size), int(ok.sum())
    out: dict = {"samples": used, "coverage": used / n if n else 0.0}
    if used == 0:
        return {
            **out,
            "max_abs_error_N": None,
            "rms_error_N": None,
            "max_rel_error": None,
            "peak_force_N": None,
            "max_abs_yaw_error_Nm": None,
            "reason": "no sample has both the true and the measured wrench",
        }
    err = F[ok] - Fh[ok]
    peak = float(np.abs(F[ok]).max())
    out.update(
        max_abs_error_N=float(np.abs(err).max()),
        rms_error_N=float(math.sqrt(np.mean(err**2))),
        max_rel_error=float(np.abs(err).max() / peak) if peak > 0 else None,
        peak_force_N=peak,
        max_abs_yaw_error_Nm=float(np.abs(rec["true_wrench"][ok, 5] - rec["ll_wrench"][ok, 5]).max()),
    )
    if peak == 0:
        out["reason"] = "the true sway force is zero throughout: no relative error"
    return out
