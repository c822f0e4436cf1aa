"""thruster_driver: thrusters/command -> the thruster bus, failing safe (docs/hardware.md).

Each accepted command goes out at once as a command frame (ll_thrusters.core.wire), and a monotonic
timer writes one every `period` in which none went out (so the frames never stop), with the
throttle that gives each thruster its commanded thrust through its calibration (the vehicle
YAML's `esc`), or zero throttle, disarmed, whenever the fail-safe says so (ll_thrusters.core.
failsafe): it starts disarmed, ~/arm (std_srvs/SetBool) arms, the watchdog disarms on a stale
stream, bad commands are refused, and a publisher of thrusters/command not in the allow-list
disarms it. It reads the telemetry frames back and publishes thrusters/state (SI) and its
diagnostics (per thruster: speed, current, temperature, faults). If the port vanishes it says so
and reopens it every reconnect_period; the electronics' own timeout holds the thrusters at zero
meanwhile."""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from ll_common.diagnostics import ERROR, OK, WARN, Diagnostics, LogThrottle
from ll_common.endpoints import publisher, subscription
from ll_common.interfaces import COMMAND, THRUSTER_STATE
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, ParameterError, declare, vehicle_from_param
from ll_common.time_checks import stamp_ns
from ll_thrusters.core.curve import throttle_for_thrust, thrust_for_speed
from ll_thrusters.core.failsafe import GuardConfig, ThrusterGuard
from ll_thrusters.core.wire import FAULTS, TELEMETRY, BusDecoder, encode_command

PARAMS = [
    Param("port", "", "serial device of the thruster bus (e.g. /dev/ttyUSB1, or thruster_emulator's --link)"),
    Param("baud", 921600, "baud rate", lo=1200, hi=12_000_000),
    VEHICLE_CONFIG,
    Param(
        "period",
        0.01,
        "a command frame at least every period (and one per accepted command) [s, monotonic]",
        lo=1e-3,
        hi=1.0,
    ),
    Param("command_timeout", 0.2, "no valid command this long: zero thrust, disarmed [s, monotonic]", lo=1e-3, hi=10.0),
    Param("max_age", 0.1, "a command stamped longer ago than this is refused [s]", lo=1e-3, hi=10.0),
    Param("future_tolerance", 0.02, "a command stamped further ahead than this is refused [s]", lo=1e-4, hi=10.0),
    Param("refusal_limit", 5, "refused commands in a row that trip the watchdog", lo=1, hi=1000),
    Param(
        "allowed_publishers",
        ["controller_node"],
        "node names that may publish thrusters/command; another one: zero thrust, disarmed, ERROR naming it",
    ),
    Param(
        "publisher_check_period",
        0.01,
        "how often the publishers of thrusters/command are checked [s]",
        lo=1e-3,
        hi=10.0,
    ),
    Param("telemetry_timeout", 0.5, "no telemetry this long: arming refused, WARN [s]", lo=1e-3, hi=60.0),
    Param("reconnect_period", 0.5, "how often a lost port is reopened [s, wall]", lo=0.01, hi=60.0),
]


class ThrusterDriver(Node):
    def __init__(self) -> None:
        super().__init__("thruster_driver")
        self.diag = Diagnostics(self, hardware_id="thruster_bus")
        self.log_ok = LogThrottle()
        p = self.p = declare(self, PARAMS)
        if not p.port:
            raise ParameterError("parameter 'port': give the serial device of the thruster bus")
        self.vehicle = vehicle_from_param(p.vehicle_config)
        missing = [t.name for t in self.vehicle.thrusters if t.curve is None]
        if missing:
            raise ParameterError(f"parameter 'vehicle_config': no esc calibration for {', '.join(missing)}")
        lo, hi = self.vehicle.thruster_limits()
        try:
            cfg = GuardConfig(
                tuple(self.vehicle.thruster_names),
                lo,
                hi,
                command_timeout=p.command_timeout,
                max_age=p.max_age,
                future_tolerance=p.future_tolerance,
                refusal_limit=p.refusal_limit,
                allowed_publishers=tuple(n for n in p.allowed_publishers if n),
            )
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.guard = ThrusterGuard(cfg)
        self.curves = [t.curve for t in self.vehicle.thrusters]
        self.decoder = BusDecoder(len(self.curves), TELEMETRY)
        self.telemetry = None
        self.telemetry_at: float | None = None
        self.seq = 0
        self.serial = None
        self.last_open_try = -math.inf
        self._said = None
        self._last_check = -math.inf
        self._sent_at = -math.inf
        self.command_topic = self.resolve_topic_name(COMMAND.name)
        self.pub_state = publisher(self, THRUSTER_STATE)
        subscription(self, COMMAND, self.on_command)
        self.create_service(SetBool, "~/arm", self.on_arm)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.period, self.tick, clock=wall)
        self.create_timer(1.0, self.report, clock=wall)
        self.diag.set(WARN, "disarmed (starting): ~/arm to arm", force=True)

    # --- inputs ---------------------------------------------------------------------------
    def on_command(self, msg: JointState) -> None:
        ok, why = self.guard.command(
            list(msg.name),
            list(msg.effort),
            stamp_ns(msg.header.stamp),
            self.get_clock().now().nanoseconds,
            time.monotonic(),
        )
        if ok:  # on the bus now, not at the next period: the timer only keeps the frames flowing
            self.send()
            return
        if self.log_ok("refused", 1.0):
            self.get_logger().warning(f"thrusters/command refused: {why}")
        self.diag.counters.update({f"refused_{k}": v for k, v in self.guard.refused.items()})

    def faults(self, now: float) -> list[str]:
        """Thruster faults from the last telemetry; no telemetry for telemetry_timeout is one."""
        if self.telemetry is None or now - self.telemetry_at > self.p.telemetry_timeout:
            return [f"no telemetry for {self.p.telemetry_timeout:g} s"]
        out = []
        for name, bits in zip(self.vehicle.thruster_names, self.telemetry.faults):
            out += [f"{name}: {FAULTS[b]}" for b in FAULTS if int(bits) >> b & 1 and FAULTS[b] != "no_command"]
        return out

    def on_arm(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        now = time.monotonic()
        resp.success, resp.message = self.guard.arm(bool(req.data), now, self.faults(now) if req.data else None)
        self.get_logger().info(f"~/arm {req.data}: {resp.message}")
        return resp

    # --- the bus --------------------------------------------------------------------------
    def open_port(self) -> None:
        import serial

        now = time.monotonic()
        if now - self.last_open_try < self.p.reconnect_period:
            return
        self.last_open_try = now
        try:
            self.serial = serial.Serial(self.p.port, self.p.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError) as exc:
            self.serial = None
            self.diag.set(ERROR, f"cannot open {self.p.port}: {exc}")

    def _lost(self, exc: Exception) -> None:
        self.get_logger().warning(f"{self.p.port} lost: {exc}")
        self.diag.count("port_lost")
        self.diag.set(ERROR, f"{self.p.port} lost: {exc} (the electronics' own timeout holds zero thrust)")
        try:
            self.serial.close()
        except Exception:  # noqa: BLE001 - closing a port that is gone
            pass
        self.serial = None

    def tick(self) -> None:
        """The period's frame, unless a command's own went out in the last half period."""
        if time.monotonic() - self._sent_at >= 0.5 * self.p.period:
            self.send()

    def send(self) -> None:
        import serial

        now = self._sent_at = time.monotonic()
        if now - self._last_check >= self.p.publisher_check_period:
            self._last_check = now
            nodes = [i.node_name for i in self.get_publishers_info_by_topic(self.command_topic)]
            why = self.guard.publishers([n for n in nodes if n != self.get_name()], now)
            if why and self.log_ok("intruder", 1.0):
                self.get_logger().error(why)
        thrust = self.guard.output(now)
        throttle = np.array([float(throttle_for_thrust(c, f)) for c, f in zip(self.curves, thrust)])
        self.seq += 1
        frame = encode_command(self.seq, self.guard.armed, throttle)
        if self.serial is None:
            self.open_port()
        if self.serial is not None:
            try:
                self.serial.write(frame)
                data = self.serial.read(65536)
            except (serial.SerialException, OSError) as exc:
                self._lost(exc)
                data = b""
            for t in self.decoder.feed(data):
                self.telemetry, self.telemetry_at = t, now
                self.publish_state(t)
        state = (self.guard.armed, self.guard.tripped)
        if state != self._said:
            self._said = state
            if self.guard.armed:
                self.diag.set(OK, "armed", force=True)
            else:
                level = WARN if self.guard.tripped.startswith(("starting", "disarmed on request")) else ERROR
                self.diag.set(level, f"disarmed: {self.guard.tripped}", force=True)
                if level == ERROR:
                    self.get_logger().error(f"disarmed: {self.guard.tripped}")

    def publish_state(self, t) -> None:
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.vehicle.thruster_names)
        rpm = np.asarray(t.speed_rpm, dtype=float)
        msg.velocity = (rpm * (2.0 * math.pi / 60.0)).tolist()
        msg.effort = [float(thrust_for_speed(c, r / c.max_speed)) for c, r in zip(self.curves, rpm)]
        self.pub_state.publish(msg)

    def report(self) -> None:
        self.diag.counters.update(self.decoder.stats.as_dict())
        self.diag.counters.update({f"refused_{k}": v for k, v in self.guard.refused.items()})
        t = self.telemetry
        stale = t is None or time.monotonic() - self.telemetry_at > self.p.telemetry_timeout
        for i, name in enumerate(self.vehicle.thruster_names):  # one status per thruster
            if stale:
                self.diag.parts[name] = (WARN, f"no telemetry for {self.p.telemetry_timeout:g} s", {})
                continue
            bits = int(t.faults[i])
            faults = [FAULTS[b] for b in FAULTS if bits >> b & 1]
            hard = [f for f in faults if f != "no_command"]
            level = ERROR if hard else WARN if faults else OK
            self.diag.parts[name] = (
                level,
                ", ".join(faults) if faults else "ok",
                {
                    "speed_rpm": round(float(t.speed_rpm[i])),
                    "current_a": round(float(t.current_a[i]), 3),
                    "temperature_c": round(float(t.temperature_c[i]), 2),
                    "faults": bits,
                },
            )
        if t is not None:
            for i, name in enumerate(self.vehicle.thruster_names):
                self.diag.counters[f"{name}.speed_rpm"] = round(float(t.speed_rpm[i]))
                self.diag.counters[f"{name}.current_a"] = round(float(t.current_a[i]), 3)
                self.diag.counters[f"{name}.temperature_c"] = round(float(t.temperature_c[i]), 2)
                self.diag.counters[f"{name}.faults"] = int(t.faults[i])
        self.diag.publish()

    def close(self) -> None:
        if self.serial is not None:
            try:  # a last disarmed zero frame: the electronics stop now, not after their timeout
                self.serial.write(encode_command(self.seq + 1, False, np.zeros(len(self.curves))))
                self.serial.close()
            except Exception:  # noqa: BLE001 - the port may be gone
                pass


def main(args: list[str] | None = None) -> int:
    return main_for("thruster_driver", ThrusterDriver, args)


if __name__ == "__main__":
    sys.exit(main())
