"""Record relay node: forwards a site's recorded topics to the recorder of the other site
in batches (issue #20; the batch format and why: relay_core).

It subscribes raw to ``topics`` with the graph's QoS (in a site process the local path
hands it the wire codec's bytes, the bytes DDS would carry), keeps each message with the
time it took it, and publishes one telerehab_msgs/RecordBatch on ``relay_topic`` every
``batch_period`` (steady clock), and once more with what is left when it is destroyed. The
recorder (``relayed_topics``, ``relay_topic``) writes every message of a batch into the
bag at its relay time, on the topic it came from. Nothing here is part of the loop.
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from telerehab_common.ros.endpoints import publisher
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import RELAY_QOS
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError
from telerehab_common.wire import maker, stamped_header
from telerehab_msgs.msg import RecordBatch

from .recorder_topics import GRAPH_TYPES, message_class, start_qos
from .relay_core import RELAY_PARAMS, RelayBuffer

__all__ = ["RELAY_PARAMS", "RecordRelayNode"]

_BATCH = maker(RecordBatch)
_HOLD_MAX = 200_000     # messages kept while no recorder is matched (a minute of a site)


class RecordRelayNode(Node):
    graph_guard = False      # it forwards what the recorder would record, a stray too

    def __init__(self, name: str = "record_relay", **kwargs):
        super().__init__(name, **kwargs)
        self.p = p = declare_params(self, RELAY_PARAMS)
        topics = [t for t in p["topics"] if t]
        unknown = [t for t in topics if t not in GRAPH_TYPES]
        if unknown:
            raise ParamError(f"{name}.topics: {unknown[0]} is not a topic of the graph's "
                             f"topic map (known: {', '.join(sorted(GRAPH_TYPES))})")
        self.buffer = RelayBuffer()
        self.pub = publisher(self, RecordBatch, p["relay_topic"], RELAY_QOS)
        self.subs = []
        for topic in topics:
            qos, _offered = start_qos(topic, p["queue_depth"])
            self.subs.append(self.create_subscription(
                message_class(GRAPH_TYPES[topic]), topic,
                self._taker(topic), qos, raw=True))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["batch_period"], self.flush, clock=steady)
        self.get_logger().info(f"relaying {len(topics)} topics to {p['relay_topic']} every "
                               f"{p['batch_period'] * 1e3:g} ms")

    def _taker(self, topic: str):
        add = self.buffer.add

        def take(data: bytes) -> None:
            add(topic, time.time_ns(), data)
        return take

    def flush(self) -> None:
        """Publish what waits as one batch (nothing if nothing waits). While no recorder is
        matched yet it keeps waiting (up to _HOLD_MAX messages): the run starts when the
        recorder listens as the master site sees it, and this site may discover the recorder
        later; a batch sent before that would be lost to it."""
        if not len(self.buffer):
            return
        if self.pub.get_subscription_count() == 0 and len(self.buffer) < _HOLD_MAX:
            return
        topics, times, sizes, data = self.buffer.take()
        self.pub.publish(_BATCH(header=stamped_header(time.time_ns(), self.p["run_id"]),
                                source=self.get_name(), topics=topics, receive_times=times,
                                sizes=sizes, data=data))

    def destroy_node(self):
        try:
            self.flush()
        except Exception:       # the context is gone: nothing can be sent any more
            pass
        self.get_logger().debug(f"relayed {self.buffer.relayed} messages in "
                                f"{self.buffer.batches} batches")
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(RecordRelayNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
