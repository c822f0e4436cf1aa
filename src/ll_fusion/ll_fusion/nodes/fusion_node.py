"""fusion_node: lateral_line/pressure (18 modules) -> lateral_line/wrench, the estimated
hydrodynamic wrench on the hull in base_link, stamped with the pressure sample it came from.

A cloud that cannot be used (wrong fields, unknown or repeated modules, ports that disagree with
the vehicle YAML, a stale stamp, too few valid modules) is dropped with a log line and a
diagnostic; a module whose reading is NaN, missing or flagged invalid is left out of the fit.
Nothing non-finite is ever published.
"""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import AccelWithCovarianceStamped, WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from ll_fusion.core.fusion import AXIAL_FITS, InsufficientModules, LateralLineFusion
from ll_sensors.core.cloud import FAULTS, CloudError, match_modules, unpack_msg
from ll_common.ros_util import (
    TIME_PARAMS,
    wait_matched,
    stamp_check,
    watch_clock,
    DATA_QOS,
    ERROR,
    OK,
    VEHICLE_CONFIG,
    WARN,
    declare,
    Diagnostics,
    main_for,
    Param,
    stamp_ns,
    vehicle_from_param,
    wrench_msg,
)

PARAMS = [
    VEHICLE_CONFIG,
    Param(
        "axial_fit",
        "quadratic",
        "fit of a1(x) along the hull ('linear': [39]'s ring-to-ring line)",
        choices=tuple(AXIAL_FITS),
    ),
    Param("max_age", 0.5, "drop a sample older than this against the node clock [s]; 0: no check", lo=0.0, hi=3600.0),
    Param("position_tolerance", 0.002, "a port may differ from the vehicle YAML by this much [m]", lo=0.0, hi=1.0),
    Param("base_frame", "base_link", "frame the clouds must be in, and of the wrench"),
    *TIME_PARAMS,
    Param(
        "unobserved_variance",
        1e6,
        "variance published for components the lateral line does not sense (surge, roll)",
        lo=0.0,
        hi=1e300,
    ),
]


class FusionNode(Node):
    def __init__(self) -> None:
        super().__init__("fusion_node")
        self.diag = Diagnostics(self)
        p = self.p = declare(self, PARAMS)
        self.vehicle = vehicle_from_param(p.vehicle_config)
        self.fusion = LateralLineFusion(self.vehicle, p.axial_fit)
        self.ports = self.vehicle.port_positions()
        self.pub = self.create_publisher(WrenchStamped, "lateral_line/wrench", DATA_QOS)
        # No WrenchWithCovariance in common_interfaces: the same wrench with its 6x6 covariance in an
        # AccelWithCovarianceStamped, accel.linear = force (N), accel.angular = torque (N m).
        self.pub_cov = self.create_publisher(
            AccelWithCovarianceStamped, "lateral_line/wrench_with_covariance", DATA_QOS
        )
        self.create_subscription(PointCloud2, "lateral_line/pressure", self.on_cloud, DATA_QOS)
        self.last_ns: int | None = None
        self._matched = False
        if self.get_parameter("use_sim_time").value:
            watch_clock(self, self.diag)
        self.diag.set(OK, "waiting for lateral_line/pressure", force=True)

    def refuse(self, reason: str, counter: str, level: int = WARN) -> None:
        self.diag.count(counter)
        self.get_logger().warning(f"lateral_line/pressure dropped: {reason}", throttle_duration_sec=1.0)
        self.diag.set(level, f"dropped sample: {reason}")

    def on_cloud(self, msg: PointCloud2) -> None:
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
        if self.p.max_age > 0:
            age = (self.get_clock().now().nanoseconds - t_ns) * 1e-9
            if age > self.p.max_age:
                return self.refuse(f"stale: {age:.3f} s old (max_age {self.p.max_age} s)", "stale")
        if self.last_ns is not None and t_ns <= self.last_ns:
            return self.refuse(
                f"stamp {t_ns * 1e-9:.3f} s is not after the last one ({self.last_ns * 1e-9:.3f} s)", "out_of_order"
            )
        try:
            c = unpack_msg(msg)
            readings, variance, valid, fault = match_modules(
                c,
                self.vehicle.module_ids,
                self.ports,
                self.p.position_tolerance,
                full_scale=self.vehicle.sensor.full_scale,
                with_faults=True,
            )
        except CloudError as exc:
            return self.refuse(str(exc), "invalid_clouds")
        n_bad = int((~valid).sum())
        try:
            res = self.fusion.estimate(
                readings,
                valid=None if n_bad == 0 else valid,
                variance=np.where(np.isfinite(variance), variance, self.vehicle.sensor.noise_std**2),
            )
        except InsufficientModules as exc:
            return self.refuse(str(exc), "insufficient_modules", ERROR)
        if not np.all(np.isfinite(res.wrench)):  # cannot happen with finite valid readings; never publish NaN
            return self.refuse("non-finite estimate", "non_finite", ERROR)
        self.last_ns = t_ns
        if not self._matched:
            self._matched = wait_matched(self, [self.pub, self.pub_cov])
        w = wrench_msg(msg.header.stamp, self.p.base_frame, res.wrench)
        self.pub.publish(w)
        c = AccelWithCovarianceStamped()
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
        cov = np.where(np.isfinite(res.covariance), res.covariance, 0.0)
        cov[np.diag_indices(6)] = np.where(
            np.isfinite(np.diag(res.covariance)), np.diag(res.covariance), self.p.unobserved_variance
        )
        c.accel.covariance = [float(x) for x in cov.ravel()]
        self.pub_cov.publish(c)
        self.diag.count("samples")
        if n_bad:
            ids = self.vehicle.module_ids
            bad = [f"{int(ids[i])} ({FAULTS[int(fault[i])]})" for i in np.flatnonzero(fault)]
            for i in np.flatnonzero(fault):  # per module and reason, on /diagnostics
                self.diag.count(f"excluded.module_{int(ids[i])}.{FAULTS[int(fault[i])]}")
            self.diag.count("samples_with_invalid_modules")
            self.diag.set(WARN, f"fitted without module(s) {', '.join(bad)}", stamp=msg.header.stamp)
        else:
            self.diag.set(OK, "ok", stamp=msg.header.stamp)


def main(args: list[str] | None = None) -> int:
    return main_for("fusion_node", FusionNode, args)


if __name__ == "__main__":
    sys.exit(main())
