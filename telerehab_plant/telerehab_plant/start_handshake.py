"""The plant's start on the graph (the ROS side of start_gate.StartGate): the master plant
announces the epoch on /telerehab/start (latched; frame_id the run id, which every node
checks, telerehab_common.identity) once the gate lets it; the slave plant takes the epoch
from there. A start that does not come within ``start_timeout`` ends the node with the
gate's one line."""
from __future__ import annotations

import time
from typing import Callable

from std_msgs.msg import Header

from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.endpoints import publisher, subscription
from telerehab_common.ros.node_main import NodeExit
from telerehab_common.ros.qos import LATCHED_QOS

from .start_gate import StartGate

__all__ = ["StartHandshake"]


class StartHandshake:
    def __init__(self, node, values: dict, owner: bool, command_topic: str, state_publisher,
                 begin: Callable[[int], None]):
        self.node = node
        self.p = values
        self.owner = owner
        self.state_publisher = state_publisher
        self.begin = begin
        self.gate = StartGate(values, command_topic)
        self.created = time.monotonic()
        self.epoch: int | None = None     # slave: the announced epoch, before time starts
        self.started = False
        if owner:
            self.pub = publisher(node, Header, "/telerehab/start", LATCHED_QOS)
        else:
            subscription(node, Header, "/telerehab/start", self.on_start_signal, LATCHED_QOS)

    def _subscribers(self, topic: str) -> list[str]:
        return [info.node_name for info in self.node.get_subscriptions_info_by_topic(topic)]

    def _blocker(self) -> str | None:
        if not self.owner:
            return self.gate.slave_blocker(self.epoch is not None, self._subscribers)
        node = self.node
        connected = (self.state_publisher.readers() > 0
                     and node.count_publishers(self.gate.command_topic) > 0)
        present = (n for n, _ in node.get_node_names_and_namespaces())
        return self.gate.master_blocker(present, self._subscribers, connected)

    def poll(self) -> None:
        """Start when the gate lets the plant; past ``start_timeout``, end the node."""
        if self.started:
            return
        why = self._blocker()
        if why is not None:
            late = self.gate.timed_out(time.monotonic() - self.created, why)
            if late:
                raise NodeExit(1, late)
            return
        if self.owner:   # lockstep runs from 0; realtime ``start_lead`` from now
            self.epoch = 0 if self.p["mode"] == "lockstep" else (
                self.node.get_clock().now().nanoseconds + int(self.p["start_lead"] * 1e9))
            msg = Header(frame_id=self.p["run_id"])
            set_stamp(msg.stamp, self.epoch)
            self.pub.publish(msg)
        self.started = True
        self.begin(self.epoch)

    def on_start_signal(self, msg: Header) -> None:
        """Slave: the master's epoch (time starts once the recorder listens)."""
        if self.epoch is None:
            self.epoch = stamp_ns(msg.stamp)
            self.poll()
