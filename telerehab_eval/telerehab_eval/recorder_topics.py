"""The recorder's topic table: type and QoS of each topic of the graph (docs/topics.md).

A topic of the table is subscribed when the recorder starts, before any publisher exists,
with the type and the QoS the graph uses for it (GRAPH_TYPES, GRAPH_QOS). Another listed
topic is subscribed once discovery finds it, with OTHER_QOS relaxed to best effort /
volatile when a publisher offers only that, as rosbag2 does (:func:`subscription_qos`).
The reader cache is at least ``queue_depth`` deep (depth does not take part in QoS
matching), so a burst waits there while the node writes.

Each bag connection carries the offered QoS of the topic's publishers in the rosbag2
metadata format of Jazzy, so a player can reuse it: for a topic of the table the profile
its publishers use (OFFERED_QOS), for another topic those of its publishers as seen in the
graph (history and depth, which discovery does not report, from OTHER_QOS).
QoS profiles are rclpy's; nothing else of ROS is used here.
"""
from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from telerehab_common.ros.qos import (CLOCK_QOS, LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS,
                                      STATUS_QOS)

from .bag import make_qos
from .graph_types import DEFAULT_TOPICS, GRAPH_TYPES

__all__ = ["CLOCK_SUB_QOS", "GRAPH_QOS", "OFFERED_QOS", "GRAPH_TYPES", "DEFAULT_TOPICS",
           "OTHER_QOS", "subscription_qos", "offered_record", "start_qos", "found_qos",
           "message_class"]

# /clock: rclpy's own clock subscriptions are best effort; this also matches a
# best-effort publisher (a player). Reliable publishers (the plant) are compatible.
CLOCK_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)

_SAMPLE_TOPICS = ("/master/joint_states", "/master/human_torque", "/master/command",
                  "/master/controller_state", "/master/tau_net", "/master/tau_refl",
                  "/slave/joint_states", "/slave/human_torque", "/slave/command",
                  "/slave/controller_state", "/slave/therapist_torque", "/slave/reference",
                  "/slave/feedback_torque")

# QoS of each topic of the bilateral graph (docs/topics.md, telerehab_common.ros.qos)
GRAPH_QOS: dict[str, QoSProfile] = {
    **{t: SAMPLE_QOS for t in _SAMPLE_TOPICS},
    "/master/reference": REFERENCE_QOS,
    "/telerehab/start": LATCHED_QOS,
    "/eval/score": LATCHED_QOS,
    "/channel/stats": STATUS_QOS,
    "/diagnostics": STATUS_QOS,
    "/clock": CLOCK_SUB_QOS,
}
# what the graph's publishers offer (the plant publishes /clock reliable, depth 1)
OFFERED_QOS: dict[str, QoSProfile] = {**GRAPH_QOS, "/clock": CLOCK_QOS}
# profile of a listed topic that is not part of the graph's table
OTHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def subscription_qos(base: QoSProfile, offered: list[QoSProfile], depth: int = 0) -> QoSProfile:
    """``base`` relaxed so that it matches every offered profile: best effort if a
    publisher is best effort, volatile if one is volatile (rosbag2's adaptation); the
    reader cache is at least ``depth`` deep (depth is not part of QoS matching)."""
    reliability, durability = base.reliability, base.durability
    if any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if any(p.durability == DurabilityPolicy.VOLATILE for p in offered):
        durability = DurabilityPolicy.VOLATILE
    return QoSProfile(history=base.history, depth=max(base.depth, depth),
                      reliability=reliability, durability=durability)


def offered_record(profile: QoSProfile, fallback: QoSProfile):
    """A publisher's offered QoS as a bag QoS record (history/depth from ``fallback``
    when discovery reports them unknown)."""
    history, depth = profile.history.value, profile.depth
    if history not in (HistoryPolicy.KEEP_LAST.value, HistoryPolicy.KEEP_ALL.value) or (
            history == HistoryPolicy.KEEP_LAST.value and depth == 0):
        history, depth = fallback.history.value, fallback.depth
    return make_qos(history, depth, profile.reliability.value, profile.durability.value,
                    deadline_ns=int(profile.deadline.nanoseconds),
                    lifespan_ns=int(profile.lifespan.nanoseconds),
                    liveliness=profile.liveliness.value,
                    liveliness_lease_ns=int(profile.liveliness_lease_duration.nanoseconds),
                    avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def start_qos(topic: str, depth: int) -> tuple[QoSProfile, list]:
    """(subscription QoS, bag QoS records) of a table topic subscribed before any
    publisher exists: the graph's profile, and the profile its publishers offer."""
    offered = OFFERED_QOS[topic]
    return subscription_qos(GRAPH_QOS[topic], [], depth), [offered_record(offered, offered)]


def found_qos(topic: str, offered: list[QoSProfile], depth: int) -> tuple[QoSProfile, list]:
    """(subscription QoS, bag QoS records) of a topic found in the graph with the
    publishers' ``offered`` profiles (the base profile's record when there are none)."""
    base = GRAPH_QOS.get(topic, OTHER_QOS)
    records = [offered_record(o, base) for o in offered] or [offered_record(base, base)]
    return subscription_qos(base, offered, depth), records


def message_class(msgtype: str):
    """'pkg/msg/Name' -> the generated Python class, or None."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None
