"""Recorder node: writes the topics of a run into a rosbag2 bag (MCAP), like ros2 bag record.

It subscribes to the listed topics (the graph's table of recorder_topics at start-up, the
others when they appear in the graph: recorder_core.TopicPlan), takes the messages raw
(CDR bytes, never deserialized) and writes them from the callbacks, with the burst that
waits behind each, into the bag (bag.BagSink) at their receive time, in one file or
split into pieces (``max_bag_duration`` / ``max_bag_size``, as rosbag2's
``--max-bag-duration`` / ``--max-bag-size``; the piece that ends is completed between two
messages, in this callback: docs/results.md "Long sessions"). SIGINT (or
destroy_node) takes what still waits and closes the bag; after SIGKILL
``telerehab_eval.bag.repair`` rebuilds it from the MCAP file. A write error (disk full,
I/O) stops the recording with one line naming it and exit code 1.
"""
from __future__ import annotations

import time
from contextlib import suppress

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from telerehab_common.ros.node_main import NodeExit, run_nodes
from telerehab_common.ros.qos import RELAY_QOS
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError
from telerehab_msgs.msg import RecordBatch

from .bag import BagError, BagSink, make_typestore
from .recorder_core import (RECORDER_PARAMS, RunFilter, TopicPlan, checked_params, receive_time,
                            summary, wait_quiet)
from .recorder_topics import GRAPH_TYPES, found_qos, message_class, start_qos
from .relay_core import BatchReader

_DRAIN_LIMIT = 200       # messages taken per callback beyond the one it was called with
                         # (executors that run one message per callback)


class RecorderNode(Node):
    graph_guard = False      # it records whatever is on the domain (a stray publisher too)

    def __init__(self, name: str = "recorder", **kwargs):
        super().__init__(name, **kwargs)
        self.p = p = declare_params(self, RECORDER_PARAMS)
        self.output = checked_params(self.get_name(), p["output"], p["topics"])
        try:
            self.typestore = make_typestore()
            self.sink = BagSink(self.output, self.typestore, compression=p["compression"],
                                max_duration_ns=round(p["max_bag_duration"] * 1e9),
                                max_size=p["max_bag_size"])
        except BagError as exc:
            raise ParamError(f"{self.get_name()}.output: {exc}") from None
        self.plan = TopicPlan(p["topics"], GRAPH_TYPES, lambda msgtype: (
            message_class(msgtype) is not None and msgtype in self.typestore.fielddefs))
        self.subs: dict[str, object] = {}     # topic -> rclpy subscription
        self.failed: BagError | None = None
        self.closed = False
        self.max_lag_ns = 0                   # longest receive-to-write delay seen
        self.runs = RunFilter(p["run_id"], self.get_logger().warning)   # only this run's
        relays = [t for t in p["relay_topics"] if t]
        self.relayed = ({t for t in p["relayed_topics"] if t} & set(self.plan.wanted)
                        if relays else set())
        # relay topic -> its batches' reader (relay_core.BatchReader)
        self.batches = {relay: BatchReader(relay, self.get_logger().error)
                        for relay in (relays if self.relayed else ())}
        for topic, msgtype in self.plan.at_start():
            self._create(topic, msgtype, *start_qos(topic, p["queue_depth"]),
                         subscribe=topic not in self.relayed)
        for relay, reader in self.batches.items():
            self.subs[relay] = self.create_subscription(
                RecordBatch, relay, lambda data, info, r=reader: self._on_batch(r, data, info),
                RELAY_QOS, raw=True,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        wall = Clock(clock_type=ClockType.STEADY_TIME)   # discovery runs on /clock-less time
        self.create_timer(p["discover_period"], self.discover, clock=wall)
        self.discover()
        self.get_logger().info(f"recording {len(self.plan.wanted)} topics into {self.output}")

    def discover(self) -> None:
        if not self.plan.pending():
            return
        found = self.plan.discover(dict(self.get_topic_names_and_types()))
        for line in found.warnings:
            self.get_logger().warning(line)
        for topic, msgtype in found.subscribe:
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            self._create(topic, msgtype, *found_qos(topic, offered, self.p["queue_depth"]))

    def _create(self, topic: str, msgtype: str, qos, offered: list,
                subscribe: bool = True) -> None:
        """The bag connection of ``topic`` and its raw subscription (a relayed topic: the
        connection only)."""
        try:
            self.sink.add_topic(topic, msgtype, offered)
        except BagError as exc:
            raise NodeExit(1, f"recording stopped: {exc}") from None
        if not subscribe:
            return
        self.subs[topic] = self.create_subscription(
            message_class(msgtype), topic,
            lambda data, info: self._on_message(topic, msgtype, data, info), qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self.get_logger().debug(f"recording {topic} ({msgtype})")

    def _on_batch(self, reader: BatchReader, data: bytes, info) -> None:
        """A batch of a relay: each message of a relayed topic, written at the time the
        batch arrived (so the bag's log times stay in the order written; a refused batch
        or message is counted and named, never half-written: relay_core.BatchReader)."""
        if self.closed:
            return
        t_ns, _lag = receive_time(info, time.time_ns())
        for topic, _relay_ns, message in reader.messages(data, self.relayed):
            self._write_at(topic, self.plan.types[topic], message, t_ns)

    def _write(self, topic: str, msgtype: str, data: bytes, info) -> None:
        """Write one message at its receive time (``info``: its message info)."""
        t_ns, lag_ns = receive_time(info, time.time_ns())
        self.max_lag_ns = max(self.max_lag_ns, lag_ns)
        self._write_at(topic, msgtype, data, t_ns)

    def _write_at(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None:
        """Write one message of this run (recorder_core.RunFilter) at log time ``t_ns``."""
        if not self.runs.keep(topic, data):
            return
        try:
            self.sink.write(topic, msgtype, data, t_ns)
        except BagError as exc:
            self.failed = exc
            raise NodeExit(1, f"recording stopped: {exc}") from None

    def _take(self, sub):
        """The next message waiting on ``sub`` as (bytes, info), or None."""
        with sub.handle:
            return sub.handle.take_message(sub.msg_type, True)

    def _on_message(self, topic: str, msgtype: str, data: bytes, info) -> None:
        if self.closed:
            return
        self._write(topic, msgtype, data, info)
        if getattr(self.executor, "drains_subscriptions", False):
            return      # our executor takes every waiting message (and the local path's)
        for _ in range(_DRAIN_LIMIT):
            if (taken := self._take(self.subs[topic])) is None:
                break
            self._write(topic, msgtype, *taken)

    def drain(self) -> int:
        """Take and write every message still waiting on the subscriptions."""
        n = 0
        for topic, sub in self.subs.items():
            while True:
                try:
                    taken = self._take(sub)
                except Exception:  # subscription already gone (context shut down)
                    break
                if taken is None:
                    break
                if topic in self.batches:
                    self._on_batch(self.batches[topic], *taken)
                else:
                    self._write(topic, self.plan.types[topic], *taken)
                n += 1
        return n

    def settle(self, executor) -> None:
        """Stopping: spin until no message arrived for ``settle_time`` (at most
        ``settle_timeout``), so what was in flight when the run ended is recorded too."""
        def step():
            executor.spin_once(timeout_sec=0.05)
            self.drain()
        wait_quiet(step, lambda: self.sink.message_count, self.p["settle_time"],
                   self.p["settle_timeout"])

    def close(self) -> None:
        """Write what is still waiting, complete the bag and report (once)."""
        if self.closed:
            return
        if self.failed is None:
            with suppress(NodeExit):      # a write error: self.failed says so
                self.drain()
        self.closed = True
        if self.failed is not None:
            return
        try:
            self.sink.close()
        except BagError as exc:
            return self.get_logger().error(f"recording stopped: {exc}")
        topics = len(self.subs) - len(self.batches) + len(self.relayed)
        refused = "; ".join(r for r in (b.report() for b in self.batches.values()) if r)
        self.get_logger().info(summary(self.sink.message_count, topics,
                                       self.output, self.max_lag_ns,
                                       self.plan.silent(self.sink.counts),
                                       self.runs.report(), refused, len(self.sink.pieces)))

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
