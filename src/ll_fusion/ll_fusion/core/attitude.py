"""The vehicle's roll and pitch at a pressure sample's stamp, from a stream of attitude samples
(imu/data). Pure: the node feeds it and asks it.

A pressure sample at t takes the attitude interpolated linearly between the two attitude samples
around t when both lie within `tolerance` of t; only one side within tolerance: that sample. If the
newest attitude is older than t but within tolerance, the answer may still improve (the next
attitude sample brackets t): `lookup` says so with `pending`, and the node can hold the pressure
sample briefly for it.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Lookup:
    attitude: tuple[float, float] | None  # (roll, pitch) [rad]; None: no attitude within tolerance
    pending: bool  # a newer attitude sample would bracket t (worth waiting for)


class AttitudeBuffer:
    def __init__(self, capacity: int = 256) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be >= 2, got {capacity}")
        self.capacity = capacity
        self._t: list[int] = []  # stamps [ns], increasing
        self._att: list[tuple[float, float]] = []

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_ns(self) -> int | None:
        return self._t[-1] if self._t else None

    def clear(self) -> None:
        self._t.clear()
        self._att.clear()

    def add(self, t_ns: int, roll: float, pitch: float) -> None:
        """Append one sample; a stamp not after the newest is a ValueError (the caller decides
        whether time restarted)."""
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            raise ValueError(f"attitude must be finite, got roll {roll}, pitch {pitch}")
        if self._t and t_ns <= self._t[-1]:
            raise ValueError(f"attitude stamp {t_ns} ns is not after the newest ({self._t[-1]} ns)")
        self._t.append(int(t_ns))
        self._att.append((float(roll), float(pitch)))
        if len(self._t) > self.capacity:
            del self._t[0], self._att[0]

    def lookup(self, t_ns: int, tolerance_ns: int) -> Lookup:
        if not self._t:
            return Lookup(None, False)
        i = bisect.bisect_left(self._t, t_ns)
        if i < len(self._t) and self._t[i] == t_ns:
            return Lookup(self._att[i], False)  # an attitude sample of this very stamp
        before = i - 1 if i > 0 and t_ns - self._t[i - 1] <= tolerance_ns else None
        after = i if i < len(self._t) and self._t[i] - t_ns <= tolerance_ns else None
        if before is not None and after is not None:
            t0, t1 = self._t[before], self._t[after]
            w = (t_ns - t0) / (t1 - t0)
            (r0, p0), (r1, p1) = self._att[before], self._att[after]
            dr = math.remainder(r1 - r0, 2.0 * math.pi)  # roll may wrap at +-pi
            return Lookup((r0 + w * dr, p0 + w * (p1 - p0)), False)
        if after is not None:
            return Lookup(self._att[after], False)
        if before is not None:
            return Lookup(self._att[before], i == len(self._t))
        return Lookup(None, False)
