"""controller_node: odom (+ lateral_line/wrench) -> thrusters/command, control/wrench, reference.

The controller is chosen by the parameter `controller` (rise_ll, rise_baseline, pd_ll); the
baseline does not subscribe to the lateral line at all. Inputs are paired by stamp
(input_sync: exact, for the lockstep sim and replays: each odom waits for the wrench of the same
sample), take the newest wrench no older than wrench_timeout (input_sync: latest), or answer each
wrench at once with the newest odom no older than odom_max_age (input_sync: wrench, on the vehicle:
the lateral line's frame clocks the law, and the command carries the frame's stamp).

Fallback: when the lateral line goes stale (no wrench for the odom sample within pair_timeout of
wall time, or the newest wrench is more than wrench_timeout older than the odom sample) or
invalid, a lateral-line law hands over to the baseline RISE law (no lateral line), says so on
/diagnostics, and takes the lateral-line law back with the first fresh wrench. The two RISE laws
hand their integral term over at each switch, so the command does not jump.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ll_common.delivery import wait_matched
from ll_common.diagnostics import ERROR, OK, WARN, Diagnostics
from ll_common.endpoints import publisher, reusable, subscription
from ll_common.interfaces import COMMAND, CONTROL_WRENCH, LL_WRENCH, ODOM, REFERENCE
from ll_common.messages import odometry_msg, wrench_msg
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, ParameterError, declare, params_of, vehicle_from_param
from ll_common.time_checks import TIME_PARAMS, ns_stamp, stamp_check, stamp_ns, watch_clock
from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import (
    CONTROLLERS,
    ControllerSettings,
    desired_body_velocity,
    make_controller,
)
from ll_control.core.supervision import FALLBACK_LAW, INPUT_SYNC, Step, Supervisor, SupervisorConfig
from ll_control.core.trajectory import TRAJECTORY, SineSway, StartedAt
from ll_description.core.frames import quaternion_to_yaw
from ll_description.core.settings import build

PARAMS = [
    VEHICLE_CONFIG,
    Param("controller", "rise_ll", "control law (ll_control.core.controllers.CONTROLLERS)", choices=tuple(CONTROLLERS)),
    *params_of(ControllerSettings),
    *params_of(SineSway, TRAJECTORY),
    Param(
        "input_sync",
        "exact",
        "exact: pair odom and wrench by stamp; latest: each odom with the newest wrench within wrench_timeout; "
        "wrench: each wrench with the newest odom within odom_max_age (odom alone while the lateral line is stale)",
        choices=INPUT_SYNC,
    ),
    Param(
        "odom_max_age",
        0.1,
        "input_sync wrench: an odom sample older than this (wrench stamp minus odom stamp) is stale: no command [s]",
        lo=0.0,
        hi=60.0,
    ),
    Param(
        "wrench_timeout", 0.1, "a wrench older than this (odom stamp minus wrench stamp) is stale [s]", lo=0.0, hi=60.0
    ),
    Param(
        "pair_timeout",
        0.5,
        "exact: wall seconds an odom sample waits for its wrench before the fallback law runs",
        lo=0.0,
        hi=60.0,
    ),
    Param("fallback", True, "a lateral-line law falls back to the baseline RISE law on stale lateral-line data"),
    Param(
        "odom_timeout",
        1.0,
        "say on /diagnostics (WARN, every second) when no odom came for this long [s, wall]",
        lo=0.1,
        hi=3600.0,
    ),
    Param("max_pending", 100, "exact: samples kept while waiting for their partner", lo=1, hi=100000),
    Param(
        "reference_start",
        0.0,
        "the stamp at which the reference's clock starts (t = 0 of eta_d; the start pose held before it) [s]: "
        "0 in the sim, whose stamps start at 0; the mission's start (wall clock) on the vehicle and the HIL bench",
        lo=0.0,
        hi=1e10,
    ),
    Param("odom_frame", "odom", "frame of the reference pose"),
    Param("base_frame", "base_link", "frame of the wrenches"),
    Param(
        "quaternion_tolerance", 1e-3, "refuse an odom orientation whose norm differs from 1 by more", lo=1e-9, hi=0.5
    ),
    *TIME_PARAMS,
]


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__("controller_node")
        self.diag = Diagnostics(self)
        p = self.p = declare(self, PARAMS)
        self.vehicle = vehicle_from_param(p.vehicle_config)
        try:
            settings = build(ControllerSettings, vars(p))
            trajectory = StartedAt(build(SineSway, vars(p), TRAJECTORY), p.reference_start)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None

        def supervisor() -> Supervisor:
            """A fresh supervisor and laws (at start, and when time restarts)."""
            law = make_controller(p.controller, self.vehicle, p.control_period, settings)
            backup = (
                make_controller(FALLBACK_LAW, self.vehicle, p.control_period, settings)
                if law.uses_lateral_line and p.fallback
                else None
            )
            return Supervisor(
                law,
                trajectory,
                backup,
                SupervisorConfig(p.input_sync, p.wrench_timeout, p.pair_timeout, p.max_pending, p.odom_max_age),
                self.vehicle.limits,  # the input gates
            )

        self._last_refusal_log: dict[str, float] = {}
        self._matched = False
        try:
            self.new_supervisor = supervisor
            self.sup = supervisor()
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        law, backup = self.sup.law, self.sup.fallback
        self.alloc = ThrusterAllocator(self.vehicle.thruster_matrix(), *self.vehicle.thruster_limits())
        self.names = self.vehicle.thruster_names
        self.pub_cmd = publisher(self, COMMAND)
        self.pub_wrench = publisher(self, CONTROL_WRENCH)
        self.pub_ref = publisher(self, REFERENCE)
        # One message object per topic, filled for each command (a new Odometry is ~25 us of Python);
        # a new one each time where a node of this process is handed it (the composed sim graph's command).
        self._out_cmd = self._command_msg() if reusable(self.pub_cmd) else None
        self._out_wrench = WrenchStamped() if reusable(self.pub_wrench) else None
        self._out_ref = Odometry() if reusable(self.pub_ref) else None
        subscription(self, ODOM, self.on_odom)
        if law.uses_lateral_line:
            subscription(self, LL_WRENCH, self.on_wrench)
            if backup is not None and p.input_sync == "exact":
                self.create_timer(
                    0.02,
                    lambda: self.publish(self.sup.tick(time.monotonic())),
                    clock=Clock(clock_type=ClockType.STEADY_TIME),
                )
        self.diag.counters["controller"] = p.controller  # in every recording of /diagnostics
        if self.get_parameter("use_sim_time").value:
            watch_clock(self, self.diag, owned=[COMMAND.name, CONTROL_WRENCH.name, REFERENCE.name])
        self.diag.set(OK, f"{p.controller}: waiting for odom", force=True)
        self._last_odom = time.monotonic()
        self.create_timer(1.0, self.watch_odom, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def watch_odom(self) -> None:
        """Without odom for odom_timeout (wall) there is no command: say so every second, WARN,
        so that a missing navigation is seen on /diagnostics and in the bag."""
        quiet = time.monotonic() - self._last_odom
        if quiet >= self.p.odom_timeout:
            text = f"no odom for {quiet:.1f} s: no command"
            self.diag.counters["odom_silence_s"] = round(quiet, 1)
            self.diag.set(WARN, text, force=True)
            self.get_logger().warning(text, throttle_duration_sec=10.0)

    def on_wrench(self, msg: WrenchStamped) -> None:
        f, m = msg.wrench.force, msg.wrench.torque
        if msg.header.frame_id != self.p.base_frame:
            self.sup.counters["invalid_wrenches"] += 1
            self.diag.set(
                WARN, f"lateral_line/wrench refused: frame '{msg.header.frame_id}' is not '{self.p.base_frame}'"
            )
            return self.publish([])
        t_ns = stamp_ns(msg.header.stamp)
        if not self.time_ok(t_ns, LL_WRENCH.name):
            return
        before = self.sup.counters["invalid_wrenches"]
        steps = self.sup.on_wrench(t_ns, np.array([f.x, f.y, m.z]))
        if self.sup.counters["invalid_wrenches"] > before:
            self.diag.set(WARN, "lateral_line/wrench refused (non-finite)")
        self.publish(steps)

    def refuse(self, counter: str, text: str) -> None:
        """Count, log (at most once a second per reason) and report a refused input."""
        self.sup.counters[counter] += 1
        now = time.monotonic()
        if now - self._last_refusal_log.get(counter, -1e9) >= 1.0:
            self._last_refusal_log[counter] = now
            self.get_logger().warning(text)
        self.diag.set(WARN, text)
        self.publish([])

    def time_ok(self, t_ns: int, what: str) -> bool:
        """Refuse a stamp far ahead of the node clock or stale; reset everything when the clock jumped back."""
        when = stamp_check(self, self.p, t_ns, self.sup.last_ns)
        if when == "future":
            self.refuse("future_stamps", f"{what} stamped {t_ns * 1e-9:.3f} s is ahead of the node clock: refused")
            return False
        if when == "stale":
            self.refuse("stale_stamps", f"{what} stamped {t_ns * 1e-9:.3f} s is stale: refused")
            return False
        if when == "jump":
            counters = self.sup.counters
            self.get_logger().warning(
                f"time jumped back from {self.sup.last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s: integral, "
                "adaptive estimates and pending samples reset"
            )
            self.sup = self.new_supervisor()
            self.sup.counters = counters
            self.sup.counters["time_resets"] += 1
        return True

    def on_odom(self, msg: Odometry) -> None:
        pose, tw = msg.pose.pose, msg.twist.twist
        if msg.header.frame_id != self.p.odom_frame or msg.child_frame_id != self.p.base_frame:
            return self.refuse(
                "wrong_frames",
                f"odom refused: frames '{msg.header.frame_id}' -> '{msg.child_frame_id}', expected "
                f"'{self.p.odom_frame}' -> '{self.p.base_frame}'",
            )
        q = pose.orientation
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        if not abs(norm - 1.0) <= self.p.quaternion_tolerance:
            return self.refuse(
                "bad_orientation", f"odom refused: orientation is not a unit quaternion (norm {norm:.6g})"
            )
        t_ns = stamp_ns(msg.header.stamp)
        if not self.time_ok(t_ns, ODOM.name):
            return
        self._last_odom = time.monotonic()
        eta = np.array([pose.position.x, pose.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
        nu = np.array([tw.linear.x, tw.linear.y, tw.angular.z])
        self.publish(self.sup.on_odom(t_ns, eta, nu, time.monotonic(), msg))

    def _command_msg(self) -> JointState:
        """A thrusters/command message with the thrusters' names (its header and effort set per command)."""
        cmd = JointState()
        cmd.name = self.names
        return cmd

    def publish(self, steps: list[Step]) -> None:
        """Allocate and publish each answered sample; the supervisor's counters and log lines go
        to /diagnostics and the log."""
        # One call site per severity: rclpy's logger refuses a call site whose severity changes.
        for level, text in self.sup.log:
            if level == "info":
                self.get_logger().info(text)
                continue
            if level == "warning":
                self.get_logger().warning(text)
            else:
                self.get_logger().error(text)
            self.diag.set(WARN if level == "warning" else ERROR, text)
        self.sup.log.clear()
        for key, n in self.sup.counters.items():
            self.diag.counters[key] = n
        if steps and not self._matched:
            self._matched = wait_matched(self, [self.pub_cmd, self.pub_wrench, self.pub_ref])
        for st in steps:
            a = self.alloc.solve(st.out.tau)
            stamp = ns_stamp(st.t_ns)
            cmd = self._out_cmd if self._out_cmd is not None else self._command_msg()
            cmd.header.stamp, cmd.header.frame_id = stamp, self.p.base_frame
            cmd.effort = [float(x) for x in a.thrust]
            self.pub_cmd.publish(cmd)
            X, Y, N = st.out.tau
            self.pub_wrench.publish(wrench_msg(stamp, self.p.base_frame, (X, Y, 0.0, 0.0, 0.0, N), self._out_wrench))
            self.pub_ref.publish(
                odometry_msg(
                    stamp,
                    self.p.odom_frame,
                    self.p.base_frame,
                    st.ref.eta,
                    desired_body_velocity(st.ref)[0],
                    st.payload.pose.pose.position.z,
                    out=self._out_ref,
                )
            )
            self.diag.count("commands")
            if a.saturated:
                self.diag.count("saturated")
            if st.fallback:
                self.diag.set(WARN, "lateral line stale: baseline RISE law (fallback)", stamp=stamp)
            else:
                self.diag.set(
                    OK if not a.saturated else WARN, "ok" if not a.saturated else "thrusters saturated", stamp=stamp
                )


def main(args: list[str] | None = None) -> int:
    return main_for("controller_node", ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
