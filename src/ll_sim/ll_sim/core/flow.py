"""Background flows in the odom frame: the letter's time-dependent double gyre (eq. 18) and a
uniform current for tests. Each returns the velocity and its first derivatives, which the hull
model needs for the rate of change of the relative flow seen by a moving section (eq. 17)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np


class FlowSample(NamedTuple):
    """Velocity [m/s] and its derivatives at points (arrays of one shape)."""
    u: np.ndarray
    v: np.ndarray
    u_x: np.ndarray
    u_y: np.ndarray
    u_t: np.ndarray
    v_x: np.ndarray
    v_y: np.ndarray
    v_t: np.ndarray


class Flow(Protocol):
    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample: ...

    def along(self, x: np.ndarray, y: np.ndarray, xd: np.ndarray, yd: np.ndarray,
              t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(u, v, du/dt, dv/dt) at points moving with velocity (xd, yd): the rates are the
        local plus convective change, u_t + u_x xd + u_y yd (what a moving hull section sees)."""
        ...


@dataclass(frozen=True)
class DoubleGyre:
    """phi(x, y, t) = A sin(pi f(x, t)) sin(pi y), f = a(t) x^2 + b(t) x,
    a = eps sin(omega t), b = 1 - 2 eps sin(omega t)   (eq. 18; A = 0.1 m/s, eps = 0.3, omega = 1 rad/s).
    u_bg = -d phi / dy, v_bg = d phi / dx (letter, Sec. IV-A-3)."""
    A: float = 0.1
    epsilon: float = 0.3
    omega: float = 1.0

    def stream_function(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        a = self.epsilon * math.sin(self.omega * t)
        f = a * x * x + (1.0 - 2.0 * a) * x
        return self.A * np.sin(math.pi * f) * np.sin(math.pi * y)

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        pi, A = math.pi, self.A
        sw, cw = math.sin(self.omega * t), math.cos(self.omega * t)
        a = self.epsilon * sw
        b = 1.0 - 2.0 * a
        a_t = self.epsilon * self.omega * cw
        b_t = -2.0 * a_t
        f = (a * x + b) * x
        f_x = 2.0 * a * x + b
        f_t = (a_t * x + b_t) * x
        f_xt = 2.0 * a_t * x + b_t
        sf, cf = np.sin(pi * f), np.cos(pi * f)
        sy, cy = np.sin(pi * y), np.cos(pi * y)
        piA = pi * A
        pi2A = pi * piA
        u = -piA * sf * cy
        v = piA * cf * sy * f_x
        u_x = -pi2A * cf * f_x * cy
        u_y = pi2A * sf * sy
        u_t = -pi2A * cf * f_t * cy
        v_x = piA * sy * (cf * (2.0 * a) - pi * sf * f_x * f_x)
        v_y = pi2A * cf * cy * f_x
        v_t = piA * sy * (cf * f_xt - pi * sf * f_t * f_x)
        return FlowSample(u, v, u_x, u_y, u_t, v_x, v_y, v_t)

    def along(self, x, y, xd, yd, t):
        # The same derivatives as sample(), fused for the RK4 hot path (about half the operations).
        pi = math.pi
        sw, cw = math.sin(self.omega * t), math.cos(self.omega * t)
        a = self.epsilon * sw
        b = 1.0 - 2.0 * a
        a_t = self.epsilon * self.omega * cw
        b_t = -2.0 * a_t
        f_x = 2.0 * a * x + b
        g = (a_t * x + b_t) * x + f_x * xd          # f_t + f_x xd: rate of f along the path
        pf, py = pi * ((a * x + b) * x), pi * y
        sf, cf, sy, cy = np.sin(pf), np.cos(pf), np.sin(py), np.cos(py)
        piA = pi * self.A
        cfcy = cf * cy
        sfsy = sf * sy
        u = -piA * sf * cy
        v = piA * cf * sy * f_x
        du = (pi * piA) * (sfsy * yd - cfcy * g)
        dv = piA * (sy * (cf * (2.0 * a_t * x + b_t + 2.0 * a * xd)) - pi * (sfsy * f_x * g) + pi * (cfcy * f_x * yd))
        return u, v, du, dv


@dataclass(frozen=True)
class UniformFlow:
    """A steady uniform current [m/s] in odom (zero for still water)."""
    u0: float = 0.0
    v0: float = 0.0

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        z = np.zeros_like(np.asarray(x, dtype=float))
        return FlowSample(z + self.u0, z + self.v0, z, z, z, z, z, z)

    def along(self, x, y, xd, yd, t):
        z = np.zeros_like(np.asarray(x, dtype=float))
        return z + self.u0, z + self.v0, z, z


def make_flow(name: str, **kw: float) -> Flow:
    if name == "double_gyre":
        return DoubleGyre(**kw)
    if name in ("uniform", "none"):
        return UniformFlow(**kw)
    raise ValueError(f"unknown flow '{name}' (expected 'double_gyre', 'uniform' or 'none')")
