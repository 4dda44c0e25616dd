"""The graph-identity checks of telerehab_common.identity, run inside a node.

:func:`install_graph_guard` adds to any of our nodes (from ``run_node`` and from the
launcher's composed process alike) a subscription to ``/telerehab/start`` checked with
:class:`~telerehab_common.identity.StartCheck` against the node's ``run_id``, and a
``period`` timer on the steady clock that compares the publishers of every loop topic the
node subscribes with :data:`~telerehab_common.identity.LOOP_PUBLISHERS`, and of the topics
a node names in its ``graph_topics`` (topic -> its one publisher node: the therapist's
input device topic, whose name is a parameter). A violation is
logged with the offending node's name and ends the node (NodeExit 1, one line): the plant
stops (no torque), the launcher names the node and the cause.

Both graphs must stop, whichever finds the other first: the one that found it leaves the
domain at once, and the other's periodic publisher check may never see it. So before a
process leaves on a graph fault (its own, or the launcher's: :data:`HAND_OVER_SIGNAL`),
:func:`hand_over_start` makes sure its run's latched ``/telerehab/start`` has reached the
readers elsewhere (acknowledged), and the other graph's StartCheck names the second run.
"""
from __future__ import annotations

import signal
import time

from rclpy.clock import Clock, ClockType
from std_msgs.msg import Header

from ..checks import stamp_ns
from .endpoints import subscription
from ..identity import LOOP_PUBLISHERS, StartCheck, publisher_fault
from .node_exit import NodeExit
from .qos import LATCHED_QOS

__all__ = ["install_graph_guard", "GraphGuard", "GRAPH_FAULT", "HAND_OVER_SIGNAL",
           "hand_over_start", "is_graph_fault", "publisher_names"]

GRAPH_FAULT = "graph fault: "     # how every reason of a GraphGuard begins
# the launcher's "stop: a graph fault" to its node processes (they hand over the start first)
HAND_OVER_SIGNAL = signal.SIGUSR1

HAND_OVER = 2.0    # s: a process leaving on a graph fault stays this long for the other graph
NAME_GRACE = 2.0   # s: how long an extra publisher may stay unnamed before the fault
SHARED_FOR = 0.25  # s: nodes of one process (a site container) share a topic's answer this long

# (context, topic) -> (monotonic time, publisher names): one graph query per topic and
# process every SHARED_FOR, however many nodes of the process read the topic
_answers: dict[tuple[int, str], tuple[float, list[str]]] = {}


def _publisher_names(node, topic: str, now: float) -> list[str]:
    key = (id(node.context), topic)
    hit = _answers.get(key)
    if hit is not None and now - hit[0] < SHARED_FOR:
        return hit[1]
    names = publisher_names(node, topic)
    _answers[key] = (now, names)
    return names


def publisher_names(node, topic: str) -> list[str]:
    """The fully qualified node names of ``topic``'s publishers, one per publisher."""
    return [f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in node.get_publishers_info_by_topic(topic)]


class GraphGuard:
    def __init__(self, node, run_id: str, period: float = 0.5,
                 topics: list[str] | None = None):
        self.node = node
        self.topics = topics      # None: the loop topics the node subscribes
        # topic -> the one node that may publish it, beyond LOOP_PUBLISHERS (e.g. /joy)
        self.expected: dict[str, str] = dict(getattr(node, "graph_topics", None) or {})
        self.start = StartCheck(run_id)
        self.unnamed_since: dict[str, float] = {}
        subscription(node, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.timer = node.create_timer(period, self.check_publishers,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _fail(self, reason: str) -> None:
        raise NodeExit(1, GRAPH_FAULT + reason)

    def on_start(self, msg: Header) -> None:
        reason = self.start.check(stamp_ns(msg.stamp), msg.frame_id)
        if reason:
            self._fail(reason)

    def loop_topics(self) -> list[str]:
        """The topics checked: those given, else the loop topics this node subscribes and
        its ``graph_topics``."""
        if self.topics is not None:
            return self.topics
        return sorted({s.topic_name for s in self.node.subscriptions
                       if s.topic_name in LOOP_PUBLISHERS} | set(self.expected))

    def check_publishers(self) -> None:
        now = time.monotonic()
        for topic in self.loop_topics():
            names = _publisher_names(self.node, topic, now)
            want = self.expected.get(topic)
            reason = publisher_fault(topic, names, want, wait_for_names=True)
            if reason is None and publisher_fault(topic, names, want) is not None:
                # an extra publisher seen before its node's name: wait up to NAME_GRACE so
                # that the fault can name it
                if now - self.unnamed_since.setdefault(topic, now) >= NAME_GRACE:
                    reason = publisher_fault(topic, names, want)
            else:
                self.unnamed_since.pop(topic, None)
            if reason:
                self._fail(reason)


def install_graph_guard(node) -> GraphGuard | None:
    """A GraphGuard for ``node`` when it declares ``graph_check`` (on) and ``run_id``."""
    if not getattr(node, "graph_guard", True):   # e.g. the recorder: it records, never acts
        return None
    if not (node.has_parameter("graph_check") and node.has_parameter("run_id")):
        return None
    if not node.get_parameter("graph_check").value:
        return None
    return GraphGuard(node, node.get_parameter("run_id").value)


def is_graph_fault(done: NodeExit) -> bool:
    """Whether a node ended on a GraphGuard's fault."""
    return bool(done.code) and done.reason.startswith(GRAPH_FAULT)


def hand_over_start(nodes, linger: float = HAND_OVER) -> None:
    """Before the process of ``nodes`` leaves on a graph fault: it stays on the domain for
    ``linger`` seconds with its run's ``/telerehab/start`` published (written to DDS at
    publish, intra.ANNOUNCEMENTS; DDS hands it to every reader matched meanwhile), then
    waits for the readers' acknowledgements. The fault is found while the other graph's
    discovery of this one may still be under way (its readers not matched yet, and the
    matched count cannot tell them from this run's own readers in other processes), so a
    bounded stay, not a matched count, is what lets the other graph stop too instead of
    running on after a moment of mixed messages. The plants take no step meanwhile."""
    from rclpy.duration import Duration
    pubs = [p for node in nodes for p in node.publishers if p.topic_name == "/telerehab/start"]
    if not pubs:
        return
    time.sleep(linger)
    for pub in pubs:
        pub.wait_for_all_acked(Duration(seconds=1.0))
