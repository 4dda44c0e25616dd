"""Live view node: serves the graph's topics to the Foxglove app over the Foxglove WebSocket
protocol (foxglove-sdk), for ``telerehab view`` (docs/live_view.md).

Like the recorder it subscribes to the graph's topic table at start-up and to the other
listed topics once they appear (recorder_core.TopicPlan, with the recorder's types and
QoS), takes the messages raw (CDR bytes, never deserialized) and forwards each with its
receive time to the topic's Foxglove channel (view_core.ViewServer). It only reads: it
publishes nothing and takes no part in the graph's identity checks. A port already taken
is one line and exit code 2 (refused before it serves); SIGINT closes the channels and
stops the server.
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from telerehab_common.ros.node_main import NodeExit, run_nodes
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError

from .bag import BagError, make_typestore
from .recorder_core import TopicPlan, receive_time
from .recorder_topics import GRAPH_TYPES, found_qos, message_class, start_qos
from .view_core import VIEW_PARAMS, ViewError, ViewServer, checked_topics, ros2msg_schema


class ViewNode(Node):
    graph_guard = False      # it shows whatever is on the domain (a stray publisher too)

    def __init__(self, name: str = "view", **kwargs):
        super().__init__(name, **kwargs)
        self.p = p = declare_params(self, VIEW_PARAMS)
        topics = checked_topics(self.get_name(), p["topics"])
        try:
            self.typestore = make_typestore()
        except BagError as exc:
            raise NodeExit(1, f"view: {exc}") from None
        self.plan = TopicPlan(topics, GRAPH_TYPES, lambda msgtype: (
            message_class(msgtype) is not None and msgtype in self.typestore.fielddefs))
        try:
            self.server = ViewServer(f"telerehab {self.get_fully_qualified_name()}",
                                     p["host"], p["port"], p["backlog"])
        except ViewError as exc:           # refused before it serves (README exit codes)
            raise NodeExit(2, f"view: {exc}") from None
        self.subs: dict[str, object] = {}      # topic -> rclpy subscription
        for topic, msgtype in self.plan.at_start():
            self._serve(topic, msgtype, start_qos(topic, 0)[0])
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["discover_period"], self.discover, clock=steady)
        self.get_logger().info(f"serving {len(self.plan.wanted)} topics to Foxglove on "
                               f"{self.server.url}")

    def discover(self) -> None:
        """Serve the listed topics that appeared in the graph since the last look."""
        if not self.plan.pending():
            return
        found = self.plan.discover(dict(self.get_topic_names_and_types()))
        for line in found.warnings:
            self.get_logger().warning(line.replace("not recording", "not serving"))
        for topic, msgtype in found.subscribe:
            profiles = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            self._serve(topic, msgtype, found_qos(topic, profiles, 0)[0])

    def _serve(self, topic: str, msgtype: str, qos) -> None:
        """The channel of ``topic`` and the raw subscription that feeds it."""
        self.server.add_topic(topic, ros2msg_schema(self.typestore, msgtype))
        self.subs[topic] = self.create_subscription(
            message_class(msgtype), topic,
            lambda data, info: self.server.log(topic, data, receive_time(info, time.time_ns())[0]),
            qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

    def destroy_node(self):
        server = getattr(self, "server", None)
        if server is not None:
            server.close()
        return super().destroy_node()


def main(args=None) -> int:
    """The view alone in its process until SIGINT/SIGTERM (node_main.run_nodes)."""
    return run_nodes([("view", ViewNode)], args=args)


class ViewStartError(Exception):
    """The view could not start (a parameter, the port): ``code`` and a one-line ``reason``."""

    def __init__(self, code: int, reason: str):
        super().__init__(reason)
        self.code = code
        self.reason = reason


def serve(args=None, signals: list | None = None) -> int:
    """``telerehab view``: :func:`main`, but a view that cannot start raises
    ViewStartError, for the command's own one line (``telerehab: error: ...``);
    ``signals`` gets the signal(s) that stopped it."""
    def make():
        try:
            return ViewNode()
        except ParamError as exc:
            raise ViewStartError(2, str(exc)) from None
        except NodeExit as done:
            raise ViewStartError(done.code, done.reason) from None
    return run_nodes([("view", make)], args=args, signals=signals)


if __name__ == "__main__":
    raise SystemExit(main())
