"""Therapist node: the therapist torque tau_t on the slave site (issue #3).

Publishes /slave/therapist_torque (telerehab_msgs/JointTorque, role ``therapist``), signed
like tau_p (docs/design.md). Subscribes /slave/joint_states (q_s), /telerehab/start (the
epoch), and per ``source``:
- ``integral``: /slave/reference (telerehab_msgs/SiteMotion, q_desL = desired_position;
  empty arrays: nothing arrived yet, q_desL = q_s); tau_t = -K_t int(q_desL - q_s) dt from
  each joint's ``bilateral_start`` (region E), (4.19).
- ``evdev``: a Linux input device or raw event file/FIFO (evdev_input.EvdevReader);
  with ``force_feedback``, ``feedback_topic`` (JointTorque) is rendered on the device.
- ``joy``: sensor_msgs/Joy on ``joy_topic``; zero torque after ``joy_timeout`` without one.
  The topic is under the graph identity like the loop topics (``graph_topics``): its one
  publisher is ``joy_publisher``; each message is taken only while exactly that one
  publisher is there (identity.SoleSource), and the graph guard ends the run on a second
  one, naming it. With ``force_feedback`` the ``feedback_topic`` is the channel's alone.

Decode, core, encode: the integral source's sequencing (lockstep join, the realtime
newest master motion and its reference_timeout) is therapist_core.TherapistCore; a device
source (device_source) gives one tau_t per /slave/joint_states sample, with its stamp,
from the newest device state. Bad input gives zero torque for that sample (not
integrated) and a throttled log line; the output is always finite and within torque_max.
"""
from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Header

from telerehab_common.checks import InputError, stamp_ns, vector_or_error
from telerehab_common.identity import LOOP_PUBLISHERS, SoleSource
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.graph_guard import publisher_names
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, LOOP_QOS_REALTIME, SAMPLE_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.wire import maker, stamped_header
from telerehab_msgs.msg import JointTorque, SiteMotion

from .axes import clip_torque
from .device_source import device_source
from .therapist_config import THERAPIST_PARAMS, therapist_config
from .therapist_core import SAME_AS_STATE, TherapistCore

__all__ = ["TherapistNode", "THERAPIST_PARAMS", "main"]


_JOINT_TORQUE = maker(JointTorque)   # the per-sample output, built without __init__

class TherapistNode(Node):
    def __init__(self, name: str = "therapist", **kwargs):
        super().__init__(name, **kwargs)
        p = self.p = declare_params(self, THERAPIST_PARAMS)
        self.cfg = cfg = therapist_config(p)
        self.names, self.n = cfg.names, cfg.n
        host = core_host(self)
        self.pub = publisher(self, JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointState, "/slave/joint_states", self.on_state, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.core = TherapistCore(p, cfg, cfg.integral(), host)
        self.device = None if cfg.source == "integral" else device_source(p, cfg, host)
        self.graph_topics: dict[str, str] = {}     # beyond the loop topics (graph_guard)
        if cfg.source == "integral":
            subscription(self, SiteMotion, "/slave/reference", self.on_reference, loop)
        elif cfg.source == "joy":   # best effort matches reliable and best-effort publishers
            topic = p["joy_topic"]
            self.joy_sub = subscription(self, Joy, topic, self.on_joy, qos_profile_sensor_data)
            expected = p["joy_publisher"] if p["graph_check"] else None
            if expected:
                self.graph_topics[self.joy_sub.topic_name] = expected
            self.joy_source = SoleSource(self.joy_sub.topic_name, expected,
                                         lambda: publisher_names(self, self.joy_sub.topic_name))
        elif p["force_feedback"]:
            sub = subscription(self, JointTorque, p["feedback_topic"], self.on_feedback,
                               LOOP_QOS_REALTIME)
            if p["graph_check"]:
                self.graph_topics[sub.topic_name] = LOOP_PUBLISHERS["/slave/feedback_torque"]
        if self.device is not None:
            self.create_timer(min(0.05, p["reconnect_period"]), self.device.poll,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
            if p["mode"] == "lockstep":
                self.get_logger().warning(f"source '{cfg.source}' in lockstep: a human in the "
                                          "loop makes the run non-deterministic")
        self.get_logger().info(f"therapist: {cfg.source} source, {self.n} joint(s), {p['mode']}")

    # -- decode -----------------------------------------------------------------------
    def on_start(self, msg: Header) -> None:
        self._publish(self.core.start(stamp_ns(msg.stamp)))

    def _desired(self, msg: SiteMotion):
        if msg.name and list(msg.name) != self.names:
            return InputError(f"joint names {list(msg.name)} != {self.names}", "names")
        if len(msg.desired_position) == 0:
            return SAME_AS_STATE
        return vector_or_error(msg.desired_position, self.n, "/slave/reference desired_position")

    def on_reference(self, msg: SiteMotion) -> None:
        self._publish(self.core.reference(stamp_ns(msg.header.stamp), self._desired(msg)))

    def on_state(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        if self.device is not None:
            self._publish([(ns, self.device.torque())])
        else:
            q = vector_or_error(msg.position, self.n, "/slave/joint_states position")
            self._publish(self.core.state(ns, q))

    def on_joy(self, msg: Joy) -> None:
        self.device.axes(msg.axes, self.joy_source.fault(self.joy_sub.get_publisher_count()))

    def on_feedback(self, msg: JointTorque) -> None:
        self.device.feedback_torque(
            vector_or_error(msg.torque, self.n, f"{self.p['feedback_topic']} torque"))

    # -- encode -----------------------------------------------------------------------
    def _publish(self, outputs) -> None:
        for ns, tau in outputs:
            self.pub.publish(_JOINT_TORQUE(
                header=stamped_header(ns), role="therapist", name=self.names,
                torque=clip_torque(tau, self.cfg.torque_max).tolist()))

    def destroy_node(self):
        if self.device is not None:
            self.device.close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(TherapistNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
