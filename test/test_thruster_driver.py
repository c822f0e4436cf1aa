"""The thruster driver through the emulated thruster bus (issue 18): what goes over the bus, read
from the emulator's log of the frames it decoded and of the thrust it gives, not from the driver's
own account (ll_devtools.thruster_faults.ThrusterBench; scripts/faults --only thrusters has the
same faults as rows)."""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest

from conftest import REPO
from ll_devtools.thruster_faults import COMMAND_TIMEOUT, ESC_TIMEOUT, PERIOD, WANT, ThrusterBench
from ll_thrusters.core.curve import throttle_for_thrust
from rosutil import new_domain_id

pytestmark = pytest.mark.ros
YAML = REPO / "src/ll_description/config/cephalobot.yaml"


def test_the_driver_fails_safe_on_the_bus(tmp_path):
    with ThrusterBench(tmp_path, new_domain_id(), vehicle=YAML) as b:
        # disarmed at start: zero-thrust frames, not silence
        t_a = time.monotonic()
        b.send(0.5)
        a = b.frames(t_a)
        # (not a rate: a loaded machine slows the driver's first timer ticks; 20 of 50 seen in the suite)
        assert len(a) >= 5 and not any(f["armed"] for f in a) and all(x == 0.0 for f in a for x in f["throttle"])
        # armed: each thruster's throttle for its thrust, through its calibration
        res = b.arm_until()
        assert res.success, res.message
        t_b = time.monotonic()
        b.send(0.5)
        armed = b.frames(t_b + 0.05)
        want = [float(throttle_for_thrust(t.curve, w)) for t, w in zip(b.vehicle.thrusters, WANT)]
        assert armed and all(f["armed"] for f in armed)
        np.testing.assert_allclose(armed[-1]["throttle"], want, atol=1.0 / 32767)
        # the controller dies (its commands stop): zero frames within command_timeout + a period
        last = b.last
        time.sleep(0.6)
        off = b.first_zero_frame(last)
        delay = off["t"] - last
        print(f"killed controller -> zero-thrust frame after {delay * 1e3:.1f} ms")
        assert COMMAND_TIMEOUT <= delay <= COMMAND_TIMEOUT + PERIOD + 0.1, delay
        assert all(not f["armed"] and not any(f["throttle"]) for f in b.frames(off["t"]))
        # arming is refused on a stale stream
        res = b.arm()
        assert not res.success and "no valid thrusters/command" in res.message
        # a bad command is refused and counted; the good ones go on
        b.send(0.1)
        assert b.arm_until().success
        b.one(effort=(math.nan, 0, 0, 0, 0))
        b.send(0.2)
        assert b.frames()[-1]["armed"]  # one refusal does not trip it
        assert b.counter("refused_non_finite", "1") == "1"
        # an intruder on thrusters/command: zero thrust and an ERROR that names it
        with b.intruder():
            t_in = time.monotonic()
            while time.monotonic() < t_in + 10.0 and not any(not f["armed"] for f in b.frames(t_in)):
                b.send(0.05)
            zero = next(f for f in b.frames(t_in) if not f["armed"])
            print(f"intruder -> zero-thrust frame after {(zero['t'] - t_in) * 1e3:.0f} ms (discovery included)")
            assert b.said("intruder"), b.statuses[-3:]
    assert not b.frames()[-1]["armed"]  # the driver's last frame on its way out: disarmed


def test_a_stalled_driver_leaves_the_electronics_to_stop_on_their_own_timeout(tmp_path):
    """SIGSTOP the armed driver mid-stream: no more frames reach the bus, and the emulated
    electronics zero their thrust esc_timeout after the last one, by their own clock."""
    with ThrusterBench(tmp_path, new_domain_id(), vehicle=YAML) as b:
        b.send(0.3)
        # arm_until: on a loaded machine the first 0.3 s of commands can all precede discovery
        # (CI, 2026-12-23: 'refused: no valid thrusters/command within 0.2 s')
        t_arm = time.monotonic()
        res = b.arm_until()
        assert res.success, res.message
        assert b.armed_on_bus(t_arm) is not None
        b.send(0.5)
        os.killpg(b.driver.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        b.send(0.8)  # the controller goes on; the driver does not
        frames = b.frames()
        last = frames[-1]["t"]
        assert last < stopped + 0.05 and frames[-1]["armed"]  # the last frame before the stop was armed
        before = [x for x in b.thrust_states() if x["t"] < last]
        assert before[-1]["thrust"][0] == pytest.approx(WANT[0], rel=0.05)
        off = next(x for x in b.thrust_states(last) if x["no_command"])
        print(f"stalled driver -> electronics' timeout after {(off['t'] - last) * 1e3:.0f} ms")
        assert ESC_TIMEOUT <= off["t"] - last <= ESC_TIMEOUT + 0.15
        tail = b.thrust_states(last + ESC_TIMEOUT + 0.4)
        assert tail and max(abs(v) for v in tail[-1]["thrust"]) < 0.05


def test_each_thruster_has_its_own_diagnostic_status(tmp_path):
    """thruster_driver/<thruster> on /diagnostics, from the telemetry: a stalled thruster (the
    emulator holds vrt_bow_starboard at zero speed) is ERROR 'stalled' with its values, the others
    OK with their speed; and arming is refused while a thruster reports a fault."""
    with ThrusterBench(tmp_path, new_domain_id(), vehicle=YAML, emulator=("--stalled", "2")) as b:
        end = time.monotonic() + 10.0
        while len(b.parts) < 5 and time.monotonic() < end:
            b.send(0.1)
        names = [t.name for t in b.vehicle.thrusters]
        assert sorted(b.parts) == sorted(names), b.parts
        level, message, values = b.parts["vrt_bow_starboard"]
        assert (level, message) == (2, "stalled") and values["faults"] == "1" and values["speed_rpm"] == "0"
        assert all(b.parts[n][0] == 0 and b.parts[n][1] == "ok" for n in names if n != "vrt_bow_starboard")
        assert set(b.parts["propeller"][2]) == {"speed_rpm", "current_a", "temperature_c", "faults"}
        res = b.arm()
        assert not res.success and "vrt_bow_starboard: stalled" in res.message
