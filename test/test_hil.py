"""Hardware in the loop (sim_node mode:=hil, ll_experiment.hil): the two emulated buses in the sim's
process, and the letter's run through vehicle.launch.xml on them in real time."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
import serial

from ll_description.core.vehicle import load_vehicle
from ll_sensors.core.calibration import load_calibration
from ll_sensors.core.wire import FrameDecoder
from ll_sim.hil_buses import HilBuses
from ll_thrusters.core.curve import throttle_for_thrust
from ll_thrusters.core.wire import TELEMETRY, BusDecoder, encode_command


@pytest.fixture()
def buses(tmp_path):
    v = load_vehicle()
    b = HilBuses(tmp_path / "modules", tmp_path / "thrusters", v, load_calibration(None, v), esc_timeout=0.25)
    yield v, b
    b.close()


def test_a_module_frame_carries_the_readings_and_the_stamp(buses):
    """The readings the sim writes come back from the module bus's bytes, within one count, with
    the bus time t_ns // 1000 us and the NaN channel flagged invalid."""
    v, b = buses
    cal = load_calibration(None, v)
    port = serial.Serial(str(b.modules.link), timeout=0)
    try:
        r = np.linspace(-300.0, 400.0, v.n_modules)
        r[4] = np.nan
        b.write_frame(1_797_000_000_123_456_789, r)
        time.sleep(0.05)
        (frame,) = FrameDecoder(v.n_modules).feed(port.read(65536))
    finally:
        port.close()
    assert frame.t_us == 1_797_000_000_123_456
    got = cal.to_pascal(frame.raw)
    invalid = np.zeros(v.n_modules, bool)
    invalid[cal.module_index] = frame.invalid
    assert invalid.tolist() == [k == 4 for k in range(v.n_modules)]
    ok = ~invalid
    np.testing.assert_allclose(got[ok], r[ok], atol=float(np.max(np.abs(cal.gain))) * 0.5 + 1e-12)


def test_the_thrust_the_sim_applies_is_the_electronics_mean_over_the_period(buses):
    """An armed frame asking the propeller for 6 N at t = 0: over 0.1 s served every millisecond,
    the mean thrust is that of the first-order spin-up through the thrust curve,
    (1/T) int k (s_inf (1 - exp(-t / tau)))^2 dt, within 1 %; the bus answers with telemetry;
    and after esc_timeout with no frame the electronics give nothing."""
    v, b = buses
    c = v.thrusters[0].curve
    port = serial.Serial(str(b.thrusters.link), timeout=0)
    try:
        throttle = np.zeros(len(v.thrusters))
        throttle[0] = float(throttle_for_thrust(c, 6.0))
        t0 = time.monotonic()
        b.poll(t0)
        b.take_thrust()
        port.write(encode_command(1, True, throttle))
        time.sleep(0.01)
        b.poll(t0)  # the frame is read at t0 (the clock here is the one passed in)
        for k in range(1, 101):
            b.poll(t0 + k * 1e-3)
        mean = b.take_thrust()
        time.sleep(0.01)
        telemetry = BusDecoder(len(v.thrusters), TELEMETRY).feed(port.read(65536))
        for k in range(101, 1000):
            b.poll(t0 + k * 1e-3)
    finally:
        port.close()
    T, tau, s_inf = 0.1, c.time_constant, math.sqrt(6.0 / c.k_forward)
    # int_0^T (1 - e^{-t/tau})^2 dt = T - 2 tau (1 - e^{-T/tau}) + tau/2 (1 - e^{-2T/tau})
    integral = T - 2 * tau * (1 - math.exp(-T / tau)) + tau / 2 * (1 - math.exp(-2 * T / tau))
    expected = c.k_forward * s_inf**2 * integral / T
    assert mean[0] == pytest.approx(expected, rel=0.01)
    assert np.all(mean[1:] == 0.0)
    assert len(telemetry) == 1 and telemetry[0].armed
    assert np.all(b.bank.thrust() < 1e-3)  # no frame for 0.9 s: the electronics stopped at their timeout (0.25 s)


def test_the_hil_bench_refuses_to_start_without_its_links(tmp_path):
    """mode:=hil without the two links or the start stamp: a clear error naming the parameter."""
    from ll_experiment.graph_runner import Graph
    from rosutil import new_domain_id

    d = new_domain_id()
    with Graph(d, tmp_path) as g:
        g.start("ll_sim", "sim_node", {"mode": "hil", "start_stamp": 1.0})
        assert g.procs["sim_node"].wait(30) != 0
        g.start(
            "ll_sim",
            "sim_node",
            {"mode": "hil", "module_link": str(tmp_path / "m"), "thruster_link": str(tmp_path / "t")},
            name="sim2",
        )
        assert g.procs["sim2"].wait(30) != 0
    assert "give module_link and thruster_link" in (tmp_path / "sim_node.log").read_text()
    assert "parameter 'start_stamp'" in (tmp_path / "sim2.log").read_text()


def test_the_hil_sim_starts_when_a_writer_of_every_topic_the_stack_publishes_is_up():
    """The sim's first frame waits for a writer of each topic the vehicle stack publishes (and,
    with wait_for_recorder, for the recorder's match of it): not only the wrench and the command
    but their siblings published from the same first frame. Stop 30's CI lost 3 messages of one
    of those to the bag when the list held four of the seven."""
    from ll_experiment.hil import sim_wait_for

    waited = {item.split(":")[0] for item in sim_wait_for() if item.split(":")[1] != "0"}
    assert waited == {
        "lateral_line/pressure",
        "lateral_line/wrench",
        "lateral_line/wrench_with_covariance",
        "thrusters/command",
        "control/wrench",
        "reference",
        "thrusters/state",
    }


def test_the_letters_run_through_both_buses_in_real_time_loses_nothing(tmp_path):
    """rise_ll for 10 s through vehicle.launch.xml on the emulated buses: the bag holds every odom
    the bench published (held ticks and run), one cloud per module frame, a command for every
    sample of the run and nothing the recorder counts as lost; the vehicle sat at its initial
    state before the start; the thruster bus carried armed frames; and the loop closed: the RMS
    error is of the lockstep run's order (between 0.5x and 3x: real time on a shared machine
    is not lockstep; docs/hardware.md holds the 60 s figures)."""
    from ll_experiment.hil import hil_records, lost, run_hil
    from ll_experiment.loop import run_offline
    from ll_experiment.metrics import position_metrics
    from ll_experiment.scenario import Scenario
    from rosutil import new_domain_id

    sc = Scenario(duration=10.0)
    bag, info = run_hil("rise_ll", sc, tmp_path / "run", new_domain_id(), warmup=30.0)  # a cold machine starts slowly
    assert lost(info) == [], info
    assert info["odom_published"] == info["held_ticks"] + 1001 and info["held_ticks"] > 0
    assert info["commands_in_run"] == 1001
    # the sim's latency tap saw the run's commands (CI: its callback raised at the first command,
    # which stopped the sim's executor thread, and the run passed when the arming came first); a
    # command it cannot pair with its frame is not seen: 999 idle, 980-990 beside a CI run
    assert 900 <= info["commands_seen"] <= 1001, info
    for log in (tmp_path / "run" / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log
    from ll_experiment.bag_series import records_from_bag

    everything = records_from_bag(bag)
    before = everything["t"] < info["start_stamp"] - 1e-6
    assert before.sum() == info["held_ticks"]
    held = everything["eta"][before]
    assert np.all(held[:, :2] == 0.0)  # not moved at all
    np.testing.assert_allclose(held[:, 2], math.pi / 2, rtol=0, atol=1e-15)  # yaw through the quaternion: 1 ulp
    frames = (tmp_path / "run" / "thruster_bus.jsonl").read_text().splitlines()
    assert any('"armed": true' in f for f in frames)
    hil = position_metrics(hil_records(bag, info["start_stamp"]))["rms_error_m"]
    lock = position_metrics(run_offline("rise_ll", sc))["rms_error_m"]
    assert 0.5 * lock <= hil <= 3.0 * lock, (hil, lock, info)
    assert not os.path.exists(tmp_path / "run" / "links" / "module_bus")  # the bench closed its ports
    # every topic of the bag that the stack wrote was waited for (the bag is the oracle, not the table)
    from ll_experiment.hil import sim_wait_for
    from ll_recording.bag import iter_raw

    sims = {"/odom", "/imu/data", "/sim/true_wrench", "/diagnostics", "/rosout", "/clock"}
    waited = {"/" + item.split(":")[0] for item in sim_wait_for() if item.split(":")[1] != "0"}
    assert {t for t, *_ in iter_raw(bag)} - sims <= waited
