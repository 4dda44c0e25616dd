"""Torque-synthesis node (HTR): tau_net of the master from tau_p and tau_refl (section 5.6).

Subscribes /master/human_torque (measured tau_p) and /master/tau_refl (the therapist torque
after the channel), publishes /master/tau_net (JointTorque, role "net") for every master
sample. Decode, core, encode: the sequencing (lockstep join, the realtime refl_timeout,
region E, bad input never torque) is synthesis_core.SynthesisCore; the law is
telerehab_control.synthesis (direct 5.52, scaled 5.53, HTR 5.54).
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Header

from telerehab_common.checks import stamp_ns, vector_or_error
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.wire import maker, stamped_header
from telerehab_msgs.msg import JointTorque

from .config import SYNTHESIS_PARAMS, build_synthesis
from .synthesis_core import SynthesisCore


_JOINT_TORQUE = maker(JointTorque)   # the per-sample output, built without __init__

class SynthesisNode(Node):
    def __init__(self, name: str = "synthesis", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, SYNTHESIS_PARAMS)
        self.core = SynthesisCore(p, build_synthesis(p), core_host(self))
        self.names, self.n = list(p["joint_names"]), self.core.n
        self.pub = publisher(self, JointTorque, "/master/tau_net", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointTorque, "/master/human_torque", self.on_tau_p, loop)
        subscription(self, JointTorque, "/master/tau_refl", self.on_tau_refl, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.get_logger().info(f"strategy {p['strategy']} for {self.n} joint(s), region E from "
                               f"{self.core.start_s.tolist()} s")

    def on_start(self, msg: Header) -> None:
        self._publish(self.core.start(stamp_ns(msg.stamp)))

    def on_tau_p(self, msg: JointTorque) -> None:
        tau_p = vector_or_error(msg.torque, self.n, "/master/human_torque torque")
        self._publish(self.core.patient_torque(stamp_ns(msg.header.stamp), tau_p))

    def on_tau_refl(self, msg: JointTorque) -> None:
        tau_refl = vector_or_error(msg.torque, self.n, "/master/tau_refl torque")
        self._publish(self.core.reflected_torque(stamp_ns(msg.header.stamp), tau_refl))

    def _publish(self, outputs) -> None:
        for ns, net in outputs:
            self.pub.publish(_JOINT_TORQUE(header=stamped_header(ns), role="net",
                                           name=self.names, torque=net.tolist()))


def main(args=None) -> int:
    return run_node(SynthesisNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
