"""fusion_node: lateral_line/pressure (18 modules) -> lateral_line/wrench, the estimated
hydrodynamic wrench on the hull in base_link, stamped with the pressure sample it came from.

The hydrostatic head is removed for the attitude of imu/data (REP-145: orientation of base_link in a
z-up world frame) at the sample's stamp (interpolated, within attitude_tolerance; a sample newer
than the newest attitude is held up to attitude_wait wall seconds for the next one). With no
attitude in tolerance the level head is removed, with a WARN, and the head's error for
+-fallback_tilt_std is added to the published covariance.

A cloud that cannot be used (wrong fields, unknown or repeated modules, ports that disagree with
the vehicle YAML, a stale stamp, too few valid modules) is dropped with a log line and a
diagnostic; a module whose reading is NaN, missing or flagged invalid is left out of the fit.
Nothing non-finite is ever published.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import AccelWithCovarianceStamped, WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, PointCloud2

from ll_common.delivery import wait_matched
from ll_common.diagnostics import ERROR, OK, WARN, Diagnostics, LogThrottle
from ll_common.endpoints import publisher, reusable, subscription
from ll_common.interfaces import IMU, LL_WRENCH, LL_WRENCH_COV, PRESSURE
from ll_common.messages import wrench_msg
from ll_common.node_main import main_for
from ll_common.parameters import VEHICLE_CONFIG, Param, declare, params_of, vehicle_from_param
from ll_common.time_checks import TIME_PARAMS, stamp_check, stamp_ns, watch_clock
from ll_description.core.frames import quaternion_to_roll_pitch
from ll_description.core.kernels import all_finite
from ll_fusion.core.attitude import AttitudeBuffer
from ll_fusion.core.fusion import DEFAULT_TILT_STD, FusionSettings, InsufficientModules, LateralLineFusion
from ll_sensors.core.cloud import FAULTS, CloudError, ModuleMatcher

PARAMS = [
    VEHICLE_CONFIG,
    *params_of(FusionSettings),
    Param("position_tolerance", 0.002, "a port may differ from the vehicle YAML by this much [m]", lo=0.0, hi=1.0),
    Param("base_frame", "base_link", "frame the clouds and imu/data must be in, and of the wrench"),
    Param("imu_topic", IMU.name, "sensor_msgs/Imu with the attitude of base_link (REP-145)"),
    Param(
        "attitude_tolerance",
        0.02,
        "use attitude samples at most this far from a pressure sample's stamp [s]",
        lo=0.0,
        hi=10.0,
    ),
    Param(
        "attitude_wait",
        0.05,
        "wall seconds to hold a pressure sample newer than the newest attitude for the next one",
        lo=0.0,
        hi=10.0,
    ),
    Param(
        "fallback_tilt_std",
        DEFAULT_TILT_STD,
        "no attitude in tolerance: the level head is removed and its error for this roll and pitch "
        "[rad, 1 sigma] is added to the covariance",
        lo=0.0,
        hi=1.5,
    ),
    Param(
        "quaternion_tolerance",
        1e-3,
        "refuse an imu/data orientation whose norm differs from 1 by more",
        lo=1e-9,
        hi=0.5,
    ),
    *TIME_PARAMS,
    Param(
        "unobserved_variance",
        1e6,
        "variance published for components the lateral line does not sense (surge, roll)",
        lo=0.0,
        hi=1e300,
    ),
]


_DIAG6 = np.diag_indices(6)  # the covariance's diagonal (made once: 2 us a call)


class FusionNode(Node):
    def __init__(self) -> None:
        super().__init__("fusion_node")
        self.diag = Diagnostics(self)
        self.log_ok = LogThrottle()  # no rclpy logger call per frame (docs/benchmarks.md)
        p = self.p = declare(self, PARAMS)
        self.vehicle = vehicle_from_param(p.vehicle_config)
        self.fusion = LateralLineFusion(self.vehicle, p.axial_fit, p.fallback_tilt_std)
        v = self.vehicle
        self.match = ModuleMatcher(v.module_ids, v.port_positions(), p.position_tolerance, v.sensor.full_scale)
        self.pub = publisher(self, LL_WRENCH)
        # No WrenchWithCovariance in common_interfaces: the same wrench with its 6x6 covariance in an
        # AccelWithCovarianceStamped, accel.linear = force (N), accel.angular = torque (N m).
        self.pub_cov = publisher(self, LL_WRENCH_COV)
        # filled per sample (docs/decisions.md, "Message objects on the per-frame path"); the wrench is
        # handed to the controller itself in the composed vehicle, so a new one there
        self._out_cov = AccelWithCovarianceStamped() if reusable(self.pub_cov) else None
        self._out_w = WrenchStamped() if reusable(self.pub) else None
        # imu/data first: when both have a message, the executor takes the attitude before the cloud
        self.attitudes = AttitudeBuffer()
        subscription(self, IMU, self.on_imu, name=p.imu_topic)
        subscription(self, PRESSURE, self.on_cloud)
        self._pending: tuple[PointCloud2, float] | None = None  # a cloud held for its attitude
        if p.attitude_wait > 0:
            period = min(0.01, p.attitude_wait / 2)
            self.create_timer(period, self.flush_pending, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.last_ns: int | None = None
        self._matched = False
        if self.get_parameter("use_sim_time").value:
            watch_clock(self, self.diag, owned=[LL_WRENCH.name, LL_WRENCH_COV.name])
        self.diag.set(OK, "waiting for lateral_line/pressure", force=True)

    def refuse(self, reason: str, counter: str, level: int = WARN) -> None:
        self.diag.count(counter)
        if self.log_ok("pressure_dropped", 1.0):  # one line a second, whatever the reason (as before)
            self.get_logger().warning(f"lateral_line/pressure dropped: {reason}")
        self.diag.set(level, f"dropped sample: {reason}")

    # --- attitude -------------------------------------------------------------------------
    def refuse_imu(self, reason: str, counter: str) -> None:
        self.diag.count(counter)
        if self.log_ok("imu_refused", 1.0):  # one line a second, whatever the reason (as before)
            self.get_logger().warning(f"{self.p.imu_topic} refused: {reason}")
        self.diag.set(WARN, f"{self.p.imu_topic} refused: {reason}")

    def on_imu(self, msg: Imu) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        if msg.header.frame_id != self.p.base_frame:
            return self.refuse_imu(f"frame '{msg.header.frame_id}' is not '{self.p.base_frame}'", "imu_wrong_frame")
        if msg.orientation_covariance[0] == -1.0:  # REP-145 / sensor_msgs: no orientation estimate
            return self.refuse_imu("it carries no orientation (orientation_covariance[0] = -1)", "imu_no_orientation")
        q = msg.orientation
        norm = float(np.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w))
        if not abs(norm - 1.0) <= self.p.quaternion_tolerance:
            return self.refuse_imu(f"orientation is not a unit quaternion (norm {norm:.6g})", "imu_bad_orientation")
        when = stamp_check(self, self.p, t_ns, self.attitudes.newest_ns)
        if when == "future":
            return self.refuse_imu("stamp ahead of the node clock (future_tolerance)", "imu_future_stamps")
        if when == "stale":
            return self.refuse_imu(f"stamp {t_ns * 1e-9:.3f} s is stale (max_age, jump_back)", "imu_stale")
        if when == "jump":
            self.attitudes.clear()
        newest = self.attitudes.newest_ns
        if newest is not None and t_ns <= newest:
            return self.refuse_imu(f"stamp {t_ns * 1e-9:.3f} s is not after the last one", "imu_out_of_order")
        self.attitudes.add(
            t_ns, *quaternion_to_roll_pitch(q.x, q.y, q.z, q.w)
        )  # as received: the offline loop does the same
        if self._pending is not None and t_ns >= stamp_ns(self._pending[0].header.stamp):
            self._take_pending()

    def flush_pending(self) -> None:
        if self._pending is not None and time.monotonic() - self._pending[1] >= self.p.attitude_wait:
            self.diag.count("attitude_wait_expired")
            self._take_pending()

    def _take_pending(self) -> None:
        msg, self._pending = self._pending[0], None
        self.fuse(msg)

    # --- pressure ---------------------------------------------------------------------------
    def on_cloud(self, msg: PointCloud2) -> None:
        if self._pending is not None:  # the next sample came first: fuse the held one as it is
            self._take_pending()
        t_ns = stamp_ns(msg.header.stamp)
        if msg.header.frame_id != self.p.base_frame:
            return self.refuse(f"frame '{msg.header.frame_id}' is not '{self.p.base_frame}'", "wrong_frame")
        when = stamp_check(self, self.p, t_ns, self.last_ns)
        if when == "future":
            ahead = (t_ns - self.get_clock().now().nanoseconds) * 1e-9
            return self.refuse(f"stamp {ahead:.3f} s ahead of the node clock (future_tolerance)", "future_stamps")
        if when == "jump":
            self.get_logger().warning(
                f"time jumped back from {self.last_ns * 1e-9:.3f} s to {t_ns * 1e-9:.3f} s: state reset"
            )
            self.diag.count("time_resets")
            self.last_ns = None
        if when == "stale":
            age = (self.get_clock().now().nanoseconds - t_ns) * 1e-9
            return self.refuse(f"stale: {age:.3f} s old (max_age {self.p.max_age} s)", "stale")
        if self.last_ns is not None and t_ns <= self.last_ns:
            return self.refuse(
                f"stamp {t_ns * 1e-9:.3f} s is not after the last one ({self.last_ns * 1e-9:.3f} s)", "out_of_order"
            )
        if self.p.attitude_wait > 0 and self.attitudes.lookup(t_ns, self._tolerance_ns()).pending:
            self._pending = (msg, time.monotonic())
            return
        self.fuse(msg)

    def _tolerance_ns(self) -> int:
        return int(round(self.p.attitude_tolerance * 1e9))

    def fuse(self, msg: PointCloud2) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        if self.last_ns is not None and t_ns <= self.last_ns:  # a held sample overtaken (cannot happen)
            return self.refuse("overtaken while it waited for its attitude", "out_of_order")
        attitude = self.attitudes.lookup(t_ns, self._tolerance_ns()).attitude
        try:
            readings, variance, valid, fault = self.match.read(msg)
        except CloudError as exc:
            return self.refuse(str(exc), "invalid_clouds")
        n_bad = valid.size - int(np.count_nonzero(valid))
        try:
            res = self.fusion.estimate(
                readings,
                valid=None if n_bad == 0 else valid,
                variance=np.where(np.isfinite(variance), variance, self.fusion.default_variance),
                attitude=attitude,
            )
        except InsufficientModules as exc:
            return self.refuse(str(exc), "insufficient_modules", ERROR)
        if not all_finite(res.wrench):  # cannot happen with finite valid readings; never publish NaN
            return self.refuse("non-finite estimate", "non_finite", ERROR)
        self.last_ns = t_ns
        if not self._matched:
            self._matched = wait_matched(self, [self.pub, self.pub_cov])
        w = wrench_msg(msg.header.stamp, self.p.base_frame, res.wrench, self._out_w)
        self.pub.publish(w)
        c = self._out_cov if self._out_cov is not None else AccelWithCovarianceStamped()
        c.header = w.header
        c.accel.accel.linear.x, c.accel.accel.linear.y, c.accel.accel.linear.z = (
            w.wrench.force.x,
            w.wrench.force.y,
            w.wrench.force.z,
        )
        c.accel.accel.angular.x, c.accel.accel.angular.y, c.accel.accel.angular.z = (
            w.wrench.torque.x,
            w.wrench.torque.y,
            w.wrench.torque.z,
        )
        C = res.covariance
        cov = np.where(np.isfinite(C), C, 0.0)
        d = C.diagonal()
        cov[_DIAG6] = np.where(np.isfinite(d), d, self.p.unobserved_variance)
        c.accel.covariance = cov.ravel()  # float64[36]: the array itself, not 36 checked floats
        self.pub_cov.publish(c)
        self.diag.count("samples")
        problems = []
        if n_bad:
            ids = self.vehicle.module_ids
            bad = [f"{int(ids[i])} ({FAULTS[int(fault[i])]})" for i in np.flatnonzero(fault)]
            for i in np.flatnonzero(fault):  # per module and reason, on /diagnostics
                self.diag.count(f"excluded.module_{int(ids[i])}.{FAULTS[int(fault[i])]}")
            self.diag.count("samples_with_invalid_modules")
            problems.append(f"fitted without module(s) {', '.join(bad)}")
        if attitude is None:
            self.diag.count("level_fallback")
            text = (
                f"no {self.p.imu_topic} within {self.p.attitude_tolerance} s of the sample: level head removed, "
                f"covariance inflated for +-{self.p.fallback_tilt_std:.3f} rad of roll and pitch"
            )
            if self.log_ok("level_fallback", 5.0):
                self.get_logger().warning(text)
            problems.append(text)
        self.diag.set(WARN if problems else OK, "; ".join(problems) or "ok", stamp=msg.header.stamp)


def main(args: list[str] | None = None) -> int:
    return main_for("fusion_node", FusionNode, args)


if __name__ == "__main__":
    sys.exit(main())
