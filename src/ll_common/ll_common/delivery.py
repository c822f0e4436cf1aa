"""Delivery guarantees around a node's publishers: wait until they matched every listed reader
before the first output, and until every reader acknowledged every sample before exiting."""

from __future__ import annotations

import time

from rclpy.duration import Duration
from rclpy.node import Node


def wait_matched(node: Node, publishers, timeout: float = 2.0) -> bool:
    """Before a node's first publication: wait (wall, up to `timeout`) until each publisher has
    matched every subscriber the graph lists for its topic. A volatile reader gets nothing sent
    before it matched, so a node started into a running graph (a restarted fusion) would lose its
    first outputs to a recorder that is slower to match than the others (seen: 770 samples)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(p.get_subscription_count() >= node.count_subscribers(p.topic_name) for p in publishers):
            return True
        time.sleep(0.005)
    return False


def drain(publishers, timeout: float) -> list[str]:
    """Wait (wall, at most `timeout` s in all) until every reliable reader has acknowledged every
    sample of these publishers; the topics still not acknowledged. A node that exits on its own
    (the sim at the end of its run, the replay) calls it first: a writer's history, which holds the
    samples a stalled reader (a stopped recorder) has not taken yet, dies with its process."""
    end = time.monotonic() + timeout
    left = []
    for pub in publishers:
        remaining = max(0.0, end - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            left.append(pub.topic_name)
    return left
