"""Helpers for the tests that start real node processes: a listener node in the test process,
on its own ROS_DOMAIN_ID with localhost-only discovery, and process management via ll_experiment.graph_runner."""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections import defaultdict

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ll_common.qos import DATA_QOS  # noqa: E402

_ids = itertools.count()


def new_domain_id() -> int:
    """A domain id of this test process's own (pid-based), different for every call."""
    return 10 + (os.getpid() * 7 + next(_ids)) % 90


class Listener:
    """A node in the test process: subscribes to topics, publishes test input, queries the graph."""

    def __init__(self, domain_id: int, topics: dict[str, type] | None = None, name: str = "test_listener") -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.msgs: dict[str, list] = defaultdict(list)
        self.readers_matched: dict[str, int] = defaultdict(int)  # this listener's side of each match
        self.lock = threading.Lock()
        for topic, msg_type in (topics or {}).items():
            self.subscribe(topic, msg_type)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def subscribe(self, topic: str, msg_type: type, qos=DATA_QOS) -> None:
        def cb(msg, topic=topic):
            with self.lock:
                self.msgs[topic].append(msg)

        def on_matched(info, topic=topic):
            with self.lock:
                self.readers_matched[topic] = info.current_count

        self.node.create_subscription(
            msg_type, topic, cb, qos, event_callbacks=SubscriptionEventCallbacks(matched=on_matched)
        )

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def publisher(self, msg_type: type, topic: str):
        return self.node.create_publisher(msg_type, topic, DATA_QOS)

    def got(self, topic: str) -> list:
        with self.lock:
            return list(self.msgs[topic])

    def wait_until(self, predicate, timeout: float = 20.0, period: float = 0.05) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(period)
        return predicate()

    def wait_for_subscriber(self, pub, node: str | None = None, timeout: float = 20.0) -> bool:
        """The writer's side of a match, and with `node` the node's side too: its reader may match
        this writer seconds later under load, and what is published meanwhile is lost to it."""
        if not self.wait_until(lambda: pub.get_subscription_count() > 0, timeout):
            return False
        return node is None or self.wait_matched_by(node, pub.topic_name, 1, timeout)

    def wait_reading(self, topic: str, writers: int = 1, timeout: float = 20.0) -> bool:
        """This listener's own reader of `topic` has matched `writers` writers: from then on it
        misses nothing they send (a reader that matches late loses what was sent before)."""

        def matched() -> bool:
            with self.lock:
                return self.readers_matched[topic] >= writers

        return self.wait_until(matched, timeout)

    def wait_matched_by(self, node: str, topic: str, writers: int = 1, timeout: float = 20.0) -> bool:
        """A node's own side of the match: its /diagnostics count of the writers its reader of
        `topic` has matched (ll_common.diagnostics.WRITERS_KEY; the listener must subscribe to
        /diagnostics)."""
        from ll_common.diagnostics import WRITERS_KEY

        def matched() -> bool:
            n = counter_of(self, node, WRITERS_KEY + topic)
            return n is not None and int(n) >= writers

        return self.wait_until(matched, timeout)

    def wait_for_recorder(
        self, topic: str, writers: int = 1, recorder: str = "recorder", timeout: float = 20.0
    ) -> bool:
        return self.wait_matched_by(recorder, topic, writers, timeout)

    def close(self) -> None:
        self._stop = True
        self.thread.join(5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def diagnostics_text(listener: Listener) -> list[tuple[int, str, str]]:
    out = []
    for arr in listener.got("/diagnostics"):
        for st in arr.status:
            out.append(
                (
                    int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level),
                    st.name,
                    st.message,
                )
            )
    return out


def counter_of(listener: Listener, node: str, key: str) -> str | None:
    """The last value of a node's /diagnostics counter the listener received (None: never said)."""
    vals = [
        kv.value
        for a in listener.got("/diagnostics")
        for st in a.status
        if st.name == node
        for kv in st.values
        if kv.key == key
    ]
    return vals[-1] if vals else None


def node_statuses(bag, node: str) -> list[str]:
    """A node's /diagnostics messages, in order, as recorded in a bag."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/diagnostics"]
        return [
            st.message
            for c, _, raw in r.messages(connections=conns)
            for st in r.deserialize(raw, c.msgtype).status
            if st.name == node
        ]


def recorder_statuses(bag) -> list[str]:
    """The recorder's /diagnostics messages, as recorded in its own bag."""
    return node_statuses(bag, "recorder")
