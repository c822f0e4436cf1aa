"""recorder: every topic of the run (or a given list) to a rosbag2 directory (metadata.yaml + one
chunked, zstd-compressed .mcap) that `ros2 bag info`, rosbags' AnyReader, Foxglove and the mcap
library's ROS 2 decoder read. Messages are kept serialized (no decode); the log time of a message
that starts with a stamp (Header or Clock) is that stamp, so a sim-time run is recorded on its own
timeline; other messages get the node's clock. Killed, the bag keeps every written chunk
(`recover_bag` mends it); stopped with Ctrl-C it is closed properly. What it did not receive is
said, not silent: the writers' sequence numbers show a writer's first samples sent before the
recorder matched it and any gap (ll_recording.core.sequence; /diagnostics, written by every node,
is not counted: its writers' numbers interleave); each is logged (WARN), counted on
/diagnostics (`not_received`, `not_received:<topic>`; recorded in the bag when /diagnostics is) and
in the closing line.
"""

from __future__ import annotations

import sys
import time
from contextlib import ExitStack
from functools import partial

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_policy_name_from_kind

from ll_common.diagnostics import NOT_RECEIVED_KEY, OK, RECORDS_KEY, WARN, WRITERS_KEY, Diagnostics
from ll_common.interfaces import by_name
from ll_common.messages import message_class
from ll_common.node_main import main_for
from ll_common.parameters import Param, ParameterError, declare
from ll_common.qos import PUBLISHER_QOS
from ll_recording.bag import STAMPED_FIRST, BagWriter, leading_stamp_ns
from ll_recording.core.sequence import CLOSING, SEVERAL_WRITERS, format_counts, graph_ledger

EXECUTOR_TURN = 0.02  # s of wall time between the executor's turns (timers, discovery, QoS events, services)

PARAMS = [
    Param("output", "", "bag directory to create (must not exist or be empty)"),
    Param(
        "topics",
        [""],
        "topics to record as 'name' or 'name:pkg/msg/Type' (typed ones are subscribed at once); "
        "empty: every topic discovered",
    ),
    Param("exclude", ["/rosout", "/parameter_events"], "topics never recorded"),
    Param("discovery_period", 0.2, "how often to look for new topics [s, wall]", lo=0.01, hi=60.0),
    Param(
        "chunk_size",
        262144,
        "MCAP chunk size [bytes]: what a killed recorder can lose at most; it includes the schema and channel "
        "records each chunk repeats (about 19 kB for the graph's ten topics)",
        lo=65536,
        hi=2**30,
    ),
    Param("compression", "zstd", "chunk compression", choices=("zstd", "lz4", "none")),
    Param(
        "depth",
        0,
        "subscription history per topic; 0: keep all (never overwrite a sample not yet written)",
        lo=0,
        hi=100000,
    ),
    Param("custom_data", [""], "'key=value' pairs stored in metadata.yaml (e.g. controller=rise_ll)"),
    Param("metadata_period", 2.0, "rewrite metadata.yaml this often while recording [s, wall]", lo=0.1, hi=3600.0),
]


INCOMPATIBLE_KEY = "incompatible_writers:"  # + topic: writers its reader cannot match (their QoS)


def qos_policy_name(kind) -> str:
    try:
        return qos_policy_name_from_kind(kind)
    except Exception:  # an rmw kind rclpy does not name
        return str(kind)


def ours_latched(name: str) -> bool:
    """Whether our writers of a topic of the topic table offer transient-local durability:
    /diagnostics (ll_common.qos.DIAG_PUB_QOS), a global name. Other names (a namespaced data topic,
    a topic not in the table) are volatile."""
    try:
        topic = by_name(name)
    except KeyError:
        return False
    return PUBLISHER_QOS[topic.qos].durability == DurabilityPolicy.TRANSIENT_LOCAL


def qos_dict(q) -> dict:
    def dur(d):
        ns = d.nanoseconds
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    return {
        "history": q.history.name.lower(),
        "depth": q.depth,
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": dur(q.deadline),
        "lifespan": dur(q.lifespan),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": dur(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
    }


class Recorder(Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        self.diag = Diagnostics(self)
        p = self.p = declare(self, PARAMS)
        if not p.output:
            raise ParameterError("parameter 'output': give the bag directory to write")
        self.wanted: dict[str, str | None] = {}
        for item in (t for t in p.topics if t):
            name, _, msgtype = item.partition(":")
            self.wanted[name] = msgtype or None
        custom = {}
        for item in (c for c in p.custom_data if c):
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise ParameterError(f"parameter 'custom_data': '{item}' is not 'key=value'")
            custom[key] = value
        try:
            self.bag = BagWriter(p.output, chunk_size=p.chunk_size, compression=p.compression, custom_data=custom)
        except (OSError, ValueError) as exc:
            raise ParameterError(f"parameter 'output': {exc}") from None
        try:
            self._start(p)
        except BaseException:  # a refused topic, or Ctrl-C before the node is up: the bag is closed, not left open
            self.bag.close()
            raise

    def _start(self, p) -> None:
        self.subs = {}
        self.received: dict[str, int] = {}
        self.ledger = graph_ledger()
        for name, msgtype in self.wanted.items():
            if msgtype:
                try:
                    message_class(msgtype)
                except (ImportError, AttributeError, ValueError):
                    raise ParameterError(
                        f"parameter 'topics': cannot record {name}: type '{msgtype}' is not installed"
                    ) from None
                self.subscribe(name, msgtype, None, latched=ours_latched(name))
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.discovery_period, self.discover, clock=wall)
        self.create_timer(p.metadata_period, self.flush_metadata, clock=wall)
        self.discover()
        self.get_logger().info(f"recording to {p.output}")

    def discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or name in self.p.exclude or not types:
                continue
            if self.wanted and name not in self.wanted:
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            self.subscribe(name, types[0], [i.qos_profile for i in infos])

    def subscribe(self, name: str, msgtype: str, offered, latched: bool | None = None) -> None:
        """Record `name`. The reader's QoS follows the writers `offered` (rosbag2's rule: reliable
        and transient-local only if every one offers it); a typed topic is subscribed before any
        writer is seen (offered None): reliable, and transient-local where `latched` says our
        writers of it offer that (the topic table's /diagnostics)."""
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.diag.count("unknown_types")
            self.diag.set(WARN, f"cannot record {name}: type {msgtype} is not installed")
            self.subs[name] = None
            return
        reliable = not offered or all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        if latched is None:
            latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_ALL if self.p.depth == 0 else HistoryPolicy.KEEP_LAST,
            depth=self.p.depth or 1000,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        self.bag.add_topic(name, msgtype, [qos_dict(q) for q in offered] if offered else None)
        stamped = msgtype in STAMPED_FIRST
        clock = self.get_clock()
        writers = partial(self.writers, name)  # asked only on a break in a writer's numbering

        def on_message(data: bytes, info: dict, name=name, stamped=stamped) -> None:
            t = leading_stamp_ns(data) if stamped else None
            self.bag.write(name, data, t if t is not None else clock.now().nanoseconds)
            self.received[name] = self.received.get(name, 0) + 1
            found = self.ledger.see(name, info.get("publication_sequence_number"), writers)
            if found:
                self.report(name, *found)

        def on_incompatible(event, name=name) -> None:
            # A writer that offers less than the reader asks (a volatile /diagnostics writer that
            # appears after the reader chose transient-local): DDS matches it never, so none of
            # its messages reach the bag. Said, not silent.
            self.diag.counters[INCOMPATIBLE_KEY + name] = event.total_count
            self.get_logger().warning(
                f"{name}: {event.total_count} writer(s) offer a QoS this recorder's reader does not accept "
                f"(policy {qos_policy_name(event.last_policy_kind)}; it asked for {qos.durability.name.lower()}): "
                "their messages are not recorded"
            )
            self.diag.set(WARN, self.status() + f"; writers not recorded (incompatible QoS) on {name}", force=True)

        if name in SEVERAL_WRITERS:
            self.get_logger().info(f"{name}: written by every node; what it did not receive is not counted")
        self.subs[name] = self.create_subscription(
            cls,
            name,
            on_message,
            qos,
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible),
        )

    def run(self, executor) -> int:
        """Wait on the recorded topics alone (one wait set of the subscriptions, kept while they
        do not change) and take every message that came (drain), without the executor's wait set
        per message: it holds every timer, service and QoS event handler of the node and was built
        for each burst of messages (0.3-0.5 ms, three bursts a sample in the lockstep graph: 58 %
        of the recorder's time, the graph's busiest process). The executor (timers, discovery,
        QoS events, parameter services) gets a turn every EXECUTOR_TURN."""
        waiter = _SubscriptionWaiter(self.context)
        next_turn = 0.0
        while rclpy.ok():
            if time.monotonic() >= next_turn:
                executor.spin_once(timeout_sec=0.0)
                next_turn = time.monotonic() + EXECUTOR_TURN
            subs = [sub for sub in self.subs.values() if sub is not None]
            ready = waiter.wait(subs, max(0.0, next_turn - time.monotonic()))
            if ready:
                self.drain(ready)
        return 0

    def drain(self, subs=None, limit: int = 1000) -> int:
        """Take and record what is waiting on each subscription (all, or those given; at most
        `limit` per topic a turn, so that timers and services still get their turn under a flood).
        Returns the count."""
        n = 0
        for sub in list(self.subs.values()) if subs is None else subs:
            if sub is None:
                continue
            for _ in range(limit):
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, sub.raw)
                except InvalidHandle:  # destroyed meanwhile (shutdown)
                    break
                if taken is None:
                    break
                sub.callback(*taken)
                n += 1
        return n

    def writers(self, name: str) -> list[bytes]:
        return [bytes(i.endpoint_gid) for i in self.get_publishers_info_by_topic(name)]

    def report(self, name: str, kind: str, n: int) -> None:
        if kind == "uncounted":
            self.get_logger().info(f"{name}: several writers at a time; what it did not receive is not counted")
            return
        what = (
            "published before the first one received from a new writer"
            if kind == "before_match"
            else "skipped in a writer's numbering"
        )
        self.get_logger().warning(f"{name}: {n} message(s) {what}: not received, not in the bag")
        self.diag.counters[NOT_RECEIVED_KEY + name] = self.ledger.not_received[name]
        self.diag.counters["not_received"] = self.ledger.total
        self.diag.set(WARN, self.status())

    def status(self) -> str:
        text = f"recording: {self.bag.message_count} messages on {len(self.bag.topics)} topics"
        if self.ledger.total:
            text += f"; not received: {format_counts(self.ledger.not_received)}"
        return text

    def writers_matched(self) -> dict[str, int]:
        """Per recorded topic, the writers this recorder's reader has matched (its own side of
        the match). A writer can match the reader before the reader matches it, and what it sends
        meanwhile is lost to a volatile reader; the lockstep sim waits for these counts
        (sim_node's wait_for_recorder), not only for its own view of the graph."""
        return {name: sub.get_publisher_count() for name, sub in self.subs.items() if sub is not None}

    def flush_metadata(self) -> None:
        self.bag.write_metadata()
        matched = {f"{WRITERS_KEY}{name}": n for name, n in self.writers_matched().items()}
        changed = any(self.diag.counters.get(k) != v for k, v in matched.items())
        self.diag.counters.update(
            {
                "messages": self.bag.message_count,
                "topics": len(self.bag.topics),
                RECORDS_KEY: "listed" if self.wanted else "all",  # all: a topic not yet counted is still to come
                **matched,
            }
        )
        self.diag.set(WARN if self.ledger.total else OK, self.status(), force=changed)

    def close(self) -> None:
        self.bag.close()
        # stderr, not the ROS logger: after Ctrl-C the context (and /rosout) may be gone already
        lost = format_counts(self.ledger.not_received)
        print(
            f"[INFO] [recorder]: closed {self.p.output}: {self.bag.message_count} messages"
            + (f"; {CLOSING}{lost}" if lost else ""),
            file=sys.stderr,
            flush=True,
        )


class _SubscriptionWaiter:
    """A wait set of subscriptions only (rclpy's own WaitSet, as its executors build one), made
    again only when their number changes: wait(subs, timeout) returns those with a message."""

    def __init__(self, context) -> None:
        self.context = context
        self.wait_set, self.size = None, -1

    def wait(self, subs: list, timeout: float) -> list:
        with ExitStack() as handles:  # each handle valid while it is waited on, as the executors hold them
            handles.enter_context(self.context.handle)
            live = []
            for sub in subs:
                try:
                    handles.enter_context(sub.handle)
                    live.append(sub)
                except InvalidHandle:  # destroyed meanwhile (shutdown)
                    continue
            if not live:
                time.sleep(timeout)
                return []
            if len(live) != self.size:
                self.wait_set = _rclpy.WaitSet(len(live), 0, 0, 0, 0, 0, self.context.handle)
                self.size = len(live)
            ws = self.wait_set
            ws.clear_entities()
            for sub in live:
                ws.add_subscription(sub.handle)
            ws.wait(int(timeout * 1e9))
            ready = ws.get_ready_entities("subscription")
            return [sub for sub in live if sub.handle.pointer in ready]


def main(args: list[str] | None = None) -> int:
    return main_for("recorder", Recorder, args)


if __name__ == "__main__":
    sys.exit(main())
