"""Thrust <-> throttle through a thruster's calibration (ll_description's ThrustCurve): the one
mapping the driver inverts and the electronics model applies. Pure."""

from __future__ import annotations

import numpy as np

from ll_description.core.vehicle import ThrustCurve


def speed_for_throttle(c: ThrustCurve, throttle) -> np.ndarray:
    """Steady normalised speed in [-1, 1] of a throttle in [-1, 1]: zero inside the deadband."""
    thr = np.clip(np.asarray(throttle, dtype=float), -1.0, 1.0)
    mag = np.maximum(np.abs(thr) - c.deadband, 0.0) / (1.0 - c.deadband)
    return np.sign(thr) * mag


def thrust_for_speed(c: ThrustCurve, speed) -> np.ndarray:
    """Thrust [N] at a normalised speed: k_forward s^2 forward, -k_reverse s^2 in reverse."""
    s = np.asarray(speed, dtype=float)
    return np.where(s >= 0.0, c.k_forward * s * s, -c.k_reverse * s * s)


def throttle_for_thrust(c: ThrustCurve, thrust) -> np.ndarray:
    """The throttle whose steady thrust is `thrust` [N] (zero thrust: zero throttle, not the
    deadband's edge); beyond the curve's reach: full throttle."""
    t = np.asarray(thrust, dtype=float)
    k = np.where(t >= 0.0, c.k_forward, c.k_reverse)
    s = np.minimum(np.sqrt(np.abs(t) / k), 1.0)
    return np.where(t == 0.0, 0.0, np.sign(t) * (c.deadband + (1.0 - c.deadband) * s))
