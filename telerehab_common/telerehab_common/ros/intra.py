"""Intra-process delivery: a publish hands the message to the subscriptions of the same
process directly; DDS carries it only when a reader is in another process.

rclcpp has this for composed nodes (its IntraProcessManager); it lives in rclcpp, not in
rcl, so rclpy has none. A DDS write to a reader in the same process costs 35-50 us here and
rclpy's typed take another 20-50 us of message conversion (docs/results.md "Speed"), for a
hop that never leaves the process. The nodes stay separate ROS nodes: every publisher and
subscription still exists on DDS, the graph API and the graph-identity checks see them as
before, and a reader in another process (the other site, a recorder or ``telerehab view``
elsewhere, a plain ``ros2 topic echo``) gets every sample over DDS, encoded once by the wire
codec (telerehab_common.wire).

How (docs/design.md "Intra-process delivery"):

- The process's DDS participant ignores its own endpoints (Fast DDS's participant property
  ``fastdds.ignore_local_endpoints``, from the profile :func:`setup_process` installs before
  rclpy.init): a reader of the process is never matched with a writer of the process, so
  nothing is delivered twice and a publisher's matched readers are exactly the readers
  elsewhere. The path is on only where that holds: a site container or the launcher's own
  process (``run_nodes(..., intra_process=True)``), with the ``waitset`` executor.
- A publish (endpoints.publisher) appends the message to the local queue of every
  subscription of its topic and type in the executor (keep-last depth as the subscription's
  QoS), in publish order; the executor runs them after the callback that published, like any
  delivery. Raw subscriptions (the recorder) get the codec's bytes. The message object is
  shared: a published message is not changed afterwards, and a callback does not change what
  it got.
- DDS is written when the publisher has a matched reader (one elsewhere; checked every
  REMOTE_CHECK_PERIOD), and always for the run's announcements (ANNOUNCEMENTS: the start,
  the final score). A transient-local publisher keeps what it delivered only locally (its
  QoS depth) and writes that first when a reader elsewhere appears, so a late reader still
  gets the history, as DDS would have given it.
"""
from __future__ import annotations

import os
from collections import deque
from pathlib import Path
from typing import Optional

from rclpy.qos import DurabilityPolicy, HistoryPolicy

from ..identity import LOOP_PUBLISHERS
from ..wire import codec_for

__all__ = ["ANNOUNCEMENTS", "PROFILE", "PROFILE_PROPERTY", "REMOTE_CHECK_PERIOD", "WIRE_TOPICS",
           "Outbox", "local_info", "queue_for", "setup_process"]

PROFILE = Path(__file__).with_name("fastdds_intra_process.xml")
PROFILE_PROPERTY = "fastdds.ignore_local_endpoints"
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
REMOTE_CHECK_PERIOD = 0.01    # [s] how often a publisher asks DDS for its matched readers
# loop topics whose messages from other processes are taken as bytes and decoded by the wire
# codec, with the topic's layout fixed (wire.TopicLayout); others are taken by rclpy
WIRE_TOPICS = frozenset(t for t in LOOP_PUBLISHERS if t not in ("/telerehab/start",
                                                                   "/eval/score", "/clock"))
# a run's announcements, published once: written to DDS at once whoever is there, so that DDS
# itself keeps them for a reader elsewhere matched later, also once this process has stopped
# running callbacks (a second graph on the domain must get the start to name the fault)
ANNOUNCEMENTS = frozenset(("/telerehab/start", "/eval/score"))


def setup_process(enabled: bool, environ=os.environ) -> tuple[bool, Optional[str]]:
    """Before rclpy.init of a process whose nodes share one executor: whether the local path
    can be on, and a line to log if it cannot. It needs the participant to ignore its own
    endpoints: our profile is installed unless the environment names a Fast DDS profile file
    already, which must then set PROFILE_PROPERTY itself."""
    if not enabled:
        return False, None
    if environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return False, (f"intra_process off: {environ['RMW_IMPLEMENTATION']} is not Fast DDS "
                       f"(the local path needs its {PROFILE_PROPERTY})")
    for var in _PROFILE_VARS:
        given = environ.get(var)
        if given:
            try:
                ok = PROFILE_PROPERTY in Path(given).read_text()
            except OSError:
                ok = False
            return (True, None) if ok else (False, (
                f"intra_process off: {var}={given} does not set the participant property "
                f"{PROFILE_PROPERTY} (true) that the local path needs; every hop goes "
                "through DDS"))
    environ[_PROFILE_VARS[0]] = str(PROFILE)
    return True, None


def local_info(now_ns: int) -> dict:
    """The message info of a local delivery (what rclpy's take gives with a message)."""
    return {"source_timestamp": now_ns, "received_timestamp": now_ns,
            "publication_sequence_number": None, "reception_sequence_number": None}


def queue_for(sub) -> deque:
    """A local queue sized as the subscription's history (keep-last depth, or unbounded)."""
    qos = sub.qos_profile
    keep_all = qos.history == HistoryPolicy.KEEP_ALL
    return deque(maxlen=None if keep_all or qos.depth <= 0 else qos.depth)


class Outbox:
    """A publisher's side of the local path: whether DDS must be written, the codec, the
    history a late reader elsewhere gets (transient-local publishers)."""

    def __init__(self, pub):
        self.pub = pub
        self.codec = codec_for(pub.msg_type)
        qos = pub.qos_profile
        transient = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.history: Optional[deque] = (
            deque(maxlen=max(1, qos.depth)) if transient else None)
        # an announcement: DDS is written whoever is there, never asked again
        self.remote = pub.topic_name in ANNOUNCEMENTS
        self.next_check = float("inf") if self.remote else 0.0
        self.dds_writes = 0

    def encode(self, msg) -> bytes:
        if self.codec is not None:
            return self.codec.encode(msg)
        from rclpy.serialization import serialize_message
        return serialize_message(msg)

    def check_remote(self, now: float) -> None:
        """Ask DDS (every REMOTE_CHECK_PERIOD) whether a reader elsewhere is matched; on the
        first one, write the history delivered only locally so far."""
        if now < self.next_check:
            return
        self.next_check = now + REMOTE_CHECK_PERIOD
        remote = self.pub.get_subscription_count() > 0
        if remote and not self.remote and self.history:
            for old in self.history:
                self.write(self.encode(old))
            self.history.clear()
        self.remote = remote

    def write(self, data: bytes) -> None:
        self.pub.write_dds(data)
        self.dds_writes += 1

    def sent(self, msg) -> Optional[bytes]:
        """Write ``msg`` to DDS if a reader elsewhere needs it (its bytes, else None)."""
        if self.remote:
            data = self.encode(msg)
            self.write(data)
            return data
        if self.history is not None:
            self.history.append(msg)
        return None
