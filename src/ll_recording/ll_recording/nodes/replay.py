"""replay: publish a recorded bag's topics on their recorded timeline, with /clock, so that a node
(a new fusion variant, a controller) runs against a recorded run.

Messages are published serialized, exactly as recorded. Pacing: `rate` times real time, from
`start_offset` seconds into the bag. `/clock` is republished from the bag or, if the bag has none
(or it is not selected), made from the messages' log times. Lockstep (`wait_topic` set): after
each message on `trigger_topic` the replay waits (up to `wait_timeout`) for one message on
`wait_topic` before it goes on, as fast as the node under test allows; replaying a run's
pressures into a fresh fusion_node this way reproduces the recorded wrench exactly.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ll_common.delivery import drain, wait_matched
from ll_common.diagnostics import OK, WARN, Diagnostics, RecorderWatch
from ll_common.endpoints import publisher
from ll_common.interfaces import CLOCK, PRESSURE
from ll_common.messages import message_class
from ll_common.node_main import main_for
from ll_common.parameters import Param, ParameterError, declare
from ll_common.qos import CLOCK_QOS, DATA_QOS
from ll_common.time_checks import ns_stamp
from ll_recording.bag import iter_raw

PARAMS = [
    Param("bag", "", "rosbag2 directory (or .mcap) to replay"),
    Param("topics", [""], "topics to publish; empty: all but /clock (which is made anew)"),
    Param("remap", [""], "'from:=to' topic renames, e.g. /lateral_line/wrench:=/recorded/lateral_line/wrench"),
    Param("rate", 1.0, "replay speed as a multiple of real time (free-running mode)", lo=1e-3, hi=1e4),
    Param("start_offset", 0.0, "skip this many seconds from the bag's first message", lo=0.0, hi=1e7),
    Param("publish_clock", True, "publish /clock from the messages' log times"),
    Param("trigger_topic", PRESSURE.resolved(), "lockstep: after each message on this (input) topic ..."),
    Param("wait_topic", "", "... wait for one message on this (output) topic; empty: free-running"),
    Param(
        "wait_timeout", 5.0, "lockstep: wall seconds to wait before going on (counted as a miss)", lo=1e-3, hi=3600.0
    ),
    Param(
        "startup_timeout", 30.0, "wall seconds to wait for the subscribers of every replayed topic", lo=0.0, hi=3600.0
    ),
    Param(
        "min_subscribers",
        1,
        "wait until every replayed topic has this many subscribers matched (its node, and a recorder of the "
        "replay: 2), then until each has matched every subscriber the graph lists, so that a recording of the "
        "replay holds its first messages",
        lo=1,
        hi=1000,
    ),
    Param(
        "wait_for_recorder",
        "",
        "lockstep: before the first message, also wait until the recorder of this node name reports on "
        "/diagnostics that its reader matched every publisher of wait_topic (its own side of the match); "
        "'': do not wait",
    ),
]


class Replay(Node):
    def __init__(self) -> None:
        super().__init__("replay")
        self.diag = Diagnostics(self)
        self._now_ns = 0
        self.diag.now = lambda: ns_stamp(self._now_ns)  # the replay is the clock: the bag's time
        p = self.p = declare(self, PARAMS)
        if self.get_parameter("use_sim_time").value:
            raise ParameterError("parameter 'use_sim_time': the replay is the clock; run it with use_sim_time false")
        if not p.bag:
            raise ParameterError("parameter 'bag': give the bag to replay")
        self.remap = {}
        for item in (r for r in p.remap if r):
            a, sep, b = item.partition(":=")
            if not sep or not a or not b:
                raise ParameterError(f"parameter 'remap': '{item}' is not 'from:=to'")
            self.remap[a] = b
        try:
            msgs = list(iter_raw(Path(p.bag)))
        except (OSError, ValueError) as exc:
            raise ParameterError(f"parameter 'bag': {exc}") from None
        wanted = {t for t in p.topics if t}
        self.messages = [
            (topic, ty, t, data) for topic, ty, t, data in msgs if (topic in wanted if wanted else topic != CLOCK.name)
        ]
        if not self.messages:
            raise ParameterError(
                f"parameter 'topics': nothing to replay from {p.bag} (topics {sorted(wanted) or 'all'})"
            )
        self.messages.sort(key=lambda m: m[2])
        t_first = self.messages[0][2] + int(p.start_offset * 1e9)
        self.messages = [m for m in self.messages if m[2] >= t_first]
        if not self.messages:
            span = (max(m[2] for m in msgs) - min(m[2] for m in msgs)) * 1e-9
            raise ParameterError(f"parameter 'start_offset': {p.start_offset} s is beyond the bag ({span:.3f} s long)")
        self.pubs = {}
        for topic, ty, _, _ in self.messages:
            if topic not in self.pubs:
                qos = CLOCK_QOS if topic == CLOCK.name else DATA_QOS
                self.pubs[topic] = self.create_publisher(message_class(ty), self.remap.get(topic, topic), qos)
        self.clock_pub = publisher(self, CLOCK) if p.publish_clock and CLOCK.name not in self.pubs else None
        self.got = 0
        self.misses = 0

    def _on_output(self, _msg) -> None:
        self.got += 1

    def run(self, executor) -> int:
        p = self.p
        deadline = time.monotonic() + p.startup_timeout
        pubs = list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub is not None else [])
        while (
            any(pub.get_subscription_count() < p.min_subscribers for pub in self.pubs.values())
            and time.monotonic() < deadline
        ):
            executor.spin_once(timeout_sec=0.05)
        wait_matched(self, pubs, timeout=max(0.0, min(2.0, deadline - time.monotonic())))
        lockstep = bool(p.wait_topic)
        if lockstep:
            # the output's type comes from the graph (the node under test publishes it)
            while time.monotonic() < deadline:
                types = dict(self.get_topic_names_and_types())
                if p.wait_topic in types:
                    break
                executor.spin_once(timeout_sec=0.05)
            else:
                self.get_logger().error(f"lockstep: no publisher of {p.wait_topic} appeared")
                return 1
            self.create_subscription(
                message_class(types[p.wait_topic][0]), p.wait_topic, self._on_output, DATA_QOS, raw=True
            )
            if p.wait_for_recorder:
                watch = RecorderWatch(self, p.wait_for_recorder)
                topic = self.resolve_topic_name(p.wait_topic)
                while missing := watch.missing([(topic, max(1, self.count_publishers(topic)))]):
                    if time.monotonic() > deadline:
                        self.get_logger().error("lockstep: " + "; ".join(missing))
                        return 1
                    executor.spin_once(timeout_sec=0.05)
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
        self.diag.set(OK, f"replaying {len(self.messages)} messages from {p.bag}", force=True)
        t0_bag = self.messages[0][2]
        self._now_ns = t0_bag
        t0_wall = time.monotonic()
        last_clock = None
        for topic, _, t, data in self.messages:
            if not lockstep:
                due = t0_wall + (t - t0_bag) * 1e-9 / p.rate
                while (left := due - time.monotonic()) > 0:
                    executor.spin_once(timeout_sec=left)
            self._now_ns = t
            if self.clock_pub is not None and t != last_clock:
                self.clock_pub.publish(Clock(clock=ns_stamp(t)))
                last_clock = t
            self.pubs[topic].publish(data)
            if lockstep and topic == p.trigger_topic:
                want = self.got + 1
                end = time.monotonic() + p.wait_timeout
                while self.got < want and time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                if self.got < want:
                    self.misses += 1
                    self.diag.count("missed_outputs")
                    self.diag.set(WARN, f"lockstep: no {p.wait_topic} after the message at {t * 1e-9:.3f} s")
        time.sleep(0.2)
        self.diag.set(
            OK if not self.misses else WARN,
            f"replayed {len(self.messages)} messages, {self.misses} missed output(s)",
            force=True,
        )
        self.get_logger().info(f"replayed {len(self.messages)} messages, {self.misses} missed output(s)")
        pubs = list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub is not None else [])
        left = drain(pubs, 30.0)  # a slow reader still catching up keeps what we sent
        if left:
            self.get_logger().error(f"exiting with samples not acknowledged on {', '.join(left)}")
        return 0


def main(args: list[str] | None = None) -> int:
    return main_for("replay", Replay, args)


if __name__ == "__main__":
    sys.exit(main())
