"""Publishers and subscriptions of the graph's topics as the topic table gives them
(ll_common.interfaces): the message type and the QoS profile come from the table, the name too
unless a node's parameter renames it.

Composition (the composed vehicle, ll_bringup.vehicle_process): nodes built in one process after
`compose(topics)` hand each message on those topics to the subscribing nodes of the process by a
direct call, as rclcpp's intra-process delivery does, and still publish it for everyone else (the
recorder, tools): first the call, then the publication, so the command's path holds no DDS
write of the cloud or the wrench (docs/decisions.md, "Composed vehicle"). A node of the process
does not also take the same message back from DDS: its subscription to a handed-over topic is
the direct call only.

The types ll_common.cdr serialises are published as those bytes (the same on the wire as rclpy's
typed publication, and 4-8x cheaper), and the types it reads are taken as bytes and decoded by it
(a view with every field, 2-7x cheaper than rclpy's take); `LL_RAW_PUBLISH=0` and `LL_RAW_TAKE=0`
in the environment turn each off. Bytes it cannot read go to rclpy's deserialisation; bytes
neither can read are dropped with a warning (throttled), never raised into the executor."""

from __future__ import annotations

import itertools
import os
import time
from typing import Callable

from rclpy.node import Node

from .cdr import DECODERS, ENCODERS
from .interfaces import Topic
from .messages import message_class
from .qos import PUBLISHER_QOS, SUBSCRIBER_QOS


class _Composition:
    """The process's hand-over table: the topics handed over (as the nodes name them, resolved
    per node: namespace and remapping), and per resolved name the callbacks of its local subscribers."""

    def __init__(self) -> None:
        self.topics: tuple[str, ...] = ()
        self.local: dict[str, list[Callable]] = {}
        self.nodes: set[str] = set()  # fully qualified names of the process's composed nodes

    def here(self, namespace: str, name: str) -> bool:
        """Whether the node namespace/name (a graph query's) is one of this process's."""
        return f"{namespace.rstrip('/')}/{name}" in self.nodes

    def handed_over(self, node: Node, name: str) -> str | None:
        """The resolved name if `name`, resolved for `node`, is a handed-over topic."""
        resolved = node.resolve_topic_name(name)
        if any(node.resolve_topic_name(t) == resolved for t in self.topics):
            return resolved
        return None


COMPOSITION = _Composition()


def compose(topics: list[str]) -> None:
    """From now on, in this process, messages on these topics go to the local subscribers by a
    direct call (before the DDS publication), and local subscriptions to them take nothing from DDS."""
    COMPOSITION.topics = tuple(topics)
    COMPOSITION.local = {}
    COMPOSITION.nodes = set()


class RawPublisher:
    """A publisher that publishes each message as the bytes ll_common.cdr makes of it; everything
    else is the rclpy publisher's."""

    def __init__(self, pub, encode: Callable) -> None:
        self._pub = pub
        self._encode = encode

    def publish(self, msg) -> None:
        self._pub.publish(msg if type(msg) is bytes else self._encode(msg))  # bytes as rclpy takes them

    def __getattr__(self, name):
        return getattr(self._pub, name)


class DirectPublisher:
    """A publisher that calls the process's subscribers of its topic with each message, then
    publishes it; everything else is the (rclpy or raw) publisher's."""

    def __init__(self, pub, callbacks: list[Callable]) -> None:
        self._pub = pub
        self._callbacks = callbacks

    def publish(self, msg) -> None:
        for cb in self._callbacks:
            cb(msg)
        self._pub.publish(msg)

    def __getattr__(self, name):
        return getattr(self._pub, name)


def publishes_bytes(pub) -> bool:
    """Whether `pub` publishes the CDR bytes ll_common.cdr makes of each message (a RawPublisher,
    handed over or not), so that a view of the message's fields (a decoder's form) is enough."""
    return isinstance(pub._pub if isinstance(pub, DirectPublisher) else pub, RawPublisher)


def reusable(pub) -> bool:
    """Whether a node may fill one message object for every publication on `pub` (rclpy copies it
    into the DDS sample within publish()): not where a subscriber of this process is handed the
    object itself, which it may keep (a composed node's held command or sample)."""
    return not isinstance(pub, DirectPublisher)


def publisher(node: Node, topic: Topic, name: str | None = None):
    pub = node.create_publisher(message_class(topic.type), name or topic.name, PUBLISHER_QOS[topic.qos])
    if topic.type in ENCODERS and os.environ.get("LL_RAW_PUBLISH", "1") != "0":
        pub = RawPublisher(pub, ENCODERS[topic.type])
    if COMPOSITION.topics:
        resolved = COMPOSITION.handed_over(node, name or topic.name)
        if resolved is not None:
            return DirectPublisher(pub, COMPOSITION.local.setdefault(resolved, []))
    return pub


def subscription(node: Node, topic: Topic, callback, name: str | None = None, **kwargs):
    if COMPOSITION.topics:
        resolved = COMPOSITION.handed_over(node, name or topic.name)
        if resolved is not None:
            COMPOSITION.local.setdefault(resolved, []).append(_handed_over(callback))
            return None
    cls = message_class(topic.type)
    decode = DECODERS.get(topic.type) if os.environ.get("LL_RAW_TAKE", "1") != "0" else None
    if decode is not None:
        callback = _decoding(node, name or topic.name, cls, decode, callback)
    return node.create_subscription(
        cls, name or topic.name, callback, SUBSCRIBER_QOS[topic.qos], raw=decode is not None, **kwargs
    )


def _decoding(node: Node, topic: str, cls, decode: Callable, callback: Callable) -> Callable:
    """A raw subscription's callback: the message decoded by ll_common.cdr (rclpy's deserialisation
    for bytes it cannot read), then the node's callback; bytes neither reads are dropped, said once
    every 5 s."""
    from rclpy.serialization import deserialize_message

    def read(data: bytes):
        try:
            return decode(data)
        except Exception:
            try:
                return deserialize_message(data, cls)
            except Exception as exc:
                diag = getattr(node, "diag", None)  # the node's /diagnostics counters, where it has them
                if diag is not None:
                    diag.count(f"undecodable:{topic}")
                node.get_logger().warning(
                    f"{topic}: a message of {len(data)} bytes that is no {cls.__name__} ({exc}): dropped",
                    throttle_duration_sec=5.0,
                )
                return None

    if _takes_info(callback):  # rclpy gives the message info to a callback of two arguments: so does this

        def on_bytes_with_info(data: bytes, info) -> None:
            msg = read(data)
            if msg is not None:
                callback(msg, info)

        return on_bytes_with_info

    def on_bytes(data: bytes) -> None:
        msg = read(data)
        if msg is not None:
            callback(msg)

    return on_bytes


def _handed_over(callback: Callable) -> Callable:
    """A handed-over subscriber's callback as DirectPublisher calls it (with the message): one that
    takes the message info (rclpy's rule, _takes_info) gets a dict of rclpy's keys as a DDS take
    would give it, its source and reception times the call's (the system clock, which the
    middleware stamps by) and its sequence numbers the count of messages handed over to it."""
    if not _takes_info(callback):
        return callback
    count = itertools.count(1)

    def with_info(msg) -> None:
        t, n = time.time_ns(), next(count)
        callback(
            msg,
            {"source_timestamp": t, "received_timestamp": t, "publication_sequence_number": n,
             "reception_sequence_number": n},
        )  # fmt: skip

    return with_info


def _takes_info(callback: Callable) -> bool:
    """rclpy's rule (Subscription's callback type): a callback that cannot be called with the
    message alone but can with the message and its info (a dict) gets both; one that can be
    called with neither is refused when the subscription is made, as rclpy refuses it."""
    import inspect

    sig = inspect.signature(callback)
    for args in ((None,), (None, None)):
        try:
            sig.bind(*args)
            return len(args) == 2
        except TypeError:
            continue
    raise RuntimeError(f"subscription callback {callback!r} takes neither (msg) nor (msg, info)")
