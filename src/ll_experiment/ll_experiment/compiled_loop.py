"""One run of the offline loop as one compiled function (numba): sim -> sensors -> fusion ->
controller -> allocation -> sim, the stages of loop._loop in the same order and through the same
kernels (each stage's own: the sim's sample and RK4 step, the sensor model, the fusion's check and
fit, the law, the allocator), with no Python between them. The few formulas the Python loop and
the nodes keep outside those kernels (the attitude's round trip through a quaternion message, the
reference trajectory) are the same functions compiled here (frames, trajectory.sine_sway), so the
run is loop._loop's, and the node graph's, bit for bit (test_compiled_loop, test_graph_offline).

Where it applies (`applies`: a flow that runs inside the kernels, a level vehicle, a sine-sway
reference that starts at t = 0), run_offline uses it; elsewhere the Python loop runs.

The kernel is resumable: it returns at the first sample whose set of valid modules has no fusion
matrix W in its table yet; Python builds W (the fusion's own cache, LateralLineFusion._row) and the
kernel resumes at that sample, whose arithmetic it repeats to the same bits (its noise is row k of
the run's noise, drawn up front from the sensor model's stream)."""

from __future__ import annotations

from typing import Callable

import numba
import numpy as np

from ll_control.core import trajectory as _trajectory
from ll_control.core.allocation import ThrusterAllocator, _achieved_rows, _solve_rows_work, solve_work_size
from ll_control.core.controllers import RiseController, _desired_rows, _law_rows_work
from ll_description.core import frames, kernels  # noqa: F401 (the kernels' cache: before any compiled function)
from ll_fusion.core.fusion import _HEAD_ATTITUDE, LateralLineFusion, _check_rows, _fuse_rows_work
from ll_sensors.core.sensor_model import STATUS_OK, _measure_rows
from ll_sim.core.dynamics import EXTERNAL, _rk4_work, rk4_work_size
from ll_sim.core.simulator import Simulator, _held_wrench_work, _sample_work, sample_work_size

_rpy_to_quaternion = numba.njit(cache=True, inline="always")(frames.rpy_to_quaternion)
_quaternion_to_roll_pitch = numba.njit(cache=True, inline="always")(frames.quaternion_to_roll_pitch)
_quaternion_to_yaw = numba.njit(cache=True, inline="always")(frames.quaternion_to_yaw)
_sine_sway = numba.njit(cache=True, inline="always")(_trajectory.sine_sway)


@numba.njit(cache=True)
def attitudes_through_message(roll, pitch, yaw):
    """frames.through_attitude_message of each vehicle of a batch (one roll and pitch, a yaw each):
    rows (roll, pitch, yaw), by the functions this loop compiles, so a batch's vehicle is the single
    run's bit for bit on any CPU (numpy's arctan2 on an array is not the C library's everywhere)."""
    out = np.empty((yaw.shape[0], 3))
    for i in range(yaw.shape[0]):
        qx, qy, qz, qw = _rpy_to_quaternion(roll, pitch, yaw[i])
        out[i, 0], out[i, 1] = _quaternion_to_roll_pitch(qx, qy, qz, qw)
        out[i, 2] = _quaternion_to_yaw(qx, qy, qz, qw)
    return out


@numba.njit(cache=True)
def planar_error_norms(eta_d, eta):
    """|eta_d - eta| in the plane, per row: a run's series (error_sums) or a batch's period (loop's
    batched sums), one hypot for both."""
    out = np.empty(eta.shape[0])
    for i in range(eta.shape[0]):
        out[i] = np.hypot(eta_d[i, 0] - eta[i, 0], eta_d[i, 1] - eta[i, 1])
    return out


DONE, NEED_W, BAD_READINGS, BAD_PRESSURE, BAD_ALLOCATION = 0, 1, 2, 3, 4
_TABLE = 64  # fusion matrices the kernel's table holds (a run rarely sees more than a few valid sets)


@numba.njit(cache=True)
def _find_row(masks, n_rows, mask):
    for j in range(n_rows):
        same = True
        for i in range(mask.size):
            if masks[j, i] != mask[i]:
                same = False
                break
        if same:
            return j
    return -1


@numba.njit(cache=True, inline="always")
def _put(dst, src):
    """dst[:] = src for 1-d arrays, as a loop (a slice assignment may allocate: not without the NRT)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@numba.njit(cache=True)
def _run(k0, k_end, n, sim, sensors, fusion, table, law, alloc, rec, need):
    """Samples k0 .. k_end - 1 of a run of n periods (n + 1 samples). Returns (code, k): DONE at
    k_end, or the code of what stopped it at sample k (NEED_W: the valid set, written into need,
    has no W in the table; the others: bad input a stage refused). Allocates the scratch arrays of
    _steps, which runs the samples."""
    xi_s, n_g, xi, variance, head_errors, theta, Ba = sim[6], sim[8], sim[17], sensors[7], fusion[3], law[3], alloc[7]
    m, n_u = variance.shape[1], Ba.shape[1]
    rhs, hyd, nu_dot, tau_hyd = np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3))
    diff, readings, status = np.empty((1, m)), np.empty((1, m)), np.empty((1, m), np.uint8)
    mask, pc, vc, used = np.empty((1, m), np.bool_), np.empty((1, m)), np.empty((1, m)), np.empty(1, np.int64)
    att, ll, no_cov, no_mv = np.zeros((1, 2)), np.empty((1, 6)), np.empty((0, 6, 6)), np.empty((0, 6))
    eta, nu, ed, edd, eddd = np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 3))
    nu_d, nu_d_dot, tl, tau_req, e, s = (np.empty((1, 3)), np.empty((1, 3)), np.zeros((1, 3)), np.empty((1, 3)),
                                         np.empty((1, 3)), np.empty((1, 3)))  # fmt: skip
    u, its, achieved, saturated = np.empty((1, n_u)), np.zeros(1, np.int64), np.empty((1, 3)), np.empty(1, np.bool_)
    out = np.empty((1, 6))
    work = (
        (rhs, hyd, nu_dot, tau_hyd, diff, readings, status, mask, pc, vc, used, att, ll, no_cov, no_mv),
        (eta, nu, ed, edd, eddd, nu_d, nu_d_dot, tl, tau_req, e, s, u, its, achieved, saturated, out),
        (np.empty(sample_work_size(xi_s.shape[0], xi_s.shape[0] - n_g)), np.empty(rk4_work_size(xi.shape[0])),
         np.empty(m), np.empty((head_errors.shape[0], 6)), np.empty((3, theta.shape[1])), np.empty(3),
         np.empty(solve_work_size(n_u)), np.empty(n_u, np.int64), np.empty(n_u)),
    )  # fmt: skip
    return _steps(k0, k_end, n, sim, sensors, fusion, table, law, alloc, rec, need, work)


# Without the runtime's reference counts (docs/decisions.md, "Kernels without reference counts"):
# no allocation here or in the stages' _work kernels it calls; every array is _run's or the caller's.
@numba.njit(cache=True, _nrt=False)
def _steps(k0, k_end, n, sim, sensors, fusion, table, law, alloc, rec, need, work):
    """_run's samples, with its scratch arrays (work)."""
    (
        period_ns,
        substeps,
        S,
        tau,
        FP,
        ext,
        xi_s,
        w,
        n_g,
        kind,
        C,
        M_inv,
        M_A,
        station,
        azimuth,
        static,
        H,
        xi,
        lower,
        upper,
        B,
    ) = sim
    bias, std, Z, q, fs, dead, any_dead, variance = sensors
    rel, rho_g, level, head_errors = fusion
    masks, Ws, Ds, has_Ds, seens, unseens, n_rows = table
    rise, law_kind, K, theta, integral, uses_ll, a, w_ref, y_offset, heading = law
    Hq, WB, wq, a_lower, a_upper, active, max_iter, Ba = alloc
    r_t, r_eta, r_nu, r_eta_d, r_nu_d, r_true, r_ll, r_tau, r_applied, r_thrust, r_readings, r_att, r_sat = rec
    (rhs, hyd, nu_dot, tau_hyd, diff, readings, status, mask, pc, vc, used, att, ll, no_cov, no_mv) = work[0]
    (eta, nu, ed, edd, eddd, nu_d, nu_d_dot, tl, tau_req, e, s, u, its, achieved, saturated, out) = work[1]
    sample_work, rk4_work, x_fuse, e_fuse, Y_law, edot_law, solve_work, solve_idx, u_held = work[2]
    m = variance.shape[1]
    for k in range(k0, k_end):
        t = (k * period_ns) * 1e-9  # the sim's integer-nanosecond clock
        # The sim's sample (Simulator.sample) and the modules' readings (sensors.measure).
        _sample_work(t, S, tau, xi_s, w, n_g, kind, FP, ext, C, M_inv, M_A, station, azimuth, static, H,
                     rhs, hyd, nu_dot, tau_hyd, diff, sample_work)  # fmt: skip
        if not _measure_rows(diff, bias, std, Z[k : k + 1], q, fs, dead, any_dead, readings, status):
            return BAD_PRESSURE, k
        # What the nodes read: yaw from odom's quaternion, roll and pitch from imu/data's (level here).
        qx, qy, qz, qw = _rpy_to_quaternion(0.0, 0.0, S[0, 2])
        roll, pitch = _quaternion_to_roll_pitch(qx, qy, qz, qw)
        eta[0, 0], eta[0, 1], eta[0, 2] = S[0, 0], S[0, 1], _quaternion_to_yaw(qx, qy, qz, qw)
        for j in range(3):
            nu[0, j] = S[0, 3 + j]
        # The fusion (LateralLineFusion.estimate): valid modules, their W, the head for the attitude.
        for i in range(m):
            mask[0, i] = status[0, i] == STATUS_OK
        att[0, 0], att[0, 1] = roll, pitch
        if _check_rows(readings, mask, variance, att, True, pc, vc, used) != 0:
            return BAD_READINGS, k
        row = _find_row(masks, n_rows[0], mask[0])
        if row < 0:
            _put(need, mask[0])
            return NEED_W, k
        _fuse_rows_work(pc, vc, level, att, _HEAD_ATTITUDE, rel, rho_g, Ws[row : row + 1], Ds[row : row + 1],
                        has_Ds[row : row + 1], seens[row : row + 1], unseens[row : row + 1], head_errors,
                        ll, no_cov, no_mv, x_fuse, e_fuse)  # fmt: skip
        # The reference and the law (Reference, ControlOutput), the allocation.
        (ed[0, 0], ed[0, 1], ed[0, 2]), (edd[0, 0], edd[0, 1], edd[0, 2]), (eddd[0, 0], eddd[0, 1], eddd[0, 2]) = (
            _sine_sway(a, w_ref, y_offset, heading, t)
        )
        if uses_ll:
            tl[0, 0], tl[0, 1], tl[0, 2] = ll[0, 0], ll[0, 1], ll[0, 5]
        _law_rows_work(rise, law_kind, ed, edd, eddd, eta, nu, tl, K, theta, integral, tau_req, e, s, Y_law, edot_law)
        if _solve_rows_work(Hq, WB, wq, tau_req, a_lower, a_upper, active, max_iter, u, its, solve_work,
                            solve_idx) != 1:  # fmt: skip
            return BAD_ALLOCATION, k
        _achieved_rows(Ba, u, tau_req, achieved, saturated)
        _desired_rows(ed, edd, eddd, nu_d, nu_d_dot)
        # The record (run_offline's series).
        r_t[k] = t
        _put(r_eta[k], S[0, :3])
        _put(r_nu[k], nu[0])
        _put(r_eta_d[k], ed[0])
        _put(r_nu_d[k], nu_d[0])
        r_true[k, 0], r_true[k, 1], r_true[k, 5] = tau_hyd[0, 0], tau_hyd[0, 1], tau_hyd[0, 2]
        r_true[k, 2], r_true[k, 3], r_true[k, 4] = 0.0, 0.0, 0.0
        _put(r_ll[k], ll[0])
        _put(r_tau[k], tau_req[0])
        _put(r_applied[k], achieved[0])
        _put(r_thrust[k], u[0])
        _put(r_readings[k], readings[0])
        r_att[k, 0], r_att[k, 1] = 0.0, 0.0
        r_sat[k] = saturated[0]
        if k < n:  # the thrust held over the next period (Simulator.set_thrust, step)
            _held_wrench_work(u, lower, upper, B, tau, u_held)
            _rk4_work(t, S, tau, (period_ns * 1e-9) / substeps, substeps, xi, w, kind, FP, C, M_inv, rhs, out, rk4_work)
            _put(S[0], out[0])
    return DONE, k_end


def applies(sim: Simulator, trajectory) -> bool:
    """Whether the compiled loop runs this scenario: a flow that runs inside the kernels, a level
    vehicle (no prescribed roll or pitch), a sine-sway reference from t = 0, one vehicle."""
    return (
        sim.batch is None
        and sim.dynamics._kind != EXTERNAL
        and sim.config.attitude.level
        and isinstance(trajectory, _trajectory.SineSway)
    )


class _Table:
    """The kernel's table of fusion matrices per valid set (rows of LateralLineFusion._row)."""

    def __init__(self, n: int) -> None:
        self.masks = np.zeros((_TABLE, n), np.bool_)
        self.W, self.D = np.zeros((_TABLE, 6, n)), np.zeros((_TABLE, 6, n))
        self.has_D = np.zeros(_TABLE, np.bool_)
        self.seen, self.unseen = np.zeros((_TABLE, 6, 6), np.bool_), np.zeros((_TABLE, 6, 6))
        self.count = np.zeros(1, np.int64)

    def add(self, mask: np.ndarray, row: dict) -> None:
        j = int(self.count[0])
        if j == _TABLE:
            raise RuntimeError(f"compiled loop: more than {_TABLE} sets of valid modules in one run")
        self.masks[j] = mask
        self.W[j], self.D[j], self.has_D[j] = row["W"][0], row["D"][0], row["has_D"][0]
        self.seen[j], self.unseen[j] = row["seen"][0], row["unseen_diag"][0]
        self.count[0] = j + 1

    def args(self) -> tuple:
        return self.masks, self.W, self.D, self.has_D, self.seen, self.unseen, self.count


def run_compiled(
    sim: Simulator,
    fusion: LateralLineFusion,
    ctrl,
    alloc: ThrusterAllocator,
    trajectory: _trajectory.SineSway,
    n: int,
    rec: dict[str, np.ndarray],
    progress: Callable[[int, int], None] | None = None,
    unobservable_ok: bool = False,
    saturated: np.ndarray | None = None,
) -> None:
    """Run n periods of the stages, built as loop._loop builds them (applies(sim, trajectory)),
    into rec (run_offline's series, n + 1 rows each, preallocated). unobservable_ok: a valid set that
    cannot observe the sway mode gives a zero wrench (the study's batch), instead of the fusion's
    InsufficientModules. saturated (n + 1,) bool: where the allocation could not meet the request."""
    if not applies(sim, trajectory):
        raise ValueError("the compiled loop runs a level vehicle in a compiled flow on a sine-sway reference")
    dyn, sen, veh = sim.dynamics, sim.sensors, sim.vehicle
    S, params = dyn._rows(sim.state)
    S = S.copy()
    sim_args = (
        int(sim.period_ns), int(sim.config.substeps), S, np.array(sim._tau).reshape(1, 3), params, sim._no_ext,
        sim._xi_sample, dyn.w, int(dyn.xi.size), int(dyn._kind), dyn._C, dyn.M_inv, dyn.M_A, sim._port_station,
        sim._port_azimuth, np.atleast_2d(sim._p_static), sim._H, dyn.xi, sim.lower, sim.upper, sim.B,
    )  # fmt: skip
    variance = np.ascontiguousarray(sen._variance[:1])
    sensor_args = (sen._bias, sen._std, sen.standard_noise_rows(n + 1), sen._q1, sen._fs1, sen._dead,
                   sen._any_dead, variance)  # fmt: skip
    fusion_args = (fusion._rel, float(fusion._rho_g), fusion._level, fusion._head_errors)
    table = _Table(veh.n_modules)
    rise = isinstance(ctrl, RiseController)
    theta = np.array(ctrl.theta, dtype=float).reshape(1, -1) if rise else np.zeros((1, 1))
    integral = np.array(ctrl.integral, dtype=float).reshape(1, 3) if rise else np.zeros((1, 1))
    law_args = (
        rise, int(ctrl.regressor) if rise else 0, ctrl._K, theta, integral, bool(ctrl.uses_lateral_line),
        float(trajectory.amplitude), float(np.pi / trajectory.half_period), float(trajectory.y_offset),
        float(trajectory.heading),
    )  # fmt: skip
    alloc_args = (alloc.H, alloc.WB, alloc.w, alloc.lower, alloc.upper, alloc._active[:1].copy(), int(alloc.max_iter),
                  np.ascontiguousarray(alloc.B))  # fmt: skip
    names = ("t", "eta", "nu", "eta_d", "nu_d", "true_wrench", "ll_wrench", "tau_request", "tau_applied", "thrust",
             "readings", "attitude")  # fmt: skip
    sat = np.empty(n + 1, np.bool_) if saturated is None else saturated
    rec_args = (*(rec[k] for k in names), sat)
    need = np.zeros(veh.n_modules, np.bool_)
    quarter = max(1, n // 4)
    marks = sorted({k for k in range(0, n + 1, quarter)} | {n})  # run_offline's progress calls
    k = 0
    for mark in marks:
        while k <= mark:
            code, k = _run(k, mark + 1, n, sim_args, sensor_args, fusion_args, table.args(), law_args, alloc_args,
                           rec_args, need)  # fmt: skip
            if code == NEED_W:
                valid = need.copy()
                table.add(valid, fusion._row(valid, np.where(valid, variance[0], 0.0), unobservable_ok))
            elif code != DONE:
                raise _refused(code, k, rec)
        if progress is not None:
            progress(mark, n)


@numba.njit(cache=True)
def error_sums(eta, eta_d, true_wrench, ll_wrench, saturated):
    """A run's sums of loop.run_batch, period by period in its order: the planar error norm's sum,
    sum of squares and maximum, the sway-force error's sum of squares, the saturated periods."""
    s1 = s2 = mx = ll2 = 0.0
    sat = 0
    norms = planar_error_norms(eta_d, eta)
    for k in range(eta.shape[0]):
        norm = norms[k]
        s1 += norm
        s2 += norm * norm
        mx = max(mx, norm)
        ll2 += (true_wrench[k, 1] - ll_wrench[k, 1]) ** 2
        sat += saturated[k]
    return s1, s2, mx, ll2, sat


def _refused(code: int, k: int, rec: dict) -> Exception:
    what = {
        BAD_READINGS: "the fusion refused the sample (a non-finite reading or variance of a valid module)",
        BAD_PRESSURE: "true differential pressure: non-finite value (the run diverged)",
        BAD_ALLOCATION: "allocation: the wrench request is not finite, or the allocation did not converge",
    }[code]
    return ValueError(f"sample {k} (t = {k} periods): {what}")
