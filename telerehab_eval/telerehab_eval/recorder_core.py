"""What the recorder decides without ROS: its parameters, which topics to subscribe with
which type, the time each message is written with, when a stop has settled, its last line.
No ROS here but the rclpy QoS profiles of the topic table the defaults come from.

Topics: a listed topic of the graph's table (recorder_topics.GRAPH_TYPES) is subscribed
at start-up and is in the bag from the start (with 0 messages if nobody publishes it): no
sample is lost to discovery latency, and a topic whose publisher died early is still
there. Each look at the graph subscribes to the other listed topics that have appeared. A
topic the graph offers with another type than the table's (or with several types) is
logged once; only the table's type is recorded.

Timestamps: like rosbag2, a message is written with its receive time, not its
header.stamp: the time the middleware received it (``received_timestamp``, system
clock), or the system clock when the middleware does not report one. The recorder never
uses simulated time, even when the graph runs on /clock (lockstep): simulated time stands
still or races depending on the load, while the wall clock orders the messages as they
arrived and says when they did. The samples' own times are their header stamps (and
/clock is recorded as well).
"""
from __future__ import annotations

import struct
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from telerehab_common.identity import LOOP_PUBLISHERS
from telerehab_common.run_params import COMMON_PARAMS
from telerehab_common.spec import ParamError, ParamSpec

from .graph_types import DEFAULT_TOPICS, GRAPH_TYPES

__all__ = ["RECORDER_PARAMS", "Found", "TopicPlan", "receive_time", "checked_params",
           "wait_quiet", "summary", "RunFilter", "STAMPED_STREAMS", "cdr_stamp",
           "cdr_header"]

RECORDER_PARAMS = COMMON_PARAMS + (
    ParamSpec("output", "", "Bag folder to create (must not exist yet)"),
    ParamSpec("compression", "none", "MCAP chunk compression: none, or zstd (rosbag2's MCAP "
              "storage compression; bytes per hour: docs/results.md 'Long sessions')",
              choices=("none", "zstd")),
    ParamSpec("max_bag_duration", 0.0, "Split the bag (rosbag2's --max-bag-duration): a "
              "piece ends at the first message received more than this after its first; 0: "
              "no split [s]", 0.0, 7 * 86400.0),
    ParamSpec("max_bag_size", 0, "Split the bag (rosbag2's --max-bag-size): a piece ends at "
              "the first message that finds its file this large or larger (it grows by 1 MiB "
              "chunks before compression); 0: no split [bytes]", low=0, high=2**62),
    ParamSpec("topics", DEFAULT_TOPICS, "Absolute names of the topics to record (a topic of "
              "the graph's table is subscribed at start-up, another once it appears in the graph)"),
    ParamSpec("relay_topics", [""], "Topics of telerehab_msgs/RecordBatch batches of "
              "record_relay nodes in other processes (issue #20; empty: none): the messages "
              "of relayed_topics come in them, at the time their batch arrives"),
    ParamSpec("relayed_topics", [""], "Topics of ``topics`` that come through relay_topics "
              "instead of a subscription of their own"),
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



@dataclass
class Found:
    """What one look at the graph gives: lines to warn and (topic, type) to subscribe."""
    warnings: list[str] = field(default_factory=list)
    subscribe: list[tuple[str, str]] = field(default_factory=list)


class TopicPlan:
    """The listed topics and what became of them: subscribed (with the recorded type),
    skipped (unknown or ambiguous type), subscribed from the table and watched for
    another type. ``known(msgtype)`` says whether a type can be recorded here."""

    def __init__(self, topics: Iterable[str], table: Mapping[str, str],
                 known: Callable[[str], bool]):
        self.wanted = list(dict.fromkeys(topics))
        self.table = table
        self.known = known
        self.types: dict[str, str] = {}       # topic -> recorded type
        self.skipped: set[str] = set()        # unknown or ambiguous type, logged once
        self.early: set[str] = set()          # subscribed at start-up from the table
        self.warned: set[str] = set()         # of those, also offered with another type

    def at_start(self) -> list[tuple[str, str]]:
        """(topic, type) of the table's topics to subscribe now; a type not importable
        here is left to discovery."""
        out = []
        for topic in self.wanted:
            msgtype = self.table.get(topic)
            if msgtype is not None and self.known(msgtype):
                self.types[topic] = msgtype
                self.early.add(topic)
                out.append((topic, msgtype))
        return out

    def _missing(self) -> list[str]:
        return [t for t in self.wanted if t not in self.types and t not in self.skipped]

    def _watched(self) -> list[str]:
        return [t for t in self.wanted if t in self.early and t not in self.warned]

    def pending(self) -> bool:
        """Whether a look at the graph can still change anything."""
        return bool(self._missing() or self._watched())

    def discover(self, graph: Mapping[str, Sequence[str]]) -> Found:
        """Given the graph's topics and their types: the warnings (once per topic) and
        the newly appeared topics to subscribe, which count as subscribed from now."""
        found = Found()
        missing, watched = self._missing(), self._watched()
        for topic in watched:
            other = [t for t in graph.get(topic, ()) if t != self.types[topic]]
            if other:
                self.warned.add(topic)
                found.warnings.append(
                    f"not recording {topic} as {', '.join(other)}: the graph's type of "
                    f"{topic} is {self.types[topic]} (only that is recorded)")
        for topic in missing:
            types = list(graph.get(topic) or ())
            if not types:
                continue
            why = None
            if len(types) != 1:
                why = f"published with several types ({', '.join(types)})"
            elif not self.known(types[0]):
                why = f"type {types[0]} is unknown"
            if why is None:
                self.types[topic] = types[0]
                found.subscribe.append((topic, types[0]))
            else:
                self.skipped.add(topic)
                found.warnings.append(f"not recording {topic}: {why}")
        return found

    def silent(self, counts: Mapping[str, int]) -> list[str]:
        """The listed topics, not skipped, of which nothing was written."""
        return [t for t in self.wanted if t not in self.skipped and not counts.get(t)]


START = "/telerehab/start"
SCORE = "/eval/score"
# the graph's per-sample streams: one publishing node each, one message per sample, their
# header stamps (/clock: its time) strictly increasing within a run. Not the channel's
# outputs: in realtime the channel publishes per delivery, and two deliveries within one
# receiver sample carry the same stamp (an overloaded loop released many such pairs,
# which were then missing from the bag)
STAMPED_STREAMS = frozenset(
    t for t in GRAPH_TYPES
    if t.startswith(("/master/", "/slave/")) and t != "/master/reference"
    and LOOP_PUBLISHERS.get(t) != "channel") | {"/clock"}


def _endian(data: bytes) -> str | None:
    """struct byte order of a CDR message (its encapsulation header), None if not CDR."""
    if len(data) < 12 or data[0] != 0:
        return None
    return {0: ">", 1: "<"}.get(data[1])


def cdr_stamp(data: bytes) -> int | None:
    """The time [ns] at the start of a serialized message whose first field is a
    builtin_interfaces/Time (a std_msgs/Header's stamp, rosgraph_msgs/Clock's clock);
    None if it cannot be read."""
    order = _endian(data)
    if order is None:
        return None
    sec, nsec = struct.unpack_from(order + "iI", data, 4)
    return sec * 1_000_000_000 + nsec


def cdr_header(data: bytes) -> tuple[int, str] | None:
    """(stamp [ns], frame_id) of a serialized std_msgs/Header; None if unreadable."""
    stamp = cdr_stamp(data)
    if stamp is None or len(data) < 16:
        return None
    (n,) = struct.unpack_from(_endian(data) + "I", data, 12)
    raw = data[16:16 + n]
    if n == 0 or len(raw) != n:
        return None
    return stamp, raw[:-1].decode("utf-8", "replace")


class RunFilter:
    """Which messages belong to the recorder's own run (``run_id``; empty: the first run
    whose /telerehab/start arrives), so a second graph or a replayed bag on the domain is
    not mixed into the bag:

    * a /telerehab/start of another run id (or another epoch) is not written;
    * a sample of a per-sample stream (STAMPED_STREAMS) is written only when its stamp
      moves the stream forward: another run's samples repeat stamps (every lockstep run
      starts at 0) or run behind; while another run's start has been seen and the own
      run's has not, none is written.

    Everything not written is counted per topic; ``report()`` names it (the recorder's
    last line); ``warn`` is called once, at the first such message."""

    def __init__(self, run_id: str = "", warn: Callable[[str], None] | None = None,
                 streams: frozenset = STAMPED_STREAMS):
        self.run_id = run_id
        self.warn = warn
        self.streams = streams
        self.own: tuple[int, str] | None = None
        self.last: dict[str, int] = {}
        self.others: dict[str, int] = {}     # run id -> epoch [ns] of the other runs seen
        self.dropped: Counter = Counter()

    def keep(self, topic: str, data: bytes) -> bool:
        if topic == START:
            start = cdr_header(data)
            if start is None:
                return True          # unreadable: written, the scoring names it
            if self.own is None and (not self.run_id or start[1] == self.run_id):
                self.own = start
            if start == self.own:
                return True
            self.others.setdefault(start[1], start[0])
            return self._drop(topic, f"a /telerehab/start of another run (run id "
                                     f"'{start[1] or '-'}')")
        if topic == SCORE:
            head = cdr_header(data)     # the evaluator's run id in frame_id (older: empty)
            mine = self.own[1] if self.own is not None else self.run_id
            if head is not None and head[1] and mine and head[1] != mine:
                return self._drop(topic, f"a score of another run (run id '{head[1]}')")
            return True
        if topic not in self.streams:
            return True
        ns = cdr_stamp(data)
        if ns is None:
            return True
        if self.own is None and self.others:
            return self._drop(topic, f"{topic} samples while another run is on the domain")
        last = self.last.get(topic)
        if last is not None and ns <= last:
            return self._drop(topic, f"{topic} samples at stamps already recorded (a second "
                                     "publisher: another run or a replayed bag)")
        self.last[topic] = ns
        return True

    def _drop(self, topic: str, what: str) -> bool:
        if not self.dropped and self.warn is not None:
            self.warn(f"not recording {what}: only this run's messages are recorded")
        self.dropped[topic] += 1
        return False

    def report(self) -> str:
        """What was not written, or '' (nothing)."""
        if not self.dropped:
            return ""
        runs = (" of run " + ", ".join(f"'{r or '-'}'" for r in self.others)) if self.others else ""
        parts = ", ".join(f"{n} on {t}" for t, n in sorted(self.dropped.items()))
        return (f"not recorded {sum(self.dropped.values())} messages of another "
                f"publisher{runs} ({parts})")


def receive_time(info: Mapping | None, now_ns: int) -> tuple[int, int]:
    """(time to write a message with, its wait before writing [ns]): the middleware's
    receive time if it gives one, else ``now_ns`` (wait 0)."""
    t_ns = info.get("received_timestamp", 0) if info else 0
    if t_ns:
        return t_ns, now_ns - t_ns
    return now_ns, 0


def checked_params(node: str, output: str, topics: Sequence[str]) -> Path:
    """The bag folder to create; ParamError if it is not given or exists already, or if
    a topic name is not absolute."""
    if not output:
        raise ParamError(f"{node}.output: required (the bag folder to create)")
    path = Path(output)
    if path.exists():
        raise ParamError(f"{node}.output: {path} exists already (a bag is never overwritten)")
    bad = [t for t in topics if not t.startswith("/")]
    if bad:
        raise ParamError(f"{node}.topics: '{bad[0]}' is not an absolute name")
    return path


def wait_quiet(step: Callable[[], None], count: Callable[[], int], quiet: float,
               timeout: float, clock: Callable[[], float] = time.monotonic) -> None:
    """Call ``step`` until ``count()`` has not changed for ``quiet`` seconds, at most
    ``timeout`` seconds in all."""
    now = clock()
    quiet_since, deadline = now, now + timeout
    while now < deadline and now - quiet_since < quiet:
        before = count()
        step()
        now = clock()
        if count() != before:
            quiet_since = now


def summary(count: int, n_topics: int, output: Path, max_lag_ns: int,
            silent: Sequence[str], foreign: str = "", refused: str = "", files: int = 0) -> str:
    """The recorder's last line (``foreign``: RunFilter.report(), ``refused``:
    relay_core.BatchReader.report(), ``files``: the pieces of a split bag)."""
    lag = (f" (longest wait before writing {max_lag_ns * 1e-6:.0f} ms)" if max_lag_ns else "")
    pieces = f" ({files} files)" if files else ""
    return (f"recorded {count} messages on {n_topics} topics into {output}{pieces}{lag}"
            + (f"; nothing received on {', '.join(silent)}" if silent else "")
            + (f"; {foreign}" if foreign else "") + (f"; {refused}" if refused else ""))
