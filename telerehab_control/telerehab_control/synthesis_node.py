"""Torque-synthesis node (HTR): tau_net of the master from tau_p and tau_refl (section 5.6).

Subscribes /master/human_torque (measured tau_p) and /master/tau_refl (the therapist torque
after the channel), publishes /master/tau_net (JointTorque, role "net") for every master
sample; the law is telerehab_control.synthesis (direct 5.52, scaled 5.53, HTR 5.54).
tau_refl of a joint is ignored before its ``bilateral_start`` (region E).

lockstep: event driven; sample k is computed when tau_p and tau_refl stamped with sample k
are both in (the channel publishes one tau_refl per master sample).
realtime: one tau_net per tau_p sample with the newest tau_refl; a tau_refl older than
``refl_timeout`` is taken as zero (the channel stopped: tau_net falls back to tau_p), and
the log says so once, and again when it comes back.
Bad input never becomes torque: a bad tau_p gives tau_net = 0 for that sample, a bad
tau_refl is taken as zero.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Header

from telerehab_common.checks import FUTURE_HORIZON_NS, InputError, finite_vector, future_stamp, stamp_ns
from telerehab_common.endpoints import publisher, subscription
from telerehab_common.node_main import run_node
from telerehab_common.qos import LATCHED_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.ros_params import declare_params
from telerehab_common.spec import joint_vector
from telerehab_common.timing import SampleGrid
from telerehab_msgs.msg import JointTorque

from .config import SYNTHESIS_PARAMS, build_synthesis

_MAX_PENDING = 5000


class SynthesisNode(Node):
    def __init__(self, name: str = "synthesis", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, SYNTHESIS_PARAMS)
        self.p = p
        self.law = build_synthesis(p)
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.start = joint_vector(p, "bilateral_start", self.n)
        self.lockstep = p["mode"] == "lockstep"
        self.pub = publisher(self, JointTorque, "/master/tau_net", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointTorque, "/master/human_torque", self.on_tau_p, loop)
        subscription(self, JointTorque, "/master/tau_refl", self.on_tau_refl, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.grid: SampleGrid | None = None
        self.tau_p: dict[int, tuple] = {}
        self.tau_refl: dict[int, np.ndarray] = {}
        self.latest_refl = (np.zeros(self.n), -np.inf)    # realtime: (value, wall time)
        self.refl_lost = False
        self.last_k = -1
        self.log_rejected = KeyedThrottle(self.get_logger().error)
        self.get_logger().info(f"strategy {p['strategy']} for {self.n} joint(s), region E from "
                               f"{self.start.tolist()} s")

    def on_start(self, msg: Header) -> None:
        if self.grid is None:
            self.grid = SampleGrid.of(stamp_ns(msg.stamp), self.p["period"])
            self.try_step()

    def _vector(self, msg: JointTorque, topic: str):
        try:
            return finite_vector(msg.torque, self.n, f"{topic} torque")
        except InputError as exc:
            self.log_rejected(f"{topic}:{exc.kind}", f"rejected {exc}")
            return None

    def on_tau_p(self, msg: JointTorque) -> None:
        self.tau_p[stamp_ns(msg.header.stamp)] = (self._vector(msg, "/master/human_torque"),
                                                  msg.header)
        self.try_step()

    def on_tau_refl(self, msg: JointTorque) -> None:
        refl = self._vector(msg, "/master/tau_refl")
        refl = np.zeros(self.n) if refl is None else refl
        if self.lockstep:
            self.tau_refl[stamp_ns(msg.header.stamp)] = refl
            self.try_step()
        else:
            self.latest_refl = (refl, time.monotonic())

    def _realtime_refl(self) -> np.ndarray:
        refl, at = self.latest_refl
        lost = time.monotonic() - at > self.p["refl_timeout"]
        if lost != self.refl_lost:
            self.refl_lost = lost
            if lost:
                self.get_logger().warning(
                    f"no /master/tau_refl for {self.p['refl_timeout'] * 1e3:g} ms: tau_refl = 0, "
                    "tau_net falls back to tau_p")
            else:
                self.get_logger().info("/master/tau_refl is back")
        return np.zeros(self.n) if lost else refl

    def try_step(self) -> None:
        if self.grid is None:
            return
        if not self.lockstep:
            for ns in sorted(self.tau_p):
                self._step(ns, self._realtime_refl())
            return
        for ns in sorted(self.tau_p):
            if ns not in self.tau_refl:
                break
            self._step(ns, self.tau_refl.pop(ns))
        if len(self.tau_p) > _MAX_PENDING:
            for ns in sorted(self.tau_p)[:-_MAX_PENDING]:
                self.tau_p.pop(ns)

    def _step(self, ns: int, refl: np.ndarray) -> None:
        tau_p, header = self.tau_p.pop(ns)
        k = self.grid.tick(ns)
        try:      # a future sample taken as the newest would make every real one stale
            future_stamp(ns, self.get_clock().now().nanoseconds, FUTURE_HORIZON_NS,
                         "/master/human_torque")
        except InputError as exc:
            self.log_rejected("future", f"rejected {exc}")
            return
        if k <= self.last_k:
            self.log_rejected("stale", f"rejected stale or repeated stamp (sample {k} after "
                                       f"{self.last_k})")
            return
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        if tau_p is None:
            net = np.zeros(self.n)
        else:
            refl = np.where(self.grid.time(k) >= self.start, refl, 0.0)
            net = self.law.update(tau_p, refl, dt)
        self.pub.publish(JointTorque(header=header, role="net", name=self.names,
                                     torque=net.tolist()))


def main(args=None) -> int:
    return run_node(SynthesisNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
