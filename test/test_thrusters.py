"""The thruster side of the hardware swap (issue 18), its pure core: the bus's wire format, the
thruster electronics' model and the driver's fail-safe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import REPO
from ll_description.core.vehicle import ThrustCurve, VehicleConfigError, load_vehicle
from ll_thrusters.core.curve import speed_for_throttle, throttle_for_thrust, thrust_for_speed
from ll_thrusters.core.esc import NO_COMMAND, STALLED, EscBank
from ll_thrusters.core.failsafe import GuardConfig, ThrusterGuard
from ll_thrusters.core.wire import (
    COMMAND,
    TELEMETRY,
    BusDecoder,
    command_size,
    encode_command,
    encode_telemetry,
    telemetry_size,
)

CURVE = ThrustCurve(k_forward=12.0, k_reverse=10.5, deadband=0.05, max_speed=3000.0, time_constant=0.08)
NAMES = ("propeller", "vrt_bow_port", "vrt_bow_starboard", "vrt_stern_port", "vrt_stern_starboard")


def test_command_and_telemetry_frames_round_trip_and_resync_after_corrupt_bytes():
    thr = np.array([0.5, -0.25, 0.0, 1.0, -1.0])
    frame = encode_command(7, True, thr)
    assert len(frame) == command_size(5) == 22
    dec = BusDecoder(5, COMMAND)
    bad = bytearray(frame)
    bad[12] ^= 0x40  # a flipped bit: refused by the CRC
    stream = b"\x00\xc3junk" + bytes(bad) + frame + frame[:9]
    got = dec.feed(stream)
    assert len(got) == 1 and got[0].seq == 7 and got[0].armed
    np.testing.assert_allclose(got[0].throttle, thr, atol=1 / 32767)
    assert dec.stats.bad_crc == 1 and dec.stats.frames == 1
    assert dec.feed(frame[9:])[0].seq == 7  # the rest of a frame split across reads
    tel = encode_telemetry(
        9, True, False, [1500.0, 0, 0, -3000.0, 0], [1.2, 0.5, 0.5, 8.5, 0.5], [15.0] * 5, [0, 1, 0, 0, 8]
    )
    assert len(tel) == telemetry_size(5) == 52
    (t,) = BusDecoder(5, TELEMETRY).feed(tel)
    assert t.seq == 9 and t.armed and not t.timed_out
    np.testing.assert_array_equal(t.speed_rpm, [1500, 0, 0, -3000, 0])
    np.testing.assert_allclose(t.current_a, [1.2, 0.5, 0.5, 8.5, 0.5])
    np.testing.assert_array_equal(t.faults, [0, 1, 0, 0, 8])
    assert BusDecoder(5, TELEMETRY).feed(frame) == []  # a command is not telemetry
    with pytest.raises(ValueError, match="finite"):
        encode_command(1, True, [0.1, math.nan, 0, 0, 0])


def test_the_throttle_the_driver_sends_gives_the_thrust_it_wants_at_steady_speed():
    want = np.array([-10.0, -2.0, -0.01, 0.0, 0.01, 3.0, 10.0, 12.0])
    thr = throttle_for_thrust(CURVE, want)
    got = thrust_for_speed(CURVE, speed_for_throttle(CURVE, thr))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert thr[3] == 0.0 and abs(thr[2]) > CURVE.deadband and thr[-1] == pytest.approx(1.0)
    assert speed_for_throttle(CURVE, 0.04) == 0.0  # inside the deadband
    assert throttle_for_thrust(CURVE, 50.0) == 1.0  # beyond the curve: full throttle


def test_the_electronics_spin_up_first_order_and_stop_on_their_own_timeout():
    bank = EscBank([CURVE], esc_timeout=0.25)
    (cmd,) = BusDecoder(1, COMMAND).feed(encode_command(1, True, throttle_for_thrust(CURVE, [6.0])))
    bank.command(cmd, now=0.0)
    for k in range(8):  # 80 ms = one time constant
        bank.step(now=0.01 * (k + 1), dt=0.01)
    s_inf = speed_for_throttle(CURVE, cmd.throttle)[0]
    assert bank.speed[0] == pytest.approx(s_inf * (1 - math.exp(-1.0)), rel=2e-3)
    for k in range(8, 20):
        bank.step(now=0.01 * (k + 1), dt=0.01)
    s_02 = s_inf * (1 - math.exp(-0.2 / CURVE.time_constant))  # at 0.2 s (2.5 time constants)
    assert bank.thrust()[0] == pytest.approx(CURVE.k_forward * s_02**2, rel=2e-3)
    assert 0.8 * 6.0 < bank.thrust()[0] < 6.0  # on its way to the 6 N asked for
    assert bank.faults(0.2)[0] == 0
    for k in range(20, 25):
        bank.step(now=0.01 * (k + 1), dt=0.01)
    peak = bank.speed[0]
    assert not bank.faults(0.25)[0] & NO_COMMAND
    for k in range(25, 100):  # no frame since t = 0: after 0.25 s the electronics spin down
        bank.step(now=0.01 * (k + 1), dt=0.01)
    assert bank.faults(1.0)[0] & NO_COMMAND and bank.faults(0.2501)[0] & NO_COMMAND
    assert bank.speed[0] == pytest.approx(peak * math.exp(-0.75 / CURVE.time_constant), rel=0.05, abs=1e-9)
    bank.command(cmd._replace(seq=2), now=1.0)  # commanded again, but the thruster is stalled
    bank.stalled[0] = True
    bank.step(now=1.01, dt=0.01)
    assert bank.faults(1.01)[0] == STALLED and bank.speed[0] == 0.0 and bank.thrust()[0] == 0.0


def test_a_disarmed_frame_holds_zero_thrust():
    bank = EscBank([CURVE])
    (cmd,) = BusDecoder(1, COMMAND).feed(encode_command(1, False, [1.0]))
    bank.command(cmd, 0.0)
    for k in range(20):
        bank.step(0.01 * k, 0.01)
    assert bank.thrust()[0] == 0.0 and bank.throttle[0] == 0.0


def _guard(**kw) -> ThrusterGuard:
    return ThrusterGuard(GuardConfig(NAMES, np.array([-10.0, 0, 0, 0, 0]), np.full(5, 10.0), **kw))


def test_the_driver_starts_disarmed_refuses_to_arm_on_a_stale_stream_and_sends_zeros_disarmed():
    g = _guard()
    assert not g.armed and np.array_equal(g.output(0.0), np.zeros(5))
    ok, why = g.arm(True, now=0.0)
    assert not ok and "no valid thrusters/command" in why
    assert g.command(NAMES, [1.0, 2, 0, 0, 0], stamp_ns=10**9, clock_ns=10**9, now=1.0)[0]
    assert np.array_equal(g.output(1.0), np.zeros(5))  # a valid command, still disarmed: zeros
    assert g.arm(True, now=1.05, faults=["vrt_bow_port: stalled"]) == (
        False,
        "refused: thruster fault(s) vrt_bow_port: stalled",
    )
    assert g.arm(True, now=1.05) == (True, "armed")
    np.testing.assert_array_equal(g.output(1.1), [1.0, 2, 0, 0, 0])


def test_the_watchdog_zeroes_and_disarms_after_command_timeout_and_stays_disarmed():
    g = _guard(command_timeout=0.2)
    g.command(NAMES, [1.0, 0, 0, 0, 0], 0, 0, now=0.0)
    g.arm(True, now=0.0)
    assert g.output(0.2)[0] == 1.0  # 0.2 s: still fresh
    assert np.array_equal(g.output(0.2001), np.zeros(5)) and not g.armed and "watchdog" in g.tripped
    g.command(NAMES, [1.0, 0, 0, 0, 0], 0, 0, now=0.3)  # the stream is back ...
    assert np.array_equal(g.output(0.31), np.zeros(5))  # ... but it stays disarmed until armed


@pytest.mark.parametrize(
    ("names", "values", "stamp_s", "key"),
    [
        (NAMES, [math.nan, 0, 0, 0, 0], 1.0, "non_finite"),
        (NAMES, [1.0, 0, 0, 0], 1.0, "wrong_length"),
        (NAMES[::-1], [0.0] * 5, 1.0, "wrong_names"),
        (NAMES, [0.0, -1.0, 0, 0, 0], 1.0, "beyond_limits"),  # a one-way VRT asked to pull
        (NAMES, [0.0] * 5, 0.85, "stale"),  # 150 ms old, max_age 100 ms
        (NAMES, [0.0] * 5, 1.05, "future"),  # 50 ms ahead, tolerance 20 ms
    ],
)
def test_a_bad_command_is_refused_counted_and_a_run_of_them_trips(names, values, stamp_s, key):
    g = _guard(refusal_limit=3)
    g.command(NAMES, [1.0, 0, 0, 0, 0], 10**9, 10**9, now=0.0)
    g.arm(True, now=0.0)
    for k in range(3):
        ok, why = g.command(names, values, int(stamp_s * 1e9), 10**9, now=0.01 * (k + 1))
        assert not ok and why and g.refused[key] == k + 1
        assert g.armed == (k < 2)  # the third in a row trips
    assert np.array_equal(g.output(0.04), np.zeros(5)) and "3 commands refused in a row" in g.tripped


def test_an_intruder_on_thrusters_command_disarms_naming_it():
    g = _guard()
    g.command(NAMES, [1.0, 0, 0, 0, 0], 0, 0, now=0.0)
    g.arm(True, now=0.0)
    assert g.publishers(["controller_node"], 0.0) == "" and g.armed
    why = g.publishers(["controller_node", "teleop_twist"], 0.0)
    assert "teleop_twist" in why and not g.armed and np.array_equal(g.output(0.01), np.zeros(5))


def test_a_writer_not_yet_named_by_discovery_trips_only_once_it_stays_unnamed():
    from ll_thrusters.core.failsafe import UNKNOWN_NODE

    g = _guard()
    g.command(NAMES, [1.0, 0, 0, 0, 0], 0, 0, now=0.0)
    g.arm(True, now=0.0)
    assert g.publishers(["controller_node", UNKNOWN_NODE], 0.0) == "" and g.armed  # discovery catching up
    assert g.publishers(["controller_node", UNKNOWN_NODE], 0.49) == "" and g.armed
    assert g.publishers(["controller_node"], 0.5) == ""  # it got its name (the controller): forgotten
    assert g.publishers(["controller_node", UNKNOWN_NODE], 0.6) == "" and g.armed
    assert UNKNOWN_NODE in g.publishers(["controller_node", UNKNOWN_NODE], 1.1) and not g.armed


def test_the_vehicle_description_holds_a_valid_curve_per_thruster_and_names_a_bad_value(tmp_path):
    v = load_vehicle(REPO / "src/ll_description/config/cephalobot.yaml")
    assert all(t.curve is not None for t in v.thrusters)
    for t in v.thrusters:  # each curve reaches its thruster's limits
        assert thrust_for_speed(t.curve, 1.0) >= t.max and -thrust_for_speed(t.curve, -1.0) >= -t.min
    text = (REPO / "src/ll_description/config/cephalobot.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("k_forward: 12.0", "k_forward: 8.0", 1))
    with pytest.raises(
        VehicleConfigError, match="thruster 'propeller' esc.k_forward 8.0 N cannot reach its max 10.0 N"
    ):
        load_vehicle(bad)
    bad.write_text(text.replace("deadband: 0.05", "deadband: 0.6", 1))
    with pytest.raises(VehicleConfigError, match="esc.deadband must be < 0.5"):
        load_vehicle(bad)


def _start_emulator(tmp_path, *extra):
    import subprocess
    import sys
    import time

    from conftest import source_env

    link = tmp_path / "thrusters"
    cmd = [
        sys.executable,
        "-m",
        "ll_thrusters.bus_emulator",
        "--link",
        str(link),
        "--vehicle",
        str(REPO / "src/ll_description/config/cephalobot.yaml"),
        "--log",
        str(tmp_path / "bus.jsonl"),
        "--state",
        str(tmp_path / "state.jsonl"),
        *extra,
    ]
    proc = subprocess.Popen(cmd, env=source_env(), stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 30
    while not link.exists() and time.monotonic() < end:
        time.sleep(0.02)
    assert link.exists(), proc.stderr.read() if proc.poll() is not None else "no pty"
    return proc, link


def _lines(path):
    import json

    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_the_bus_emulator_answers_every_command_and_stops_on_its_own_timeout(tmp_path):
    """A driver that stops writing (SIGSTOPped, killed): the emulated electronics zero their
    thrust esc_timeout after the last valid frame, on their own clock, read from the thrust they
    report giving, not from any driver."""
    import time

    import serial

    proc, link = _start_emulator(tmp_path, "--esc-timeout", "0.25", "--stalled", "4")
    try:
        port = serial.Serial(str(link), 921600, timeout=0)
        dec = BusDecoder(5, TELEMETRY)
        want = np.array([6.0, 4.0, 0.0, 0.0, 5.0])  # vrt_stern_starboard (4) is stalled
        vehicle = load_vehicle(REPO / "src/ll_description/config/cephalobot.yaml")
        thr = np.array([float(throttle_for_thrust(t.curve, w)) for t, w in zip(vehicle.thrusters, want)])
        got = []
        for k in range(50):  # 0.5 s at 100 Hz
            port.write(encode_command(k + 1, True, thr))
            time.sleep(0.01)
            got += dec.feed(port.read(65536))
        last_sent = time.monotonic()
        time.sleep(0.8)
        got += dec.feed(port.read(65536))
        port.close()
    finally:
        proc.terminate()
        proc.wait(10)
    frames = _lines(tmp_path / "bus.jsonl")
    assert [f["seq"] for f in frames] == list(range(1, 51))  # every frame arrived, in order
    assert len(got) >= 45 and got[-1].armed and got[-1].faults[4] & STALLED and got[-1].faults[0] == 0
    assert got[-1].speed_rpm[0] > 0.9 * 3000 * speed_for_throttle(CURVE, thr[0])
    state = _lines(tmp_path / "state.jsonl")
    before = [s for s in state if s["t"] < frames[-1]["t"]]
    assert before[-1]["thrust"][0] == pytest.approx(6.0, rel=0.02) and before[-1]["thrust"][4] == 0.0
    # the electronics' own timeout: no_command from 0.25 s after the last frame, thrust zero soon after
    first_off = next(s["t"] for s in state if s["no_command"] and s["t"] > frames[-1]["t"])
    # (the state is sampled every 10 ms by a process that a loaded machine may delay: upper bound loose)
    assert 0.25 <= first_off - frames[-1]["t"] <= 0.25 + 0.15, first_off - frames[-1]["t"]
    after = [s for s in state if s["t"] > frames[-1]["t"] + 0.25 + 0.5]
    assert after and max(abs(x) for x in after[-1]["thrust"]) < 0.01
    assert last_sent - frames[-1]["t"] < 0.1


def test_the_bus_emulator_faults_no_reply_and_corrupt_replies(tmp_path):
    import time

    import serial

    for extra, check in (
        (("--no-reply",), lambda got, dec: got == [] and dec.stats.noise_bytes == 0),
        (("--corrupt-every", "3"), lambda got, dec: dec.stats.bad_crc >= 5 and 10 <= len(got) <= 14),
    ):
        proc, link = _start_emulator(tmp_path, *extra)
        try:
            port = serial.Serial(str(link), 921600, timeout=0)
            dec, got = BusDecoder(5, TELEMETRY), []
            for k in range(18):
                port.write(encode_command(k + 1, False, np.zeros(5)))
                time.sleep(0.01)
                got += dec.feed(port.read(65536))
            time.sleep(0.1)
            got += dec.feed(port.read(65536))
            port.close()
        finally:
            proc.terminate()
            proc.wait(10)
        assert check(got, dec), (extra, len(got), dec.stats)
        (tmp_path / "bus.jsonl").unlink()
        (tmp_path / "state.jsonl").unlink()
