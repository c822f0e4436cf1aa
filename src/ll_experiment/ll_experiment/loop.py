"""The letter's experiment as one Python loop over the cores (no ROS): sim -> sensors -> fusion ->
controller -> allocation -> sim, in the same order and with the same arithmetic as the node graph.

One loop (_loop) for one run (run_offline: every series recorded, the shapes the nodes use) and for a
batch of runs that advance together (run_batch: the Monte Carlo of scripts/study, each run's error
figures accumulated as it goes)."""

from __future__ import annotations

from dataclasses import replace
from typing import Callable, NamedTuple

import numpy as np

from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import CONTROLLERS, desired_body_velocity, make_controller
from ll_description.core.frames import through_attitude_message
from ll_fusion.core.fusion import InsufficientModules, LateralLineFusion
from ll_sensors.core.sensor_model import STATUS_OK
from ll_sim.core.flow import make_flow
from ll_sim.core.simulator import Simulator

from .compiled_loop import applies, attitudes_through_message, error_sums, planar_error_norms, run_compiled
from .scenario import PER_RUN, Scenario, batch_key, steps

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


def _stages(controller: str, scenarios: list[Scenario], single: bool, fusion: LateralLineFusion | None = None):
    """The stages of the runs: (sim, trajectory, fusion, law, allocator, periods).
    single: one run with the nodes' shapes ((6,) state); else a batch, every array with a leading
    axis of len(scenarios). fusion: the scenarios' own, if the caller has one (its cache of W)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller '{controller}' (expected one of {', '.join(CONTROLLERS)})")
    sc = scenarios[0]
    if single and len(scenarios) != 1:
        raise ValueError("a single run takes one scenario")
    if len(scenarios) > 1 and any(batch_key(o) != batch_key(sc) for o in scenarios[1:]):
        raise ValueError(f"a batch's runs may differ only in {', '.join(PER_RUN)}")
    vehicle = sc.vehicle()
    n_mod = vehicle.n_modules
    flows = [make_flow(o.flow, **o.flow_params) for o in scenarios]
    for f, o in zip(flows, scenarios):
        if hasattr(f, "check_span"):  # a gridded flow: its times must cover the run
            f.check_span(0.0, o.duration)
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
    fusion = fusion or LateralLineFusion(vehicle, sc.axial_fit)
    ctrl = make_controller(controller, vehicle, sc.control_period, sc.controller)
    alloc = ThrusterAllocator(vehicle.thruster_matrix(), *vehicle.thruster_limits())
    return sim, trajectory, fusion, ctrl, alloc, steps(sc)


def _loop(controller: str, scenarios: list[Scenario], single: bool, study: bool = False, stages=None):
    """Build the stages for the runs (or take `stages`, _stages' for them) and yield one Step per
    control period (single: one run with the nodes' shapes; else a batch). study: the fusion
    computes the wrench alone, and a run whose modules cannot observe the sway mode gets a zero wrench."""
    sim, trajectory, fusion, ctrl, alloc, n = stages or _stages(controller, scenarios, single)
    for k in range(n + 1):
        smp = sim.sample()
        # What the nodes read: yaw from odom's quaternion, roll and pitch from imu/data's.
        if single:
            roll, pitch, yaw = through_attitude_message(*smp.attitude, float(smp.state[2]))
        else:
            roll, pitch, yaw = attitudes_through_message(*map(float, smp.attitude), smp.state[:, 2].copy()).T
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
    controller: str,
    scenario: Scenario | None = None,
    progress: Callable[[int, int], None] | None = None,
    compiled: bool = True,
) -> dict[str, np.ndarray]:
    """Run one controller; returns the time series (one row per control period, t = 0 .. duration).
    compiled: through the compiled loop where it applies (compiled_loop.applies; the same numbers
    bit for bit), else (or False) the Python loop over the stages."""
    sc = scenario or Scenario()
    stages = _stages(controller, [sc], single=True)
    sim, trajectory, fusion, ctrl, alloc, n = stages
    if compiled and applies(sim, trajectory):
        rec = {k: np.empty((n + 1, *shape)) for k, shape in _record_shapes(sim).items()}
        run_compiled(sim, fusion, ctrl, alloc, trajectory, n, rec, progress)
        return rec
    rec = {k: [] for k in RECORD_FIELDS}
    for st in _loop(controller, [sc], single=True, stages=stages):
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


def _record_shapes(sim) -> dict[str, tuple[int, ...]]:
    """Each series' row shape, in RECORD_FIELDS' order."""
    v = sim.vehicle
    return dict(zip(RECORD_FIELDS, [(), (3,), (3,), (3,), (3,), (6,), (6,), (3,), (3,), (sim.B.shape[1],),
                                    (v.n_modules,), (2,)]))  # fmt: skip


def run_batch(
    controller: str,
    scenarios: list[Scenario],
    progress: Callable[[int, int], None] | None = None,
    keep: tuple[int, ...] = (),
    compiled: bool = True,
) -> dict:
    """Run one controller on a batch of scenarios together; returns per run (arrays of len(scenarios))
    the figures of position_metrics (mean, RMS and max of the planar error norm) and, for the
    lateral line, the RMS of the sway-force error. A run whose valid modules cannot observe the sway
    mode gets no lateral-line wrench (zero, `ll_available` False), as a vehicle that lost it.
    keep: runs whose pose series ("eta", one row per period) is returned too, as {index: array}.
    compiled: where the compiled loop applies (compiled_loop.applies), each run is the compiled loop's
    single run, one after the other (run_offline's numbers; faster than advancing them together);
    else (or False) the runs advance together through the batched stages."""
    N = len(scenarios)
    fusion = LateralLineFusion(scenarios[0].vehicle(), scenarios[0].axial_fit)  # one for all: a batch shares both
    available = np.array([lateral_line_available(o, fusion) for o in scenarios])
    runs = _compiled_runs(controller, scenarios, fusion) if compiled else None
    if runs is not None:
        (s1, s2, mx, ll2, sat), count, kept = _compiled_sums(runs, N, keep, progress)
    else:
        (s1, s2, mx, ll2, sat), count, kept = _batched_sums(controller, scenarios, keep, progress)
    return {
        "mean_error_m": s1 / count,
        "rms_error_m": np.sqrt(s2 / count),
        "max_error_m": mx,
        "ll_rms_error_N": np.where(available, np.sqrt(ll2 / count), np.nan),
        "saturated_fraction": sat / count,  # of the periods in which the thrusters could not meet the request
        "ll_available": available,
        **({"eta": kept} if keep else {}),
    }


def _compiled_sums(runs, N: int, keep: tuple[int, ...], progress):
    """run_batch's sums (error_sums per run), periods and kept pose series, from the compiled runs."""
    sums = np.zeros((5, N))
    kept: dict[int, np.ndarray] = {}
    count = 0
    for i, (n, rec, saturated) in enumerate(runs):
        sums[:, i] = error_sums(rec["eta"], rec["eta_d"], rec["true_wrench"], rec["ll_wrench"], saturated)
        count = n + 1
        if i in keep:
            kept[i] = rec["eta"].copy()
        if progress is not None:
            progress(((i + 1) * n) // N, n)
    return sums, count, kept


def _batched_sums(controller: str, scenarios: list[Scenario], keep: tuple[int, ...], progress):
    """The same sums, the runs advancing together through the batched stages."""
    N = len(scenarios)
    s1, s2, mx, ll2, sat = np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N), np.zeros(N)
    rows: dict[int, list] = {i: [] for i in keep}
    count = 0
    for st in _loop(controller, scenarios, single=False, study=True):
        smp, ll = st.smp, st.ll
        norm = planar_error_norms(st.ref.eta, smp.state)
        s1 += norm
        s2 += norm * norm
        np.maximum(mx, norm, out=mx)
        ll2 += (smp.true_wrench[:, 1] - ll[:, 1]) ** 2
        sat += st.a.saturated
        for i, r in rows.items():
            r.append(smp.state[i, :3].copy())
        count += 1
        if progress is not None:
            progress(st.k, st.n)
    return (s1, s2, mx, ll2, sat), count, {i: np.array(r) for i, r in rows.items()}


def _compiled_runs(controller: str, scenarios: list[Scenario], fusion: LateralLineFusion):
    """Each scenario through the compiled loop, one after the other, as (periods, series, saturated)
    (the series' arrays are reused: read them before the next); None where it does not apply."""
    stages = _stages(controller, scenarios[:1], single=True, fusion=fusion)
    if not applies(stages[0], stages[1]):
        return None

    def runs():
        rec, saturated = None, None
        for i, sc in enumerate(scenarios):
            sim, trajectory, _, ctrl, alloc, n = stages if i == 0 else _stages(controller, [sc], True, fusion)
            if rec is None:
                rec = {k: np.empty((n + 1, *shape)) for k, shape in _record_shapes(sim).items()}
                saturated = np.empty(n + 1, np.bool_)
            run_compiled(sim, fusion, ctrl, alloc, trajectory, n, rec, unobservable_ok=True, saturated=saturated)
            yield n, rec, saturated

    return runs()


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
