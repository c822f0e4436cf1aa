"""Publishers and subscriptions of the graph's topics as the topic table gives them
(ll_common.interfaces): the message type and the QoS profile come from the table, the name too
unless a node's parameter renames it."""

from __future__ import annotations

from rclpy.node import Node

from .interfaces import Topic
from .messages import message_class
from .qos import PUBLISHER_QOS, SUBSCRIBER_QOS


def publisher(node: Node, topic: Topic, name: str | None = None):
    return node.create_publisher(message_class(topic.type), name or topic.name, PUBLISHER_QOS[topic.qos])


def subscription(node: Node, topic: Topic, callback, name: str | None = None, **kwargs):
    return node.create_subscription(
        message_class(topic.type), name or topic.name, callback, SUBSCRIBER_QOS[topic.qos], **kwargs
    )
