"""Recorder node: writes the topics of a run into a rosbag2 bag (MCAP), like ros2 bag record.

A listed topic of the graph's fixed table (GRAPH_TYPES, docs/topics.md) is subscribed
when the node starts, with its type and the QoS the graph uses for it, and is in the bag
from the start (with 0 messages if nobody publishes it): no sample is lost to discovery
latency, and a topic whose publisher died early is still there. Every
``discover_period`` the node looks for the other listed topics in the graph and
subscribes to each one once it appears, with the QoS of the table or of other topics
(relaxed to best effort / volatile when a publisher offers only that, as rosbag2 does).
A topic the graph offers with another type than the table's (or with several types) is
logged once; only the table's type is recorded. Messages
are taken raw (CDR bytes, never deserialized) and written from the subscription
callbacks straight into the bag (telerehab_eval.bag.BagSink). A callback also takes
whatever else is already waiting on its subscription, so one executor wake-up writes a
whole burst.

Timestamps: like rosbag2, a message is written with its receive time, not its
header.stamp: the time the middleware received it (``received_timestamp``, system
clock), or the system clock when the middleware does not report one. The recorder
never uses simulated time, even when the graph runs on /clock (lockstep): simulated
time stands still or races depending on the load, while the wall clock orders the
messages as they arrived and says when they did. The samples' own times are their
header stamps (and /clock is recorded as well).

The subscriptions keep up to ``queue_depth`` messages each (at least the graph's
depth; depth does not take part in QoS matching), so a burst waits in the reader cache
while the node writes. Each connection carries the offered QoS of the topic's
publishers in the rosbag2 metadata format of Jazzy, so a player can reuse it: for a
topic of the table the profile its publishers use (OFFERED_QOS; subscribed before any
publisher exists), for another topic those of its publishers as seen in the graph
(history and depth, which discovery does not report, from OTHER_QOS).

Stop with SIGINT (or destroy_node): the messages still waiting are taken, the bag is
closed and metadata.yaml written. A process killed with SIGKILL leaves an MCAP file
that is complete up to its last chunk; ``telerehab_eval.bag.repair`` rebuilds the bag.
A write error (disk full, I/O) stops the recording with one line naming it and exit
code 1.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from telerehab_common.ros.node_main import NodeExit, run_nodes
from telerehab_common.ros.qos import (CLOCK_QOS, LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS,
                                  STATUS_QOS)
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.run_params import COMMON_PARAMS
from telerehab_common.spec import ParamError, ParamSpec

from .bag import BagError, BagSink, make_qos, make_typestore

# /clock: rclpy's own clock subscriptions are best effort; this also matches a
# best-effort publisher (a player). Reliable publishers (the plant) are compatible.
CLOCK_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                           reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)

_SAMPLE_TOPICS = ("/master/joint_states", "/master/human_torque", "/master/command",
                  "/master/controller_state", "/master/tau_net", "/master/tau_refl",
                  "/slave/joint_states", "/slave/human_torque", "/slave/command",
                  "/slave/controller_state", "/slave/therapist_torque", "/slave/reference")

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
_JOINT_TORQUE = "telerehab_msgs/msg/JointTorque"
_CONTROLLER_STATE = "telerehab_msgs/msg/ControllerState"
# type of each topic of the table (docs/topics.md): subscribed at start-up
GRAPH_TYPES: dict[str, str] = {
    "/master/joint_states": "sensor_msgs/msg/JointState",
    "/master/human_torque": _JOINT_TORQUE,
    "/master/command": _JOINT_TORQUE,
    "/master/controller_state": _CONTROLLER_STATE,
    "/master/tau_net": _JOINT_TORQUE,
    "/master/tau_refl": _JOINT_TORQUE,
    "/slave/joint_states": "sensor_msgs/msg/JointState",
    "/slave/human_torque": _JOINT_TORQUE,
    "/slave/command": _JOINT_TORQUE,
    "/slave/controller_state": _CONTROLLER_STATE,
    "/slave/therapist_torque": _JOINT_TORQUE,
    "/slave/reference": "telerehab_msgs/msg/SiteMotion",
    "/master/reference": "trajectory_msgs/msg/JointTrajectory",
    "/telerehab/start": "std_msgs/msg/Header",
    "/eval/score": "telerehab_msgs/msg/Score",
    "/channel/stats": "telerehab_msgs/msg/ChannelStats",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}
DEFAULT_TOPICS = list(GRAPH_QOS)
# profile of a listed topic that is not part of the graph's table
OTHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

RECORDER_PARAMS = COMMON_PARAMS + (
    ParamSpec("output", "", "Bag folder to create (must not exist yet)"),
    ParamSpec("topics", DEFAULT_TOPICS, "Absolute names of the topics to record (a topic of "
              "the graph's table is subscribed at start-up, another once it appears in the graph)"),
    ParamSpec("discover_period", 0.1, "Period of the look for new topics in the graph [s]",
              0.01, 10.0),
    ParamSpec("queue_depth", 10000, "Reader cache of each subscription [messages]: bursts "
              "wait here until they are written (at least the graph's depth is used)",
              low=1, high=1_000_000),
    ParamSpec("settle_time", 0.3, "On stop, keep taking messages until none arrived for this "
              "long (samples still in flight when the run ended, resent by reliable QoS) [s]",
              0.0, 10.0),
    ParamSpec("settle_timeout", 3.0, "On stop, the longest wait for the topics to settle [s]",
              0.0, 60.0),
)

_DRAIN_LIMIT = 200       # messages taken per callback beyond the one it was called with


def _duration_ns(d) -> int:
    return int(d.nanoseconds)


def _offered(profile: QoSProfile, fallback: QoSProfile):
    """A publisher's offered QoS as a bag QoS record (history/depth from ``fallback``
    when discovery reports them unknown)."""
    history, depth = profile.history.value, profile.depth
    if history not in (HistoryPolicy.KEEP_LAST.value, HistoryPolicy.KEEP_ALL.value) or (
            history == HistoryPolicy.KEEP_LAST.value and depth == 0):
        history, depth = fallback.history.value, fallback.depth
    return make_qos(history, depth, profile.reliability.value, profile.durability.value,
                    deadline_ns=_duration_ns(profile.deadline),
                    lifespan_ns=_duration_ns(profile.lifespan),
                    liveliness=profile.liveliness.value,
                    liveliness_lease_ns=_duration_ns(profile.liveliness_lease_duration),
                    avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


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


def _message_class(msgtype: str):
    """'pkg/msg/Name' -> the generated Python class, or None."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None


class RecorderNode(Node):
    graph_guard = False      # it records whatever is on the domain (a stray publisher too)

    def __init__(self, name: str = "recorder", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, RECORDER_PARAMS)
        self.p = p
        if not p["output"]:
            raise ParamError(f"{self.get_name()}.output: required (the bag folder to create)")
        self.output = Path(p["output"])
        if self.output.exists():
            raise ParamError(f"{self.get_name()}.output: {self.output} exists already "
                             "(a bag is never overwritten)")
        bad = [t for t in p["topics"] if not t.startswith("/")]
        if bad:
            raise ParamError(f"{self.get_name()}.topics: '{bad[0]}' is not an absolute name")
        self.wanted = list(dict.fromkeys(p["topics"]))
        try:
            self.typestore = make_typestore()
            self.sink = BagSink(self.output, self.typestore)
        except BagError as exc:
            raise ParamError(f"{self.get_name()}.output: {exc}") from None
        self.subs: dict[str, object] = {}     # topic -> rclpy subscription
        self.types: dict[str, str] = {}        # topic -> recorded type
        self.skipped: set[str] = set()         # unknown or ambiguous type, logged once
        self.early: set[str] = set()           # subscribed at start-up from the table
        self.warned: set[str] = set()          # of those, also offered with another type
        self.failed: BagError | None = None
        self.closed = False
        self.max_lag_ns = 0                   # longest receive-to-write delay seen
        for topic in self.wanted:
            if topic in GRAPH_TYPES:
                self._subscribe_known(topic)
        wall = Clock(clock_type=ClockType.STEADY_TIME)   # discovery runs on /clock-less time
        self.create_timer(p["discover_period"], self.discover, clock=wall)
        self.discover()
        self.get_logger().info(f"recording {len(self.wanted)} topics into {self.output}")

    # ------------------------------------------------------------------ discovery
    def discover(self) -> None:
        missing = [t for t in self.wanted if t not in self.subs and t not in self.skipped]
        watched = [t for t in self.wanted if t in self.early and t not in self.warned]
        if not missing and not watched:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in watched:
            self._check_type(topic, graph.get(topic, ()))
        for topic in missing:
            types = graph.get(topic)
            if types:
                self._subscribe(topic, types)

    def _skip(self, topic: str, why: str) -> None:
        self.skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _check_type(self, topic: str, types) -> None:
        """A topic subscribed from the table: warn (once) when the graph also has it with
        another type (a publisher of that type is not recorded)."""
        other = [t for t in types if t != self.types[topic]]
        if other:
            self.warned.add(topic)
            self.get_logger().warning(
                f"not recording {topic} as {', '.join(other)}: the graph's type of {topic} is "
                f"{self.types[topic]} (only that is recorded)")

    def _subscribe_known(self, topic: str) -> None:
        """Subscribe to a topic of the graph's table before it appears, with the table's
        type and QoS; its connection (offered QoS of the table) is in the bag at once."""
        msgtype = GRAPH_TYPES[topic]
        cls = _message_class(msgtype)
        if cls is None or msgtype not in self.typestore.fielddefs:
            return           # not importable here: found by discovery if it appears
        base = GRAPH_QOS[topic]
        offered = OFFERED_QOS[topic]
        self._create(topic, msgtype, cls, subscription_qos(base, [], self.p["queue_depth"]),
                     [_offered(offered, offered)])
        self.early.add(topic)

    def _subscribe(self, topic: str, types: list[str]) -> None:
        if len(types) != 1:
            return self._skip(topic, f"published with several types ({', '.join(types)})")
        msgtype = types[0]
        cls = _message_class(msgtype)
        if cls is None or msgtype not in self.typestore.fielddefs:
            return self._skip(topic, f"type {msgtype} is unknown")
        base = GRAPH_QOS.get(topic, OTHER_QOS)
        offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
        qos = subscription_qos(base, offered, self.p["queue_depth"])
        self._create(topic, msgtype, cls, qos,
                     [_offered(o, base) for o in offered] or [_offered(base, base)])

    def _create(self, topic: str, msgtype: str, cls, qos: QoSProfile, offered: list) -> None:
        """The bag connection of ``topic`` and its raw subscription."""
        try:
            self.sink.add_topic(topic, msgtype, offered)
        except BagError as exc:
            raise NodeExit(1, f"recording stopped: {exc}") from None
        holder: list = []
        sub = self.create_subscription(
            cls, topic, lambda data, info: self._on_message(topic, msgtype, holder[0], data, info),
            qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        holder.append(sub)
        self.subs[topic] = sub
        self.types[topic] = msgtype
        self.get_logger().debug(f"recording {topic} ({msgtype})")

    # ------------------------------------------------------------------ writing
    def _write(self, topic: str, msgtype: str, data: bytes, info) -> None:
        now = time.time_ns()
        t_ns = info.get("received_timestamp", 0) if info else 0
        if t_ns:
            self.max_lag_ns = max(self.max_lag_ns, now - t_ns)
        else:
            t_ns = now
        try:
            self.sink.write(topic, msgtype, data, t_ns)
        except BagError as exc:
            self.failed = exc
            raise NodeExit(1, f"recording stopped: {exc}") from None

    def _take(self, sub):
        """The next message waiting on ``sub`` as (bytes, info), or None."""
        with sub.handle:
            return sub.handle.take_message(sub.msg_type, True)

    def _on_message(self, topic: str, msgtype: str, sub, data: bytes, info) -> None:
        if self.closed:
            return
        self._write(topic, msgtype, data, info)
        for _ in range(_DRAIN_LIMIT):
            taken = self._take(sub)
            if taken is None:
                break
            self._write(topic, msgtype, *taken)

    def drain(self) -> int:
        """Take and write every message still waiting on the subscriptions."""
        n = 0
        for topic, sub in self.subs.items():
            msgtype = self.types[topic]
            while True:
                try:
                    taken = self._take(sub)
                except Exception:  # subscription already gone (context shut down)
                    break
                if taken is None:
                    break
                self._write(topic, msgtype, *taken)
                n += 1
        return n

    def settle(self, executor) -> None:
        """Stopping: spin until no message arrived for ``settle_time`` (at most
        ``settle_timeout``), so what was in flight when the run ended is recorded too."""
        now = time.monotonic()
        quiet_since, deadline = now, now + self.p["settle_timeout"]
        while now < deadline and now - quiet_since < self.p["settle_time"]:
            before = self.sink.message_count
            executor.spin_once(timeout_sec=0.05)
            self.drain()
            now = time.monotonic()
            if self.sink.message_count != before:
                quiet_since = now

    def close(self) -> None:
        """Write what is still waiting, complete the bag and report (once)."""
        if self.closed:
            return
        log = self.get_logger()
        if self.failed is None:
            try:
                self.drain()
            except NodeExit:
                pass
        self.closed = True
        if self.failed is not None:
            return
        try:
            self.sink.close()
        except BagError as exc:
            log.error(f"recording stopped: {exc}")
            return
        silent = [t for t in self.wanted if t not in self.skipped and not self.sink.counts.get(t)]
        lag = (f" (longest wait before writing {self.max_lag_ns * 1e-6:.0f} ms)"
               if self.max_lag_ns else "")
        log.info(f"recorded {self.sink.message_count} messages on {len(self.subs)} topics "
                 f"into {self.output}{lag}"
                 + (f"; nothing received on {', '.join(silent)}" if silent else ""))

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args=None) -> int:
    """The recorder alone in its process (telerehab_common.ros.node_main.run_nodes): SIGINT and
    SIGTERM only set a flag, so no message is lost half-way through a write; it then takes
    what is still waiting and closes the bag."""
    return run_nodes([("recorder", RecorderNode)], args=args)


if __name__ == "__main__":
    raise SystemExit(main())
