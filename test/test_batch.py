"""The batched core (issue 10): one implementation over N vehicles. A run gives the same numbers
alone or anywhere in any batch (its noise and bias from its own seed only); each stage's batch
equals its one-vehicle calls row by row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import CONTROLLERS, make_controller
from ll_control.core.trajectory import SineSway
from ll_experiment.loop import run_batch, run_offline
from ll_experiment.metrics import position_metrics
from ll_experiment.scenario import Scenario
from ll_fusion.core.fusion import InsufficientModules, LateralLineFusion
from ll_sensors.core.sensor_model import STATUS_INVALID, DifferentialPressureSensors
from ll_sim.core.flow import DoubleGyre, KarmanStreet, UniformFlow, stack_flows
from ll_study.monte_carlo import RANGES, draw, scenario

pytestmark = pytest.mark.core


@pytest.mark.parametrize("compiled", [False, True], ids=["batched stages", "compiled runs"])
def test_a_draw_in_a_batch_of_1000_equals_its_single_run(compiled):
    """Issue 10: a draw's result in a batch of 1000 equals its single run to 1e-12 m (2 s of the
    letter's scenario, every 10 ms; three positions in the batch, one of them with dead modules),
    the runs advancing together through the batched stages or one by one through the compiled loop."""
    draws = [draw(7, i) for i in range(1000)]
    scs = [scenario(d, Scenario(duration=2.0)) for d in draws]
    scs[999] = scenario(draws[999], Scenario(duration=2.0), dead_modules=6)
    keep = (0, 417, 999)
    res = run_batch("rise_ll", scs, keep=keep, compiled=compiled)
    for i in keep:
        single = run_offline("rise_ll", scs[i])
        assert res["eta"][i].shape == single["eta"].shape == (201, 3)
        assert np.abs(res["eta"][i] - single["eta"]).max() <= 1e-12
        assert res["rms_error_m"][i] == pytest.approx(position_metrics(single)["rms_error_m"], abs=1e-12)
    # the draws differ (a test that compared a run with itself would pass on a broken batch)
    assert np.abs(res["eta"][0] - res["eta"][417]).max() > 1e-3


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_a_run_is_the_same_in_any_position_and_any_batch(controller):
    draws = [draw(3, i) for i in range(6)]
    scs = [scenario(d, Scenario(duration=1.0)) for d in draws]
    a = run_batch(controller, scs, keep=(1,), compiled=False)
    b = run_batch(controller, scs[::-1] + scs[:2], keep=(4,), compiled=False)  # draw 1 now at position 4 of 8
    assert np.abs(a["eta"][1] - b["eta"][4]).max() <= 1e-12
    np.testing.assert_allclose(a["rms_error_m"], b["rms_error_m"][:6][::-1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_the_compiled_runs_of_a_batch_are_its_batched_stages_bit_for_bit(controller):
    """run_batch's compiled path (each run through the compiled loop) gives every figure of the
    batched stages to the bit: the error sums, the saturated periods, the kept poses, a run whose
    modules cannot observe the sway mode (a zero wrench, ll_available False) and one that can."""
    base = Scenario(duration=3.0).with_(n_sections=8)
    scs = [scenario(draw(2026, i), base) for i in range(4)]
    scs[1] = scenario(draw(2026, 3), base, dead_modules=12)  # draw 3's first 12 dead: unobservable
    scs[2] = scenario(draw(2026, 2), base, dead_modules=12)  # observable still
    scs[3] = scenario(draw(2026, 5), base).with_(sensor_overrides={"noise_std": 20.0})
    a = run_batch(controller, scs, keep=(0, 1, 3), compiled=True)
    b = run_batch(controller, scs, keep=(0, 1, 3), compiled=False)
    assert list(a["ll_available"]) == list(b["ll_available"]) == [True, False, True, True]
    assert a.keys() == b.keys()
    for k in a:
        if k == "eta":
            assert a[k].keys() == b[k].keys() == {0, 1, 3}
            for i in a[k]:
                assert a[k][i].shape == (301, 3)
                np.testing.assert_array_equal(a[k][i], b[k][i])
        else:
            np.testing.assert_array_equal(a[k], b[k])
    assert np.isnan(a["ll_rms_error_N"][1]) and np.isfinite(a["ll_rms_error_N"][[0, 2, 3]]).all()
    assert len(set(a["rms_error_m"])) == 4  # four different runs


def test_draws_depend_on_their_index_only_and_stay_in_their_ranges():
    assert draw(5, 3) == draw(5, 3)
    assert draw(5, 3) != draw(5, 4) and draw(5, 3) != draw(6, 3)
    ds = [draw(11, i) for i in range(300)]
    for k, (lo, hi, _) in RANGES.items():
        x = np.array([d[k] for d in ds])
        assert lo <= x.min() and x.max() <= hi
        assert x.max() - x.min() > 0.8 * (hi - lo)  # the whole range is drawn from
    assert sorted(ds[0]["dead_order"]) == list(range(18))


def test_a_draws_scenario_starts_at_its_offset_at_rest_in_its_gyre():
    d = draw(1, 0)
    sc = scenario(d)
    eta0 = SineSway()(0.0).eta
    assert sc.initial_state() == pytest.approx((eta0[0] + d["dx"], eta0[1] + d["dy"], eta0[2] + d["dpsi"], 0, 0, 0))
    assert sc.flow_params == {k: d[k] for k in ("A", "epsilon", "omega", "phase")} and sc.seed == d["sensor_seed"]
    assert scenario(d, dead_modules=4).dead_modules == tuple(sorted(d["dead_order"][:4]))
    assert scenario(d, control_period=20.0).control_period == 0.02
    assert scenario(d, flow_amplitude=0.0).flow_params["A"] == 0.0
    with pytest.raises(ValueError, match="unknown sweep"):
        scenario(d, warp=1.0)


def test_a_batchs_sensors_read_as_each_vehicle_alone_bit_for_bit(vehicle):
    spec = vehicle.sensor
    seeds = [4, 9, 4000]
    dead = np.zeros((3, 18), bool)
    dead[2, [0, 5]] = True
    batch = DifferentialPressureSensors([spec] * 3, 18, seeds, dead=dead, block=7)
    alone = [DifferentialPressureSensors(spec, 18, s, block=256) for s in seeds]
    rng = np.random.default_rng(0)
    for _ in range(20):  # across several of the batch's 7-sample blocks
        true = rng.normal(0, 300, (3, 18))
        mb = batch.measure(true)
        for i, sensors in enumerate(alone):
            mi = sensors.measure(true[i])
            ok = ~dead[i]
            np.testing.assert_array_equal(mb.readings[i, ok], mi.readings[ok])
        assert np.isnan(mb.readings[2, [0, 5]]).all() and (mb.status[2, [0, 5]] == STATUS_INVALID).all()
    # the noise is noise: two seeds never read alike
    assert not np.array_equal(mb.readings[0], mb.readings[1])


def test_a_block_of_noise_is_the_sequence_of_single_draws(vehicle):
    """The noise drawn a block at a time is the normal(0, sigma) sequence drawn sample by sample."""
    spec = vehicle.sensor
    s = DifferentialPressureSensors(spec, 18, 21, block=50)
    _, noise_rng = (np.random.default_rng(x) for x in np.random.SeedSequence(21).spawn(2))
    zero = np.zeros(18)
    for _ in range(120):
        expect = s.bias + noise_rng.normal(0.0, spec.noise_std, 18)
        q = spec.resolution
        expect = np.clip(np.round(expect / q) * q, -spec.full_scale, spec.full_scale)
        np.testing.assert_array_equal(s.measure(zero).readings, expect)


def test_stacked_flows_are_each_flow_column_by_column():
    """Points of a batch are (P, N): vehicle i's stations are column i, its flow parameters entry i."""
    flows = [DoubleGyre(0.1, 0.3, 1.0, 0.0), DoubleGyre(0.05, 0.2, 0.7, 1.3), DoubleGyre(0.3, 0.45, 1.5, 6.0)]
    st = stack_flows(flows)
    rng = np.random.default_rng(1)
    x, y, xd, yd = rng.normal(0, 1, (4, 11, 3))
    for t in (0.0, 2.7):
        got = st.along(x, y, xd, yd, t)
        for i, f in enumerate(flows):
            for g, e in zip(got, f.along(x[:, i], y[:, i], xd[:, i], yd[:, i], t)):
                np.testing.assert_allclose(g[:, i], e, rtol=1e-14, atol=1e-15)
    assert stack_flows([flows[0], flows[0]]) is flows[0]
    u = stack_flows([UniformFlow(0.1, 0.0), UniformFlow(-0.2, 0.3)])
    np.testing.assert_array_equal(u.along(x[:, :2], y[:, :2], xd[:, :2], yd[:, :2], 0.0)[0], [[0.1, -0.2]] * 11)
    with pytest.raises(ValueError, match="batchable"):
        stack_flows([KarmanStreet(), KarmanStreet(U=0.2)])
    with pytest.raises(ValueError, match="batchable"):
        stack_flows([flows[0], UniformFlow()])


def test_a_phase_shifts_the_gyres_oscillation_in_time():
    g0, g1 = DoubleGyre(phase=0.0), DoubleGyre(phase=0.7)
    x, y = np.linspace(0.1, 1.9, 7), np.linspace(0.05, 0.95, 7)
    np.testing.assert_allclose(g1.sample(x, y, 0.0).u, g0.sample(x, y, 0.7).u, rtol=1e-13, atol=1e-16)
    assert np.abs(g1.sample(x, y, 0.0).u - g0.sample(x, y, 0.0).u).max() > 1e-3


@pytest.mark.parametrize("hydrodynamics", [True, False])
def test_the_batched_dynamics_is_each_vehicle_alone(vehicle, hydrodynamics):
    """Eq. 6 for N vehicles, each in its own gyre, at its own state and thrust: the derivative,
    the hydrodynamic wrench, the section flow and one RK4 step of each row equal the one-vehicle
    calls (math floats there, numpy arrays here: equal to rounding)."""
    from ll_sim.core.dynamics import DynamicsOptions, VehicleDynamics

    flows = [DoubleGyre(0.1, 0.3, 1.0, 0.0), DoubleGyre(0.05, 0.2, 0.7, 1.3), DoubleGyre(0.3, 0.45, 1.5, 6.0)]
    opts = DynamicsOptions(n_sections=8, hydrodynamics=hydrodynamics)
    batch = VehicleDynamics(vehicle, stack_flows(flows), opts)
    alone = [VehicleDynamics(vehicle, f, opts) for f in flows]
    rng = np.random.default_rng(7)
    state = np.column_stack([rng.uniform(0.2, 1.8, 3), rng.uniform(0.1, 0.9, 3), rng.uniform(-3, 3, 3)])
    state = np.column_stack([state, rng.normal(0, 0.3, (3, 3))])
    tau = rng.normal(0, 5, (3, 3))
    xi = np.array([-0.3, 0.0, 0.25])
    for t in (0.0, 3.7):
        d = batch.derivative(t, state, tau)
        V, dWy = batch.section_flow(t, state, xi)
        step = batch.rk4_step(t, state, tau, 0.01)
        for i, dyn in enumerate(alone):
            di = dyn.derivative(t, state[i], tau[i])
            for got, want in zip(d, di):
                np.testing.assert_allclose(got[i], want, rtol=1e-12, atol=1e-13)
            Vi, dWyi = dyn.section_flow(t, state[i], xi)
            np.testing.assert_allclose(V[:, i], Vi, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(dWy[:, i], dWyi, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(step[i], dyn.rk4_step(t, state[i], tau[i], 0.01), rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(batch.kinetic_energy(state)[i], dyn.kinetic_energy(state[i]), rtol=1e-14)
            # the forces with the flow at extra stations (the simulator's ports), from one flow call
            (rhs, hyd), (Vx, dWx) = batch.state_forces(t, state, xi)
            (rhs_i, hyd_i), (Vx_i, dWx_i) = dyn.state_forces(t, state[i], xi)
            assert Vx.shape == dWx.shape == (3, 3) and Vx_i.shape == dWx_i.shape == (3,)
            np.testing.assert_allclose(rhs[i], rhs_i, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(hyd[i], hyd_i, rtol=1e-12, atol=1e-13)
            # (in vacuum no water acts: zero at the ports, as in the vacuum of the letter's claim)
            want_V, want_dW = (Vi, dWyi) if hydrodynamics else (0.0 * Vi, 0.0 * dWyi)
            np.testing.assert_allclose(Vx[:, i], want_V, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(dWx[:, i], want_dW, rtol=1e-12, atol=1e-14)
    assert step.shape == (3, 6) and d.tau_hyd.shape == (3, 3)


def test_the_batched_fusion_is_each_vehicle_alone(vehicle):
    rng = np.random.default_rng(2)
    f_b, f_1 = LateralLineFusion(vehicle), LateralLineFusion(vehicle)
    N = 5
    p = f_1.hydrostatic + rng.normal(0, 40, (N, 18))
    valid = np.ones((N, 18), bool)
    valid[1, [2, 7]] = False
    valid[3, :6] = False
    var = rng.uniform(1, 9, (N, 18))
    att = rng.normal(0, 0.1, (N, 2))
    for attitude in (att, None):
        rb = f_b.estimate(np.where(valid, p, np.nan), valid=valid, variance=var, attitude=attitude)
        for i in range(N):
            r1 = f_1.estimate(
                np.where(valid[i], p[i], np.nan),
                valid=valid[i],
                variance=var[i],
                attitude=None if attitude is None else tuple(att[i]),
            )
            np.testing.assert_allclose(rb.wrench[i], r1.wrench, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(rb.covariance[i], r1.covariance, rtol=1e-12, atol=1e-12)
            assert rb.n_valid[i] == r1.n_valid and rb.degree[i] == r1.degree
    # a vehicle whose modules change is rebuilt; the others keep their W
    valid[0, 4] = False
    rb = f_b.estimate(np.where(valid, p, np.nan), valid=valid, variance=var, attitude=att)
    r1 = f_1.estimate(np.where(valid[0], p[0], np.nan), valid=valid[0], variance=var[0], attitude=tuple(att[0]))
    np.testing.assert_allclose(rb.wrench[0], r1.wrench, rtol=1e-12, atol=1e-12)


def test_the_batched_fusion_follows_each_vehicles_changes_call_after_call(vehicle):
    """The batch keeps each vehicle's W between calls and rebuilds a row only when its valid set or
    variances change: variances up in one row and down in another, noise-free modules (variance 0)
    of which one then dies (only the valid set changes), and a batch of another size and back.
    After every call each row equals a fresh one-vehicle fusion."""
    rng = np.random.default_rng(5)
    f_b = LateralLineFusion(vehicle)
    p = f_b.hydrostatic + rng.normal(0, 40, (3, 18))
    var = np.full((3, 18), 4.0)
    valid = np.ones((3, 18), bool)

    def check(p, valid, var):
        rb = f_b.estimate(np.where(valid, p, np.nan), valid=valid, variance=var)
        for i in range(len(p)):
            r1 = LateralLineFusion(vehicle).estimate(np.where(valid[i], p[i], np.nan), valid=valid[i], variance=var[i])
            np.testing.assert_allclose(rb.wrench[i], r1.wrench, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(rb.covariance[i], r1.covariance, rtol=1e-12, atol=1e-12)

    check(p, valid, var)
    var[0, 3], var[2, 5] = 9.0, 1.0  # up in one row, down in another
    check(p, valid, var)
    var[0, 3] = 4.0  # and back down
    check(p, valid, var)
    var[1] = 0.0  # noise-free modules: an unweighted fit
    check(p, valid, var)
    valid[1, 7] = False  # one dies; its variance stays 0: only the valid set changed
    check(p, valid, var)
    valid[1, 7] = True  # and comes back
    check(p, valid, var)
    check(p[:2], valid[:2], var[:2])  # a smaller batch
    check(p, valid, var)  # and the first size again


def test_one_vehicle_without_covariance_is_the_wrench_of_the_full_estimate(vehicle):
    f = LateralLineFusion(vehicle)
    p = f.hydrostatic + np.random.default_rng(6).normal(0, 40, 18)
    full, bare = f.estimate(p), f.estimate(p, covariance=False)
    np.testing.assert_array_equal(bare.wrench, full.wrench)
    assert bare.wrench.shape == (6,) and bare.covariance is None
    assert (bare.n_valid, bare.degree) == (full.n_valid, full.degree) == (18, full.degree)


def test_a_batch_vehicle_that_cannot_see_the_sway_mode_is_unobserved_only_when_asked(vehicle):
    f = LateralLineFusion(vehicle)
    p = np.tile(f.hydrostatic + 5.0, (2, 1))
    valid = np.ones((2, 18), bool)
    valid[1, 6:] = False  # one ring left: a single a1 station
    with pytest.raises(InsufficientModules):
        f.estimate(p, valid=valid)
    r = f.estimate(p, valid=valid, unobservable_ok=True)
    assert np.all(r.wrench[1] == 0.0) and np.all(np.isinf(np.diag(r.covariance[1])))
    assert np.isfinite(r.covariance[0, 1, 1]) and r.degree[1] == -1


def test_the_batched_allocation_is_each_vehicle_alone_with_its_warm_start(vehicle):
    B, (lo, hi) = vehicle.thruster_matrix(), vehicle.thruster_limits()
    batch, alone = ThrusterAllocator(B, lo, hi), [ThrusterAllocator(B, lo, hi) for _ in range(40)]
    rng = np.random.default_rng(3)
    cold = 0
    for _ in range(30):
        tau = rng.normal(0, [6, 12, 2], (40, 3))  # many beyond the thrusters: active bounds
        ab = batch.solve(tau)
        for i, al in enumerate(alone):
            a1 = al.solve(tau[i])
            np.testing.assert_allclose(ab.thrust[i], a1.thrust, rtol=0, atol=1e-12)
            assert bool(ab.saturated[i]) == a1.saturated
            assert batch.iterations[i] == al.iterations
            cold += al.iterations > 0
    assert cold > 100  # the active-set iterations ran, not only the warm starts
    assert (np.abs(ab.thrust) <= 10.0 + 1e-12).all()


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_a_batched_law_is_each_vehicle_alone(vehicle, name):
    N = 4
    law_b = make_controller(name, vehicle, 0.01)
    laws = [make_controller(name, vehicle, 0.01) for _ in range(N)]
    amp = np.array([1.0, 0.5, 2.0, 1.2])
    traj_b = SineSway(amplitude=amp)
    rng = np.random.default_rng(4)
    for k in range(50):
        t = 0.01 * k
        eta = np.column_stack([amp * math.sin(0.1 * math.pi * t), np.zeros(N), np.full(N, math.pi / 2)])
        eta = eta + rng.normal(0, 0.05, (N, 3))
        nu = rng.normal(0, 0.1, (N, 3))
        ll = rng.normal(0, 1, (N, 3))
        ob = law_b.update(traj_b(t), eta, nu, ll)
        for i in range(N):
            o1 = laws[i].update(SineSway(amplitude=float(amp[i]))(t), eta[i], nu[i], ll[i])
            np.testing.assert_allclose(ob.tau[i], o1.tau, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(ob.s[i], o1.s, rtol=1e-12, atol=1e-12)
