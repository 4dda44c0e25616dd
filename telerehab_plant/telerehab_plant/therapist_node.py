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

Decode, core, encode: the integral source's sequencing (lockstep join, the realtime
newest master motion and its reference_timeout) is therapist_core.TherapistCore; a device
source gives one tau_t per /slave/joint_states sample, with its stamp, from the newest
device state. Bad input gives zero torque for that sample (not integrated) and a throttled
log line; the output is always finite and within torque_max.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Header

from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, LOOP_QOS_REALTIME, SAMPLE_QOS, loop_qos
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.ros.ros_params import declare_params
from telerehab_msgs.msg import JointTorque, SiteMotion

from .axes import axis_torques, clip_torque
from .evdev_input import EvdevReader
from .force_feedback import ConstantForce
from .therapist_config import THERAPIST_PARAMS, therapist_config
from .therapist_core import SAME_AS_STATE, TherapistCore

__all__ = ["TherapistNode", "THERAPIST_PARAMS", "main"]


class TherapistNode(Node):
    def __init__(self, name: str = "therapist", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, THERAPIST_PARAMS)
        self.p = p
        self.cfg = cfg = therapist_config(p)
        self.names, self.n = cfg.names, cfg.n
        self.source = cfg.source
        self.lockstep = p["mode"] == "lockstep"
        self.log_rejected = KeyedThrottle(self.get_logger().error)
        self.pub = publisher(self, JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointState, "/slave/joint_states", self.on_state, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.core = TherapistCore(p, cfg, cfg.integral(), core_host(self))
        self.reader = None
        self.ff = None
        self.joy_values: list | None = None
        self.joy_wall = time.monotonic()
        self.joy_stale = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.source == "integral":
            subscription(self, SiteMotion, "/slave/reference", self.on_reference, loop)
        elif self.source == "evdev":
            self.reader = EvdevReader(p["device"], cfg.codes, cfg.axis_maps(),
                                      p["reconnect_period"], info=self.get_logger().info,
                                      error=self.get_logger().error)
            if p["force_feedback"]:
                self.ff = ConstantForce(cfg.ff_scale)
                self.ff_checked, self.ff_ok = None, False   # device whose FF support was checked
                self.feedback, self.feedback_wall = 0.0, -1e9
                subscription(self, JointTorque, p["feedback_topic"], self.on_feedback,
                             LOOP_QOS_REALTIME)
            self.reader.poll()
        else:
            self.maps = cfg.axis_maps([(-1.0, 1.0)] * self.n)
            # best effort matches both reliable and best-effort Joy publishers
            subscription(self, Joy, p["joy_topic"], self.on_joy, qos_profile_sensor_data)
        if self.source != "integral":
            self.create_timer(min(0.05, p["reconnect_period"]), self.on_monitor, clock=self.steady)
            if self.lockstep:
                self.get_logger().warning(f"source '{self.source}' in lockstep: a human in the "
                                          "loop makes the run non-deterministic")
        self.get_logger().info(f"therapist: {self.source} source, {self.n} joint(s), {p['mode']}")

    # -- inputs -----------------------------------------------------------------------
    def _bad(self, what: str, exc: Exception) -> None:
        self.log_rejected(f"{what}:{getattr(exc, 'kind', '')}", f"rejected {what}: {exc}")

    def on_start(self, msg: Header) -> None:
        self._publish(self.core.start(stamp_ns(msg.stamp)))

    def _desired(self, msg: SiteMotion):
        try:
            if msg.name and list(msg.name) != self.names:
                raise InputError(f"joint names {list(msg.name)} != {self.names}", "names")
            if len(msg.desired_position) == 0:
                return SAME_AS_STATE
            return finite_vector(msg.desired_position, self.n, "/slave/reference desired_position")
        except InputError as exc:
            return exc

    def on_reference(self, msg: SiteMotion) -> None:
        self._publish(self.core.reference(stamp_ns(msg.header.stamp), self._desired(msg)))

    def on_state(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        if self.source != "integral":
            self._publish([(ns, self._device_torque())])
            return
        try:
            q = finite_vector(msg.position, self.n, "/slave/joint_states position")
        except InputError as exc:
            q = exc
        self._publish(self.core.state(ns, q))

    def on_joy(self, msg: Joy) -> None:
        values = []
        for i in self.cfg.joy_axes:
            if i >= len(msg.axes):
                self._bad("Joy", InputError(f"{len(msg.axes)} axes, no index {i}", "index"))
                values.append(None)
            else:
                values.append(msg.axes[i])
        self.joy_values = values
        self.joy_wall = time.monotonic()
        if self.joy_stale:
            self.joy_stale = False
            self.get_logger().info(f"Joy messages on {self.p['joy_topic']} are back")

    def on_feedback(self, msg: JointTorque) -> None:
        try:
            tau = finite_vector(msg.torque, self.n, f"{self.p['feedback_topic']} torque")
        except InputError as exc:
            self._bad("feedback torque", exc)
            tau = np.zeros(self.n)
        j = self.cfg.ff_joint
        self.feedback, self.feedback_wall = float(self.cfg.sign[j] * tau[j]), time.monotonic()
        self._render()

    def on_monitor(self) -> None:
        if self.reader is not None:
            self.reader.poll()
            if self.ff is not None:
                if time.monotonic() - self.feedback_wall > self.p["feedback_timeout"]:
                    self.feedback = 0.0
                self._render()
        elif self._joy_stale() and not self.joy_stale:
            self.joy_stale = True
            self.get_logger().warning(f"no Joy message on {self.p['joy_topic']} for "
                                      f"{self.p['joy_timeout']:g} s; zero torque")

    # -- device sources ---------------------------------------------------------------
    def _joy_stale(self) -> bool:
        return time.monotonic() - self.joy_wall > self.p["joy_timeout"]

    def _device_torque(self) -> np.ndarray:
        if self.reader is not None:
            self.reader.poll()
            return self.reader.torque()
        if self.joy_values is None or self._joy_stale():
            return np.zeros(self.n)
        return axis_torques(self.maps, self.joy_values)

    def _render(self) -> None:
        dev = self.reader.device if self.reader.connected else None
        if dev is not None and dev is not self.ff_checked:
            self.ff_checked, self.ff_ok = dev, ConstantForce.supported(dev)
            if not self.ff_ok:
                self.get_logger().warning(f"force feedback: {self.p['device']} has no "
                                          "FF_CONSTANT; input only")
        if not self.ff_ok:
            dev = None
        try:
            self.ff.render(dev, self.feedback)
        except OSError as exc:
            self._bad("force feedback", exc)

    def _publish(self, outputs) -> None:
        for ns, tau in outputs:
            msg = JointTorque(role="therapist", name=self.names,
                              torque=clip_torque(tau, self.cfg.torque_max).tolist())
            set_stamp(msg.header.stamp, ns)
            self.pub.publish(msg)

    def destroy_node(self):
        if self.ff is not None:
            self.ff.stop()
        if self.reader is not None:
            self.reader.close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(TherapistNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
