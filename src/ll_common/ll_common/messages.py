"""Builders of the graph's standard messages (wrench, odometry, IMU, the sim's flow view) and message
classes by type name."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu, PointCloud2, PointField

from ll_description.core.frames import body_rates, rpy_to_quaternion


def wrench_msg(stamp: Time, frame_id: str, w6, out: WrenchStamped | None = None):
    """geometry_msgs/WrenchStamped from [Fx, Fy, Fz, Mx, My, Mz]; out: a message to fill instead of
    a new one (every field is written)."""
    w = WrenchStamped() if out is None else out
    w.header.stamp, w.header.frame_id = stamp, frame_id
    w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = float(w6[0]), float(w6[1]), float(w6[2])
    w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = float(w6[3]), float(w6[4]), float(w6[5])
    return w


FLOW_FIELDS = ("x", "y", "z", "u", "v")  # sim/flow's point layout: float64 each, in this order


def flow_cloud_msg(stamp: Time, frame_id: str, x, y, z: float, u, v) -> PointCloud2:
    """sim/flow: the flow (u, v) [m/s] at points (x, y, z) [m] of frame_id, float64 fields FLOW_FIELDS."""
    import numpy as np

    cols = np.column_stack([np.asarray(x, float), np.asarray(y, float), np.full(len(x), float(z)), u, v])
    pc = PointCloud2()
    pc.header.stamp, pc.header.frame_id = stamp, frame_id
    pc.height, pc.width = 1, len(cols)
    pc.fields = [
        PointField(name=n, offset=8 * k, datatype=PointField.FLOAT64, count=1) for k, n in enumerate(FLOW_FIELDS)
    ]
    pc.is_bigendian = False
    pc.point_step, pc.row_step = 8 * len(FLOW_FIELDS), 8 * len(FLOW_FIELDS) * len(cols)
    pc.data = np.ascontiguousarray(cols, dtype="<f8").tobytes()
    pc.is_dense = bool(np.all(np.isfinite(cols)))
    return pc


def odometry_msg(
    stamp: Time, odom_frame: str, base_frame: str, eta, nu, z: float, attitude=(0.0, 0.0), out: Odometry | None = None
):
    """nav_msgs/Odometry of a planar state: pose [x, y, psi] in odom (at height z, with roll and pitch
    `attitude`), twist [u, v, r] in base_link (the planar model's). out: a message this function
    filled before, to fill again instead of a new one (the fields it leaves are the defaults still)."""
    od = Odometry() if out is None else out
    od.header.stamp, od.header.frame_id, od.child_frame_id = stamp, odom_frame, base_frame
    pos, o = od.pose.pose.position, od.pose.pose.orientation
    pos.x, pos.y, pos.z = float(eta[0]), float(eta[1]), float(z)
    o.x, o.y, o.z, o.w = rpy_to_quaternion(float(attitude[0]), float(attitude[1]), float(eta[2]))
    tw = od.twist.twist
    tw.linear.x, tw.linear.y, tw.angular.z = float(nu[0]), float(nu[1]), float(nu[2])
    return od


def imu_msg(stamp: Time, frame: str, attitude, attitude_rate, yaw: float, yaw_rate: float, variance: float):
    """sensor_msgs/Imu as REP-145 describes it: orientation of `frame` relative to a z-up world frame
    (here odom), angular velocity in `frame`; no linear acceleration (covariance[0] = -1)."""
    m = Imu()
    m.header.stamp, m.header.frame_id = stamp, frame
    o = m.orientation
    o.x, o.y, o.z, o.w = rpy_to_quaternion(float(attitude[0]), float(attitude[1]), float(yaw))
    w = body_rates(float(attitude[0]), float(attitude[1]), float(attitude_rate[0]), float(attitude_rate[1]), yaw_rate)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(x) for x in w)
    diag = [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance]
    m.orientation_covariance = diag
    m.angular_velocity_covariance = diag
    m.linear_acceleration_covariance = [-1.0] + [0.0] * 8
    return m


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Type'."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
