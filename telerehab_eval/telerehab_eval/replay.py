"""Replay of a bag on DDS, like ros2 bag play: ``telerehab replay BAG``.

Every selected topic gets one publisher with the topic's recorded offered QoS
(history, depth, reliability, durability of the first profile in the bag; the graph's
profile from telerehab_common.ros.qos when the bag has none) and its messages are published
as the recorded CDR bytes, never deserialized.

Choices:

- Timing: message i goes out at wall ``t0 + (t_i - t_first) / rate``, ``t_i`` its log
  time (the recorder's receive time, system clock); ``rate`` 0 is as fast as possible.
- /clock: a recorded /clock (lockstep runs: simulated time) is replayed like any topic,
  also when ``topics`` does not list it (a /clock topic without messages, as a realtime
  run's bag has, counts as none). A bag without /clock gets a synthesised one:
  the log time itself (so the recording's system clock, the stamps' time base of a
  realtime run) every ``CLOCK_PERIOD_NS`` of log time, with the plant's /clock QoS.
  ``clock=False`` publishes no /clock at all.
- Types: a topic whose type cannot be imported is skipped with a warning, or is a
  :class:`BagError` when it was asked for by ``topics``.
- Discovery: before the first message the node waits up to ``discovery`` s for
  subscriptions (less when every topic has one), then until its publishers match every
  subscription the graph lists (bounded), so a reader started before the replay gets
  the first samples even of topics with more messages than their history depth.
- Delivery: at ``rate`` 0 a reliable publisher waits for its readers'
  acknowledgements once every history depth, so keep-last never overwrites a sample
  a reader has not got (as fast as possible = as fast as the readers acknowledge;
  /clock, a newest-value stream, never waits); a
  paced replay keeps the recorded timing instead, as the recorded publishers did. At
  the end every reliable publisher waits until all is acknowledged (bounded by
  ``ack_timeout``). An acknowledgement means the sample is in the reader's cache: a
  reader slower than the replay still loses samples once its keep-last cache is full.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from telerehab_common.ros.qos import CLOCK_QOS

from .bag import Bag, BagError, TopicSummary
from .recorder_topics import GRAPH_QOS, OTHER_QOS, message_class

__all__ = ["ReplayStats", "replay_bag", "qos_profile", "CLOCK_PERIOD_NS"]

CLOCK_TOPIC = "/clock"
CLOCK_PERIOD_NS = 10_000_000     # synthesised /clock: every 10 ms of log time (as the plant)
DISCOVERY_S = 5.0                # longest wait for subscriptions before the first message
                                 # (discovery on a loaded 2-core host took up to 3 s)
MATCH_TIMEOUT_S = 2.0            # then for the publishers to match what the graph lists
ACK_TIMEOUT_S = 5.0              # one acknowledgement wait (then that topic is not waited on)


@dataclass
class ReplayStats:
    """What a replay published: messages per topic, wall time, recorded time covered."""

    counts: dict = field(default_factory=dict)
    wall_s: float = 0.0            # first to last publication
    span_s: float = 0.0            # log time from the first to the last message
    clock: str = "off"             # "recorded", "synthesised" or "off"

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def speed(self) -> float:
        """Achieved rate: recorded time replayed per wall second."""
        return self.span_s / self.wall_s if self.wall_s > 0 else 0.0

    def short_of(self, rate: float) -> str | None:
        """A warning when the achieved speed fell short of ``rate`` (> 0) by more than 10 %
        (publishing every message is the limit), else None."""
        if rate > 0 and self.wall_s > 0 and self.speed < 0.9 * rate:
            return (f"replay reached {self.speed:.2f}x recorded speed, not the {rate:g}x asked "
                    f"(--rate): publishing {self.total} messages took {self.wall_s:.2f} s")
        return None

    def summary(self) -> str:
        per_s = self.total / self.wall_s if self.wall_s > 0 else 0.0
        topics = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()))
        return (f"replayed {self.total} messages in {self.wall_s:.2f} s ({per_s:.0f} msg/s, "
                f"{self.speed:.2f}x recorded speed, /clock {self.clock}): {topics or 'none'}")


# --------------------------------------------------------------------------- QoS

def _graph_qos(topic: str) -> QoSProfile:
    """The graph's profile of a topic (docs/topics.md), for bags without recorded QoS."""
    if topic == CLOCK_TOPIC:
        return CLOCK_QOS
    return GRAPH_QOS.get(topic, OTHER_QOS)


def qos_profile(topic: str, offered: Sequence) -> tuple[QoSProfile, str]:
    """Publisher QoS for ``topic`` from its recorded offered profiles (rosbags Qos
    records): history, depth, reliability and durability of the first one, the graph's
    profile for what is missing or unknown. Returns (profile, note for the debug log)."""
    base = _graph_qos(topic)
    if not offered:
        return base, "no offered QoS recorded, the graph's profile"
    q = offered[0]

    def pick(cls, value, default, allowed):
        try:
            policy = cls(int(getattr(value, "value", value)))
        except (ValueError, TypeError):
            return default
        return policy if policy in allowed else default

    history = pick(HistoryPolicy, q.history, base.history,
                   (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL))
    depth = int(q.depth) if int(q.depth) > 0 else base.depth
    reliability = pick(ReliabilityPolicy, q.reliability, base.reliability,
                       (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT))
    durability = pick(DurabilityPolicy, q.durability, base.durability,
                      (DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE))
    profile = QoSProfile(history=history, depth=depth, reliability=reliability,
                         durability=durability)
    keys = {(p.history, p.depth, p.reliability, p.durability) for p in offered}
    note = "recorded QoS" + (f" (first of {len(keys)} different profiles)" if len(keys) > 1 else "")
    return profile, note


# --------------------------------------------------------------------------- selection

def _select(summaries: dict[str, TopicSummary], topics: Iterable[str] | None, clock: bool):
    """(classes by topic to replay, warnings, clock mode); BagError on bad requests."""
    asked = None if topics is None else list(dict.fromkeys(topics))
    if asked is not None:
        unknown = [t for t in asked if t not in summaries]
        if unknown:
            raise BagError(f"{unknown[0]}: not in the bag (its topics: "
                           f"{', '.join(summaries) or 'none'})")
        if CLOCK_TOPIC in asked and not clock:
            raise BagError(f"{CLOCK_TOPIC} asked for with --no-clock")
    names = list(summaries) if asked is None else list(asked)
    empty_clock = CLOCK_TOPIC in summaries and summaries[CLOCK_TOPIC].count == 0
    if empty_clock and CLOCK_TOPIC in names:
        names.remove(CLOCK_TOPIC)            # (a realtime run's bag: the topic, no message)
    if clock and CLOCK_TOPIC in summaries and CLOCK_TOPIC not in names and not empty_clock:
        names.append(CLOCK_TOPIC)            # a recorded /clock goes along with any selection
    if not clock and CLOCK_TOPIC in names:
        names.remove(CLOCK_TOPIC)
    classes, warnings = {}, []
    for name in names:
        msgtype = summaries[name].msgtype
        cls = message_class(str(msgtype))
        if cls is None:
            why = ("is recorded with several types" if msgtype is None
                   else f"has type {msgtype}, which cannot be imported")
            if asked is not None and name in asked:
                raise BagError(f"{name} {why}")
            warnings.append(f"skipping {name}: it {why}")
            continue
        classes[name] = cls
    if not classes:
        raise BagError("nothing to replay" + (f" ({'; '.join(warnings)})" if warnings else ""))
    mode = "off"
    if clock:
        mode = "recorded" if CLOCK_TOPIC in classes else "synthesised"
    return classes, warnings, mode


def _timeline(bag: Bag, names: list[str], synth_clock: bool
              ) -> Iterator[tuple[str | None, int, bytes | None]]:
    """(topic, log time, CDR) in log-time order; with ``synth_clock`` also (None, t, None)
    every CLOCK_PERIOD_NS of log time from the first message to the last."""
    tick = None
    last = None
    for topic, _, t_ns, data in bag.raw_messages(names):
        if synth_clock:
            if tick is None:
                tick = t_ns
            while tick <= t_ns:
                yield None, tick, None
                tick += CLOCK_PERIOD_NS
        last = t_ns
        yield topic, t_ns, data
    if synth_clock and last is not None and tick is not None and tick - CLOCK_PERIOD_NS < last:
        yield None, last, None


# --------------------------------------------------------------------------- publishing

class _Out:
    """One publisher and its acknowledgement bookkeeping. With ``throttle`` a reliable
    publisher waits until its readers have acknowledged everything once every history
    depth, so keep-last never drops a sample a reader has not got."""

    def __init__(self, node, cls, topic: str, qos: QoSProfile, throttle: bool):
        self.topic = topic
        self.pub = node.create_publisher(cls, topic, qos)
        self.reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        self.ack_every = qos.depth if qos.history == HistoryPolicy.KEEP_LAST else 1000
        self.since_ack = 0
        self.waiting = self.reliable and throttle   # off after a reader failed to acknowledge

    def acked(self, timeout_s: float) -> bool:
        return self.pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))

    def publish(self, data: bytes, log) -> None:
        if self.waiting and self.since_ack >= self.ack_every:
            self.since_ack = 0
            if not self.acked(ACK_TIMEOUT_S):
                self.waiting = False
                log.warning(f"{self.topic}: a reader did not acknowledge within "
                            f"{ACK_TIMEOUT_S:.0f} s; no longer waiting for it")
        self.pub.publish(data)
        self.since_ack += 1


def _await_readers(node, outs: dict[str, _Out], grace_s: float, log) -> None:
    """Wait up to ``grace_s`` for subscriptions (less once every topic has one), then
    up to MATCH_TIMEOUT_S until each publisher matched those the graph lists."""
    start = time.monotonic()
    while True:
        matched = {t: o.pub.get_subscription_count() for t, o in outs.items()}
        behind = [t for t in outs if matched[t] < node.count_subscribers(t)]
        elapsed = time.monotonic() - start
        if not behind and (elapsed >= grace_s or all(matched.values())):
            return
        if elapsed >= grace_s + MATCH_TIMEOUT_S:
            log.debug(f"publishers not matched with every listed subscription: "
                      f"{', '.join(behind)}")
            return
        time.sleep(0.01)


def _progress(total: int, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, unit="msg", file=sys.stderr, disable=None if enabled else True,
                mininterval=0.25, leave=False)


def replay_bag(path: str | Path, *, rate: float = 1.0, topics: Iterable[str] | None = None,
               clock: bool = True, domain_id: int | None = None, progress: bool = True,
               discovery: float = DISCOVERY_S, ack_timeout: float = 10.0) -> ReplayStats:
    """Publish the messages of the bag at ``path`` on DDS (see the module docstring);
    ``topics`` None is every topic, ``domain_id`` None the environment's ROS_DOMAIN_ID.
    Raises BagError (one line) for a bad bag, rate or topic."""
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate >= 0):
        raise BagError(f"rate {rate}: must be a number >= 0 (0: as fast as possible)")
    with Bag(path) as bag:
        summaries = bag.topics
        classes, warnings, clock_mode = _select(summaries, topics, clock)
        total = sum(summaries[t].count for t in classes)
        synth = clock_mode == "synthesised"
        if synth:
            classes[CLOCK_TOPIC] = Clock
        stats = ReplayStats(counts={t: 0 for t in classes}, clock=clock_mode)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            node = rclpy.create_node("replay", context=context)
            log = node.get_logger()
            for w in warnings:
                log.warning(w)
            outs = {}
            for topic, cls in classes.items():
                if synth and topic == CLOCK_TOPIC:
                    qos, note = CLOCK_QOS, "synthesised from the log times, the plant's QoS"
                else:
                    qos, note = qos_profile(topic, summaries[topic].offered_qos)
                log.debug(f"{topic}: {note}: {qos.history.name} {qos.depth} "
                          f"{qos.reliability.name} {qos.durability.name}")
                outs[topic] = _Out(node, cls, topic, qos,
                                   throttle=rate == 0 and topic != CLOCK_TOPIC)
            _await_readers(node, outs, discovery, log)
            _play(bag, outs, list(k for k in classes if not (synth and k == CLOCK_TOPIC)),
                  rate, synth, stats, _progress(total, progress), log)
            _flush(outs.values(), ack_timeout, log)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    return stats


def _clock_cdr(t_ns: int) -> bytes:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
    return serialize_message(msg)


def _play(bag, outs, names, rate, synth, stats, bar, log) -> None:
    t_first = t_last = None
    t0 = None
    try:
        for topic, t_ns, data in _timeline(bag, names, synth):
            if t_first is None:
                t_first, t0 = t_ns, time.monotonic()
            elif rate > 0:
                delay = t0 + (t_ns - t_first) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if topic is None:
                topic, data = CLOCK_TOPIC, _clock_cdr(t_ns)
            else:
                bar.update(1)
            outs[topic].publish(data if isinstance(data, bytes) else bytes(data), log)
            stats.counts[topic] += 1
            t_last = t_ns
    finally:
        bar.close()
        if t0 is not None:
            stats.wall_s = time.monotonic() - t0
            stats.span_s = (t_last - t_first) * 1e-9


def _flush(outs: Iterable[_Out], timeout_s: float, log) -> None:
    """Wait (at most ``timeout_s`` in all) until the reliable readers have everything."""
    deadline = time.monotonic() + timeout_s
    for out in outs:
        if out.reliable and out.since_ack:
            left = max(0.0, deadline - time.monotonic())
            if not out.acked(left):
                log.warning(f"{out.topic}: not every reader acknowledged the last messages")
