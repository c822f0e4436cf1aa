"""Background flows in the odom frame, in a registry (FLOWS): the letter's time-dependent double
gyre (eq. 18), a uniform current and still water. Each returns the velocity
and its first derivatives, which the hull model needs for the rate of change of the relative flow
seen by a moving section (eq. 17).

A flow is one frozen dataclass plus one FLOWS entry: its fields (with `flow_field` metadata: a
description and a range) are its parameters, and the sim node declares `<flow>.<field>` from them."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, NamedTuple, Protocol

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


def flow_field(default: float, doc: str, lo: float | None = None, hi: float | None = None) -> Any:
    """A flow parameter: its default, what it means (with its unit) and its inclusive range."""
    return field(default=default, metadata={"doc": doc, "lo": lo, "hi": hi})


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
    A: float = flow_field(0.1, "amplitude A [m/s] (eq. 18)", 0.0, 10.0)
    epsilon: float = flow_field(0.3, "epsilon, the oscillation of the gyres' boundary (eq. 18)", 0.0, 10.0)
    omega: float = flow_field(1.0, "omega [rad/s] (eq. 18)", 0.0, 100.0)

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
    """A steady uniform current [m/s] in odom."""
    u0: float = flow_field(0.0, "current towards odom x (east) [m/s]", -10.0, 10.0)
    v0: float = flow_field(0.0, "current towards odom y (north) [m/s]", -10.0, 10.0)

    def sample(self, x: np.ndarray, y: np.ndarray, t: float) -> FlowSample:
        z = np.zeros_like(np.asarray(x, dtype=float))
        return FlowSample(z + self.u0, z + self.v0, z, z, z, z, z, z)

    def along(self, x, y, xd, yd, t):
        z = np.zeros_like(np.asarray(x, dtype=float))
        return z + self.u0, z + self.v0, z, z


@dataclass(frozen=True)
class StillWater(UniformFlow):
    """No background flow (a uniform current of zero, with no parameters of its own)."""
    u0: ClassVar[float] = 0.0
    v0: ClassVar[float] = 0.0


# The registry: a flow is one class above plus one entry here.
FLOWS: dict[str, type] = {"double_gyre": DoubleGyre, "uniform": UniformFlow,
                          "none": StillWater}


def flow_parameters(name: str) -> list[tuple[str, float, str, float | None, float | None]]:
    """(field, default, description, lo, hi) of each parameter of a registered flow."""
    return [(f.name, f.default, f.metadata.get("doc", f.name), f.metadata.get("lo"), f.metadata.get("hi"))
            for f in fields(FLOWS[name])]


def make_flow(name: str, **params: float) -> Flow:
    if name not in FLOWS:
        raise ValueError(f"unknown flow '{name}' (expected one of {', '.join(FLOWS)})")
    known = {f[0] for f in flow_parameters(name)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ValueError(f"flow '{name}' has no parameter(s) {unknown} (it has {sorted(known)})")
    return FLOWS[name](**params)
