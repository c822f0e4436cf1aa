"""The module bus's clock on the node's clock (module_driver stamp:=bus_offset). A frame's
receipt minus its bus time is the clock offset plus the frame's delay (the link, the driver's read
period, a backlog at start-up); the least-delayed frame is the closest to the offset, so the
estimate is the minimum of receipt - bus over a sliding window (`window`, bus time): it follows
a drifting bus clock in either direction. A lower minimum is approached at no more than `slew`
seconds per second of bus time; a higher one (the bus clock slower than the node's, or the
least-delayed frame left the window) is taken at once (a jump forward keeps the order). A stamp is
never later than its frame's receipt: while the estimate slews down after a backlog it runs
ahead of the frames, and the stamp is then the receipt (a frame cannot have been measured after it
was read; a command clocked by that frame, input_sync wrench, would be refused as stamped in the
future). The stamps are strictly increasing: frames read in one burst, clamped to its one receipt,
are 1 ns apart. Pure."""

from __future__ import annotations

from collections import deque


class BusClock:
    def __init__(self, window: float = 10.0, slew: float = 0.1) -> None:
        if not window > 0:
            raise ValueError(f"window must be > 0 s, got {window}")
        if not 0 < slew < 1:
            raise ValueError(f"slew must be in (0, 1), got {slew}")
        self.window_ns = int(window * 1e9)
        self.slew = slew
        self.reset()

    def reset(self) -> None:
        """A new connection or a module reset: the bus clock is unknown again."""
        self._mins: deque[tuple[int, int]] = deque()  # (bus_ns, delay_ns), delays increasing
        self.offset_ns: int | None = None
        self._last_bus: int | None = None
        self._last_stamp = getattr(self, "_last_stamp", None)  # kept: the order holds across a reset

    def stamp(self, bus_ns: int, receipt_ns: int) -> int:
        """The node-clock stamp of a frame with bus time bus_ns read at receipt_ns."""
        d = receipt_ns - bus_ns
        q = self._mins
        while q and q[-1][1] >= d:  # a monotonic queue: its head is the window's minimum
            q.pop()
        q.append((bus_ns, d))
        while q[0][0] < bus_ns - self.window_ns:
            q.popleft()
        target = q[0][1]
        if self.offset_ns is None or target >= self.offset_ns:
            self.offset_ns = target
        else:
            step = int(self.slew * max(0, bus_ns - (self._last_bus if self._last_bus is not None else bus_ns)))
            self.offset_ns = max(target, self.offset_ns - step)
        self._last_bus = bus_ns
        t = min(bus_ns + self.offset_ns, receipt_ns)
        if self._last_stamp is not None and t <= self._last_stamp:
            t = self._last_stamp + 1
        self._last_stamp = t
        return t
