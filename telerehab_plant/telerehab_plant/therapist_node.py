"""Therapist node: the therapist torque tau_t on the slave site (issue #3).

Publishes /slave/therapist_torque (telerehab_msgs/JointTorque, role ``therapist``), signed
like tau_p (docs/design.md). Subscribes /slave/joint_states (q_s), /telerehab/start (the
epoch), and per ``source``:
- ``integral``: /slave/reference (telerehab_msgs/SiteMotion, q_desL = desired_position;
  empty arrays: nothing arrived yet, q_desL = q_s); tau_t = -K_t int(q_desL - q_s) dt from
  each joint's ``bilateral_start`` (region E), (4.19).
- ``evdev``: a Linux input device or raw event file/FIFO (input_device.EvdevReader);
  with ``force_feedback``, ``feedback_topic`` (JointTorque) is rendered on the device.
- ``joy``: sensor_msgs/Joy on ``joy_topic``; zero torque after ``joy_timeout`` without one.

lockstep + integral: event driven; when /slave/joint_states and /slave/reference of one
stamp are both in, tau_t of that sample is published with that stamp, in stamp order.
realtime, and device sources in either mode: one tau_t per /slave/joint_states sample,
with its stamp, from the newest inputs; a /slave/reference older than ``reference_timeout``
(the master site is lost) integrates nothing, so tau_t is held ("peer lost"/"peer back"
in the log). Bad input gives zero torque for that sample (not
integrated) and a throttled log line; the output is always finite and within torque_max.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import Header

from telerehab_common.checks import InputError, PeerWatch, finite_vector, stamp_ns
from telerehab_common.endpoints import publisher, subscription
from telerehab_common.node_main import run_node
from telerehab_common.qos import LATCHED_QOS, LOOP_QOS_REALTIME, SAMPLE_QOS, loop_qos
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.ros_params import declare_params
from telerehab_common.timing import SampleGrid
from telerehab_msgs.msg import JointTorque, SiteMotion

from .input_device import (THERAPIST_PARAMS, ConstantForce, EvdevReader, axis_torques,
                           clip_torque, therapist_config)

__all__ = ["TherapistNode", "THERAPIST_PARAMS", "main"]

_MAX_PENDING = 5000
_SAME_AS_STATE = "q_s"          # a SiteMotion with empty arrays: q_desL = q_s


class TherapistNode(Node):
    def __init__(self, name: str = "therapist", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, THERAPIST_PARAMS)
        self.p = p
        self.cfg = cfg = therapist_config(p)
        self.names, self.n = cfg.names, cfg.n
        self.source = cfg.source
        self.lockstep = p["mode"] == "lockstep"
        self.joined = self.lockstep and self.source == "integral"
        self.log_rejected = KeyedThrottle(self.get_logger().error)
        self.pub = publisher(self, JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointState, "/slave/joint_states", self.on_state, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.grid: SampleGrid | None = None
        self.states: dict[int, tuple] = {}     # lockstep join: stamp -> (q_s or None, header)
        self.refs: dict[int, object] = {}      # stamp -> q_desL, _SAME_AS_STATE or None (bad)
        self.done_ns = -1                      # newest stamp answered
        self.last_k = -1                       # newest sample integrated
        self.latest_ref: tuple[int, object] = (-1, _SAME_AS_STATE)   # realtime: newest ref
        self.ref_watch = PeerWatch(self.p["reference_timeout"])   # realtime
        self.law = cfg.integral()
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
        if self.grid is None:
            self.grid = SampleGrid.of(stamp_ns(msg.stamp), self.p["period"])
            if self.joined:
                self.try_step()

    def _desired(self, msg: SiteMotion):
        try:
            if msg.name and list(msg.name) != self.names:
                raise InputError(f"joint names {list(msg.name)} != {self.names}", "names")
            if len(msg.desired_position) == 0:
                return _SAME_AS_STATE
            return finite_vector(msg.desired_position, self.n, "/slave/reference desired_position")
        except InputError as exc:
            self._bad("/slave/reference", exc)
            return None

    def on_reference(self, msg: SiteMotion) -> None:
        ns = stamp_ns(msg.header.stamp)
        q_desl = self._desired(msg)
        if self.joined:
            if ns > self.done_ns:
                self.refs[ns] = q_desl
                self.try_step()
        elif ns > self.latest_ref[0]:
            self.latest_ref = (ns, q_desl)
            if self.ref_watch.heard(time.monotonic()) == "back":
                self.get_logger().info("peer back: /slave/reference is back")

    def on_state(self, msg: JointState) -> None:
        if self.source != "integral":
            self._publish(msg.header, self._device_torque())
            return
        try:
            q = finite_vector(msg.position, self.n, "/slave/joint_states position")
        except InputError as exc:
            self._bad("joint state", exc)
            q = None
        if self.joined:
            self.states[stamp_ns(msg.header.stamp)] = (q, msg.header)
            self.try_step()
        else:
            self._realtime_step(q, msg.header)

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

    # -- integral source --------------------------------------------------------------
    def try_step(self) -> None:
        """lockstep: answer the joined samples in stamp order."""
        for pending in (self.states, self.refs):        # unanswerable samples: keep the newest
            while len(pending) > _MAX_PENDING:
                pending.pop(min(pending))
        if self.grid is None:
            return
        for ns in sorted(self.states):
            q, header = self.states[ns]
            if ns <= self.done_ns:
                self.states.pop(ns)
                self._bad("sample", InputError(f"stale or repeated stamp {ns} ns", "stale"))
                continue
            if q is not None and ns not in self.refs:
                if self.refs and min(self.refs) > ns:      # its reference will never come
                    self._bad("sample", InputError(f"no /slave/reference for stamp {ns} ns",
                                                   "missing"))
                    self.refs[ns] = None
                else:
                    break
            self.states.pop(ns)
            self._joined_step(ns, q, self.refs.pop(ns, None), header)
        for ns in [x for x in self.refs if x <= self.done_ns]:
            self.refs.pop(ns)

    def _joined_step(self, ns: int, q, q_desl, header) -> None:
        self.done_ns = ns
        if q is None or q_desl is None:
            self._publish(header, np.zeros(self.n))
            return
        self._publish(header, self._integrate(self.grid.tick(ns), q, q_desl))

    def _realtime_step(self, q, header) -> None:
        if self.grid is None:
            self._bad("sample", InputError("no /telerehab/start yet", "no-start"))
            self._publish(header, np.zeros(self.n))
            return
        k = self.grid.tick(stamp_ns(header.stamp))
        if k <= self.last_k:
            self._bad("sample", InputError(f"stale or repeated sample {k}", "stale"))
            return
        q_desl = self.latest_ref[1]
        if self.ref_watch.check(time.monotonic()) == "lost":
            self.get_logger().warning(
                f"peer lost: no /slave/reference for {self.p['reference_timeout'] * 1e3:g} ms; "
                "tau_t held (no integration)")
        if self.ref_watch.lost and q_desl is not None:
            q_desl = _SAME_AS_STATE
        if q is None or q_desl is None:
            self._publish(header, np.zeros(self.n))
            return
        self._publish(header, self._integrate(k, q, q_desl))

    def _integrate(self, k: int, q: np.ndarray, q_desl) -> np.ndarray:
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        q_desl = q if q_desl is _SAME_AS_STATE else q_desl
        return self.law.update(self.grid.time(k), q_desl, q, dt)

    def _publish(self, header, tau) -> None:
        tau = clip_torque(tau, self.cfg.torque_max)
        self.pub.publish(JointTorque(header=header, role="therapist", name=self.names,
                                     torque=tau.tolist()))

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
