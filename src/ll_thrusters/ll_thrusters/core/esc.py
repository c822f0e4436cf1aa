"""A model of the thruster electronics on the thruster bus (what the bus emulator runs): per
thruster a first-order spin-up to the speed its throttle asks for (ThrustCurve), the thrust curve,
and the electronics' own watchdog: no valid command frame for `esc_timeout` -> zero throttle and
the no_command fault bit, whatever the driver does. A frame that is not armed holds zero too.
Faults on request: a stalled thruster (its speed held at zero, the stalled bit). Pure."""

from __future__ import annotations

import math

import numpy as np

from ll_description.core.vehicle import ThrustCurve

from .curve import speed_for_throttle, thrust_for_speed
from .wire import Command, encode_telemetry

STALLED, NO_COMMAND = 1 << 0, 1 << 3


class EscBank:
    """The electronics of n thrusters. Times are the electronics' own clock [s] (monotonic)."""

    def __init__(self, curves: list[ThrustCurve], esc_timeout: float = 0.25, temperature_c: float = 15.0) -> None:
        if not esc_timeout > 0:
            raise ValueError(f"esc_timeout must be > 0 s, got {esc_timeout}")
        self.curves = list(curves)
        self.n = len(self.curves)
        self.esc_timeout = esc_timeout
        self.throttle = np.zeros(self.n)
        self.speed = np.zeros(self.n)  # normalised
        self.armed = False
        self.last_valid: float | None = None  # when the last valid command frame came
        self.last_seq = 0
        self.stalled = np.zeros(self.n, dtype=bool)
        self.temperature_c = np.full(self.n, temperature_c)

    def command(self, frame: Command, now: float) -> None:
        """A command frame that passed the decoder's CRC: it is the valid command from now on."""
        self.armed = frame.armed
        self.throttle = np.where(frame.armed, np.asarray(frame.throttle, dtype=float), 0.0)
        self.last_valid = now
        self.last_seq = frame.seq

    def timed_out(self, now: float) -> bool:
        return self.last_valid is None or now - self.last_valid > self.esc_timeout

    def step(self, now: float, dt: float) -> None:
        """Advance the spin-up by dt [s] at time now."""
        target = np.zeros(self.n)
        if not self.timed_out(now) and self.armed:
            target = np.array([float(speed_for_throttle(c, u)) for c, u in zip(self.curves, self.throttle)])
        for i, c in enumerate(self.curves):
            a = 1.0 - math.exp(-dt / c.time_constant)
            self.speed[i] += a * (target[i] - self.speed[i])
        self.speed[self.stalled] = 0.0

    def thrust(self) -> np.ndarray:
        """The thrust [N] each thruster gives now (the spun-up speed through its curve)."""
        return np.array([float(thrust_for_speed(c, s)) for c, s in zip(self.curves, self.speed)])

    def faults(self, now: float) -> np.ndarray:
        bits = np.where(self.stalled, STALLED, 0).astype(np.uint16)
        if self.timed_out(now):
            bits |= NO_COMMAND
        return bits

    def telemetry(self, now: float) -> bytes:
        rpm = self.speed * np.array([c.max_speed for c in self.curves])
        current = 0.5 + 8.0 * np.abs(self.speed) ** 3  # [A]: idle draw plus the propeller's load
        return encode_telemetry(
            self.last_seq,
            self.armed and not self.timed_out(now),
            self.timed_out(now),
            rpm,
            current,
            self.temperature_c,
            self.faults(now),
        )
