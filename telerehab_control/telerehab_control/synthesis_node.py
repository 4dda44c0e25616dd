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

from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_msgs.msg import JointTorque

from .config import SYNTHESIS_PARAMS, build_synthesis
from .synthesis_core import SynthesisCore


class SynthesisNode(Node):
    def __init__(self, name: str = "synthesis", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, SYNTHESIS_PARAMS)
        self.law = build_synthesis(p)
        self.core = SynthesisCore(p, self.law, core_host(self))
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.pub = publisher(self, JointTorque, "/master/tau_net", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointTorque, "/master/human_torque", self.on_tau_p, loop)
        subscription(self, JointTorque, "/master/tau_refl", self.on_tau_refl, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.get_logger().info(f"strategy {p['strategy']} for {self.n} joint(s), region E from "
                               f"{self.core.start_s.tolist()} s")

    def _vector(self, msg: JointTorque, topic: str):
        try:
            return finite_vector(msg.torque, self.n, f"{topic} torque")
        except InputError as exc:
            return exc

    def on_start(self, msg: Header) -> None:
        self._publish(self.core.start(stamp_ns(msg.stamp)))

    def on_tau_p(self, msg: JointTorque) -> None:
        self._publish(self.core.patient_torque(stamp_ns(msg.header.stamp),
                                               self._vector(msg, "/master/human_torque")))

    def on_tau_refl(self, msg: JointTorque) -> None:
        self._publish(self.core.reflected_torque(stamp_ns(msg.header.stamp),
                                                 self._vector(msg, "/master/tau_refl")))

    def _publish(self, outputs) -> None:
        for ns, net in outputs:
            msg = JointTorque(role="net", name=self.names, torque=net.tolist())
            set_stamp(msg.header.stamp, ns)
            self.pub.publish(msg)


def main(args=None) -> int:
    return run_node(SynthesisNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
