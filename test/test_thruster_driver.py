"""The thruster driver through the emulated thruster bus (issue 18): what goes over the bus, read
from the emulator's log of the frames it decoded, not from the driver's own account."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, source_env
from ll_description.core.vehicle import load_vehicle
from ll_thrusters.core.curve import throttle_for_thrust
from rosutil import Listener, counter_of, diagnostics_text, new_domain_id

pytestmark = pytest.mark.ros
YAML = REPO / "src/ll_description/config/cephalobot.yaml"
WANT = [6.0, 4.0, 0.0, 0.0, 5.0]
TIMEOUT, PERIOD = 0.2, 0.01


def _frames(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class Commander:
    """The controller's side: thrusters/command at 100 Hz from the test (a node named controller_node)."""

    def __init__(self, lis: Listener) -> None:
        from sensor_msgs.msg import JointState

        self.lis, self.JointState = lis, JointState
        self.pub = lis.publisher(JointState, "/thrusters/command")
        self.names = load_vehicle(YAML).thruster_names
        self.last = None

    def one(self, effort=WANT) -> None:
        msg = self.JointState()
        msg.header.stamp = self.lis.node.get_clock().now().to_msg()
        msg.name = list(self.names)
        msg.effort = [float(e) for e in effort]
        self.pub.publish(msg)
        self.last = time.monotonic()

    def send(self, seconds: float, effort=WANT) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.one(effort)
            time.sleep(0.01)


def _arm(lis: Listener, on: bool = True):
    from std_srvs.srv import SetBool

    cli = lis.node.create_client(SetBool, "/thruster_driver/arm")
    assert cli.wait_for_service(timeout_sec=20)
    fut = cli.call_async(SetBool.Request(data=on))
    assert lis.wait_until(fut.done, 10)
    return fut.result()


def test_the_driver_fails_safe_on_the_bus(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    from ll_experiment.graph_runner import Graph

    link, log = tmp_path / "thrusters", tmp_path / "bus.jsonl"
    emu = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ll_thrusters.bus_emulator",
            "--link",
            str(link),
            "--vehicle",
            str(YAML),
            "--log",
            str(log),
        ],
        env=source_env(),
    )
    dom = new_domain_id()
    try:
        end = time.monotonic() + 30
        while not link.exists() and time.monotonic() < end:
            time.sleep(0.02)
        with (
            Graph(dom, tmp_path / "logs") as g,
            Listener(dom, {"/diagnostics": DiagnosticArray}, name="controller_node") as lis,
        ):
            g.start(
                "ll_thrusters",
                "thruster_driver",
                {"port": str(link), "vehicle_config": str(YAML), "command_timeout": TIMEOUT, "period": PERIOD},
            )
            cmd = Commander(lis)
            assert lis.wait_until(lambda: lis.node.count_subscribers("/thrusters/command") >= 1, 30)
            # A: disarmed at start: zero-thrust frames, not silence
            t_a = time.monotonic()
            cmd.send(0.5)
            a = [f for f in _frames(log) if f["t"] > t_a]
            assert len(a) > 20 and not any(f["armed"] for f in a) and all(x == 0.0 for f in a for x in f["throttle"])
            # B: armed: each thruster's throttle for its thrust, through its calibration
            res = _arm(lis)
            assert res.success, res.message
            t_b = time.monotonic()
            cmd.send(0.5)
            b = [f for f in _frames(log) if f["t"] > t_b + 0.05]
            want = [float(throttle_for_thrust(t.curve, w)) for t, w in zip(load_vehicle(YAML).thrusters, WANT)]
            assert b and all(f["armed"] for f in b)
            np.testing.assert_allclose(b[-1]["throttle"], want, atol=1.0 / 32767)
            # C: the controller dies (its commands stop): zero frames within command_timeout + a period
            last = cmd.last
            time.sleep(0.6)
            off = next(f for f in _frames(log) if f["t"] > last and not f["armed"])
            delay = off["t"] - last
            print(f"killed controller -> zero-thrust frame after {delay * 1e3:.1f} ms")
            assert TIMEOUT <= delay <= TIMEOUT + PERIOD + 0.1, delay
            assert all(not f["armed"] and max(map(abs, f["throttle"])) == 0 for f in _frames(log) if f["t"] > off["t"])
            # D: arming is refused on a stale stream
            res = _arm(lis)
            assert not res.success and "no valid thrusters/command" in res.message
            # E: a bad command is refused and counted; good ones go on
            cmd.send(0.1)
            assert _arm(lis).success
            cmd.one(effort=[math.nan, 0, 0, 0, 0])
            cmd.send(0.2)
            assert _frames(log)[-1]["armed"]  # one refusal does not trip it
            assert lis.wait_until(lambda: counter_of(lis, "thruster_driver", "refused_non_finite") == "1", 5)
            cmd.send(0.1)
            assert _arm(lis).success  # (the wait let the watchdog disarm it)
            # F: an intruder on thrusters/command: zero thrust and an ERROR that names it
            with Listener(dom, name="intruder") as other:
                from sensor_msgs.msg import JointState

                other.publisher(JointState, "/thrusters/command")
                t_in = time.monotonic()
                feeder_end = time.monotonic() + 3.0
                while time.monotonic() < feeder_end and not any(f["t"] > t_in and not f["armed"] for f in _frames(log)):
                    cmd.send(0.05)
                zero = next(f for f in _frames(log) if f["t"] > t_in and not f["armed"])
                print(f"intruder -> zero-thrust frame after {(zero['t'] - t_in) * 1e3:.0f} ms (discovery included)")
                assert lis.wait_until(
                    lambda: any("intruder" in text and level == 2 for level, _, text in diagnostics_text(lis)), 5
                ), diagnostics_text(lis)[-3:]
            g.stop("thruster_driver")
        # the driver's last frame on the way out: disarmed
        assert not _frames(log)[-1]["armed"]
    finally:
        emu.terminate()
        emu.wait(10)
