"""When a plant may start time, and the one line that says why it has not, without ROS.

The master plant starts once every expected node is up, the recorder is subscribed to
every plant topic it records, every observer (a live view started before the run) to every
plant topic it observes, and a controller is connected. A node's name is in the graph
before its subscriptions are: waiting for the name alone lost the first joint state of a
lockstep run to discovery now and then, hence the check on the readers' subscriptions.
The slave plant starts once it has the master's epoch (/telerehab/start) and, when it is
recorded or observed, its readers listen.
"""
from __future__ import annotations

from typing import Callable, Iterable

__all__ = ["StartGate"]


class StartGate:
    def __init__(self, values: dict, command_topic: str):
        self.expected = [x for x in values["expected_nodes"] if x]
        recorder = values["recorder_node"]
        observed = [x for x in values["observed_topics"] if x]
        # the readers time waits for (the recorder, the observers), each with its topics
        self.readers = (([(recorder, [x for x in values["recorded_topics"] if x])]
                         if recorder else [])
                        + [(x, observed) for x in values["observer_nodes"] if x])
        self.timeout = values["start_timeout"]
        self.command_topic = command_topic

    def unheard(self, subscribers: Callable[[str], Iterable[str]]) -> str | None:
        """The first reader not subscribed to all of its topics yet, with those topics, as
        a line (None: every reader listens); ``subscribers(topic)`` names the nodes
        subscribed to a topic."""
        for reader, topics in self.readers:
            missing = [t for t in topics if reader not in set(subscribers(t))]
            if missing:
                return f"{reader} not subscribed to {', '.join(missing)}"
        return None

    def master_blocker(self, present: Iterable[str], subscribers,
                       controller_connected: bool) -> str | None:
        """Why the master cannot start yet (None: it can)."""
        present = set(present)
        missing = [x for x in self.expected if x not in present]
        if missing:
            return f"nodes {', '.join(missing)} not up"
        return self.unheard(subscribers) or (
            None if controller_connected else f"no controller connected to {self.command_topic}")

    def slave_blocker(self, epoch_known: bool, subscribers) -> str | None:
        """Why the slave cannot start yet (None: it can)."""
        if not epoch_known:
            return "no /telerehab/start from the master plant"
        return self.unheard(subscribers)

    def timed_out(self, waited_s: float, why: str) -> str | None:
        """The start timeout's one line, once ``start_timeout`` has passed."""
        return (f"start timeout after {self.timeout:g} s: {why}"
                if waited_s > self.timeout else None)
