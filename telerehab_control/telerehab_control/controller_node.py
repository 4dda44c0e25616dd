"""Controller node: ARII or RBFNN-I adaptive impedance control (chapters 5-6) of the master
or the slave exoskeleton (``site``; topics /SITE/...).

Decode, core, encode: each message is checked and turned into numbers, handed to the
ControllerCore (controller_core.py: when a sample is complete, the stamp join, the hold,
the sources and the peer-lost handling), and every ControlOutput it returns is published
as the command and the ControllerState stamped with that sample. The master's reference is
the trajectory (/master/reference chunks); the slave's is the master motion that came over
the channel (/slave/reference, telerehab_msgs/SiteMotion: q_sd, q_sd'). No timer sits in the
loop, so in lockstep the plant->controller->plant round trip is the only hop. Bad input
never becomes torque: the command of that sample is zero and the log says why.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from telerehab_common.checks import InputError, finite_vector, stamp_ns, vector_or_error
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.wire import stamped_header
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

from .config import CONTROLLER_PARAMS, build_controller
from .controller_core import ControlOutput, ControllerCore
from .controller_msgs import rejected_msgs, step_msgs
from .reference import Sample


class ControllerNode(Node):
    def __init__(self, name: str = "master_controller", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, CONTROLLER_PARAMS)
        self.law = build_controller(p)
        self.core = ControllerCore(p, self.law, core_host(self))
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        site = f"/{p['site']}"
        self.pub_cmd = publisher(self, JointTorque, f"{site}/command", SAMPLE_QOS)
        self.pub_state = publisher(self, ControllerState, f"{site}/controller_state", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        self.topics = {k: f"{site}/{k}" for k in ("joint_states", "human_torque", "tau_net", "reference")}
        subscription(self, JointState, self.topics["joint_states"], self.on_state, loop)
        subscription(self, JointTorque, self.topics["human_torque"], self.on_human_torque, loop)
        if p["site"] == "slave":
            subscription(self, SiteMotion, self.topics["reference"], self.on_site_motion, loop)
        else:
            subscription(self, JointTrajectory, self.topics["reference"], self.on_reference,
                         REFERENCE_QOS)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        if p["tau_net_source"] == "topic":
            subscription(self, JointTorque, self.topics["tau_net"], self.on_tau_net, loop)
        self.last_state: ControllerState | None = None   # held for rejected samples
        self.estimate_names = list(getattr(self.law.estimator, "names", ()))
        self.get_logger().info(f"{p['controller']} controller for {self.n} joint(s)")

    # -- decode -----------------------------------------------------------------
    def on_start(self, msg: Header) -> None:
        self._publish(self.core.start(stamp_ns(msg.stamp)))

    def on_reference(self, msg: JointTrajectory) -> None:
        base = stamp_ns(msg.header.stamp)
        try:
            if list(msg.joint_names) != self.names:
                raise InputError(f"joint names {list(msg.joint_names)} != {self.names}")
            samples = [(base + stamp_ns(pt.time_from_start),
                        Sample(finite_vector(pt.positions, self.n, "positions"),
                               finite_vector(pt.velocities, self.n, "velocities"),
                               finite_vector(pt.accelerations, self.n, "accelerations")))
                       for pt in msg.points]
        except InputError as exc:
            samples = exc
        self._publish(self.core.reference(samples))

    def _motion(self, msg, topic: str):
        """(q, q') of a message, or the InputError of the first refused (twice)."""
        q = vector_or_error(msg.position, self.n, f"{topic} position")
        qd = q if isinstance(q, InputError) else vector_or_error(msg.velocity, self.n,
                                                                 f"{topic} velocity")
        return (qd, qd) if isinstance(qd, InputError) else (q, qd)

    def on_state(self, msg: JointState) -> None:
        q, qd = self._motion(msg, self.topics["joint_states"])
        self._publish(self.core.state(stamp_ns(msg.header.stamp), q, qd))

    def on_human_torque(self, msg: JointTorque) -> None:
        tau = vector_or_error(msg.torque, self.n, f"{self.topics['human_torque']} torque")
        self._publish(self.core.human_torque(stamp_ns(msg.header.stamp), tau))

    def on_site_motion(self, msg: SiteMotion) -> None:
        ref = None                               # empty arrays: nothing arrived yet
        if len(msg.position) or len(msg.velocity):
            q, qd = self._motion(msg, self.topics["reference"])
            ref = qd if isinstance(qd, InputError) else Sample(q, qd, np.zeros(self.n))
        self._publish(self.core.site_motion(stamp_ns(msg.header.stamp), ref))

    def on_tau_net(self, msg: JointTorque) -> None:
        tau = vector_or_error(msg.torque, self.n, f"{self.topics['tau_net']} torque")
        self._publish(self.core.tau_net(stamp_ns(msg.header.stamp), tau))

    # -- encode -----------------------------------------------------------------
    def _publish(self, outputs: list[ControlOutput]) -> None:
        for out in outputs:
            header = stamped_header(out.stamp_ns)
            if out.rejected is not None:   # zero, and the last q_d,imp held
                command, state = rejected_msgs(header, self.law, self.names, out.rejected,
                                               self.last_state)
            else:
                command, state = step_msgs(header, self.law.name, self.names, out,
                                           self.estimate_names)
                self.last_state = state
            self.pub_cmd.publish(command)
            self.pub_state.publish(state)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
