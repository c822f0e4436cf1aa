"""Reference trajectories eta_d(t) = [x_d, y_d, psi_d] in odom with two time derivatives.

A field may be an (N,) array (a batch of vehicles, scripts/study): the reference is then (N, 3)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ll_description.core.batch import stack_last
from ll_description.core.settings import setting

TRAJECTORY = "trajectory_"  # the prefix of the reference's settings among the controller's parameters


class Reference(NamedTuple):
    eta: np.ndarray  # [x, y, psi]
    eta_dot: np.ndarray
    eta_ddot: np.ndarray


@dataclass(frozen=True)
class SineSway:
    """The letter's eta_d = [A sin(pi t / T), 0, psi_d] with A = 1 m, T = 10 s, psi_d = pi/2 (Sec. IV-B):
    heading north while moving east-west, so the motion is pure sway and so is the flow's push."""

    amplitude: float = setting(1.0, "eta_d = [A sin(pi t / T), y_offset, heading]: A", "m", lo=0.0, hi=1e4)
    half_period: float = setting(10.0, "T (the half period)", "s", lo=1e-3, hi=1e6)
    heading: float = setting(math.pi / 2, "heading psi_d", "rad", lo=-math.pi, hi=math.pi)
    y_offset: float = setting(
        0.0, "y_d: the odom y of the line the sway runs along (0 in the letter)", "m", lo=-1e4, hi=1e4
    )

    def __post_init__(self) -> None:
        if not (np.all(np.isfinite(self.amplitude)) and np.all(np.isfinite(self.heading))):
            raise ValueError("trajectory amplitude and heading must be finite")
        if not (np.ndim(self.half_period) == 0 and self.half_period > 0):
            raise ValueError(f"trajectory half_period must be > 0 s, got {self.half_period}")
        # one vehicle: its amplitude as a float, the same products as the 0-d arrays' below
        one = all(np.ndim(v) == 0 for v in (self.amplitude, self.y_offset, self.heading))
        object.__setattr__(self, "_one", float(self.amplitude) if one else None)

    def __call__(self, t: float) -> Reference:
        if self._one is not None:  # one vehicle, without the batch's stacking (12 us a period on the vehicle)
            (x, y, psi), (x_dot, _, _), (x_ddot, _, _) = sine_sway(
                self._one, math.pi / self.half_period, self.y_offset, self.heading, t
            )
            return Reference(
                np.array((x, 0.0 + y, 0.0 + psi)), np.array((x_dot, 0.0, 0.0)), np.array((x_ddot, 0.0, 0.0))
            )
        a = np.asarray(self.amplitude, dtype=float)
        z = np.zeros_like(a)
        (x, y, psi), (x_dot, _, _), (x_ddot, _, _) = sine_sway(
            a, math.pi / self.half_period, self.y_offset, self.heading, t
        )
        return Reference(stack_last(x, z + y, z + psi), stack_last(x_dot, z, z), stack_last(x_ddot, z, z))


def sine_sway(a, w, y_offset, heading, t):
    """SineSway's (eta_d, eta_d_dot, eta_d_ddot) at t, w = pi / T, as three triples (a may be an
    array: a batch). Plain arithmetic, so that the compiled offline loop (ll_experiment.compiled_loop)
    compiles this same function."""
    sw, cw = math.sin(w * t), math.cos(w * t)
    return (a * sw, y_offset, heading), (a * w * cw, 0.0, 0.0), (-a * w * w * sw, 0.0, 0.0)


@dataclass(frozen=True)
class StartedAt:
    """A reference whose clock starts at the stamp `start` [s] (the run's t = 0): eta_d(t - start),
    and before the start the start pose, held still (eta_d(0), zero derivatives). In a sim the
    stamps begin at 0 and start is 0, which is the trajectory itself; on the vehicle (and on the
    HIL bench) the stamps are the wall clock's, and start is the mission's start."""

    trajectory: SineSway
    start: float = 0.0

    def __call__(self, t: float) -> Reference:
        if t >= self.start:
            return self.trajectory(t - self.start)
        r = self.trajectory(0.0)
        return Reference(r.eta, np.zeros_like(r.eta_dot), np.zeros_like(r.eta_ddot))
