"""QoS profiles of the telerehab topics (docs/topics.md)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _reliable(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=durability)


__all__ = ["SAMPLE_QOS", "LATCHED_QOS", "REFERENCE_QOS", "CLOCK_QOS", "STATUS_QOS", "RELAY_QOS",
           "LOOP_QOS_REALTIME", "CHANNEL_QOS_REALTIME", "loop_qos", "channel_qos"]

# Per-sample loop data (states, torques, commands, controller states). Reliable with a
# deep history: in lockstep no sample may be lost, and the evaluator may lag a little.
# Transient-local, so that a subscription matched a moment after the first samples (the
# plant starts when the nodes are in the graph, not when every endpoint has matched)
# still receives them.
SAMPLE_QOS = _reliable(1000, DurabilityPolicy.TRANSIENT_LOCAL)
# Reference chunks are published ahead of time; late joiners get what is still pending.
REFERENCE_QOS = _reliable(100, DurabilityPolicy.TRANSIENT_LOCAL)
# Start signal and final score: the last value is kept for late subscribers.
LATCHED_QOS = _reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
# /clock: reliable writer, compatible with rclpy's best-effort clock subscription.
CLOCK_QOS = _reliable(1, DurabilityPolicy.VOLATILE)
# Live scores, diagnostics.
STATUS_QOS = _reliable(10, DurabilityPolicy.VOLATILE)
# Realtime loop inputs: only the freshest samples matter. A shallow reader cache lets a
# reader that fell behind skip to the newest sample instead of working off a backlog.
LOOP_QOS_REALTIME = _reliable(2, DurabilityPolicy.VOLATILE)
# The channel's inputs in realtime: every sample enters its delay line (the network drops
# only what its loss model drops), so a site that stalled a few samples loses none of them.
CHANNEL_QOS_REALTIME = _reliable(64, DurabilityPolicy.VOLATILE)


def loop_qos(mode: str) -> QoSProfile:
    """QoS of a subscription inside the plant-controller loop for a time mode."""
    return SAMPLE_QOS if mode == "lockstep" else LOOP_QOS_REALTIME


def channel_qos(mode: str) -> QoSProfile:
    """QoS of the channel's input subscriptions for a time mode."""
    return SAMPLE_QOS if mode == "lockstep" else CHANNEL_QOS_REALTIME

# the record relay's batches (telerehab_eval.record_relay_node): 200 batches of 50 ms kept
# for a recorder that matches late or lags (10 s), as the loop topics keep 1000 samples
RELAY_QOS = _reliable(200, DurabilityPolicy.TRANSIENT_LOCAL)
