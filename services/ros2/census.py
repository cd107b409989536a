"""What the other nodes of the ROS graph publish, with message counts.

A wrong topic name is the commonest reason a ROS 2 controller never answers: the
bridge's failure names the topic it waited on and every topic the other nodes
publish, with how many messages it saw on each, so the mistake shows in one look.
Counting means subscribing: a topic is counted from when the census first sees it
(every 0.25 s), and only for message types importable here.
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

__all__ = ["TopicCensus"]

#: Every node publishes these; they say nothing about a controller.
_EVERY_NODE = ("/rosout", "/parameter_events")
_MAX_TOPICS = 64


def message_class(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Name``, or None when it is not importable."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        return None
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2], None)
    except ImportError:
        return None


class TopicCensus:
    """Topics with a publisher other than ``own_name``, and messages seen on each."""

    def __init__(self, node: Node, own_name: str) -> None:
        self._node = node
        self._own = own_name
        self.types: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._subs: list[Any] = []

    def update(self) -> None:
        node = self._node
        for topic, types in node.get_topic_names_and_types():
            if topic in self.types or topic in _EVERY_NODE or len(self.types) >= _MAX_TOPICS:
                continue
            foreign = [i for i in node.get_publishers_info_by_topic(topic)
                       if i.node_name != self._own]
            if not foreign:
                continue
            self.types[topic] = types[0] if types else "?"
            cls = message_class(self.types[topic])
            if cls is None:
                continue
            self.counts[topic] = 0

            def count(_msg: Any, t: str = topic) -> None:
                self.counts[t] += 1

            # Best effort matches every publisher, reliable or not.
            self._subs.append(node.create_subscription(
                cls, topic, count, QoSProfile(depth=10,
                                              reliability=ReliabilityPolicy.BEST_EFFORT)))

    def describe(self) -> str:
        """``the other nodes publish: /a (pkg/msg/T): 12 messages, ...``."""
        if not self.types:
            return "no other ROS 2 node publishes any topic (ROS_DOMAIN_ID and discovery " \
                   "range must match the bridge's)"
        parts = []
        for t in sorted(self.types):
            n = self.counts.get(t)
            parts.append(f"{t} ({self.types[t]}): " +
                         (f"{n} messages" if n is not None else "not counted"))
        return "the other nodes publish: " + ", ".join(parts)
