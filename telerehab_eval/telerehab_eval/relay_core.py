"""The record relay's batches, without ROS (issue #20).

A site whose topics are recorded by the recorder of the other site's process would write
every sample of each of them across the processes (a DDS write to another process costs
~75 us of CPU on this VM, and each arrival wakes the recorder's process). The relay
(record_relay_node) takes them in its own process, where the local path hands it the wire
codec's bytes, and forwards them in one telerehab_msgs/RecordBatch per ``batch_period``;
the recorder writes each message of a batch into the bag as if it had come alone.

:class:`RelayBuffer` collects (topic, receive time, bytes) and gives a batch's fields;
:func:`unpack_batch` checks a batch and gives its messages back.
"""
from __future__ import annotations

from collections import Counter
from typing import Callable, Iterable, Iterator

from telerehab_common.run_params import COMMON_PARAMS
from telerehab_common.spec import ParamSpec

__all__ = ["RelayBuffer", "unpack_batch", "BatchError", "BatchReader", "RELAY_TOPIC_PREFIX",
           "relay_topic", "RELAY_PARAMS"]

RELAY_TOPIC_PREFIX = "/telerehab/record/"


def relay_topic(site: str) -> str:
    """The topic of the batches relayed from ``site`` (master | slave)."""
    return RELAY_TOPIC_PREFIX + site

# the record relay node's parameters (record_relay_node), here without ROS: the launcher
# checks a scenario's names against every node's table in a process that may have no rclpy
RELAY_PARAMS = COMMON_PARAMS + (
    ParamSpec("topics", [""], "Topics to forward to the recorder (absolute names of the "
              "graph's topic map, docs/topics.md)"),
    ParamSpec("relay_topic", relay_topic("slave"), "Topic of the batches "
              "(telerehab_msgs/RecordBatch)"),
    ParamSpec("batch_period", 0.05, "A batch is sent this often [s] (steady clock)",
              0.001, 10.0),
    ParamSpec("queue_depth", 10000, "Reader cache of each subscription [messages]",
              low=1, high=1_000_000),
)


class BatchError(ValueError):
    """A batch whose fields do not describe its bytes (message: one line)."""


class RelayBuffer:
    """Messages waiting for the next batch, in the order taken."""

    def __init__(self) -> None:
        self.topics: list[str] = []
        self.times: list[int] = []
        self.sizes: list[int] = []
        self.parts: list[bytes] = []
        self.relayed = 0          # messages handed out in batches so far
        self.batches = 0

    def add(self, topic: str, receive_ns: int, data: bytes) -> None:
        self.topics.append(topic)
        self.times.append(receive_ns)
        self.sizes.append(len(data))
        self.parts.append(data)

    def __len__(self) -> int:
        return len(self.topics)

    def take(self) -> tuple[list[str], list[int], list[int], bytes]:
        """(topics, receive times, sizes, the bytes one after another) of every message
        waiting, which then no longer waits."""
        out = (self.topics, self.times, self.sizes, b"".join(self.parts))
        self.relayed += len(self.topics)
        self.batches += 1
        self.topics, self.times, self.sizes, self.parts = [], [], [], []
        return out


def unpack_batch(topics, times, sizes, data) -> Iterator[tuple[str, int, bytes]]:
    """(topic, receive time, bytes) of every message of a batch, in order; BatchError if
    the fields disagree (nothing of such a batch is given: it is checked first)."""
    n = len(topics)
    if len(times) != n or len(sizes) != n:
        raise BatchError(f"{n} topics, {len(times)} receive times and {len(sizes)} sizes")
    total = sum(sizes)
    if total != len(data):
        raise BatchError(f"sizes add up to {total} bytes, the batch holds {len(data)}")
    view = memoryview(data)
    at = 0
    for topic, t, size in zip(topics, times, sizes):
        yield topic, int(t), bytes(view[at:at + size])
        at += size


class BatchReader:
    """The recorder's side: the messages of a batch's CDR bytes (the wire codec's decode of
    telerehab_msgs/RecordBatch, every length checked) whose topic is one of ``allowed``.
    A batch that does not decode or whose fields disagree is refused whole; a message of a
    topic not relayed to this recorder is left out; both are counted, logged once per
    reason (``log``) and named by :meth:`report`."""

    def __init__(self, topic: str, log: Callable[[str], None] | None = None):
        from telerehab_common.wire import CodecError, codec_for
        from telerehab_msgs.msg import RecordBatch
        self.topic = topic
        self._codec = codec_for(RecordBatch)
        self._codec_error = CodecError
        self._log = log
        self.refused: Counter = Counter()     # reason -> batches or messages
        self.messages_in = 0

    def messages(self, data: bytes, allowed: Iterable[str]) -> list[tuple[str, int, bytes]]:
        try:
            batch = self._codec.decode(data)
            out = list(unpack_batch(batch.topics, batch.receive_times, batch.sizes,
                                    batch.data))
        except (self._codec_error, BatchError) as exc:
            return self._refuse(f"batches refused ({exc})")
        kept = [m for m in out if m[0] in allowed]
        if len(kept) != len(out):
            stray = sorted({m[0] for m in out if m[0] not in allowed})
            self._refuse(f"relayed messages of topics not relayed here ({', '.join(stray)})",
                         len(out) - len(kept))
        self.messages_in += len(kept)
        return kept

    def _refuse(self, reason: str, n: int = 1) -> list:
        if reason not in self.refused and self._log is not None:
            self._log(f"{self.topic}: {reason}")
        self.refused[reason] += n
        return []

    def report(self) -> str:
        """What was not written, or '' (nothing)."""
        return "; ".join(f"{n} {reason}" for reason, n in self.refused.items())
