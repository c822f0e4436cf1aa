"""/diagnostics: one DiagnosticStatus per node (level, message, counters) and the levels."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from .interfaces import DIAGNOSTICS
from .qos import DIAG_PUB_QOS, DIAG_QOS

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE)


# A recorder's counter per recorded topic: the writers its reader has matched, on its own side
# (ll_recording's recorder publishes them; the lockstep sim's wait_for_recorder reads them).
WRITERS_KEY = "writers_matched:"
NOT_RECEIVED_KEY = "not_received:"  # + topic: what the recorder counts as published and not received
RECORDS_KEY = "records"  # 'all' (every topic it discovers) or 'listed' (its topics parameter)


class Diagnostics:
    """One DiagnosticStatus per node on /diagnostics: level, message and counters, published on
    every change of level or message and otherwise at most once per `period` of wall time; and
    one more per part of the hardware a node drives (`parts`: name -> (level, message, values),
    published as '<node>/<name>', e.g. thruster_driver/propeller). A node with nothing new says
    so again once per `period` (a heartbeat on the steady clock, as diagnostic_updater does): a
    silent node looks dead to an aggregator, and its readers' match counts must stay current."""

    def __init__(self, node: Node, hardware_id: str = "cephalobot", period: float = 1.0) -> None:
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, DIAG_PUB_QOS)
        self.name = f"{node.get_name()}"
        self.hardware_id = hardware_id
        self.period = period
        self.counters: dict[str, Any] = {}
        self.parts: dict[str, tuple[int, str, dict[str, Any]]] = {}
        self.level, self.message = OK, "starting"
        self._last_pub = 0.0
        self._lock = threading.Lock()  # the heartbeat may run on an executor thread of its own
        node.create_timer(period, self._heartbeat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        # The stamp of a status without one of its own: the node's clock. A node that is the clock
        # (the sim, the replay) passes its own time here, so that a sim-time recording holds no
        # wall-clock stamp (a bag would otherwise span decades).
        self.now = lambda: node.get_clock().now().to_msg()

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def set(self, level: int, message: str, stamp: Time | None = None, force: bool = False) -> None:
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed or force or time.monotonic() - self._last_pub >= self.period:
            self.publish(stamp)

    def _heartbeat(self) -> None:
        if time.monotonic() - self._last_pub >= 0.9 * self.period:
            self.publish()

    def publish(self, stamp: Time | None = None) -> None:
        with self._lock:
            self._publish(stamp)

    def _publish(self, stamp: Time | None) -> None:
        # Each input's own side of its matches (WRITERS_KEY): a writer can match a reader seconds
        # before the reader matches it, and what it sends meanwhile is lost to a volatile reader;
        # a test or a node that feeds this one waits for this count, not for its own view.
        for sub in list(getattr(self.node, "subscriptions", ())):
            if sub.topic_name not in (DIAGNOSTICS.resolved(), "/parameter_events"):
                self.counters[WRITERS_KEY + sub.topic_name] = sub.get_publisher_count()
        msg = DiagnosticArray()
        msg.header.stamp = stamp if stamp is not None else self.now()
        st = DiagnosticStatus(level=self.level, name=self.name, message=self.message, hardware_id=self.hardware_id)
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(dict(self.counters).items())]
        msg.status = [st] + [
            DiagnosticStatus(
                level=level,
                name=f"{self.name}/{part}",
                message=text,
                hardware_id=self.hardware_id,
                values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
            )
            for part, (level, text, values) in dict(self.parts).items()
        ]
        self.pub.publish(msg)
        self._last_pub = time.monotonic()


class RecorderWatch:
    """A recorder's own side of its matches, read from its diagnostics (WRITERS_KEY counters): a
    node that starts a run its recorder must hold from the first sample (the lockstep sim, the
    replay) waits until the recorder's reader has matched the writers of each topic. A writer can
    match a reader seconds before the reader matches it (seen under load), and what it sends in
    between is lost to a volatile reader; the writer's own matched count does not show it."""

    def __init__(self, node: Node, recorder: str) -> None:
        self.recorder = recorder
        self.values: dict[str, str] | None = None
        node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on, DIAG_QOS)

    def _on(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == self.recorder:
                self.values = {kv.key: kv.value for kv in st.values}

    def missing(self, wanted: list[tuple[str, int]]) -> list[str]:
        """What is still missing of (absolute topic, writers) pairs. A topic a recorder of a listed
        set does not count is one it does not record, and is not waited for; one that records every
        topic it discovers will count it."""
        if self.values is None:
            return [f"no diagnostics from {self.recorder} yet"]
        out = []
        every = self.values.get(RECORDS_KEY) == "all"
        for topic, n in wanted:
            got = self.values.get(WRITERS_KEY + topic)
            if got is None and every:
                out.append(f"{topic} (not yet subscribed by {self.recorder})")
            elif got is not None and int(got) < n:
                out.append(f"{topic} ({got}/{n} writers matched by {self.recorder})")
        return out


class LogThrottle:
    """Per-reason throttle of log lines, checked before the logger is called: a throttled rclpy
    log call still walks the stack to find its call site every time (about 0.1 ms here, a quarter
    of the composed vehicle's CPU when the fusion warned once per frame), so the per-frame path
    asks this first."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}

    def __call__(self, key: str, period: float) -> bool:
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= period:
            self._last[key] = now
            return True
        return False
