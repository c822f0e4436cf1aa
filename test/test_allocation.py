"""Thruster allocation: never beyond the limits, exact on feasible wrenches, optimal otherwise."""

from collections import Counter

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from ll_control.core.allocation import ThrusterAllocator


@pytest.fixture(scope="module")
def alloc(vehicle):
    return ThrusterAllocator(vehicle.thruster_matrix(), *vehicle.thruster_limits())


def test_never_exceeds_the_limits(alloc, vehicle):
    lo, hi = vehicle.thruster_limits()
    rng = np.random.default_rng(0)
    for scale in (1.0, 10.0, 1000.0):
        for tau in rng.normal(0, scale, (300, 3)):
            u = alloc.solve(tau).thrust
            assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
            assert np.all(np.abs(u) <= 10.0 + 1e-12)


def test_meets_every_feasible_wrench_exactly(alloc, vehicle):
    lo, hi = vehicle.thruster_limits()
    B = vehicle.thruster_matrix()
    rng = np.random.default_rng(1)
    for _ in range(500):
        u_true = rng.uniform(lo, hi)  # any thrust vector within limits -> a feasible wrench
        tau = B @ u_true
        a = alloc.solve(tau)
        np.testing.assert_allclose(a.achieved, tau, atol=1e-6)
        assert not a.saturated


def test_optimal_against_scipy_on_infeasible_wrenches(alloc, vehicle):
    B = vehicle.thruster_matrix()
    lo, hi = vehicle.thruster_limits()
    lam = 1e-9
    A = np.vstack([B, np.sqrt(lam) * np.eye(5)])
    rng = np.random.default_rng(2)
    for tau in rng.normal(0, 25, (200, 3)):
        a = alloc.solve(tau)
        ref = lsq_linear(A, np.concatenate([tau, np.zeros(5)]), bounds=(lo, hi), method="bvls", tol=1e-14)
        cost = lambda u: np.sum((B @ u - tau) ** 2) + lam * np.sum(u**2)  # noqa: B023 (used at once)
        assert cost(a.thrust) <= cost(ref.x) + 1e-9


def test_least_effort_vrt_pairs_do_not_fight(alloc):
    a = alloc.solve(np.array([0.0, 6.0, 0.0]))
    np.testing.assert_allclose(a.thrust, [0.0, 3.0, 0.0, 3.0, 0.0], atol=1e-6)
    a = alloc.solve(np.array([2.0, 0.0, 1.5]))  # pure yaw: bow to port, stern to starboard
    np.testing.assert_allclose(a.thrust, [2.0, 2.5, 0.0, 0.0, 2.5], atol=1e-6)


def test_saturation_is_reported_and_bad_input_refused(alloc):
    a = alloc.solve(np.array([0.0, 35.0, 0.0]))
    assert a.saturated and a.achieved[1] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="finite"):
        alloc.solve(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="3 finite"):
        alloc.solve(np.zeros(4))


def test_warm_started_calls_equal_cold_ones(vehicle):
    """The warm start (last call's active set) is a shortcut only: a long sequence of wrenches,
    feasible and not, gives what a fresh allocator gives for each one alone."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    warm = ThrusterAllocator(B, lo, hi)
    rng = np.random.default_rng(7)
    taus = np.concatenate([rng.normal(0, 3, (100, 3)), rng.normal(0, 30, (100, 3))])
    rng.shuffle(taus)
    for tau in taus:
        cold = ThrusterAllocator(B, lo, hi).solve(tau)
        got = warm.solve(tau)
        np.testing.assert_allclose(got.thrust, cold.thrust, atol=1e-9)
        assert got.saturated == cold.saturated


def test_weighted_allocation_is_the_weighted_least_squares_optimum(vehicle):
    """Weights per wrench component: infeasible wrenches are traded off as scipy's weighted
    bounded least squares does; a weight of 100 on yaw meets yaw first."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    w = np.array([1.0, 1.0, 100.0])
    alloc = ThrusterAllocator(B, lo, hi, weights=w)
    lam = 1e-9
    A = np.vstack([w[:, None] * B, np.sqrt(lam) * np.eye(5)])
    rng = np.random.default_rng(8)
    for tau in rng.normal(0, 25, (100, 3)):
        a = alloc.solve(tau)
        ref = lsq_linear(A, np.concatenate([w * tau, np.zeros(5)]), bounds=(lo, hi), method="bvls", tol=1e-14)
        cost = lambda u: np.sum((w * (B @ u - tau)) ** 2) + lam * np.sum(u**2)  # noqa: B023
        assert cost(a.thrust) <= cost(ref.x) + 1e-9
        assert cost(a.thrust) >= cost(ref.x) - 1e-6 * (1 + cost(ref.x))
    tau = np.array([0.0, 30.0, 2.0])
    a, plain = alloc.solve(tau), ThrusterAllocator(B, lo, hi).solve(tau)
    assert a.saturated and abs(a.achieved[2] - 2.0) < 0.01 < abs(plain.achieved[2] - 2.0)


def test_bad_limits_and_weights_are_refused(vehicle):
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    for bad_lo, bad_hi in ((hi, lo), (lo[:4], hi), (lo, hi[:4]), (lo, lo)):
        with pytest.raises(ValueError, match="min < max"):
            ThrusterAllocator(B, bad_lo, bad_hi)
    for w in (np.array([1.0, 0.0, 1.0]), np.array([1.0, -1.0, 1.0]), np.ones(4)):
        with pytest.raises(ValueError, match="weights"):
            ThrusterAllocator(B, lo, hi, weights=w)


def test_optimal_where_a_saturated_thruster_couples_to_a_free_one(vehicle):
    """Sway and yaw beyond what one pair can give: one VRT at its upper limit while another one
    stays free (their columns couple through yaw); every wrench of a grid over that corner against
    scipy's bounded least squares, as cost and as thrust."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)
    lam = 1e-9
    A = np.vstack([B, np.sqrt(lam) * np.eye(5)])
    coupled = 0
    for Y in np.linspace(-24.0, 24.0, 13):
        for N in np.linspace(-5.0, 5.0, 11):
            tau = np.array([3.0, Y, N])
            a = alloc.solve(tau)
            ref = lsq_linear(A, np.concatenate([tau, np.zeros(5)]), bounds=(lo, hi), method="bvls", tol=1e-14)
            np.testing.assert_allclose(a.thrust, ref.x, atol=1e-6)
            vrt = ref.x[1:]
            coupled += bool((vrt > 10.0 - 1e-9).any() and ((vrt > 1e-6) & (vrt < 10.0 - 1e-6)).any())
    assert coupled >= 10  # the grid does reach that corner


def test_the_warm_start_is_used_and_a_wrong_one_is_caught(vehicle):
    """A wrench like the last one reuses its active set (no active-set iterations); a wrench whose
    active set differs is detected (bounds or KKT) and solved afresh (iterations > 0), to the
    thrust of a cold solve."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)

    def solve(tau):
        a = alloc.solve(np.array(tau))
        np.testing.assert_allclose(a.thrust, ThrusterAllocator(B, lo, hi).solve(np.array(tau)).thrust, atol=1e-9)
        return alloc.iterations

    assert solve([2.0, 15.0, 2.5]) > 0  # cold: active-set iterations
    for k in range(5):  # nearby wrenches, the same active set: no iterations
        assert solve([2.0, 15.0 + 0.1 * k, 2.5]) == 0
    assert solve([-2.0, -15.0, -2.5]) > 0  # other thrusters saturate: solved afresh
    assert solve([0.5, 1.0, 0.1]) > 0  # nothing saturated: the warm start's bounds fail


def test_wrong_sizes_are_refused_and_a_tiny_wrench_is_not_saturation(vehicle):
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    for bad_lo, bad_hi in ((np.append(lo, -1.0), hi), (lo, np.append(hi, 1.0))):
        with pytest.raises(ValueError, match="min < max"):
            ThrusterAllocator(B, bad_lo, bad_hi)
    with pytest.raises(ValueError, match="weights"):
        ThrusterAllocator(B, lo, hi, weights=np.ones(2))
    alloc = ThrusterAllocator(B, lo, hi)
    for n in (2, 4):
        with pytest.raises(ValueError, match="3 finite"):
            alloc.solve(np.zeros(n))
    for tau in (np.zeros(3), np.array([1e-4, -2e-4, 1e-5]), np.array([5.0, 8.0, 1.0])):
        a = alloc.solve(tau)
        assert not a.saturated and np.abs(a.achieved - tau).max() < 1e-6


def _cold_iterations(B, lo, hi) -> list[int]:
    """The iterations of 600 cold solves (a fresh allocator each): 300 feasible-sized wrenches,
    300 beyond the limits (seed 0)."""
    rng = np.random.default_rng(0)
    its = []
    for tau in np.concatenate([rng.normal(0, 3, (300, 3)), rng.normal(0, 25, (300, 3))]):
        a = ThrusterAllocator(B, lo, hi)
        a.solve(tau)
        its.append(a.iterations)
    return its


def _shuffled_wrenches() -> np.ndarray:
    """300 wrenches in a row for a warm allocator: 150 feasible-sized, 150 beyond the limits,
    shuffled (seed 31), so that the active set changes often."""
    rng = np.random.default_rng(31)
    taus = np.concatenate([rng.normal(0, 3, (150, 3)), rng.normal(0, 30, (150, 3))])
    rng.shuffle(taus)
    return taus


def test_the_active_set_method_takes_a_few_iterations(vehicle):
    """The docstring's claim, counted: from the clipped unconstrained minimiser, 600 cold solves
    (300 feasible-sized, 300 beyond the limits) take one to five iterations, 1097 in all (as
    measured when written; a start or a step rule made worse takes more); a warm start that holds
    takes none."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    its = _cold_iterations(B, lo, hi)
    assert 1 <= min(its) and max(its) <= 5 and sum(its) <= 1097, (min(its), max(its), sum(its))
    a = ThrusterAllocator(B, lo, hi)
    a.solve(np.array([2.0, 15.0, 2.5]))
    a.solve(np.array([2.0, 15.1, 2.5]))
    assert a.iterations == 0


def test_saturation_means_missing_the_wrench_by_more_than_rounding(vehicle):
    """Two VRTs give at most 20 N of sway. A wrench beyond that by less than 1e-6 (1 + |tau|)
    counts as met (rounding of a feasible one); by more, as saturated."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)
    tol = lambda Y: 1e-6 * (1.0 + Y)  # noqa: E731
    under = 20.0 + 0.97 * tol(20.0)
    over = 20.0 + 1.03 * tol(20.0)
    assert not alloc.solve(np.array([0.0, under, 0.0])).saturated
    assert alloc.solve(np.array([0.0, over, 0.0])).saturated


def test_a_batch_of_wrenches_is_solved_row_by_row_and_any_batch_size_follows_another(vehicle):
    """(N, 3) wrenches give (N, 5) thrusts, each the optimum of its row (scipy); the same allocator
    then takes a smaller batch and one wrench (its warm starts reset to the new size)."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)
    A = np.vstack([B, np.sqrt(1e-9) * np.eye(5)])
    rng = np.random.default_rng(12)
    for n in (6, 2, 5, 1):
        tau = rng.normal(0, [6, 12, 2], (n, 3))
        a = alloc.solve(tau)
        assert a.thrust.shape == (n, 5) and a.achieved.shape == (n, 3) and a.saturated.shape == (n,)
        for i in range(n):
            ref = lsq_linear(A, np.concatenate([tau[i], np.zeros(5)]), bounds=(lo, hi), method="bvls", tol=1e-14).x
            cost = lambda u: np.sum((B @ u - tau[i]) ** 2) + 1e-9 * np.sum(u**2)  # noqa: B023 (used at once)
            assert cost(a.thrust[i]) <= cost(ref) + 1e-9
            assert (a.thrust[i] >= lo - 1e-12).all() and (a.thrust[i] <= hi + 1e-12).all()
    one = alloc.solve(tau[0])
    assert one.thrust.shape == (5,) and isinstance(one.saturated, bool)
    with pytest.raises(ValueError, match="wrench must be 3 finite values"):
        alloc.solve(np.zeros((2, 2, 3)))  # one axis of vehicles at most


def test_the_applied_wrench_of_a_thrust_is_b_u_and_a_stack_of_wrong_shape_is_refused(vehicle):
    """applied_wrench (the report's tau_applied of a recorded command) is B u, the allocator's
    `achieved`, for any thrust; a request that is neither one wrench nor rows of them is refused."""
    from ll_control.core.allocation import applied_wrench

    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)
    rng = np.random.default_rng(21)
    for u in rng.uniform(lo, hi, (50, 5)):
        w = applied_wrench(B, u)
        assert w.shape == (3,)
        np.testing.assert_allclose(w, B @ u, rtol=0, atol=1e-12)
        a = alloc.solve(w)  # a feasible wrench: met, and its achieved wrench is applied_wrench of its thrust
        np.testing.assert_array_equal(a.achieved, applied_wrench(B, a.thrust))
    np.testing.assert_array_equal(applied_wrench(B, list(hi)), applied_wrench(B, np.asarray(hi)))
    for bad in (np.zeros((2, 3, 3)), np.zeros((2, 4))):
        with pytest.raises(ValueError, match="3 finite values"):
            alloc.solve(bad)


def test_a_refused_warm_start_is_the_cold_solve_bit_for_bit(vehicle):
    """When the last call's active set does not hold (its free minimiser leaves the box, or a
    bound's multiplier has the wrong sign), the solve starts again from the clipped unconstrained
    minimiser, as a fresh allocator does: the same iterations and the same thrust, bit for bit
    (not another path through the active sets that ends at the same optimum)."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    warm = ThrusterAllocator(B, lo, hi)
    taus = _shuffled_wrenches()
    refused = 0
    for tau in taus:
        got = warm.solve(tau)
        if warm.iterations == 0:
            continue  # the warm start held: its own path (test_warm_started_calls_equal_cold_ones)
        refused += 1
        cold = ThrusterAllocator(B, lo, hi)
        ref = cold.solve(tau)
        assert warm.iterations == cold.iterations, tau
        np.testing.assert_array_equal(got.thrust, ref.thrust)
    assert refused >= 100  # the shuffled sequence changes active sets often


def test_an_allocation_that_does_not_converge_is_an_error_not_bad_input(vehicle):
    """A solve that runs out of active-set iterations raises RuntimeError (it cannot happen with
    the default bound, 10 n + 10, for this strictly convex QP); a non-finite wrench is the caller's
    ValueError. The same saturating wrench with the default bound is solved."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    tau = np.array([0.0, 30.0, 4.0])  # beyond what the VRTs give: the cold path's iterations
    alloc = ThrusterAllocator(B, lo, hi)
    alloc.max_iter = 0
    with pytest.raises(RuntimeError, match="did not converge"):
        alloc.solve(tau)
    with pytest.raises(ValueError, match="finite"):
        alloc.solve(np.array([np.inf, 0.0, 0.0]))
    ok = ThrusterAllocator(B, lo, hi)
    assert ok.solve(tau).saturated and 1 <= ok.iterations <= ok.max_iter


def test_any_thruster_matrix_and_box_is_solved_to_the_bounded_least_squares_optimum():
    """The allocator solves the problem of any B and box, not only CephaloBot's, whose VRTs' lower
    bound of 0 and decoupled propeller leave out the terms of a thrust held at a non-zero lower
    bound and of a blocking thruster that comes first: random B (3 x 4..7), boxes across zero and
    off it, each wrench warm (a sequence) and cold against scipy's bounded least squares, every
    thrust within its box; and the iterations each took, pinned as measured (ANY_B_ITERATIONS: a
    path that still ends at the optimum changes them, such as a step towards the target skipped)."""
    rng = np.random.default_rng(41)
    lam = 1e-9
    its = {"cold": Counter(), "warm": Counter()}
    for _ in range(30):
        n = int(rng.integers(4, 8))
        B = rng.normal(0.0, 1.0, (3, n))
        lo = rng.uniform(-3.0, 1.0, n)
        hi = lo + rng.uniform(0.5, 4.0, n)
        warm = ThrusterAllocator(B, lo, hi)
        A = np.vstack([B, np.sqrt(lam) * np.eye(n)])
        cost = lambda u, tau: np.sum((B @ u - tau) ** 2) + lam * np.sum(u**2)  # noqa: E731, B023
        for tau in rng.normal(0.0, 4.0, (20, 3)):
            ref = lsq_linear(A, np.concatenate([tau, np.zeros(n)]), bounds=(lo, hi), method="bvls", tol=1e-14).x
            for key, a in (("warm", warm), ("cold", ThrusterAllocator(B, lo, hi))):
                u = a.solve(tau).thrust
                its[key][a.iterations] += 1
                assert (u >= lo).all() and (u <= hi).all(), (u, lo, hi)
                assert cost(u, tau) <= cost(ref, tau) + 1e-9
                assert cost(u, tau) >= cost(ref, tau) - 1e-6 * (1.0 + cost(ref, tau))
                np.testing.assert_allclose(u, ref, atol=1e-5)
    assert {k: dict(sorted(c.items())) for k, c in its.items()} == ANY_B_ITERATIONS


# 600 solves of random B and boxes (seed 41), cold and warm; measured 2026-12-23
ANY_B_ITERATIONS = {
    "cold": {0: 5, 1: 81, 2: 107, 3: 134, 4: 118, 5: 75, 6: 39, 7: 23, 8: 12, 9: 6},
    "warm": {0: 32, 1: 79, 2: 105, 3: 123, 4: 112, 5: 71, 6: 38, 7: 23, 8: 11, 9: 6},
}


def test_a_scalar_request_is_refused_and_a_shrinking_batch_reports_its_own_iterations(vehicle):
    """A request that is not one wrench or rows of them (a scalar) is a ValueError, as a wrong
    size is; a batch smaller than the last one gets warm starts and iteration counts of its own
    size."""
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    alloc = ThrusterAllocator(B, lo, hi)
    for bad in (np.float64(1.0), 3.0):
        with pytest.raises(ValueError, match="3 finite values"):
            alloc.solve(bad)
    rng = np.random.default_rng(5)
    alloc.solve(rng.normal(0, 20, (6, 3)))
    assert alloc.iterations.shape == (6,)
    small = rng.normal(0, 20, (2, 3))
    got = alloc.solve(small)
    assert alloc.iterations.shape == (2,) and got.thrust.shape == (2, 5)
    for i in range(2):
        np.testing.assert_array_equal(got.thrust[i], ThrusterAllocator(B, lo, hi).solve(small[i]).thrust)


# The active-set path, pinned: how many iterations each solve took when this was written. A step
# rule, a start or a bound's bookkeeping that changes (still ending at the optimum, which the tests
# above check) changes these counts; a change made on purpose updates them.
COLD_ITERATIONS = {1: 345, 2: 133, 3: 26, 4: 72, 5: 24}  # 600 cold solves, seed 0
WARM_ITERATIONS = {0: 25, 1: 151, 2: 55, 3: 13, 4: 39, 5: 17}  # 300 in a row, seed 31


def test_the_active_set_path_takes_the_iterations_it_took_when_written(vehicle):
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    cold = _cold_iterations(B, lo, hi)
    assert dict(sorted(Counter(cold).items())) == COLD_ITERATIONS
    warm = ThrusterAllocator(B, lo, hi)
    taus = _shuffled_wrenches()
    counts = []
    for tau in taus:
        warm.solve(tau)
        counts.append(warm.iterations)
    assert dict(sorted(Counter(counts).items())) == WARM_ITERATIONS
