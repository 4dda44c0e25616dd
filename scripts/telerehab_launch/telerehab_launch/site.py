"""Two sites on two hosts (issue #5): ``telerehab site master|slave SCENARIO``.

Each site starts only its own nodes of a bilateral scenario (``SITE_NODES``; the channel
runs on the site ``--channel`` names, the master by default) through the launcher's
``run_scenario``. The site's launcher node (``telerehab_site_<role>``) publishes a
heartbeat (telerehab_msgs/SiteHello) on ``/telerehab/site/<role>`` and listens to the
peer's:
- start-up handshake: no node starts before the peer answered with the same scenario,
  testbed, joint count, time mode and hash of the shared parameters and has heard us;
  a mismatch is refused on both sides with one line, a silent peer after ``peer_timeout``;
- liveness: a peer silent for ``loss_timeout`` is logged as ``peer lost: ...`` and its
  return as ``peer back: ...`` (the nodes themselves fall back: synthesis drops tau_refl,
  the slave controller and the therapist hold on a stale /slave/reference);
- clock probe: each heartbeat echoes the peer's newest one (NTP-style), which gives the
  round trip and the offset of the peer's wall clock; the stamps of a stream that crosses
  the link give its age on arrival (realtime, ``peer_sample_delay``).
The maths (``ClockProbe``, ``compare``, and telerehab_common.checks.PeerWatch) is ROS-free.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field

from telerehab_common.checks import PeerWatch

__all__ = ["SITE_NODES", "SiteOptions", "SiteError", "ClockProbe", "compare",
           "shared_hash", "identity", "SiteLink"]

ROLES = ("master", "slave")
SITE_NODES = {
    "master": ("master_plant", "master_controller", "reference", "synthesis", "evaluator",
               "recorder", "master_record_relay"),
    "slave": ("slave_plant", "slave_controller", "therapist", "record_relay"),
}
# parameters that may differ between the hosts (not part of the shared hash)
# run_id: the slave takes the first run; the recorder (master site) is awaited by the
# master plant, which sees the whole graph
_LOCAL = {"thread_priority", "cpu_latency_us", "expected_nodes", "output", "run_id", "recorder_node",
          "recorded_topics", "observer_nodes", "observed_topics"}


# nodes of one site's recording, whatever the other site does
_LOCAL_NODES = {"recorder", "record_relay", "master_record_relay"}


class SiteError(RuntimeError):
    """A site that cannot start or whose peer refused (message is one line)."""


@dataclass
class SiteOptions:
    role: str                              # master | slave
    channel: str = "master"                # site that runs the channel node
    peers: list[str] = field(default_factory=list)   # static unicast peers (ROS_STATIC_PEERS)
    discovery: str = "localhost"           # localhost | subnet
    transport: str = "auto"                # auto | udp | shm | default
    peer_timeout: float = 60.0             # wait this long for the peer at start-up [s]
    loss_timeout: float = 1.0              # a peer silent this long is lost [s]
    heartbeat_period: float = 0.05         # [s]
    finish_timeout: float = 15.0           # wait this long for the peer to finish [s]

    @property
    def peer_role(self) -> str:
        return "slave" if self.role == "master" else "master"

    @property
    def launcher_node(self) -> str:
        return f"telerehab_site_{self.role}"

    @property
    def crosses_hosts(self) -> bool:
        return bool(self.peers) or self.discovery == "subnet"

    def nodes(self, scenario_nodes: list[str]) -> list[str]:
        """The scenario's nodes this site starts, in scenario order."""
        mine = set(SITE_NODES[self.role]) | ({"channel"} if self.channel == self.role else set())
        return [n for n in scenario_nodes if n in mine]

    def env(self) -> dict:
        """Discovery and transport: on this host unless peers or subnet were asked for."""
        out = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET" if self.discovery == "subnet"
               else "LOCALHOST",
               "ROS_STATIC_PEERS": ";".join(self.peers)}
        transport = self.transport
        if transport == "auto":
            transport = "udp" if self.crosses_hosts else "default"
        if transport == "udp":
            out["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
        elif transport == "shm":
            out["FASTDDS_BUILTIN_TRANSPORTS"] = "SHM"
        return out

    def check(self) -> None:
        if self.role not in ROLES:
            raise SiteError(f"site must be master or slave, not '{self.role}'")
        if self.channel not in ROLES:
            raise SiteError(f"--channel must be master or slave, not '{self.channel}'")
        if self.discovery not in ("localhost", "subnet"):
            raise SiteError(f"--discovery must be localhost or subnet, not '{self.discovery}'")
        for p in self.peers:
            if not p or any(c.isspace() or c == ";" for c in p):
                raise SiteError(f"--peer '{p}': expected one host name or IP address")


def shared_hash(values: dict[str, dict]) -> str:
    """sha256 prefix of every parameter both sites must agree on (the recorder and the
    record relays, priorities and the start-up node list are local)."""
    doc = {node: {k: v for k, v in sorted(p.items()) if k not in _LOCAL}
           for node, p in sorted(values.items()) if node not in _LOCAL_NODES}
    text = json.dumps(doc, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def identity(scenario: str, values: dict[str, dict]) -> dict:
    """What the handshake compares."""
    p = values["master_plant"]
    return {"scenario": scenario, "testbed": p["testbed"], "joints": len(p["joint_names"]),
            "mode": p["mode"], "params_hash": shared_hash(values)}


def compare(mine: dict, theirs: dict, peer: str) -> str | None:
    """One-line reason why the two sites disagree, or None."""
    for key, what in (("scenario", "scenario"), ("testbed", "testbed"), ("joints", "joint count"),
                      ("mode", "time mode")):
        if mine[key] != theirs[key]:
            return (f"{what} mismatch: this site has {mine[key]!r}, the {peer} site "
                    f"{theirs[key]!r}")
    if mine["params_hash"] != theirs["params_hash"]:
        return (f"parameter mismatch: hash {mine['params_hash']} here, {theirs['params_hash']} "
                f"on the {peer} site (same --set/--case/--strategy/--seed/--duration on both)")
    return None


class ClockProbe:
    """Round trips and clock offset from echoed heartbeats (NTP's on-wire estimate).

    Seen from this site: it sent a heartbeat at t1 (own clock), the peer received it at t2
    and sent its own at t3 (peer clock), echoing (t1, t2); that arrives here at t4 (own
    clock). rtt = (t4 - t1) - (t3 - t2); the peer's clock is ahead by
    ((t2 - t1) + (t3 - t4)) / 2, exact for a symmetric path. The offset reported is the
    median over the fastest quarter of the round trips (least queueing).
    """

    def __init__(self, keep: int = 2000):
        self.keep = keep
        self.samples: list[tuple[float, float]] = []      # (rtt, offset) [s]
        self.oneway: list[float] = []                      # t4 - t3 [s]: includes the offset

    def add(self, t1: int, t2: int, t3: int, t4: int) -> None:
        rtt = ((t4 - t1) - (t3 - t2)) * 1e-9
        offset = ((t2 - t1) + (t3 - t4)) * 0.5e-9
        if rtt < 0 or t1 <= 0:
            return
        self.samples.append((rtt, offset))
        self.oneway.append((t4 - t3) * 1e-9)
        for lst in (self.samples, self.oneway):
            if len(lst) > self.keep:
                del lst[0]

    def summary(self) -> dict:
        if not self.samples:
            return {"probes": 0}
        rtts = sorted(r for r, _ in self.samples)
        best = sorted(self.samples)[:max(1, len(self.samples) // 4)]
        offs = sorted(o for _, o in best)
        return {"probes": len(self.samples), "rtt_p50_ms": _pct(rtts, 50) * 1e3,
                "rtt_p99_ms": _pct(rtts, 99) * 1e3,
                "peer_clock_offset_ms": offs[len(offs) // 2] * 1e3,
                "heartbeat_oneway_p50_ms": _pct(sorted(self.oneway), 50) * 1e3}


def _pct(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    i = min(len(sorted_values) - 1, max(0, int(round(q / 100 * (len(sorted_values) - 1)))))
    return sorted_values[i]


class DelayStats:
    """One-way delays (arrival on our clock - the sender's stamp) of the peer's samples."""

    def __init__(self, keep: int = 100_000):
        self.keep = keep
        self.values: list[float] = []

    def add(self, seconds: float) -> None:
        if len(self.values) < self.keep:
            self.values.append(seconds)

    def summary(self) -> dict:
        v = sorted(self.values)
        if not v:
            return {"samples": 0}
        return {"samples": len(v), "p50_ms": _pct(v, 50) * 1e3, "p99_ms": _pct(v, 99) * 1e3,
                "max_ms": v[-1] * 1e3, "mean_ms": sum(v) / len(v) * 1e3}


class SiteLink:
    """The ROS side: heartbeat publisher/subscriber on the site launcher's node."""

    def __init__(self, node, opts: SiteOptions, ident: dict, log):
        from rclpy.clock import Clock, ClockType
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        from telerehab_msgs.msg import SiteHello

        self.node, self.opts, self.ident, self.log = node, opts, ident, log
        self.Hello = SiteHello
        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.pub = node.create_publisher(SiteHello, f"/telerehab/site/{opts.role}", qos)
        node.create_subscription(SiteHello, f"/telerehab/site/{opts.peer_role}", self._on_hello, qos)
        # a stream that crosses the link anyway: its age on arrival from the stamps (realtime)
        from telerehab_msgs.msg import JointTorque, SiteMotion
        crossing = {("master", "master"): (JointState, "/slave/joint_states"),
                    ("master", "slave"): (JointTorque, "/master/tau_refl"),
                    ("slave", "master"): (SiteMotion, "/slave/reference"),
                    ("slave", "slave"): (JointState, "/master/joint_states")}
        msg_type, self.peer_topic = crossing[(opts.role, opts.channel)]
        node.create_subscription(msg_type, self.peer_topic, self._on_peer_sample,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.state = "waiting"
        self.reason = ""
        self.seq = 0
        self.peer: dict | None = None          # newest peer heartbeat as a dict
        self.peer_heard_us = False
        self.echo = (0, 0)                     # (peer's stamp t1, its arrival here t2)
        self.refusal: str | None = None        # why the run must stop
        self.ignored = False
        self.probe = ClockProbe()
        self.delays = DelayStats()
        self.watch = PeerWatch(opts.loss_timeout)
        self.realtime = ident["mode"] == "realtime"
        self.started = time.monotonic()
        node.create_timer(opts.heartbeat_period, self.send)
        node.create_timer(0.05, self._check)
        self.send()

    # -- heartbeats -------------------------------------------------------------------
    def send(self) -> None:
        from telerehab_common.checks import set_stamp
        msg = self.Hello(site=self.opts.role, state=self.state, reason=self.reason,
                         scenario=self.ident["scenario"], testbed=self.ident["testbed"],
                         joints=self.ident["joints"], mode=self.ident["mode"],
                         params_hash=self.ident["params_hash"], seq=self.seq)
        self.seq += 1
        t1, t2 = self.echo
        set_stamp(msg.echo_sent, t1)
        set_stamp(msg.echo_received, t2)
        set_stamp(msg.header.stamp, self.wall.now().nanoseconds)
        self.pub.publish(msg)

    def _on_hello(self, msg) -> None:
        from telerehab_common.checks import stamp_ns
        t4 = self.wall.now().nanoseconds
        t3 = stamp_ns(msg.header.stamp)
        self.echo = (t3, t4)
        t1, t2 = stamp_ns(msg.echo_sent), stamp_ns(msg.echo_received)
        peer = {"state": msg.state, "reason": msg.reason, "scenario": msg.scenario,
                "testbed": msg.testbed, "joints": int(msg.joints), "mode": msg.mode,
                "params_hash": msg.params_hash}
        why = compare(self.ident, peer, self.opts.peer_role)
        if self.state != "waiting" and (why or msg.state == "refused"):
            self._ignore(why or msg.reason)
            return
        self.peer = peer
        if t1 > 0:
            self.peer_heard_us = True
            self.probe.add(t1, t2, t3, t4)
        if self.watch.heard(time.monotonic()) == "back":
            self.log(f"peer back: the {self.opts.peer_role} site answers again after "
                     f"{self.watch.events[-1]['silent_s']:.2f} s")
        if self.state != "waiting" or self.refusal is not None:
            return
        if msg.state == "refused":
            self.refusal = f"the {self.opts.peer_role} site refused the run: {msg.reason}"
        elif why:
            self.state, self.reason = "refused", why
            self.refusal = why

    def _ignore(self, reason: str) -> None:
        """A stray or restarted peer with other settings does not stop a running site; the
        first one is named."""
        if not self.ignored:
            self.log(f"ignoring a {self.opts.peer_role} site that does not match: {reason}")
        self.ignored = True

    def _on_peer_sample(self, msg) -> None:
        if self.realtime:
            from telerehab_common.checks import stamp_ns
            self.delays.add((self.wall.now().nanoseconds - stamp_ns(msg.header.stamp)) * 1e-9)

    def _check(self) -> None:
        if self.state in ("running", "done") and self.watch.check(time.monotonic()) == "lost":
            self.log(f"peer lost: no heartbeat from the {self.opts.peer_role} site for "
                     f"{self.opts.loss_timeout * 1e3:g} ms"
                     + ("; master: unilateral (no therapist torque)" if self.opts.role == "master"
                        else "; slave: holding the last master position"))

    # -- phases -----------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return (self.refusal is None and self.peer is not None and self.peer_heard_us
                and self.peer["state"] in ("waiting", "running"))

    def peer_done(self) -> bool:
        return self.peer is not None and self.peer["state"] == "done"

    def report(self) -> dict:
        out = {"role": self.opts.role, "peer": self.opts.peer_role,
               "channel_site": self.opts.channel, "discovery": self.opts.env(),
               "clock": self.probe.summary(),
               "events": [dict(e, at=round(e["at"] - self.started, 3)) for e in self.watch.events]}
        if self.realtime:
            out["peer_sample_delay"] = dict(self.delays.summary(), topic=self.peer_topic)
        return out


def site_banner(opts: SiteOptions) -> str:
    env = opts.env()
    where = (f"static peers {env['ROS_STATIC_PEERS']}" if opts.peers else
             "subnet multicast" if opts.discovery == "subnet" else "this host only")
    tr = env.get("FASTDDS_BUILTIN_TRANSPORTS", "Fast DDS default (SHM + UDP)")
    return f"discovery: {where}; transport: {tr}"


def getenv_domain() -> int | None:
    text = os.environ.get("ROS_DOMAIN_ID", "")
    return int(text) if text.isdigit() else None
