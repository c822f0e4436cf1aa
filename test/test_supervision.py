"""The controller's supervision (ll_control.core.supervision), without ROS: pairing by stamp,
staleness, the fallback law and back, and the hand-over of the integral and the adaptive estimates."""

import numpy as np
import pytest

from ll_control.core.controllers import make_controller
from ll_control.core.supervision import Supervisor, SupervisorConfig, hand_over
from ll_control.core.trajectory import SineSway

MS = 1_000_000
ETA, NU = np.array([0.01, -0.02, 1.5]), np.array([0.05, 0.0, 0.01])
W = np.array([0.0, 3.0, 0.2])


def make(vehicle, controller="rise_ll", fallback=True, **cfg):
    law = make_controller(controller, vehicle, 0.01)
    backup = make_controller("rise_baseline", vehicle, 0.01) if fallback and law.uses_lateral_line else None
    return Supervisor(law, SineSway(), backup, SupervisorConfig(**cfg))


def odom(sup, k, now=0.0, eta=ETA):
    return sup.on_odom(k * 10 * MS, eta, NU, now, payload=k)


def test_exact_pairs_odom_and_wrench_by_stamp_in_either_order(vehicle):
    sup = make(vehicle)
    assert odom(sup, 1) == []  # waits for its wrench
    assert sup.on_wrench(20 * MS, W) == []  # another sample's wrench: keeps it
    (st,) = sup.on_wrench(10 * MS, W)
    assert (st.t_ns, st.payload, st.fallback) == (10 * MS, 1, False)
    twin = make_controller("rise_ll", vehicle, 0.01)  # the law alone, fed the same pairs
    np.testing.assert_array_equal(st.out.tau, twin.update(SineSway()(0.01), ETA, NU, W).tau)
    (st2,) = odom(sup, 2)  # its wrench came first
    assert st2.t_ns == 20 * MS and not st2.fallback
    np.testing.assert_array_equal(st2.out.tau, twin.update(SineSway()(0.02), ETA, NU, W).tau)
    assert not sup.odom and not sup.wrench and sup.last_ns == 20 * MS


def test_a_law_without_the_lateral_line_answers_at_once(vehicle):
    sup = make(vehicle, "rise_baseline")
    (st,) = odom(sup, 1)
    assert not st.fallback and sup.fallback is None and st.t_ns == 10 * MS


def test_stale_pair_falls_back_after_pair_timeout_and_hands_over_the_state(vehicle):
    sup = make(vehicle, pair_timeout=0.5)
    for k in range(1, 4):  # three good steps: integral and theta move
        odom(sup, k, now=0.01 * k)
        sup.on_wrench(k * 10 * MS, W)
    integral, theta = sup.law.integral.copy(), sup.law.theta.copy()
    assert np.any(integral != 0) and np.any(theta != [vehicle.mass, vehicle.inertia_z])
    assert odom(sup, 4, now=1.0) == []
    assert sup.tick(1.49) == []  # not yet pair_timeout
    (st,) = sup.tick(1.5)
    assert st.fallback and st.t_ns == 40 * MS and sup.in_fallback and sup.counters["fallbacks"] == 1
    # the fallback law started from the primary's integral and its m, I_z estimates
    fresh = make_controller("rise_baseline", vehicle, 0.01)
    fresh.integral = integral.copy()
    fresh.theta[:2] = theta
    expected = fresh.update(SineSway()(0.04), ETA, NU, None)
    np.testing.assert_array_equal(st.out.tau, expected.tau)
    assert any("stale" in text for level, text in sup.log if level == "warning")
    # in fallback with nothing new from the lateral line: answered at once, no second wait
    (st5,) = odom(sup, 5, now=1.6)
    assert st5.fallback


def test_fresh_wrench_takes_the_primary_law_back_with_the_fallbacks_state(vehicle):
    sup = make(vehicle, pair_timeout=0.0)
    odom(sup, 1)
    (st,) = sup.tick(0.0)
    assert st.fallback
    odom(sup, 2)  # fallback again, at once
    b_integral, b_theta = sup.fallback.integral.copy(), sup.fallback.theta.copy()
    sup.on_wrench(30 * MS, W)
    (st3,) = odom(sup, 3)
    assert not st3.fallback and not sup.in_fallback
    twin = make_controller("rise_ll", vehicle, 0.01)
    twin.integral, twin.theta = b_integral, b_theta[:2].copy()
    np.testing.assert_array_equal(st3.out.tau, twin.update(SineSway()(0.03), ETA, NU, W).tau)
    assert any(level == "info" and "fresh again" in text for level, text in sup.log)


def test_latest_uses_the_newest_wrench_within_wrench_timeout(vehicle):
    sup = make(vehicle, input_sync="latest", wrench_timeout=0.1)
    assert sup.on_wrench(0, W) == []
    (a,) = sup.on_odom(100 * MS, ETA, NU, 0.0)  # 0.1 s old: still fresh
    assert not a.fallback
    (b,) = sup.on_odom(101 * MS + 1, ETA, NU, 0.0)  # just over 0.1 s: stale
    assert b.fallback
    sup.on_wrench(101 * MS, W)
    (c,) = sup.on_odom(102 * MS, ETA, NU, 0.0)
    assert not c.fallback


def test_wrench_clocks_the_law_with_the_newest_odom_and_falls_back_on_odom_alone(vehicle):
    sup = make(vehicle, input_sync="wrench", wrench_timeout=0.1, odom_max_age=0.05)
    assert sup.on_wrench(5 * MS, W) == [] and sup.counters["stale_odom"] == 1  # no pose yet: no command
    assert odom(sup, 1) == []  # the lateral line is fresh (5 ms old): the next wrench answers it
    (a,) = sup.on_wrench(14 * MS, W)
    assert (a.t_ns, a.payload, a.fallback) == (14 * MS, 1, False)  # the wrench's stamp, the odom's pose
    twin = make_controller("rise_ll", vehicle, 0.01)
    np.testing.assert_array_equal(a.out.tau, twin.update(SineSway()(0.014), ETA, NU, W).tau)
    assert sup.on_odom(12 * MS, ETA, NU, 0.0, payload=1.2) == []  # before the answered 14 ms, after odom 1: kept
    assert sup.counters["out_of_order_odom"] == 0 and sup.latest_odom[3] == 1.2
    assert odom(sup, 2) == []
    (b,) = sup.on_wrench(24 * MS, W)
    assert (b.t_ns, b.payload) == (24 * MS, 2)
    assert sup.on_wrench(24 * MS, W) == [] and sup.counters["late_wrenches"] == 1
    assert sup.on_wrench(70 * MS + 1, W) == [] and sup.counters["stale_odom"] == 2  # odom 50 ms + 1 ns old
    assert sup.on_wrench(75 * MS, W) == [] and sup.counters["stale_odom"] == 3
    # odom keeps coming, the lateral line stops: each odom sample is answered by the fallback law
    assert odom(sup, 15) == []  # the last wrench (75 ms) is fresh still
    (d,) = odom(sup, 19)  # 115 ms after it: stale
    assert (d.t_ns, d.fallback) == (190 * MS, True)
    (e,) = sup.on_wrench(195 * MS, W)  # back: the lateral-line law, with odom 19
    assert (e.t_ns, e.payload, e.fallback) == (195 * MS, 19, False)
    assert sup.counters["out_of_order_odom"] == 0
    assert odom(sup, 19) == [] and sup.counters["out_of_order_odom"] == 1  # not after the last odom sample


def test_without_a_fallback_law_stale_data_gives_no_command(vehicle):
    sup = make(vehicle, fallback=False, pair_timeout=0.0)
    odom(sup, 1)
    assert sup.tick(1.0) == []
    assert sup.counters["stale_wrench"] == 1 and any("no command" in t for _, t in sup.log)


def test_out_of_order_late_invalid_and_too_many_pending(vehicle):
    sup = make(vehicle, max_pending=3)
    odom(sup, 2)
    sup.on_wrench(20 * MS, W)
    assert odom(sup, 2) == [] and odom(sup, 1) == []
    assert sup.counters["out_of_order_odom"] == 2
    assert sup.on_wrench(10 * MS, W) == [] and sup.counters["late_wrenches"] == 1
    assert sup.on_wrench(50 * MS, np.array([np.nan, 0, 0])) == [] and sup.counters["invalid_wrenches"] == 1
    for k in range(10, 15):  # five odom samples without wrenches
        odom(sup, k)
    assert len(sup.odom) == 3 and sup.counters["unpaired_samples"] == 2
    # a non-finite odom sample is refused when it is answered
    sup2 = make(vehicle, "rise_baseline")
    assert sup2.on_odom(10 * MS, np.array([np.inf, 0, 0]), NU, 0.0) == []
    assert sup2.counters["invalid_odom"] == 1 and sup2.last_ns is None


def test_hand_over_copies_the_shared_estimates_by_name(vehicle):
    a, b = make_controller("rise_ll", vehicle, 0.01), make_controller("rise_baseline", vehicle, 0.01)
    a.integral[:] = [1.0, 2.0, 3.0]
    a.theta[:] = [17.0, 3.0]
    before = b.theta.copy()
    hand_over(a, b)
    np.testing.assert_array_equal(b.integral, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(b.theta[:2], [17.0, 3.0])
    np.testing.assert_array_equal(b.theta[2:], before[2:])
    b.integral[0] = 9.0
    assert a.integral[0] == 1.0  # a copy, not a shared array
    pd = make_controller("pd_ll", vehicle, 0.01)
    hand_over(pd, b)  # PD has no state: nothing changes
    assert b.integral[0] == 9.0


def test_invalid_configuration_is_refused(vehicle):
    with pytest.raises(ValueError, match="input_sync"):
        make(vehicle, input_sync="newest")
    with pytest.raises(ValueError, match="max_pending"):
        make(vehicle, max_pending=0)


# --- input gates and transactions (issue: one bad message must not disable the vehicle) ----------


def _letter_samples(n=120):
    """n consecutive (stamp, eta, nu, planar wrench) samples of the letter's offline run."""
    from ll_experiment.loop import run_offline
    from ll_experiment.scenario import Scenario

    rec = run_offline("rise_ll", Scenario(duration=(n - 1) * 0.01))
    ll = rec["ll_wrench"][:, [0, 1, 5]]
    return [(round(t * 1e9), rec["eta"][k], rec["nu"][k], ll[k]) for k, t in enumerate(rec["t"])]


def gated(vehicle, controller="rise_ll"):
    """A supervisor with the vehicle description's input limits."""
    sup = make(vehicle, controller)
    if hasattr(vehicle, "limits"):
        sup.limits = vehicle.limits
    return sup


def _feed(vehicle, samples, bad_at=None, bad_odom=None, bad_wrench=None):
    """Commands (by stamp) of a supervisor fed each sample's odom, then its wrench; at sample
    bad_at the odom (or the wrench) is replaced by bad_odom(eta) (bad_wrench(w)), or left out
    when that is 'absent'."""
    sup = gated(vehicle)
    out = {}
    for k, (t, eta, nu, w) in enumerate(samples):
        steps = []
        if k != bad_at or bad_odom is None:
            steps += sup.on_odom(t, eta, nu, 0.0)
        elif bad_odom != "absent":
            steps += sup.on_odom(t, bad_odom(eta), nu, 0.0)
        if k != bad_at or bad_wrench is None:
            steps += sup.on_wrench(t, w)
        elif bad_wrench != "absent":
            steps += sup.on_wrench(t, bad_wrench(w))
        for st in steps:
            out[st.t_ns] = st.out.tau
    return out, sup


@pytest.mark.parametrize(
    "what, bad",
    [
        ("odom y = -1e308", {"bad_odom": lambda eta: eta + [0.0, -1e308, 0.0]}),
        ("odom jumps 100 m for one sample", {"bad_odom": lambda eta: eta + [0.0, 100.0, 0.0]}),
    ],
)
def test_one_implausible_odom_leaves_every_later_command_as_if_it_never_came(vehicle, what, bad):
    samples = _letter_samples()
    ref, _ = _feed(vehicle, samples, bad_at=20, bad_odom="absent")
    got, sup = _feed(vehicle, samples, bad_at=20, **bad)
    later = [t for t, *_ in samples[21:]]
    assert all(t in got for t in later), f"{what}: commands missing after the bad sample"
    worst = max(float(np.abs(got[t] - ref[t]).max()) for t in later)
    assert worst <= 1e-9, (what, worst)
    assert sup.counters["implausible_odom"] == 1


def test_a_speed_or_yaw_rate_beyond_the_vehicle_is_refused(vehicle):
    samples = _letter_samples(60)
    for nu_bad in ([1e300, 0.0, 0.0], [0.0, 1e200, 0.0], [0.0, 0.0, 50.0]):
        sup, ref = gated(vehicle), gated(vehicle)
        for k, (t, eta, nu, w) in enumerate(samples):
            if k == 20:
                assert sup.on_odom(t, eta, np.array(nu_bad), 0.0) == []
                sup.on_wrench(t, w)
                ref.on_wrench(t, w)
                continue
            a = sup.on_odom(t, eta, nu, 0.0) + sup.on_wrench(t, w)
            b = ref.on_odom(t, eta, nu, 0.0) + ref.on_wrench(t, w)
            if k > 20:
                np.testing.assert_allclose(a[0].out.tau, b[0].out.tau, atol=1e-9, rtol=0)
        assert sup.counters["implausible_odom"] == 1, nu_bad


def test_one_implausible_wrench_leaves_every_later_command_as_if_it_never_came(vehicle):
    samples = _letter_samples()
    ref, _ = _feed(vehicle, samples, bad_at=20, bad_wrench="absent")
    got, sup = _feed(vehicle, samples, bad_at=20, bad_wrench=lambda w: w + [0.0, 1e300, 0.0])
    later = [t for t, *_ in samples[21:]]
    assert all(t in got for t in later)
    assert max(float(np.abs(got[t] - ref[t]).max()) for t in later) <= 1e-9
    assert sup.counters["implausible_wrenches"] == 1
    assert max(abs(got[t][1]) for t in later) < 50.0  # not saturated ever after


def test_a_real_position_jump_is_accepted_again_once_the_vehicle_could_have_made_it(vehicle):
    """The gate widens with the time since the last accepted odom: a 3 m navigation reset is
    refused for 3 m / max_speed, then accepted (and the refusals counted in a row)."""
    sup = gated(vehicle, "rise_baseline")
    L = vehicle.limits
    assert len(sup.on_odom(0, ETA, NU, 0.0)) == 1
    moved = ETA + [0.0, 3.0, 0.0]
    need = (3.0 - L.max_position_jump) / L.max_speed
    answered = [k for k in range(1, 200) if sup.on_odom(k * 10 * MS, moved, NU, 0.0)]
    assert answered and answered[0] * 0.01 == pytest.approx(need, abs=0.011)
    assert sup.counters["implausible_odom"] == answered[0] - 1


def test_a_non_finite_law_output_rolls_the_law_state_back(vehicle):
    sup = make(vehicle)
    for k in range(1, 4):
        odom(sup, k)
        sup.on_wrench(k * 10 * MS, W)
    before = {k: np.copy(v) for k, v in vars(sup.law).items() if isinstance(v, np.ndarray)}
    real = sup.law.update

    def poisoned(*a):
        out = real(*a)  # the state advances ...
        return out._replace(tau=out.tau * np.nan)  # ... and the output is not finite

    sup.law.update = poisoned
    odom(sup, 4)
    assert sup.on_wrench(40 * MS, W) == [] and sup.counters["non_finite_control"] == 1
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(sup.law, k), v, err_msg=k)


@pytest.mark.parametrize("input_sync", ["exact", "latest", "wrench"])
def test_without_a_fallback_law_an_outage_is_one_warning_not_one_per_sample(vehicle, input_sync):
    """Each odom sample without a fresh wrench is counted, and the outage is logged once: a line per
    period went through rclpy's logger at 100 Hz (0.5 ms a call here) on the vehicle before its first
    frame. A wrench answered ends the outage; the next one is logged again."""
    sup = make(vehicle, fallback=False, input_sync=input_sync, pair_timeout=0.0)
    for k in range(1, 51):
        assert odom(sup, k) == [] and sup.tick(k * 0.01) == []
    assert sup.counters["stale_wrench"] == 50
    assert [t for _, t in sup.log] == ["no fresh lateral_line/wrench: no command"]
    sup.log.clear()
    assert len(sup.on_wrench(51 * 10 * MS, W) + odom(sup, 51)) == 1  # answered: the outage is over
    assert sup.log == []
    for k in range(60, 70):  # 100 ms after the last wrench: stale again
        odom(sup, k)
        sup.tick(k * 0.01)
    assert [t for _, t in sup.log] == ["no fresh lateral_line/wrench: no command"]


def test_a_refusing_source_is_one_warning_per_episode_and_every_refusal_is_counted(vehicle):
    """A source that refuses every sample (NaN odom at 100 Hz, a reordering bridge, a wrench
    beyond the limits) is counted per sample and warned of once, at the first: a line per sample
    went through rclpy's logger on the per-frame path (0.5 ms a call here). The next accepted sample
    ends the episode with one info line; a refusal after it is warned of again."""
    sup = make(vehicle, "rise_baseline")
    nan = np.array([np.nan, 0.0, 0.0])
    assert len(odom(sup, 1)) == 1
    for k in range(2, 52):
        assert sup.on_odom(k * 10 * MS, nan, NU, 0.0) == []
    assert sup.counters["invalid_odom"] == 50
    assert [(lv, t.split(":")[0]) for lv, t in sup.log] == [("warning", "odom at 0.020 s refused")]
    sup.log.clear()
    assert len(odom(sup, 52)) == 1
    assert sup.log == [("info", "odom sample accepted again (50 refused since the warning)")]
    sup.log.clear()
    for k in (40, 41, 42):  # out of order: one more episode of the same source
        assert odom(sup, k) == []
    assert sup.counters["out_of_order_odom"] == 3 and len(sup.log) == 1 and "is not after" in sup.log[0][1]
    sup.log.clear()
    # wrenches: their own episodes
    sup = make(vehicle, input_sync="latest")
    for k in range(1, 11):
        sup.on_wrench(k * 10 * MS, W + [0.0, 1e300, 0.0])
    assert sup.counters["implausible_wrenches"] == 10 and len(sup.log) == 1 and sup.log[0][0] == "warning"
    sup.on_wrench(11 * 10 * MS, W)
    assert sup.log[1:] == [("info", "wrench sample accepted again (10 refused since the warning)")]
    sup.on_wrench(12 * 10 * MS, W + [0.0, 1e300, 0.0])
    assert len(sup.log) == 3 and sup.log[2][0] == "warning"
