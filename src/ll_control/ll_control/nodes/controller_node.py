"""controller_node: odom (+ lateral_line/wrench) -> thrusters/command, control/wrench, reference.

The controller is chosen by the parameter `controller` (rise_ll, rise_baseline, pd_ll); the
baseline does not subscribe to the lateral line at all. Inputs are paired by stamp
(input_sync: exact, for the lockstep sim and replays: each odom waits for the wrench of the same
sample) or take the newest wrench no older than wrench_timeout (input_sync: latest, on the vehicle).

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
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ll_control.core.allocation import ThrusterAllocator
from ll_control.core.controllers import (CONTROLLERS, ControllerSettings, PdGains, RiseGains, desired_body_velocity,
                                         make_controller)
from ll_control.core.trajectory import SineSway
from ll_description.core.frames import quaternion_to_yaw
from ll_common.ros_util import (DATA_QOS, ERROR, OK, VEHICLE_CONFIG, WARN, declare, Diagnostics, main_for,
                                 odometry_msg, Param, ParameterError, stamp_ns, vehicle_from_param, wrench_msg)

PARAMS = [
    VEHICLE_CONFIG,
    Param("controller", "rise_ll", "control law", choices=CONTROLLERS),
    Param("control_period", 0.01, "period of the discrete control law [s] (= the sim's)", lo=1e-4, hi=1.0),
    Param("K_s", 25.0, "RISE gain K_s (eq. 8)", lo=1e-6, hi=1e6),
    Param("alpha", 1.0, "RISE filtered-error gain alpha (s = e_dot + alpha e)", lo=1e-6, hi=1e6),
    Param("beta", 1.0, "RISE sign gain beta (eq. 8)", lo=0.0, hi=1e6),
    Param("Gamma", 1.0, "adaptation gain Gamma (eq. 9)", lo=0.0, hi=1e6),
    Param("pd_kp", list(PdGains().K_p), "PD proportional gains [x, y, psi] (N/m, N/m, N m/rad)", lo=0.0, hi=1e6, length=3),
    Param("pd_kd", list(PdGains().K_d), "PD derivative gains [x, y, psi]", lo=0.0, hi=1e6, length=3),
    Param("baseline_nominal_damping", True, "baseline: start the quadratic damping estimates at the textbook drag"),
    Param("nominal_speed", math.pi / 10, "baseline: speed for the a-priori drag coefficient [m/s]", lo=1e-3, hi=10.0),
    Param("trajectory_amplitude", 1.0, "eta_d = [A sin(pi t / T), 0, heading]: A [m]", lo=0.0, hi=1e4),
    Param("trajectory_half_period", 10.0, "T [s]", lo=1e-3, hi=1e6),
    Param("trajectory_heading", math.pi / 2, "heading psi_d [rad]", lo=-math.pi, hi=math.pi),
    Param("input_sync", "exact", "exact: pair odom and wrench by stamp; latest: newest wrench within wrench_timeout",
          choices=("exact", "latest")),
    Param("wrench_timeout", 0.1, "a wrench older than this (odom stamp minus wrench stamp) is stale [s]", lo=0.0, hi=60.0),
    Param("pair_timeout", 0.5, "exact: wall seconds an odom sample waits for its wrench before the fallback law runs",
          lo=0.0, hi=60.0),
    Param("fallback", True, "a lateral-line law falls back to the baseline RISE law on stale lateral-line data"),
    Param("max_pending", 100, "exact: samples kept while waiting for their partner", lo=1, hi=100000),
    Param("odom_frame", "odom", "frame of the reference pose"),
    Param("base_frame", "base_link", "frame of the wrenches"),
]


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__("controller_node")
        self.diag = Diagnostics(self)
        p = self.p = declare(self, PARAMS)
        self.vehicle = vehicle_from_param(p.vehicle_config)
        settings = ControllerSettings(rise=RiseGains(p.K_s, p.alpha, p.beta, p.Gamma),
                                      pd=PdGains(tuple(p.pd_kp), tuple(p.pd_kd)),
                                      nominal_speed=p.nominal_speed, baseline_nominal_damping=p.baseline_nominal_damping)
        try:
            self.ctrl = make_controller(p.controller, self.vehicle, p.control_period, settings)
            self.traj = SineSway(p.trajectory_amplitude, p.trajectory_half_period, p.trajectory_heading)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.alloc = ThrusterAllocator(self.vehicle.thruster_matrix(), *self.vehicle.thruster_limits())
        self.names = self.vehicle.thruster_names
        self.pub_cmd = self.create_publisher(JointState, "thrusters/command", DATA_QOS)
        self.pub_wrench = self.create_publisher(WrenchStamped, "control/wrench", DATA_QOS)
        self.pub_ref = self.create_publisher(Odometry, "reference", DATA_QOS)
        self.create_subscription(Odometry, "odom", self.on_odom, DATA_QOS)
        self.uses_ll = self.ctrl.uses_lateral_line
        self.backup = None
        if self.uses_ll:
            self.create_subscription(WrenchStamped, "lateral_line/wrench", self.on_wrench, DATA_QOS)
            if p.fallback:
                self.backup = make_controller("rise_baseline", self.vehicle, p.control_period, settings)
                from rclpy.clock import Clock, ClockType
                self.create_timer(0.02, self.check_pending, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.in_fallback = False
        self.outage_from = -1               # stamp of the last wrench before the outage
        self.pending_since: dict[int, float] = {}
        self.odom: dict[int, Odometry] = {}
        self.wrench: dict[int, np.ndarray] = {}
        self.latest_wrench: tuple[int, np.ndarray] | None = None
        self.last_ns: int | None = None
        self.diag.set(OK, f"{p.controller}: waiting for odom", force=True)

    def on_wrench(self, msg: WrenchStamped) -> None:
        t = stamp_ns(msg.header.stamp)
        f, m = msg.wrench.force, msg.wrench.torque
        w = np.array([f.x, f.y, m.z])
        if not np.all(np.isfinite(w)) or msg.header.frame_id != self.p.base_frame:
            self.diag.count("invalid_wrenches")
            self.diag.set(WARN, "lateral_line/wrench refused (non-finite or wrong frame)")
            return
        self.latest_wrench = (t, w)
        if self.p.input_sync == "exact":
            if self.last_ns is not None and t <= self.last_ns:
                self.diag.count("late_wrenches")
                return
            self.wrench[t] = w
            if t in self.odom:
                self.compute(t, self.odom.pop(t), self.wrench.pop(t))
            self._trim()

    def on_odom(self, msg: Odometry) -> None:
        t = stamp_ns(msg.header.stamp)
        if self.last_ns is not None and t <= self.last_ns:
            self.diag.count("out_of_order_odom")
            self.diag.set(WARN, f"odom at {t * 1e-9:.3f} s is not after {self.last_ns * 1e-9:.3f} s: dropped")
            return
        if not self.uses_ll:
            return self.compute(t, msg, None)
        lw = self.latest_wrench
        stale = lw is None or (t - lw[0]) * 1e-9 > self.p.wrench_timeout
        if self.in_fallback and (lw is None or lw[0] <= self.outage_from):
            stale = True    # nothing new since the outage began: do not wait for a pair again
        if self.p.input_sync == "latest":
            if not stale:
                return self.compute(t, msg, lw[1])
            return self.stale(t, msg)
        if t in self.wrench:
            self.compute(t, msg, self.wrench.pop(t))
        elif stale and self.in_fallback:
            self.stale(t, msg)          # already on the fallback law: do not wait again
        else:
            self.odom[t] = msg
            self.pending_since[t] = time.monotonic()
        self._trim()

    def check_pending(self) -> None:
        """exact: an odom sample whose wrench has not come within pair_timeout (wall) runs the fallback."""
        now = time.monotonic()
        for t in sorted(self.odom):
            if now - self.pending_since.get(t, now) >= self.p.pair_timeout:
                self.stale(t, self.odom.pop(t))
        for t in [t for t in self.pending_since if t not in self.odom]:
            self.pending_since.pop(t)

    def stale(self, t: int, msg: Odometry) -> None:
        self.diag.count("stale_wrench")
        if self.backup is None:
            self.diag.set(WARN, "no fresh lateral_line/wrench: no command")
            return
        self.compute(t, msg, None)

    def _trim(self) -> None:
        for buf in (self.odom, self.wrench):
            while len(buf) > self.p.max_pending:
                buf.pop(min(buf))
                self.diag.count("unpaired_samples")
        if self.last_ns is not None:
            for buf in (self.odom, self.wrench):
                for k in [k for k in buf if k <= self.last_ns]:
                    buf.pop(k)

    def compute(self, t_ns: int, odom: Odometry, tau_ll: np.ndarray | None) -> None:
        pose, tw = odom.pose.pose, odom.twist.twist
        q = pose.orientation
        eta = np.array([pose.position.x, pose.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])
        nu = np.array([tw.linear.x, tw.linear.y, tw.angular.z])
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            self.diag.count("invalid_odom")
            self.diag.set(WARN, "odom with non-finite values: no command")
            return
        ref = self.traj(t_ns * 1e-9)
        law = self.ctrl
        if self.uses_ll and tau_ll is None:          # stale lateral line: the baseline law
            law = self.backup
            if not self.in_fallback:
                self.in_fallback = True
                self.outage_from = self.latest_wrench[0] if self.latest_wrench else -1
                if hasattr(self.ctrl, "integral"):
                    self.backup.integral = self.ctrl.integral.copy()
                self.diag.count("fallbacks")
                self.get_logger().warning(f"lateral line stale at t = {t_ns * 1e-9:.3f} s: baseline RISE law")
        elif self.in_fallback:
            self.in_fallback = False
            if hasattr(self.ctrl, "integral"):
                self.ctrl.integral = self.backup.integral.copy()
            self.get_logger().info(f"lateral line fresh again at t = {t_ns * 1e-9:.3f} s: {self.p.controller} law")
        out = law.update(ref, eta, nu, tau_ll)
        if not np.all(np.isfinite(out.tau)):
            self.diag.count("non_finite_control")
            self.diag.set(ERROR, "non-finite control output: no command")
            return
        a = self.alloc.solve(out.tau)
        self.last_ns = t_ns
        stamp = odom.header.stamp
        cmd = JointState()
        cmd.header.stamp, cmd.header.frame_id = stamp, self.p.base_frame
        cmd.name = self.names
        cmd.effort = [float(x) for x in a.thrust]
        self.pub_cmd.publish(cmd)
        X, Y, N = out.tau
        self.pub_wrench.publish(wrench_msg(stamp, self.p.base_frame, (X, Y, 0.0, 0.0, 0.0, N)))
        self.pub_ref.publish(odometry_msg(stamp, self.p.odom_frame, self.p.base_frame, ref.eta,
                                          desired_body_velocity(ref)[0], pose.position.z))
        self.diag.count("commands")
        if a.saturated:
            self.diag.count("saturated")
        if self.in_fallback:
            self.diag.set(WARN, "lateral line stale: baseline RISE law (fallback)", stamp=stamp)
        else:
            self.diag.set(OK if not a.saturated else WARN, "ok" if not a.saturated else "thrusters saturated", stamp=stamp)


def main(args: list[str] | None = None) -> int:
    return main_for("controller_node", ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
