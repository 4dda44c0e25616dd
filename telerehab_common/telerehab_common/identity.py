"""Graph identity: which node must publish each loop topic, and which run a node is in.
No ROS.

Without DDS-Security any process on the domain can publish on the graph's topics: a
second graph started on the same ROS_DOMAIN_ID, a stray ``ros2 topic pub``, a replayed
bag. Their samples carry valid stamps and would be taken as the graph's own. Two checks
make that a named fault instead of torque or a silently merged result:

- :data:`LOOP_PUBLISHERS`: for every topic of the control loop and of the score, the one
  node (by its graph name, docs/topics.md) that publishes it. :func:`publisher_fault`
  compares what the graph reports against it.
- :class:`StartCheck`: every run's ``/telerehab/start`` carries its run id (the
  launcher's ``run_id`` parameter, in ``header.frame_id``); a node accepts one run only.
"""
from __future__ import annotations

import time
from typing import Callable, Iterable

__all__ = ["LOOP_PUBLISHERS", "PUBLISHERS", "PUBLISHED_WITH", "publisher_fault", "StartCheck",
           "SoleSource", "topics_of"]

_UNKNOWN = "_NODE_NAME_UNKNOWN_"

# topic -> the node that must be its only publisher (docs/topics.md)
LOOP_PUBLISHERS: dict[str, str] = {
    "/telerehab/start": "master_plant",
    "/clock": "master_plant",
    "/master/joint_states": "master_plant",
    "/master/human_torque": "master_plant",
    "/master/command": "master_controller",
    "/master/controller_state": "master_controller",
    "/master/reference": "reference",
    "/master/tau_net": "synthesis",
    "/master/tau_refl": "channel",
    "/slave/reference": "channel",
    "/slave/joint_states": "slave_plant",
    "/slave/human_torque": "slave_plant",
    "/slave/command": "slave_controller",
    "/slave/controller_state": "slave_controller",
    "/slave/therapist_torque": "therapist",
    "/slave/feedback_torque": "channel",       # with the channel's ``feedback`` on
    "/eval/score": "evaluator",
}


# every topic of docs/topics.md with one publishing node (statistics too; /diagnostics has many)
PUBLISHERS: dict[str, str] = {**LOOP_PUBLISHERS, "/channel/stats": "channel"}


# topics whose node publishes them only with one of its boolean parameters on:
# topic -> (node, parameter)
PUBLISHED_WITH: dict[str, tuple[str, str]] = {
    "/slave/feedback_torque": ("channel", "feedback"),
}


def topics_of(nodes, table: dict[str, str] = LOOP_PUBLISHERS, param=None) -> list[str]:
    """The topics of ``table`` whose publishing node is one of ``nodes`` (a scenario's).
    With ``param(node, name, default)`` (a scenario's lookup), a topic of
    :data:`PUBLISHED_WITH` only when its parameter is on."""
    def published(topic: str) -> bool:
        if param is None or topic not in PUBLISHED_WITH:
            return True
        return bool(param(*PUBLISHED_WITH[topic], False))
    return sorted(t for t, n in table.items() if n in nodes and published(t))


def publisher_fault(topic: str, publishers: Iterable[str], expected: str | None = None,
                    wait_for_names: bool = False) -> str | None:
    """One line naming what is wrong with the publishers of ``topic``, or None.

    ``publishers`` are the fully qualified node names the graph reports for the topic
    (one entry per publisher, so two graphs give the same name twice); ``expected`` the
    node that must be the only one (default: :data:`LOOP_PUBLISHERS`). No publisher at
    all is not a fault here (a node that stopped is the watchdogs' case).
    ``wait_for_names``: a second publisher whose node is not discovered yet is no fault
    (yet): the caller asks again, so that the fault can name it.
    """
    want = expected if expected is not None else LOOP_PUBLISHERS.get(topic)
    names = [n.lstrip("/") for n in publishers]
    if want is None or not names:
        return None
    # a publisher whose node is not discovered yet shows as _NODE_NAME_UNKNOWN_: it is
    # counted, named once it is known
    known = [n for n in names if _UNKNOWN not in n]
    strangers = [n for n in known if n.rsplit("/", 1)[-1] != want]
    if strangers:
        return (f"{topic} has a publisher that is not {want}: node '{strangers[0]}'"
                f"{f' (and {len(strangers) - 1} more)' if len(strangers) > 1 else ''}; "
                "a stray tool or another graph on this ROS_DOMAIN_ID")
    if len(names) > 1 and not (wait_for_names and len(known) < len(names)):
        return (f"{topic} has {len(names)} publishers, {len(known)} of them named {want} "
                f"(one expected): another graph runs on this ROS_DOMAIN_ID (use --domain-id)")
    return None


class StartCheck:
    """Accepts the ``/telerehab/start`` of one run.

    ``run_id`` is the id this node was started for (empty: the first run seen is taken).
    :meth:`check` returns None for the run's start (also when it is delivered again) and
    one line for the start of any other run.
    """

    def __init__(self, run_id: str = ""):
        self.run_id = run_id
        self.accepted: tuple[int, str] | None = None

    def check(self, epoch_ns: int, run_id: str) -> str | None:
        if self.accepted is None:
            if self.run_id and run_id != self.run_id:
                return (f"/telerehab/start of another run (run id '{run_id or '-'}', this node "
                        f"belongs to '{self.run_id}'): another graph on this ROS_DOMAIN_ID")
            self.accepted = (int(epoch_ns), run_id)
            return None
        if (int(epoch_ns), run_id) != self.accepted:
            return (f"a second /telerehab/start (run id '{run_id or '-'}', epoch {epoch_ns} ns) "
                    f"after run '{self.accepted[1] or '-'}': two runs on this ROS_DOMAIN_ID")
        return None


class SoleSource:
    """Whether a message of an input device topic (the therapist's Joy) may command torque.

    The graph guard's publisher check runs twice a second and may wait for a publisher's
    name; a device topic commands torque on a person, so each message is checked as it
    comes: it is taken only while its subscription has exactly one matched publisher (a
    writer is matched before any of its samples arrive, so a second source never gets one
    through) and, with ``expected``, the graph names that one publisher ``expected``.
    ``names()`` asks the graph for the topic's publisher names; it is asked again when the
    matched count changes, and at most every ``recheck`` seconds while the answer is unclear.
    :meth:`fault` returns None or one line why not.
    """

    def __init__(self, topic: str, expected: str | None, names: Callable[[], list[str]],
                 recheck: float = 0.1, clock: Callable[[], float] = time.monotonic):
        self.topic, self.expected, self.names = topic, expected, names
        self.recheck, self.clock = recheck, clock
        self._asked: tuple[float, str | None] | None = None   # (when, verdict) of one publisher

    def fault(self, matched: int) -> str | None:
        if matched != 1:
            self._asked = None            # asked again once one is left
            return f"{matched} publishers on {self.topic} (exactly one source expected)"
        if not self.expected:
            return None
        now = self.clock()
        if self._asked is not None and (self._asked[1] is None
                                        or now - self._asked[0] < self.recheck):
            return self._asked[1]
        verdict = self._verdict(self.names())
        self._asked = (now, verdict)
        return verdict

    def _verdict(self, names: list[str]) -> str | None:
        known = [n for n in names if _UNKNOWN not in n]
        if len(names) == 1 and len(known) == 1 and publisher_fault(
                self.topic, known, self.expected) is None:
            return None
        return (publisher_fault(self.topic, names, self.expected)
                or f"the publisher of {self.topic} is not known as {self.expected} yet")
