"""Supervision of a control law that uses the lateral line: which odom sample is answered, with
which wrench and by which law (pure: no ROS; the controller node converts messages and publishes).

- input_sync 'exact' (lockstep sim, replays): an odom sample is answered with the wrench of the same
  stamp; an odom sample whose wrench has not come within pair_timeout (wall time, `tick`) is
  answered by the fallback law. 'latest': the newest wrench no older than wrench_timeout (odom
  stamp minus wrench stamp), else the fallback law. 'wrench' (the vehicle: the lateral line's frame
  clocks the law): each fresh wrench is answered at once, stamped with its own stamp, with the
  newest accepted odom sample no older than odom_max_age (wrench stamp minus odom stamp; none: no
  command); while the lateral line is stale (no wrench within wrench_timeout of an odom sample),
  each odom sample is answered by the fallback law, as in 'latest'.
- Fallback: a lateral-line law hands over to the fallback law (the baseline RISE law) while the
  lateral line is stale, and takes over again with the first fresh wrench. At each switch the
  integral term and the adaptive estimates that both laws share (by parameter name) are handed
  over, so the command does not jump.
- Stamps: an odom sample not after the last one answered is dropped; pending samples older than
  the last answer are forgotten; at most max_pending of each kind wait for their partner.
- Input gates (the vehicle description's InputLimits), before any state is touched: an odom sample
  faster than max_speed or max_yaw_rate, or farther from the last accepted one than max_speed dt +
  max_position_jump, and a wrench beyond max_force or max_moment, are refused and counted, as if
  they never came. A run of refused odom samples leaves the law without input: no command, so the
  thruster side's watchdog acts; the position gate widens with the time since the last accepted
  sample, so a real jump (a navigation reset) is accepted again after jump / max_speed seconds.
- Transactions: the law's update (and a hand-over before it) is undone when its output is not
  finite, so a bad step leaves the state as it was.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np

from ll_description.core.kernels import all_finite
from ll_description.core.vehicle import InputLimits

from .controllers import ControlOutput
from .trajectory import Reference

FALLBACK_LAW = "rise_baseline"  # the law that runs while the lateral line is stale
INPUT_SYNC = ("exact", "latest", "wrench")


@dataclass
class SupervisorConfig:
    input_sync: str = "exact"  # one of INPUT_SYNC
    wrench_timeout: float = 0.1  # s of stamp time
    pair_timeout: float = 0.5  # s of wall time
    max_pending: int = 100
    odom_max_age: float = 0.1  # 'wrench': s of stamp time

    def validate(self) -> None:
        if self.input_sync not in INPUT_SYNC:
            raise ValueError(f"input_sync must be one of {', '.join(INPUT_SYNC)}, got '{self.input_sync}'")
        for name in ("wrench_timeout", "pair_timeout", "odom_max_age"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0")
        if self.max_pending < 1:
            raise ValueError("max_pending must be >= 1")


class Step(NamedTuple):
    """One answered sample (an odom sample; with input_sync 'wrench', a wrench): what the node publishes."""

    t_ns: int  # its stamp: the command's
    payload: Any  # the caller's object of the odom sample used (e.g. the message)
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
    limits: InputLimits = field(default_factory=InputLimits)
    counters: Counter = field(default_factory=Counter)
    log: list = field(default_factory=list)  # (level, text): 'warning' | 'info' | 'error'

    def __post_init__(self) -> None:
        self.config.validate()
        self.uses_ll = bool(self.law.uses_lateral_line)
        self.in_fallback = False
        self.outage_from = -1  # stamp of the last wrench before the outage
        self.commandless = False  # without a fallback: no command since the last warning (one per outage)
        # Refusals of one kind warned of since the last accepted input (one line per episode, each counted):
        # a faulty source refuses every sample, and a log line per sample costs the per-frame path ~0.5 ms.
        self.quiet: dict[str, int] = {}  # kind -> refusals since its warning
        self.last_ns: int | None = None
        self.odom: dict[int, tuple[np.ndarray, np.ndarray, Any]] = {}
        self.pending_since: dict[int, float] = {}
        self.wrench: dict[int, np.ndarray] = {}
        self.latest_wrench: tuple[int, np.ndarray] | None = None
        self.latest_odom: tuple[int, np.ndarray, np.ndarray, Any] | None = None  # 'wrench': stamp, eta, nu, payload
        self.last_pose: tuple[int, np.ndarray] | None = None  # stamp and [x, y] of the last accepted odom
        self.refused_in_a_row = 0

    # --- inputs -------------------------------------------------------------------------------
    def on_wrench(self, t_ns: int, w: np.ndarray) -> list[Step]:
        """A lateral-line wrench [Fx, Fy, Mz]-planar (X, Y, N) stamped t_ns."""
        w = np.asarray(w, dtype=float)
        if w.shape != (3,) or not all_finite(w):
            self.counters["invalid_wrenches"] += 1
            return []
        L = self.limits
        if math.hypot(w[0], w[1]) > L.max_force or abs(w[2]) > L.max_moment:
            self.counters["implausible_wrenches"] += 1
            self._refused(
                "wrench sample", f"lateral_line/wrench at {t_ns * 1e-9:.3f} s beyond max_force/max_moment: refused"
            )
            return []
        self._accepted("wrench sample")
        self.latest_wrench = (t_ns, w)
        if self.config.input_sync == "wrench":
            return self._answer_wrench(t_ns, w)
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

    def _answer_wrench(self, t_ns: int, w: np.ndarray) -> list[Step]:
        """'wrench': answer a fresh wrench with the newest odom sample, if that is young enough."""
        if self.last_ns is not None and t_ns <= self.last_ns:
            self.counters["late_wrenches"] += 1
            return []
        od = self.latest_odom
        if od is None or (t_ns - od[0]) * 1e-9 > self.config.odom_max_age:
            self.counters["stale_odom"] += 1
            return []  # no pose to act on: no command (the thruster side's watchdog acts)
        return self._answer(t_ns, od[1], od[2], od[3], w)

    def on_odom(self, t_ns: int, eta: np.ndarray, nu: np.ndarray, now: float, payload: Any = None) -> list[Step]:
        """An odom sample (eta in odom, nu in base_link) stamped t_ns, received at wall time now."""
        clocked = self.uses_ll and self.config.input_sync == "wrench"
        # 'wrench': a wrench stamped after this sample may have been answered with the one before it
        last = (self.latest_odom[0] if self.latest_odom else None) if clocked else self.last_ns
        if last is not None and t_ns <= last:
            self.counters["out_of_order_odom"] += 1
            self._refused("odom sample", f"odom at {t_ns * 1e-9:.3f} s is not after {last * 1e-9:.3f} s: dropped")
            return []
        eta, nu = np.asarray(eta, dtype=float), np.asarray(nu, dtype=float)
        counter, why = self._implausible(t_ns, eta, nu)
        if why:
            self.counters[counter] += 1
            self.refused_in_a_row += 1
            self._refused("odom sample", f"odom at {t_ns * 1e-9:.3f} s refused: {why}")
            return []
        self.refused_in_a_row = 0
        self._accepted("odom sample")
        self.last_pose = (t_ns, eta[:2].copy())
        if not self.uses_ll:
            return self._answer(t_ns, eta, nu, payload, None)
        lw = self.latest_wrench
        stale = lw is None or (t_ns - lw[0]) * 1e-9 > self.config.wrench_timeout
        if self.in_fallback and (lw is None or lw[0] <= self.outage_from):
            stale = True  # nothing new since the outage began: do not wait for a pair again
        if clocked:
            self.latest_odom = (t_ns, eta, nu, payload)
            if not stale or (self.last_ns is not None and t_ns <= self.last_ns):
                return []  # the next wrench answers it (or a wrench after it was answered already)
            return self._answer(t_ns, eta, nu, payload, None)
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

    def _implausible(self, t_ns: int, eta: np.ndarray, nu: np.ndarray) -> tuple[str, str]:
        """The counter and the reason of an odom sample that cannot be the vehicle's ('' when it can)."""
        if not (eta.shape == (3,) and nu.shape == (3,) and all_finite(eta) and all_finite(nu)):
            return "invalid_odom", "not 3 + 3 finite values"
        L = self.limits
        speed = math.hypot(nu[0], nu[1])
        if speed > L.max_speed:
            return "implausible_odom", f"speed {speed:.3g} m/s above max_speed {L.max_speed} m/s"
        if abs(nu[2]) > L.max_yaw_rate:
            return "implausible_odom", f"yaw rate {nu[2]:.3g} rad/s beyond max_yaw_rate {L.max_yaw_rate} rad/s"
        if self.last_pose is not None:
            dt = (t_ns - self.last_pose[0]) * 1e-9
            jump = math.hypot(eta[0] - self.last_pose[1][0], eta[1] - self.last_pose[1][1])
            allowed = L.max_speed * dt + L.max_position_jump
            if jump > allowed:
                return "implausible_odom", f"position moved {jump:.3g} m in {dt:.3g} s (at most {allowed:.3g} m)"
        return "", ""

    def _refused(self, kind: str, text: str) -> None:
        """A refused input of `kind` ('odom sample', 'wrench sample'): a warning for the first of an
        episode only."""
        if kind in self.quiet:
            self.quiet[kind] += 1
            return
        self.quiet[kind] = 0
        self.log.append(("warning", f"{text} (more refusals counted, not logged, until one is accepted)"))

    def _accepted(self, kind: str) -> None:
        """An accepted input of `kind`: ends its episode of refusals, with a line if there was one."""
        n = self.quiet.pop(kind, None)
        if n is not None:
            self.log.append(("info", f"{kind} accepted again ({n + 1} refused since the warning)"))

    # --- the control step ---------------------------------------------------------------------
    def _answer(self, t_ns: int, eta, nu, payload, tau_ll: np.ndarray | None) -> list[Step]:
        saved = self._save()
        law = self.law
        if self.uses_ll and tau_ll is None:
            self.counters["stale_wrench"] += 1
            if self.fallback is None:
                if not self.commandless:  # one line per outage, not one per odom sample (counted above)
                    self.commandless = True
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
        self.commandless = False
        ref = self.trajectory(t_ns * 1e-9)
        out = law.update(ref, eta, nu, tau_ll)
        if not all_finite(out.tau):
            self._restore(saved)
            self.counters["non_finite_control"] += 1
            self.log.append(("error", "non-finite control output: no command, the law's state kept as it was"))
            return []
        self.last_ns = t_ns
        self._trim()
        return [Step(t_ns, payload, ref, out, law is not self.law)]

    def _save(self):
        """The state an answer may change: each law's attributes (arrays copied) and the fallback flags."""
        laws = [law for law in (self.law, self.fallback) if law is not None]
        copy = lambda law: {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in vars(law).items()}
        return [(law, copy(law)) for law in laws], (self.in_fallback, self.outage_from)

    def _restore(self, saved) -> None:
        laws, (self.in_fallback, self.outage_from) = saved
        for law, state in laws:
            vars(law).clear()
            vars(law).update(state)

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
