"""Publishers and subscriptions without rclpy's default QoS-event handlers, and the
:class:`telerehab_common.core.Host` of a node.

rclpy adds event handlers (incompatible QoS/type warnings) to every endpoint, and the
executor rebuilds its wait set with all of them on every wake-up; at 1 kHz that was the
largest single cost of a node (docs/design.md, "Performance"). The graph's QoS profiles
are fixed in telerehab_common.ros.qos, so the per-sample endpoints go without them.
"""
from __future__ import annotations

import time
import weakref

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.publisher import Publisher

from ..core import Host
from ..ratelog import KeyedThrottle
from .intra import Outbox

__all__ = ["publisher", "subscription", "core_host"]


def core_host(node) -> Host:
    """A core's clocks and log on ``node``: its clock (simulated in lockstep), the steady
    clock, its logger, refused inputs throttled per kind (KeyedThrottle)."""
    log = node.get_logger()
    clock = node.get_clock().handle     # the node's clock (sim time in lockstep) itself:

    def now_ns() -> int:                # Clock.now() builds a Time object, 2.5x the cost
        with clock:
            return clock.get_now().nanoseconds

    # rclpy keys a log call by its caller's Python frame and refuses two severities from one
    # caller; a compiled core (telerehab_common.cores_compiled) has no frames, so each
    # severity is called from a function of its own here
    def info(text: str) -> None:
        log.info(text)

    def warning(text: str) -> None:
        log.warning(text)

    def error(text: str) -> None:
        log.error(text)

    return Host(now_ns=now_ns, wall=time.monotonic, rejected=KeyedThrottle(error),
                info=info, warning=warning, error=error)


class _LocalPublisher(Publisher):
    """A publisher of the intra-process path (telerehab_common.ros.intra): with its node on a
    WaitSetExecutor whose ``intra_process`` is on, a publish goes to the executor
    (WaitSetExecutor.publish_local: the local subscriptions directly, DDS for readers
    elsewhere). Otherwise it writes to DDS and tells the executor which topic it wrote
    (WaitSetExecutor.wrote: the executor takes from the local subscribers without another
    wait). With any other executor it is rclpy's Publisher."""

    node = staticmethod(lambda: None)   # weak reference to the node (the node holds us)
    name = ""
    outbox: Outbox | None = None        # the local path's state

    def publish(self, msg) -> None:
        node = self.node()
        executor = node.executor if node is not None else None
        if getattr(executor, "intra_process", False):
            executor.publish_local(self, msg)
            return
        super().publish(msg)
        wrote = getattr(executor, "wrote", None)
        if wrote is not None:
            wrote(self.name)

    def readers(self) -> int:
        """The subscriptions this publisher reaches: its matched DDS readers, plus, on the
        local path, the subscriptions of its topic in its executor (the process's participant
        does not match those: telerehab_common.ros.intra)."""
        node = self.node()
        executor = node.executor if node is not None else None
        local = executor.local_readers(self) if getattr(executor, "intra_process", False) else 0
        return self.get_subscription_count() + local

    def write_dds(self, data: bytes) -> None:
        """Write CDR bytes to DDS (the local path's write for readers in other processes)."""
        super().publish(data)


def publisher(node, msg_type, topic: str, qos):
    pub = node.create_publisher(msg_type, topic, qos, publisher_class=_LocalPublisher,
                                event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
    pub.node, pub.name = weakref.ref(node), pub.topic_name
    pub.outbox = Outbox(pub)
    return pub


def subscription(node, msg_type, topic: str, callback, qos):
    return node.create_subscription(
        msg_type, topic, callback, qos,
        event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))

