"""Supervision of a control law that uses the lateral line: which odom sample is answered, with
which wrench and by which law (pure: no ROS; the controller node converts messages and publishes).

- input_sync 'exact' (lockstep sim, replays): an odom sample is answered with the wrench of the same
  stamp; an odom sample whose wrench has not come within pair_timeout (wall time, `tick`) is
  answered by the fallback law. 'latest' (the vehicle): the newest wrench no older than
  wrench_timeout (odom stamp minus wrench stamp), else the fallback law.
- Fallback: a lateral-line law hands over to the fallback law (the baseline RISE law) while the
  lateral line is stale, and takes over again with the first fresh wrench. At each switch the
  integral term and the adaptive estimates that both laws share (by parameter name) are handed
  over, so the command does not jump.
- Stamps: an odom sample not after the last one answered is dropped; pending samples older than
  the last answer are forgotten; at most max_pending of each kind wait for their partner.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

from .controllers import ControlOutput
from .trajectory import Reference

FALLBACK_LAW = "rise_baseline"  # the law that runs while the lateral line is stale


@dataclass
class SupervisorConfig:
    input_sync: str = "exact"  # 'exact' | 'latest'
    wrench_timeout: float = 0.1  # s of stamp time
    pair_timeout: float = 0.5  # s of wall time
    max_pending: int = 100

    def validate(self) -> None:
        if self.input_sync not in ("exact", "latest"):
            raise ValueError(f"input_sync must be 'exact' or 'latest', got '{self.input_sync}'")
        for name in ("wrench_timeout", "pair_timeout"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0")
        if self.max_pending < 1:
            raise ValueError("max_pending must be >= 1")


class Step(NamedTuple):
    """One answered odom sample: what the node publishes."""

    t_ns: int
    payload: Any  # the caller's odom object (e.g. the message, for its stamp)
    ref: Reference
    out: ControlOutput
    fallback: bool  # answered by the fallback law


def hand_over(src, dst) -> None:
    """Give dst the integral term and the adaptive estimates it shares (by name) with src."""
    if hasattr(src, "integral") and hasattr(dst, "integral"):
        dst.integral = src.integral.copy()
    shared = [n for n in getattr(src, "parameter_names", ()) if n in getattr(dst, "parameter_names", ())]
    for n in shared:
        dst.theta[dst.parameter_names.index(n)] = src.theta[src.parameter_names.index(n)]


@dataclass
class Supervisor:
    law: Any  # the configured control law
    trajectory: Callable[[float], Reference]
    fallback: Any | None = None  # the law for stale lateral-line data; None: no command then
    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    counters: Counter = field(default_factory=Counter)
    log: list = field(default_factory=list)  # (level, text): 'warning' | 'info' | 'error'

    def __post_init__(self) -> None:
        self.config.validate()
        self.uses_ll = bool(self.law.uses_lateral_line)
        self.in_fallback = False
        self.outage_from = -1  # stamp of the last wrench before the outage
        self.last_ns: int | None = None
        self.odom: dict[int, tuple[np.ndarray, np.ndarray, Any]] = {}
        self.pending_since: dict[int, float] = {}
        self.wrench: dict[int, np.ndarray] = {}
        self.latest_wrench: tuple[int, np.ndarray] | None = None

    # --- inputs -------------------------------------------------------------------------------
    def on_wrench(self, t_ns: int, w: np.ndarray) -> list[Step]:
        """A lateral-line wrench [Fx, Fy, Mz]-planar (X, Y, N) stamped t_ns."""
        w = np.asarray(w, dtype=float)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            self.counters["invalid_wrenches"] += 1
            return []
        self.latest_wrench = (t_ns, w)
        if self.config.input_sync != "exact":
            return []
        if self.last_ns is not None and t_ns <= self.last_ns:
            self.counters["late_wrenches"] += 1
            return []
        self.wrench[t_ns] = w
        steps = []
        if t_ns in self.odom:
            eta, nu, payload = self.odom.pop(t_ns)
            self.pending_since.pop(t_ns, None)
            steps = self._answer(t_ns, eta, nu, payload, self.wrench.pop(t_ns))
        self._trim()
        return steps

    def on_odom(self, t_ns: int, eta: np.ndarray, nu: np.ndarray, now: float, payload: Any = None) -> list[Step]:
        """An odom sample (eta in odom, nu in base_link) stamped t_ns, received at wall time now."""
        if self.last_ns is not None and t_ns <= self.last_ns:
            self.counters["out_of_order_odom"] += 1
            self.log.append(
                ("warning", f"odom at {t_ns * 1e-9:.3f} s is not after {self.last_ns * 1e-9:.3f} s: dropped")
            )
            return []
        if not self.uses_ll:
            return self._answer(t_ns, eta, nu, payload, None)
        lw = self.latest_wrench
        stale = lw is None or (t_ns - lw[0]) * 1e-9 > self.config.wrench_timeout
        if self.in_fallback and (lw is None or lw[0] <= self.outage_from):
            stale = True  # nothing new since the outage began: do not wait for a pair again
        if self.config.input_sync == "latest":
            return self._answer(t_ns, eta, nu, payload, None if stale else lw[1])
        steps = []
        if t_ns in self.wrench:
            steps = self._answer(t_ns, eta, nu, payload, self.wrench.pop(t_ns))
        elif stale and self.in_fallback:
            steps = self._answer(t_ns, eta, nu, payload, None)  # already on the fallback law: do not wait again
        else:
            self.odom[t_ns] = (eta, nu, payload)
            self.pending_since[t_ns] = now
        self._trim()
        return steps

    def tick(self, now: float) -> list[Step]:
        """exact: answer each odom sample whose wrench has not come within pair_timeout by the fallback law."""
        steps = []
        for t in sorted(self.odom):
            if t in self.odom and now - self.pending_since.get(t, now) >= self.config.pair_timeout:
                eta, nu, payload = self.odom.pop(t)
                self.pending_since.pop(t, None)
                steps += self._answer(t, eta, nu, payload, None)
        return steps

    # --- the control step ---------------------------------------------------------------------
    def _answer(self, t_ns: int, eta, nu, payload, tau_ll: np.ndarray | None) -> list[Step]:
        eta, nu = np.asarray(eta, dtype=float), np.asarray(nu, dtype=float)
        if not (eta.shape == (3,) and nu.shape == (3,) and np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            self.counters["invalid_odom"] += 1
            self.log.append(("warning", "odom with non-finite values: no command"))
            return []
        law = self.law
        if self.uses_ll and tau_ll is None:
            self.counters["stale_wrench"] += 1
            if self.fallback is None:
                self.log.append(("warning", "no fresh lateral_line/wrench: no command"))
                return []
            law = self.fallback
            if not self.in_fallback:
                self.in_fallback = True
                self.outage_from = self.latest_wrench[0] if self.latest_wrench else -1
                hand_over(self.law, self.fallback)
                self.counters["fallbacks"] += 1
                self.log.append(("warning", f"lateral line stale at t = {t_ns * 1e-9:.3f} s: {self.fallback.name} law"))
        elif self.in_fallback:
            self.in_fallback = False
            hand_over(self.fallback, self.law)
            self.log.append(("info", f"lateral line fresh again at t = {t_ns * 1e-9:.3f} s: {self.law.name} law"))
        ref = self.trajectory(t_ns * 1e-9)
        out = law.update(ref, eta, nu, tau_ll)
        if not np.all(np.isfinite(out.tau)):
            self.counters["non_finite_control"] += 1
            self.log.append(("error", "non-finite control output: no command"))
            return []
        self.last_ns = t_ns
        self._trim()
        return [Step(t_ns, payload, ref, out, law is not self.law)]

    def _trim(self) -> None:
        for buf in (self.odom, self.wrench):
            while len(buf) > self.config.max_pending:
                k = min(buf)
                buf.pop(k)
                self.pending_since.pop(k, None)
                self.counters["unpaired_samples"] += 1
        if self.last_ns is not None:
            for buf in (self.odom, self.wrench):
                for k in [k for k in buf if k <= self.last_ns]:
                    buf.pop(k)
                    self.pending_since.pop(k, None)
