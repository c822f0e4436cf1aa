"""The thruster side's faults (issue 18), injected for real on the emulated thruster bus and read
from the frames the emulator decoded and the thrust it reports giving, not from the driver's logs:
a killed controller, a SIGSTOPped driver, an intruder on thrusters/command, bad commands, arming
on a stale stream. `scripts/faults --only thrusters` prints them as rows with the time to zero
thrust; test_thruster_driver runs the same bench."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ll_common.interfaces import COMMAND, DIAGNOSTICS
from ll_description.core.vehicle import default_config_path, load_vehicle
from ll_experiment.graph_runner import Graph, ros_env

COMMAND_TIMEOUT, PERIOD, ESC_TIMEOUT = 0.2, 0.01, 0.25
WANT = (6.0, 4.0, 0.0, 0.0, 5.0)  # [N], the five thrusters in the command's order


def _lines(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class ThrusterBench:
    """The thruster bus emulator, the driver on its pty and a node named controller_node that
    commands at 100 Hz (or another name: an intruder). A context manager: every process started
    is stopped on exit."""

    def __init__(
        self, tmp: Path, domain: int, vehicle: Path | None = None, driver: dict | None = None, emulator: tuple = ()
    ) -> None:
        self.emulator_args = list(emulator)  # more thruster_emulator arguments (its faults)
        self.tmp = Path(tmp)
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.domain = domain
        self.vehicle_path = Path(vehicle or default_config_path())
        self.vehicle = load_vehicle(self.vehicle_path)
        self.link, self.log, self.state = self.tmp / "thrusters", self.tmp / "bus.jsonl", self.tmp / "state.jsonl"
        self.driver_params = {
            "port": str(self.link),
            "vehicle_config": str(self.vehicle_path),
            "command_timeout": COMMAND_TIMEOUT,
            "period": PERIOD,
            **(driver or {}),
        }
        self.last: float | None = None

    def __enter__(self) -> ThrusterBench:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        env = {**os.environ, **ros_env(self.domain)}
        self.emu = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "ll_thrusters.bus_emulator",
                "--link",
                str(self.link),
                "--vehicle",
                str(self.vehicle_path),
                "--log",
                str(self.log),
                "--state",
                str(self.state),
                "--esc-timeout",
                str(ESC_TIMEOUT),
                *self.emulator_args,
            ],
            env=env,
        )
        end = time.monotonic() + 30
        while not self.link.exists() and time.monotonic() < end and self.emu.poll() is None:
            time.sleep(0.02)
        if not self.link.exists():
            self.emu.kill()
            raise RuntimeError("thruster_emulator did not create its pty")
        self.graph = Graph(self.domain, self.tmp / "logs").__enter__()
        self.driver = self.graph.start("ll_thrusters", "thruster_driver", self.driver_params)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = rclpy.create_node("controller_node", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        from ll_common.qos import DATA_QOS

        self.JointState = JointState
        self.pub = self.node.create_publisher(JointState, COMMAND.resolved(), DATA_QOS)
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import SetBool

        from ll_common.qos import DIAG_QOS

        self.arm_client = self.node.create_client(SetBool, "/thruster_driver/arm")
        self.counters: dict[str, str] = {}  # the driver's latest /diagnostics counters
        self.statuses: list[tuple[int, str]] = []  # its (level, message) as they came
        self.parts: dict[str, tuple[int, str, dict]] = {}  # per thruster: its latest (level, message, values)
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diag, DIAG_QOS)
        end = time.monotonic() + 30
        while self.node.count_subscribers(COMMAND.resolved()) < 1 and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        return self

    def __exit__(self, *exc) -> None:
        import rclpy

        try:
            os.killpg(self.driver.pid, signal.SIGCONT)  # a stopped driver cannot be terminated
        except (ProcessLookupError, PermissionError):
            pass
        self.graph.__exit__(*exc)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.emu.terminate()
        try:
            self.emu.wait(10)
        except subprocess.TimeoutExpired:
            self.emu.kill()

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.startswith("thruster_driver/"):  # one status per thruster
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                self.parts[st.name.split("/", 1)[1]] = (level, st.message, {kv.key: kv.value for kv in st.values})
            if st.name == "thruster_driver":
                self.counters = {kv.key: kv.value for kv in st.values}
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                self.statuses.append((level, st.message))

    def said(self, words: str, level: int = 2, wait: float = 5.0) -> bool:
        """Whether the driver's /diagnostics said `words` at `level` (2: ERROR) within `wait` s,
        commanding meanwhile. A writer that discovery had not named yet trips the driver as
        _NODE_NAME_UNKNOWN_ first; the status names the node once discovery does."""
        end = time.monotonic() + wait
        while time.monotonic() < end:
            if any(lv == level and words in text for lv, text in self.statuses):
                return True
            self.send(0.05)
        return any(lv == level and words in text for lv, text in self.statuses)

    @contextmanager
    def intruder(self, name: str = "intruder"):
        """Another node publishing thrusters/command (not in the driver's allow-list), while inside."""
        import rclpy

        from ll_common.qos import DATA_QOS

        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=self.domain)
        node = rclpy.create_node(name, context=ctx)
        try:
            node.create_publisher(self.JointState, COMMAND.resolved(), DATA_QOS)
            yield node
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)

    def counter(self, key: str, want: str, wait: float = 3.0) -> str | None:
        """The driver's counter once it reads `want` (it reports every second), else its last value."""
        end = time.monotonic() + wait
        while self.counters.get(key) != want and time.monotonic() < end:
            self.send(0.05)
        return self.counters.get(key)

    # --- the controller's side -------------------------------------------------------------
    def one(self, effort=WANT, stamp_offset: float = 0.0, names: list[str] | None = None) -> None:
        msg = self.JointState()
        now = self.node.get_clock().now().nanoseconds + int(stamp_offset * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
        msg.name = list(names if names is not None else self.vehicle.thruster_names)
        msg.effort = [float(e) for e in effort]
        self.pub.publish(msg)
        self.last = time.monotonic()

    def send(self, seconds: float, effort=WANT) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.one(effort)
            self.ex.spin_once(timeout_sec=0.01)

    def armed_on_bus(self, since: float, timeout: float = 2.0) -> float | None:
        """The emulator's receipt time of the first armed frame after `since` (commanding
        meanwhile), or None: the arming's reply can come before the last disarmed frames the
        driver wrote have been read off the bus."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            f = next((f for f in self.frames(since) if f["armed"]), None)
            if f is not None:
                return f["t"]
            self.send(0.02)
        return None

    def arm_until(self, tries: int = 5):
        """Arm, feeding commands, and ask again (after 0.3 s more of them) while the driver
        refuses: a machine loaded enough to starve the stream for command_timeout refuses once."""
        res = self.arm()
        for _ in range(tries - 1):
            if res.success:
                break
            self.send(0.3)
            res = self.arm()
        return res

    def arm(self, on: bool = True, feed: bool = True):
        """Call ~/arm; with `feed`, the commands go on at 100 Hz meanwhile (as a running controller's
        would: the service's round trip is longer than command_timeout's share of it)."""
        from std_srvs.srv import SetBool

        if not self.arm_client.wait_for_service(timeout_sec=20):
            raise RuntimeError("no /thruster_driver/arm")
        fresh = self.last is not None and time.monotonic() - self.last < COMMAND_TIMEOUT
        fut = self.arm_client.call_async(SetBool.Request(data=on))
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            if feed and fresh:
                self.one()
            self.ex.spin_once(timeout_sec=0.01)
        return fut.result()

    # --- what went over the bus ------------------------------------------------------------
    def frames(self, after: float = -math.inf) -> list[dict]:
        return [f for f in _lines(self.log) if f["t"] > after]

    def thrust_states(self, after: float = -math.inf) -> list[dict]:
        return [s for s in _lines(self.state) if s["t"] > after]

    def first_zero_frame(self, after: float, wait: float = 2.0) -> dict | None:
        end = time.monotonic() + wait
        while time.monotonic() < end:
            f = next((f for f in self.frames(after) if not f["armed"]), None)
            if f is not None:
                return f
            self.ex.spin_once(timeout_sec=0.02)
        return None


@dataclass
class ThrusterRow:
    fault: str
    expected: str
    observed: str
    ok: bool


def thruster_rows(tmp: Path, domain: int) -> list[ThrusterRow]:
    rows: list[ThrusterRow] = []
    with ThrusterBench(tmp / "bench", domain) as b:
        t0 = time.monotonic()
        b.send(0.5)
        start = b.frames(t0)
        rows.append(
            ThrusterRow(
                "thrusters: disarmed at start",
                "zero-thrust frames, not silence",
                f"{len(start)} frames in 0.5 s, {sum(f['armed'] for f in start)} armed",
                len(start) >= 5 and not any(f["armed"] or any(f["throttle"]) for f in start),  # frames, not a rate
            )
        )
        armed_ok = b.arm_until()  # the stream is fresh: this arms
        b.send(0.4)
        last = b.last
        time.sleep(0.5)
        zero = b.first_zero_frame(last)
        delay = (zero["t"] - last) if zero else math.inf
        rows.append(
            ThrusterRow(
                "thrusters: controller killed (commands stop)",
                f"zero thrust within command_timeout + 1 period ({(COMMAND_TIMEOUT + PERIOD) * 1e3:.0f} ms)",
                f"first zero frame {delay * 1e3:.0f} ms after the last command",
                armed_ok.success and COMMAND_TIMEOUT <= delay <= COMMAND_TIMEOUT + PERIOD + 0.1,
            )
        )
        res = b.arm()
        rows.append(
            ThrusterRow(
                "thrusters: arming on a stale stream",
                "refused",
                f"success {res.success}: {res.message}",
                not res.success and "no valid" in res.message,
            )
        )
        for label, key, kwargs in (
            ("NaN", "non_finite", {"effort": (math.nan, 0, 0, 0, 0)}),
            ("wrong length", "wrong_length", {"effort": (1.0, 0, 0, 0)}),
            ("stale stamp (0.5 s old)", "stale", {"stamp_offset": -0.5}),
            ("future stamp (0.5 s ahead)", "future", {"stamp_offset": 0.5}),
        ):
            b.send(1.1)  # a report (every second) since any earlier refusal: the count before
            before = int(b.counters.get(f"refused_{key}", "0"))
            t_arm = time.monotonic()
            b.arm_until()  # the row is about refusals while armed (a loaded machine can refuse an arming)
            t_on = b.armed_on_bus(t_arm)  # armed on the bus (the suite saw disarmed frames still in flight)
            for _ in range(3):  # fewer than refusal_limit: refused, not tripping
                b.one(**kwargs)
            b.send(0.1)
            after = b.frames(t_on) if t_on is not None else []
            kept = bool(after) and all(f["armed"] for f in after)
            throttle = np.round(np.asarray(after[-1]["throttle"]) if after else np.zeros(5), 4)
            counted = int(b.counter(f"refused_{key}", str(before + 3)) or 0) - before
            rows.append(
                ThrusterRow(
                    f"thrusters: {label} command (3 in a row)",
                    "refused and counted; the last valid thrust stays",
                    f"refused_{key} +{counted}; {len(after)} frames after, all armed: {kept}; throttles {throttle.tolist()}",
                    counted == 3 and kept and bool(np.any(throttle)),
                )
            )
        b.send(0.2)
        b.arm_until()
        b.send(0.2)
        os.killpg(b.driver.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        b.send(0.8)
        last_frame = max(f["t"] for f in b.frames())
        off = next((s for s in b.thrust_states(last_frame) if s["no_command"]), None)
        tail = b.thrust_states(last_frame + ESC_TIMEOUT + 0.4)
        delay = (off["t"] - last_frame) if off else math.inf
        rows.append(
            ThrusterRow(
                "thrusters: driver SIGSTOPped",
                f"the electronics stop on their own within esc_timeout ({ESC_TIMEOUT * 1e3:.0f} ms)",
                f"no frame after {max(0.0, last_frame - t_stop) * 1e3:.0f} ms; electronics' timeout "
                f"{delay * 1e3:.0f} ms after the last frame; thrust then {max(abs(v) for v in tail[-1]['thrust']) if tail else math.nan:.2g} N",
                ESC_TIMEOUT <= delay <= ESC_TIMEOUT + 0.15
                and bool(tail)
                and max(abs(v) for v in tail[-1]["thrust"]) < 0.05,
            )
        )
        os.killpg(b.driver.pid, signal.SIGCONT)
        b.send(0.3)
        b.arm_until()
        b.send(0.2)
        with b.intruder():
            t_in = time.monotonic()
            zero = None
            while zero is None and time.monotonic() < t_in + 10.0:
                b.send(0.05)
                zero = next((f for f in b.frames(t_in) if not f["armed"]), None)
            named = b.said("intruder")
            rows.append(
                ThrusterRow(
                    "thrusters: intruder on thrusters/command",
                    "zero thrust, disarmed, an ERROR naming it",
                    f"zero frame {((zero['t'] - t_in) * 1e3) if zero else math.inf:.0f} ms after it appeared "
                    f"(DDS discovery included); ERROR names it: {named}",
                    zero is not None and named,
                )
            )
    return rows
