"""Publishers and subscriptions without rclpy's default QoS-event handlers.

rclpy adds event handlers (incompatible QoS/type warnings) to every endpoint, and the
executor rebuilds its wait set with all of them on every wake-up; at 1 kHz that was the
largest single cost of a node (docs/design.md, "Performance"). The graph's QoS profiles
are fixed in telerehab_common.qos, so the per-sample endpoints go without them.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

__all__ = ["publisher", "subscription"]


def publisher(node, msg_type, topic: str, qos):
    return node.create_publisher(msg_type, topic, qos,
                                 event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))


def subscription(node, msg_type, topic: str, callback, qos):
    return node.create_subscription(
        msg_type, topic, callback, qos,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
