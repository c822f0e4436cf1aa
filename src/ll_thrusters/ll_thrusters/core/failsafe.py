"""The thruster driver's fail-safe, in this order of priority (docs/hardware.md):

1. It starts disarmed; arm() arms, and is refused while the command stream is stale or any thruster
   reports a fault. Disarmed means zero-thrust frames, not silence.
2. A watchdog on a monotonic clock: no valid command for `command_timeout` -> zero thrust, an ERROR,
   and disarmed until armed again.
3. A command that is not finite, has the wrong names or length, is beyond a thruster's limits, or
   whose stamp is too old or ahead is refused and counted; a run of `refusal_limit` refusals trips
   the watchdog like silence does.
4. An allow-list of the nodes that may publish thrusters/command: another publisher -> zero thrust,
   disarmed, an ERROR naming it.

Pure: the node passes the messages' fields, its clocks and the graph's publishers; this decides.
Times: `now` is monotonic seconds (the watchdog's), stamps and `clock_ns` the node clock's ns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for a writer whose node discovery has not named yet


@dataclass
class GuardConfig:
    names: tuple[str, ...]  # the thrusters, in bus order
    lower: np.ndarray  # (n,) [N]
    upper: np.ndarray  # (n,) [N]
    command_timeout: float = 0.2  # [s] without a valid command -> zero thrust, disarmed
    max_age: float = 0.1  # [s] a command's stamp may lag the node clock
    future_tolerance: float = 0.02  # [s] it may lead it
    refusal_limit: int = 5  # refused commands in a row that trip the watchdog
    allowed_publishers: tuple[str, ...] = ("controller_node",)
    unknown_grace: float = 0.5  # [s] a writer of a node not named yet may stay unnamed this long

    def __post_init__(self) -> None:
        for name, v in (
            ("command_timeout", self.command_timeout),
            ("max_age", self.max_age),
            ("future_tolerance", self.future_tolerance),
        ):
            if not v > 0:
                raise ValueError(f"{name} must be > 0 s, got {v}")
        if self.refusal_limit < 1:
            raise ValueError(f"refusal_limit must be >= 1, got {self.refusal_limit}")
        if len(set(self.names)) != len(self.names) or not self.names:
            raise ValueError(f"thruster names must be distinct and not empty: {self.names}")


@dataclass
class ThrusterGuard:
    cfg: GuardConfig
    armed: bool = False
    tripped: str = "starting: disarmed"  # why it is disarmed ('' while armed)
    refused: dict[str, int] = field(default_factory=dict)  # counters by reason
    _run: int = 0  # refusals in a row
    _last_ok: float | None = None  # monotonic time of the last valid command
    _thrust: np.ndarray | None = None
    _unknown_since: float | None = None

    def _refuse(self, reason: str, key: str) -> tuple[bool, str]:
        self.refused[key] = self.refused.get(key, 0) + 1
        self._run += 1
        if self._run >= self.cfg.refusal_limit and self.armed:
            self._trip(f"{self._run} commands refused in a row (the last: {reason})")
        return False, reason

    def _trip(self, why: str) -> None:
        self.armed = False
        self.tripped = why

    def command(self, names, values, stamp_ns: int, clock_ns: int, now: float) -> tuple[bool, str]:
        """A thrusters/command message: (accepted, reason refused)."""
        c = self.cfg
        if tuple(names) != c.names:
            return self._refuse(f"names {list(names)} are not {list(c.names)}", "wrong_names")
        v = np.asarray(values, dtype=float)
        if v.shape != (len(c.names),):
            return self._refuse(f"{v.size} efforts for {len(c.names)} thrusters", "wrong_length")
        if not np.all(np.isfinite(v)):
            return self._refuse("a non-finite effort", "non_finite")
        if np.any(v < c.lower - 1e-9) or np.any(v > c.upper + 1e-9):
            k = int(np.argmax((v < c.lower - 1e-9) | (v > c.upper + 1e-9)))
            return self._refuse(f"{c.names[k]}: {v[k]:g} N beyond [{c.lower[k]:g}, {c.upper[k]:g}] N", "beyond_limits")
        age = (clock_ns - stamp_ns) * 1e-9
        if age > c.max_age:
            return self._refuse(f"stamp {age:.3f} s old (max_age {c.max_age:g} s)", "stale")
        if -age > c.future_tolerance:
            return self._refuse(f"stamp {-age:.3f} s ahead of the clock", "future")
        self._run = 0
        self._last_ok = now
        self._thrust = v.copy()
        return True, ""

    def fresh(self, now: float) -> bool:
        return self._last_ok is not None and now - self._last_ok <= self.cfg.command_timeout

    def arm(self, request: bool, now: float, faults: list[str] | None = None) -> tuple[bool, str]:
        """The ~/arm service: (success, message). Disarming always succeeds."""
        if not request:
            self._trip("disarmed on request")
            return True, "disarmed"
        if not self.fresh(now):
            return False, f"refused: no valid thrusters/command within {self.cfg.command_timeout:g} s"
        if faults:
            return False, f"refused: thruster fault(s) {', '.join(faults)}"
        self.armed, self.tripped = True, ""
        return True, "armed"

    def publishers(self, nodes: list[str], now: float) -> str:
        """The nodes publishing thrusters/command now (the graph's view): an ERROR text when one is
        not allowed (and the guard disarms), else ''. A writer whose node is not known yet
        (UNKNOWN_NODE: discovery has its endpoint, not yet its node's name, for a moment) counts as
        an intruder once it has stayed unnamed for `unknown_grace`."""
        unknown = UNKNOWN_NODE in nodes
        if not unknown:
            self._unknown_since = None
        elif self._unknown_since is None:
            self._unknown_since = now
        grace_over = unknown and now - self._unknown_since >= self.cfg.unknown_grace
        intruders = sorted(
            {n for n in nodes if n not in self.cfg.allowed_publishers and (n != UNKNOWN_NODE or grace_over)}
        )
        if not intruders:
            return ""
        why = f"thrusters/command published by {', '.join(intruders)}, not in the allow-list {list(self.cfg.allowed_publishers)}"
        self._trip(why)
        return why

    def output(self, now: float) -> np.ndarray:
        """The thrust to send now [N]: the last valid command while armed and fresh, else zeros
        (the watchdog disarms on a stale stream)."""
        if self.armed and not self.fresh(now):
            self._trip(f"no valid thrusters/command for {self.cfg.command_timeout:g} s (watchdog)")
        if not self.armed or self._thrust is None:
            return np.zeros(len(self.cfg.names))
        return self._thrust.copy()
