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

from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

from .config import CONTROLLER_PARAMS, build_controller
from .controller_core import ControlOutput, ControllerCore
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
    def _vector(self, values, what: str):
        try:
            return finite_vector(values, self.n, what)
        except InputError as exc:
            return exc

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

    def on_state(self, msg: JointState) -> None:
        topic = self.topics["joint_states"]
        q = self._vector(msg.position, f"{topic} position")
        qd = None if isinstance(q, InputError) else self._vector(msg.velocity, f"{topic} velocity")
        if isinstance(qd, InputError):
            q = qd
        self._publish(self.core.state(stamp_ns(msg.header.stamp), q, qd))

    def on_human_torque(self, msg: JointTorque) -> None:
        tau = self._vector(msg.torque, f"{self.topics['human_torque']} torque")
        self._publish(self.core.human_torque(stamp_ns(msg.header.stamp), tau))

    def on_site_motion(self, msg: SiteMotion) -> None:
        ref = None                               # empty arrays: nothing arrived yet
        if len(msg.position) or len(msg.velocity):
            topic = self.topics["reference"]
            q = self._vector(msg.position, f"{topic} position")
            qd = q if isinstance(q, InputError) else self._vector(msg.velocity, f"{topic} velocity")
            ref = qd if isinstance(qd, InputError) else Sample(q, qd, np.zeros(self.n))
        self._publish(self.core.site_motion(stamp_ns(msg.header.stamp), ref))

    def on_tau_net(self, msg: JointTorque) -> None:
        tau = self._vector(msg.torque, f"{self.topics['tau_net']} torque")
        self._publish(self.core.tau_net(stamp_ns(msg.header.stamp), tau))

    # -- encode -----------------------------------------------------------------
    def _publish(self, outputs: list[ControlOutput]) -> None:
        for out in outputs:
            header = Header()
            set_stamp(header.stamp, out.stamp_ns)
            if out.rejected is not None:
                self._publish_zero(header, out.rejected)
            else:
                self._publish_step(header, out)

    def _publish_step(self, header: Header, out: ControlOutput) -> None:
        step, ref = out.step, out.reference
        self.pub_cmd.publish(JointTorque(header=header, role="command", name=self.names,
                                         torque=step.command.tolist()))
        st = ControllerState(header=header, controller=self.law.name, name=self.names)
        st.position_desired = ref.position.tolist()
        st.velocity_desired = ref.velocity.tolist()
        st.acceleration_desired = ref.acceleration.tolist()
        st.position_impedance = step.position_impedance.tolist()
        st.velocity_impedance = step.velocity_impedance.tolist()
        st.impedance_error = step.impedance_error.tolist()
        st.impedance_error_rate = step.impedance_error_rate.tolist()
        st.sliding_error = step.sliding_error.tolist()
        st.tau_net = np.asarray(out.tau_net, dtype=float).tolist()
        st.command_unsaturated = [float(x) if np.isfinite(x) else 0.0 for x in step.command_unsaturated]
        st.command = step.command.tolist()
        st.adapting = bool(step.adapting)
        st.saturated = bool(step.saturated)
        st.fault = bool(step.fault)
        st.fault_reason = step.fault
        st.estimate_names = self.estimate_names
        st.estimates = np.asarray(step.estimates, dtype=float).tolist()
        self.pub_state.publish(st)
        self.last_state = st

    def _publish_zero(self, header: Header, reason: str) -> None:
        """Zero command for a sample whose input was rejected, and its ControllerState
        (``rejected``, the last q_d,imp held) so that the sample is scored as what happened."""
        zero = [0.0] * self.n
        self.pub_cmd.publish(JointTorque(header=header, role="command", name=self.names,
                                         torque=zero))
        last = self.last_state
        nan = [float("nan")] * self.n
        st = ControllerState(header=header, controller=self.law.name, name=self.names,
                             command=zero, command_unsaturated=zero, rejected=True,
                             rejected_reason=reason, fault=bool(self.law.fault),
                             fault_reason=self.law.fault)
        for field in ("position_desired", "velocity_desired", "acceleration_desired",
                      "position_impedance", "velocity_impedance", "tau_net"):
            setattr(st, field, list(getattr(last, field)) if last is not None else nan)
        st.impedance_error = st.impedance_error_rate = st.sliding_error = nan
        self.pub_state.publish(st)


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
