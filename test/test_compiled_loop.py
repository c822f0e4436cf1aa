"""The compiled offline loop (ll_experiment.compiled_loop) is the Python loop over the stages, bit
for bit: every series of every controller, with the valid set of modules changing during the run
(the kernel stops for each new W and resumes), with dead modules and with RK4 substeps. The node
graph equals the offline loop (test_graph), so it equals the compiled loop too."""

import math

import numpy as np
import pytest

from ll_control.core.controllers import CONTROLLERS
from ll_description.core import frames
from ll_experiment import compiled_loop
from ll_experiment.loop import RECORD_FIELDS, _record_shapes, _stages, run_batch, run_offline
from ll_experiment.metrics import position_metrics
from ll_experiment.scenario import Scenario
from ll_sim.core.simulator import AttitudeMotion
from ll_study.monte_carlo import draw, scenario

pytestmark = pytest.mark.core


def assert_equal_runs(a: dict, b: dict) -> None:
    assert set(a) == set(b) == set(RECORD_FIELDS)
    for k in RECORD_FIELDS:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.shape == y.shape, k
        assert np.array_equal(x, y, equal_nan=True), (k, float(np.nanmax(np.abs(x - y))))


def test_a_short_run_of_each_controller_is_the_python_loop_bit_for_bit():
    """0.2 s (20 periods) of every controller: the first comparison, fast (scripts/mutation runs
    the compiled loop as Python, 17 s for the 4 s runs below; -x stops a killed mutant here)."""
    sc = Scenario(duration=0.2)
    for controller in CONTROLLERS:
        assert_equal_runs(run_offline(controller, sc), run_offline(controller, sc, compiled=False))


def test_a_batchs_error_sums_are_each_runs_metrics_from_its_record():
    """run_batch's figures of a run (compiled_loop.error_sums over planar_error_norms) against the
    run's own record through the report's numpy (metrics.position_metrics) and the definitions
    written out: the sway force's RMS error, and the periods whose applied wrench misses the request
    by more than 1e-6 (1 + |request|_inf). Starts and gyres drawn, and the reference off odom's x
    axis (y_offset; at 0, eta_d's y is 0 and a norm of eta_d_y + eta_y would pass), so that x and y,
    and the errors' signs, differ."""
    bases = [Scenario(duration=1.0).with_(n_sections=8, trajectory_y_offset=y) for y in (0.3, -0.2, 0.0)]
    scs = [scenario(draw(11, i), base) for i, base in enumerate(bases)]
    scs[2] = scs[2].with_(sensor_overrides={"noise_std": 20.0})
    res = run_batch("rise_ll", scs, compiled=True)
    for i, sc in enumerate(scs):
        rec = run_offline("rise_ll", sc)
        m = position_metrics(rec)
        for k in ("mean_error_m", "rms_error_m", "max_error_m"):
            assert res[k][i] == pytest.approx(m[k], rel=1e-12, abs=0.0), (i, k)
        ll = rec["true_wrench"][:, 1] - rec["ll_wrench"][:, 1]
        assert res["ll_rms_error_N"][i] == pytest.approx(math.sqrt(np.mean(ll**2)), rel=1e-12, abs=0.0)
        miss = np.abs(rec["tau_applied"] - rec["tau_request"]).max(axis=1)
        sat = miss > 1e-6 * (1.0 + np.abs(rec["tau_request"]).max(axis=1))
        assert res["saturated_fraction"][i] == np.mean(sat)
    assert len(set(res["rms_error_m"])) == 3 and min(res["ll_rms_error_N"]) > 0.0


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_the_compiled_loop_is_the_python_loop_bit_for_bit(controller):
    sc = Scenario(duration=4.0)
    assert compiled_loop.applies(*_stages(controller, [sc], True)[:2])
    assert_equal_runs(run_offline(controller, sc), run_offline(controller, sc, compiled=False))


def test_a_valid_set_that_changes_mid_run_resumes_the_kernel_with_its_own_W():
    """A full scale just below the largest readings: the top modules saturate now and then, so the
    run sees several valid sets (each a stop for a new W) and the same numbers as the Python loop."""
    sc = Scenario(duration=6.0).with_(sensor_overrides={"full_scale": 1450.0}, dead_modules=(4,))
    fast, slow = run_offline("rise_ll", sc), run_offline("rise_ll", sc, compiled=False)
    saturated = np.abs(fast["readings"]) >= 1450.0
    sets = {row.tobytes() for row in saturated}
    assert len(sets) >= 3, len(sets)
    assert np.isnan(fast["readings"][:, 4]).all()
    assert_equal_runs(fast, slow)


def test_substeps_and_another_flow_and_seed():
    sc = Scenario(duration=2.0, flow="karman_street").with_(substeps=3, seed=7)
    assert_equal_runs(run_offline("pd_ll", sc), run_offline("pd_ll", sc, compiled=False))


def test_progress_is_reported_at_the_same_samples():
    sc = Scenario(duration=1.0)
    calls = {True: [], False: []}
    for compiled in calls:
        run_offline("pd", sc, progress=lambda k, n, c=compiled: calls[c].append((k, n)), compiled=compiled)
    assert calls[True] == calls[False] == [(0, 100), (25, 100), (50, 100), (75, 100), (100, 100)]


def test_a_rolling_vehicle_or_a_flow_evaluated_in_python_runs_the_python_loop():
    rolling = Scenario(duration=1.0).with_(attitude=AttitudeMotion(roll_amplitude=0.1, roll_frequency=0.5))
    sim, trajectory = _stages("pd", [rolling], True)[:2]
    assert not compiled_loop.applies(sim, trajectory)
    with pytest.raises(ValueError, match="level vehicle"):
        compiled_loop.run_compiled(*_stages("pd", [rolling], True)[:1], None, None, None, trajectory, 1, {})
    assert_equal_runs(run_offline("pd", rolling), run_offline("pd", rolling, compiled=False))


def test_a_state_that_left_the_finite_numbers_is_refused_naming_the_sample():
    """As the Python loop's sensor model refuses a non-finite true pressure (ValueError), the kernel
    stops at that sample and says which."""
    sim, trajectory, fusion, ctrl, alloc, n = _stages("pd", [Scenario(duration=1.0)], True)
    sim.state = np.full(6, np.nan)
    rec = {k: np.empty((n + 1, *shape)) for k, shape in _record_shapes(sim).items()}
    with pytest.raises(ValueError, match=r"sample 0 .*non-finite"):
        compiled_loop.run_compiled(sim, fusion, ctrl, alloc, trajectory, n, rec)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_single_run_whose_modules_cannot_observe_the_sway_mode_is_refused(compiled):
    """Only the study's batch (unobservable_ok) flies such a vehicle on a zero wrench; a single run
    stops with the fusion's InsufficientModules, compiled or not."""
    from ll_fusion.core.fusion import InsufficientModules

    sc = Scenario(duration=1.0).with_(dead_modules=tuple(range(2, 18)))  # two modules of one ring left
    with pytest.raises(InsufficientModules):
        run_offline("rise_ll", sc, compiled=compiled)


def test_the_attitude_round_trip_is_one_function_for_a_node_the_compiled_loop_and_a_batch():
    """A pose through a quaternion and back (odom, imu/data) in Python floats as the nodes do it, in
    the compiled loop and for a batch, bit for bit, on any CPU: numpy's arctan2 and arcsin on a CPU
    with AVX-512 differ from the C library's (which numba calls) in the last bit for about 1
    argument in 15, which made a batch differ from its compiled runs and a node's heading from the
    compiled loop's."""
    yaw = np.random.default_rng(17).uniform(-math.pi, math.pi, 3000)
    for roll, pitch in ((0.0, 0.0), (0.17, -0.09)):
        batch = compiled_loop.attitudes_through_message(roll, pitch, yaw)
        assert batch.shape == (3000, 3)
        for i, psi in enumerate(yaw):
            q = compiled_loop._rpy_to_quaternion(roll, pitch, psi)
            compiled = (*compiled_loop._quaternion_to_roll_pitch(*q), compiled_loop._quaternion_to_yaw(*q))
            assert frames.through_attitude_message(roll, pitch, float(psi)) == compiled == tuple(batch[i])
        assert np.abs(batch[:, 2] - yaw).max() < 1e-15 and np.abs(batch[:, :2] - [roll, pitch]).max() < 1e-15
