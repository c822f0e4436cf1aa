"""The letter's experiment as one Python loop over the cores (no ROS): sim -> sensors -> fusion ->
controller -> allocation -> sim, in the same order and with the same arithmetic as the node graph.

One loop (_loop) for one run (run_offline: every series recorded, the shapes the nodes use) and for a
batch of runs that advance together (run_batch: the Monte Carlo of scripts/study, each run's error
figures accumulated as it goes)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Callable, NamedTuple

import numpy as np

from . import paths  # noqa: F401  (source paths for the cores)
from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import CONTROLLERS, ControllerSettings, desired_body_velocity, make_controller
from ll_control.core.trajectory import SineSway
from ll_fusion.core.fusion import InsufficientModules, LateralLineFusion
from ll_description.core.frames import through_attitude_message
from ll_description.core.vehicle import Vehicle, load_vehicle
from ll_sim.core.dynamics import DynamicsOptions
from ll_sim.core.flow import make_flow
from ll_sim.core.simulator import AttitudeMotion, SimConfig, Simulator
from ll_sensors.core.sensor_model import STATUS_OK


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


class Step(NamedTuple):
    """One control period of _loop: the sample, what the law read, and what each stage gave."""

    k: int
    n: int
    smp: object  # simulator.Sample
    eta: np.ndarray
    nu: np.ndarray
    ll: np.ndarray
    ref: object  # trajectory.Reference
    out: object  # controllers.ControlOutput
    a: object  # allocation.Allocation


def _loop(controller: str, scenarios: list[Scenario], single: bool, study: bool = False):
    """Build sim, fusion, law and allocator for the runs and yield one Step per control period.
    single: one run with the nodes' shapes ((6,) state);
    else a batch, every array with a leading axis of len(scenarios). study: the fusion computes the
    wrench alone, and a run whose modules cannot observe the sway mode gets a zero wrench."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller '{controller}' (expected one of {', '.join(CONTROLLERS)})")
    sc = scenarios[0]
    if single and len(scenarios) != 1:
        raise ValueError("a single run takes one scenario")
    if any(batch_key(o) != batch_key(sc) for o in scenarios):
        raise ValueError(f"a batch's runs may differ only in {', '.join(PER_RUN)}")
    vehicle = sc.vehicle()
    n_mod = vehicle.n_modules
    flows = [make_flow(o.flow, **o.flow_params) for o in scenarios]
    if single:
        sim = Simulator(vehicle, flows[0], sc.sim_config())
        trajectory = sc.trajectory
    else:
        cfg = replace(
            sc.sim_config(),
            seed=tuple(o.seed for o in scenarios),
            initial_state=np.array([o.initial_state() for o in scenarios]),
            sensors=tuple(o.vehicle().sensor for o in scenarios),
            dead=np.array([o.dead_mask(n_mod) for o in scenarios]),
        )
        sim = Simulator(vehicle, flows, cfg)
        trajectory = replace(sc.trajectory, amplitude=np.array([o.trajectory.amplitude for o in scenarios]))
    fusion = LateralLineFusion(vehicle, sc.axial_fit)
    ctrl = make_controller(controller, vehicle, sc.control_period, sc.controller)
    alloc = ThrusterAllocator(vehicle.thruster_matrix(), *vehicle.thruster_limits())
    n = steps(sc)
    for k in range(n + 1):
        smp = sim.sample()
        # What the nodes read: yaw from odom's quaternion, roll and pitch from imu/data's.
        roll, pitch, yaw = through_attitude_message(*smp.attitude, smp.state[..., 2])
        eta = np.concatenate([smp.state[..., :2], np.asarray(yaw)[..., None]], -1)
        nu = smp.state[..., 3:].copy()
        m = smp.measurement
        valid = m.status == STATUS_OK  # saturated or dead modules are left out, as by the fusion node
        att = (roll, pitch) if single else np.broadcast_to(np.stack([roll, pitch], -1), (len(scenarios), 2))
        ll = fusion.estimate(
            m.readings, valid=valid, variance=m.variance, attitude=att, unobservable_ok=study, covariance=not study
        ).wrench
        ll_planar = ll[..., [0, 1, 5]]
        ref = trajectory(smp.t)
        out = ctrl.update(ref, eta, nu, ll_planar if ctrl.uses_lateral_line else None)
        a = alloc.solve(out.tau)
        yield Step(k, n, smp, eta, nu, ll, ref, out, a)
        if k < n:
            sim.set_thrust(a.thrust)
            sim.step()


def run_offline(
    controller: str, scenario: Scenario | None = None, progress: Callable[[int, int], None] | None = None
) -> dict[str, np.ndarray]:
    """Run one controller; returns the time series (one row per control period, t = 0 .. duration)."""
    sc = scenario or Scenario()
    rec = {k: [] for k in RECORD_FIELDS}
    for st in _loop(controller, [sc], single=True):
        smp = st.smp
        for key, val in (
            ("t", smp.t),
            ("eta", smp.state[:3]),
            ("nu", st.nu),
            ("eta_d", st.ref.eta),
            ("nu_d", desired_body_velocity(st.ref)[0]),
            ("true_wrench", smp.true_wrench),
            ("ll_wrench", st.ll),
            ("tau_request", st.out.tau),
            ("tau_applied", st.a.achieved),
            ("thrust", st.a.thrust),
            ("readings", smp.measurement.readings),
            ("attitude", smp.attitude),
        ):
            rec[key].append(val)
        if progress is not None and (st.k % max(1, st.n // 4) == 0 or st.k == st.n):
            progress(st.k, st.n)
    return {k: np.asarray(v) for k, v in rec.items()}


def run_batch(
    controller: str,
    scenarios: list[Scenario],
    progress: Callable[[int, int], None] | None = None,
    keep: tuple[int, ...] = (),
) -> dict:
    """Run one controller on a batch of scenarios together; returns per run (arrays of len(scenarios))
    the figures of position_metrics (mean, RMS and max of the planar error norm) and, for the
    lateral line, the RMS of the sway-force error. A run whose valid modules cannot observe the sway
    mode gets no lateral-line wrench (zero, `ll_available` False), as a vehicle that lost it.
    keep: runs whose pose series ("eta", one row per period) is returned too, as {index: array}."""
    N = len(scenarios)
    kept: dict[int, list] = {i: [] for i in keep}
    s1, s2, mx, ll2, sat = np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N)
    fusion = LateralLineFusion(scenarios[0].vehicle(), scenarios[0].axial_fit)  # one for all: a batch shares both
    available = np.array([lateral_line_available(o, fusion) for o in scenarios])
    count = 0
    for st in _loop(controller, scenarios, single=False, study=True):
        smp, ll = st.smp, st.ll
        e = st.ref.eta[:, :2] - smp.state[:, :2]
        norm = np.hypot(e[:, 0], e[:, 1])
        s1 += norm
        s2 += norm * norm
        np.maximum(mx, norm, out=mx)
        ll2 += (smp.true_wrench[:, 1] - ll[:, 1]) ** 2
        sat += st.a.saturated
        for i, rows in kept.items():
            rows.append(smp.state[i, :3].copy())
        count += 1
        if progress is not None:
            progress(st.k, st.n)
    return {
        "mean_error_m": s1 / count,
        "rms_error_m": np.sqrt(s2 / count),
        "max_error_m": mx,
        "ll_rms_error_N": np.where(available, np.sqrt(ll2 / count), np.nan),
        "saturated_fraction": sat / count,  # of the periods in which the thrusters could not meet the request
        "ll_available": available,
        **({"eta": {i: np.array(rows) for i, rows in kept.items()}} if keep else {}),
    }


def lateral_line_available(sc: Scenario, fusion: LateralLineFusion | None = None) -> bool:
    """Whether the modules left alive still observe the sway mode along the hull (`fusion`: the
    scenario's, to reuse its cache of weights across the runs of a batch)."""
    if not sc.dead_modules:
        return True
    vehicle = sc.vehicle()
    fusion = fusion or LateralLineFusion(vehicle, sc.axial_fit)
    try:
        fusion.weights(valid=~sc.dead_mask(vehicle.n_modules))
    except InsufficientModules:
        return False
    return True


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
