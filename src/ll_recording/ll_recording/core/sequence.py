"""What a recorder did not receive, counted from the writers' publication sequence numbers.

DDS numbers every sample a writer publishes 1, 2, 3, ... and hands the number to the reader with
the sample (rmw's `publication_sequence_number`). A volatile reader gets nothing a writer sent
before the two matched, so a writer started into a running graph (a restarted fusion or
controller) can lose its first samples to the recorder: the first number the recorder sees from it
is then larger than 1, and the difference is the count of samples it published and the bag lacks.
A number that skips within one writer's stream is a gap of the same kind.

rclpy gives the number but not the writer's id, so a change of writer is told by the topic's
publisher endpoints: a break in the numbering while a writer is listed that was not there when
the current stream began is a new writer. A topic with several live writers at once (/diagnostics)
interleaves their numbers and cannot be counted this way: it is not counted (SEVERAL_WRITERS, from
its first sample; another topic found with several writers at a time, from then on). Pure Python
(no rclpy): the recorder node passes the numbers and a function that lists the endpoints' ids.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable, Hashable, Iterable

from ll_common.interfaces import DIAGNOSTICS


@dataclass
class _Stream:
    last: int  # the highest number received from the stream's writer
    writers: frozenset  # the topic's publisher ids listed when the stream began


@dataclass
class SequenceLedger:
    """Per topic: samples published and never received, from the sequence numbers seen."""

    streams: dict[str, _Stream] = field(default_factory=dict)
    not_received: dict[str, int] = field(default_factory=dict)
    uncounted: set[str] = field(default_factory=set)

    def see(self, topic: str, seq: int | None, writers: Callable[[], Iterable[Hashable]]) -> tuple[str, int] | None:
        """Account for one received sample with publication number `seq` (None or 0: the rmw does
        not give one). `writers()` lists the topic's publisher ids now; it is called only on a
        break in the numbering and when a stream starts. Returns what was found, if anything:
        ("before_match", n) for a new writer's first n samples (sent before it was matched, or
        dropped by a shallow reader before the first one taken), ("gap", n) for n skipped within
        one writer's stream, ("uncounted", 0) once for a topic with several writers at a time."""
        if not seq or topic in self.uncounted:
            return None
        st = self.streams.get(topic)
        if st is not None and seq == st.last + 1:
            st.last = seq
            return None
        now = frozenset(writers())
        if st is None and len(now) > 1:
            self.uncounted.add(topic)  # whose is the first? not to be told
            return ("uncounted", 0)
        if st is None or now - st.writers:
            # the topic's first sample, or a writer listed that was not there when this stream
            # began: its stream starts here
            self.streams[topic] = _Stream(seq, now)
            return self._lost(topic, "before_match", seq - 1)
        if len(now) > 1:
            # a break with several writers listed and none new: a second live writer interleaving
            # (or a dead one not yet gone from the list): not to be told apart
            self.uncounted.add(topic)
            return ("uncounted", 0)
        if seq <= st.last:
            return None  # a number already received (reliable DDS does not repeat one): nothing skipped
        skipped = seq - st.last - 1
        st.last = seq
        return self._lost(topic, "gap", skipped)

    def _lost(self, topic: str, kind: str, n: int) -> tuple[str, int] | None:
        if not n:
            return None
        self.not_received[topic] = self.not_received.get(topic, 0) + n
        return (kind, n)

    @property
    def total(self) -> int:
        return sum(self.not_received.values())


# Topics that have several live writers by design: every node writes /diagnostics. Their breaks
# in the numbering cannot be told apart: a sample of an old writer that breaks the stream while a
# new writer has just been listed reads as the new writer's first, and its number less one is
# counted as lost (stop 31's CI, and a CI run here with the diagnostics' history: "/diagnostics 2").
# They are not counted from their first sample; our /diagnostics writers keep their last 100
# statuses for a reader that matches them late (ll_common.qos.DIAG_PUB_QOS).
SEVERAL_WRITERS = (DIAGNOSTICS.resolved(),)


def graph_ledger() -> SequenceLedger:
    """The recorder's ledger: the topics with several writers by design not counted."""
    return SequenceLedger(uncounted=set(SEVERAL_WRITERS))


# The recorder's closing line ends with this and the counts (format_counts); parse_counts reads a log.
CLOSING = "not received (published, not in the bag): "


def format_counts(counts: dict[str, int]) -> str:
    """'/a 4, /b 6': topic and count, by topic."""
    return ", ".join(f"{t} {k}" for t, k in sorted(counts.items()))


def parse_counts(log_text: str) -> dict[str, int]:
    """The counts of a recorder's closing line in a log ({} when it received everything)."""
    _, found, tail = log_text.rpartition(CLOSING)
    line = tail.split("\n", 1)[0] if found else ""
    return {t: int(k) for t, k in re.findall(r"(/\S+) (\d+)", line)}
