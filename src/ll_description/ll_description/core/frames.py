"""The one place where the letter's Fossen notation meets REP-103.

The letter writes eta = [x, y, psi] (inertial) and nu = [u, v, r] (body) with eta_dot = J(eta) nu
(eq. 1b). We use odom (x east, y north, z up) for eta and base_link (x forward, y left, z up) for
nu, with psi counter-clockwise from odom x. Both are right-handed in the plane with psi turning x
towards y, so eq. 1-9 hold unchanged; only the out-of-plane axes (z up, not down) differ from
Fossen's NED/FRD, which matters for heave and pitch (see ll_fusion.core.fusion).

J, up_in_body and body_rates take a scalar or an array of angles (a batch of vehicles) and
broadcast. The quaternion conversions take floats and use math's functions, the C library's, which
the compiled kernels call too (compiled_loop compiles these same functions; the batched loop
applies them vehicle by vehicle): numpy's own arctan2 and arcsin are SIMD approximations on CPUs
with AVX-512, which differ from the C library's in the last bit (1 in 15 arguments), so the nodes'
headings would not be the compiled loop's bit for bit there.
"""

from __future__ import annotations

import math

import numpy as np

from .batch import matrix, stack_last


def J(psi: float | np.ndarray) -> np.ndarray:
    """Velocity transformation body -> inertial for the planar case (letter eq. 1b); shape
    psi.shape + (3, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    z, o = np.zeros_like(c), np.ones_like(c)
    return matrix([[c, -s, z], [s, c, z], [z, z, o]])


def wrap_angle(a):
    """Wrap an angle to [-pi, pi). Plain arithmetic, so that the control laws' kernels compile this
    same function (ll_control.core.controllers) and this module needs no numba: the recorder and
    the drivers import it, and numba's import costs them a second of start-up."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_to_quaternion(psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation psi about z, as geometry_msgs/Quaternion orders them."""
    return (0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion (ZYX convention); exact inverse of yaw_to_quaternion up to rounding."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def through_message(eta: np.ndarray) -> np.ndarray:
    """eta as a node receives it after a round trip through nav_msgs/Odometry (yaw as a quaternion).

    The offline loop calls this so that it does the same arithmetic as the node graph."""
    q = yaw_to_quaternion(float(eta[2]))
    return np.array([float(eta[0]), float(eta[1]), quaternion_to_yaw(*q)])


def rpy_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX, REP-103 fixed axes X-Y-Z)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def quaternion_to_roll_pitch(x: float, y: float, z: float, w: float) -> tuple[float, float]:
    """Roll and pitch (ZYX) of a unit quaternion; independent of the world frame's yaw reference, so
    any z-up world frame of REP-145 gives the same two angles."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(np.minimum(np.maximum(2.0 * (w * y - z * x), -1.0), 1.0))  # (np.clip does not compile on scalars)
    return roll, pitch


def up_in_body(roll, pitch) -> np.ndarray:
    """The world's z (up) axis expressed in base_link for a ZYX attitude (yaw does not enter);
    shape roll.shape + (3,)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    return stack_last(-sp, sr * cp, cr * cp)


def body_rates(roll: float, pitch: float, roll_rate: float, pitch_rate: float, yaw_rate: float) -> np.ndarray:
    """Angular velocity in base_link [p, q, r] from the ZYX Euler rates (what a gyro measures)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    return stack_last(
        roll_rate - yaw_rate * sp,
        pitch_rate * cr + yaw_rate * cp * sr,
        -pitch_rate * sr + yaw_rate * cp * cr,
    )


def through_attitude_message(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) after a round trip through a quaternion message (imu/data, odom), so the
    offline loop does the node graph's arithmetic."""
    q = rpy_to_quaternion(roll, pitch, yaw)
    return (*quaternion_to_roll_pitch(*q), quaternion_to_yaw(*q))


def quaternion_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """a * b, both (x, y, z, w): the rotation b, then a."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )
