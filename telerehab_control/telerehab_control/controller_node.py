"""Controller node: ARII or RBFNN-I adaptive impedance control (chapters 5-6) of the master
or the slave exoskeleton (``site``; topics /SITE/...).

Event driven: when the joint state, the measured human torque (and tau_net when it comes
from a topic) and the reference of one sample are all in, it calls the control law once
and publishes the command and the ControllerState stamped with that sample. The master's
reference is the trajectory (/master/reference chunks); the slave's is the master motion
that came over the channel (/slave/reference, telerehab_msgs/SiteMotion: q_sd, q_sd'),
one message per sample in lockstep, the latest one in realtime; until the first one has
arrived the slave holds its first measured position. In realtime a /slave/reference older
than ``reference_timeout`` (the master site is lost) makes the slave hold the last master
position with zero velocity, logged once ("peer lost"), and again when it is back. No timer sits
in the loop, so in lockstep the plant->controller->plant round trip is the only hop.
Bad input never becomes torque: the command of that sample is zero and the log says why.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory

from telerehab_common.endpoints import publisher, subscription
from telerehab_common.checks import (FUTURE_HORIZON_NS, InputError, PeerWatch, finite_vector,
                                     future_stamp, stamp_ns)
from telerehab_common.node_main import run_node
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.qos import LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS, loop_qos
from telerehab_common.ros_params import declare_params
from telerehab_common.timing import SampleGrid
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

from .config import CONTROLLER_PARAMS, build_controller
from .controller import tau_net_of
from .reference import Sample

_MAX_PENDING = 5000
_REALTIME_KEEP = 8          # realtime: samples of parts kept behind the newest state


class ControllerNode(Node):
    def __init__(self, name: str = "master_controller", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, CONTROLLER_PARAMS)
        self.p = p
        self.law = build_controller(p)
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.lockstep = p["mode"] == "lockstep"
        self.source = p["tau_net_source"]
        self.slave = p["site"] == "slave"
        site = f"/{p['site']}"
        self.pub_cmd = publisher(self, JointTorque, f"{site}/command", SAMPLE_QOS)
        self.pub_state = publisher(self, ControllerState, f"{site}/controller_state", SAMPLE_QOS)
        loop = loop_qos(p["mode"])
        self.topics = {k: f"{site}/{k}" for k in ("joint_states", "human_torque", "tau_net", "reference")}
        subscription(self, JointState, self.topics["joint_states"], self.on_state, loop)
        subscription(self, JointTorque, self.topics["human_torque"], self.on_human_torque, loop)
        if self.slave:
            subscription(self, SiteMotion, self.topics["reference"], self.on_site_motion, loop)
        else:
            subscription(self, JointTrajectory, self.topics["reference"], self.on_reference,
                         REFERENCE_QOS)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        if self.source == "topic":
            subscription(self, JointTorque, self.topics["tau_net"], self.on_tau_net, loop)
        self.grid: SampleGrid | None = None
        self.states: dict[int, tuple] = {}
        self.torques: dict[int, np.ndarray] = {}
        self.refs: dict[int, Sample | None] = {}     # None: nothing has come over the channel
        self.tau_nets: dict[int, np.ndarray | None] = {}
        self.latest_ref: Sample | None = None        # slave, realtime
        self.ref_watch = PeerWatch(self.p["reference_timeout"])   # slave, realtime
        self.latest_tau_net = np.zeros(self.n)       # realtime
        self.hold: np.ndarray | None = None          # slave: first measured position
        self.zero = np.zeros(self.n)
        self.last_k = -1
        self.fault_logged = False
        self.last_state: ControllerState | None = None   # held for rejected samples
        self.log_rejected = KeyedThrottle(self.get_logger().error)
        self.estimate_names = list(getattr(self.law.estimator, "names", ()))
        self.get_logger().info(f"{p['controller']} controller for {self.n} joint(s)")

    # -- inputs -----------------------------------------------------------------
    def _bad(self, what: str, exc: Exception) -> str:
        self.log_rejected(f"{what}:{getattr(exc, 'kind', '')}", f"rejected {what}: {exc}")
        return f"{what}: {exc}"

    def on_start(self, msg: Header) -> None:
        if self.grid is None:
            self.grid = SampleGrid.of(stamp_ns(msg.stamp), self.p["period"])
            self.try_step()

    def on_reference(self, msg: JointTrajectory) -> None:
        base = stamp_ns(msg.header.stamp)
        try:
            if list(msg.joint_names) != self.names:
                raise InputError(f"joint names {list(msg.joint_names)} != {self.names}")
            samples = []
            for pt in msg.points:
                s = Sample(finite_vector(pt.positions, self.n, "positions"),
                           finite_vector(pt.velocities, self.n, "velocities"),
                           finite_vector(pt.accelerations, self.n, "accelerations"))
                samples.append((base + stamp_ns(pt.time_from_start), s))
        except InputError as exc:
            self._bad("/master/reference chunk", exc)
            return
        if self.last_k >= 0:       # drop reference samples already passed (10 Hz, cheap)
            cut = self.grid.stamp(self.last_k)
            for ns in [x for x in self.refs if x <= cut]:
                self.refs.pop(ns)
        for ns, s in samples:
            self.refs[ns] = s
        self.try_step()

    def on_state(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        try:
            q = finite_vector(msg.position, self.n, "/master/joint_states position")
            qd = finite_vector(msg.velocity, self.n, "/master/joint_states velocity")
        except InputError as exc:
            self._publish_zero(msg.header, self._bad("joint state", exc))
            return
        self.states[ns] = (q, qd, msg.header)
        self._prune_realtime(ns)
        self.try_step()

    def on_human_torque(self, msg: JointTorque) -> None:
        ns = stamp_ns(msg.header.stamp)
        try:
            self.torques[ns] = finite_vector(msg.torque, self.n, "/master/human_torque torque")
        except InputError as exc:
            self._bad("human torque", exc)
            self.torques[ns] = None
        self._prune_realtime(ns)
        self.try_step()

    def on_site_motion(self, msg: SiteMotion) -> None:
        ns = stamp_ns(msg.header.stamp)
        ref = None
        if len(msg.position) or len(msg.velocity):
            try:
                ref = Sample(finite_vector(msg.position, self.n, "/slave/reference position"),
                             finite_vector(msg.velocity, self.n, "/slave/reference velocity"),
                             self.zero)
            except InputError as exc:
                self._bad("/slave/reference", exc)
                ref = self.latest_ref        # hold the last good master motion
        if ref is not None:
            self.latest_ref = ref
            if self.ref_watch.heard(time.monotonic()) == "back":
                self.get_logger().info("peer back: /slave/reference is back")
        if self.lockstep:
            self.refs[ns] = ref
        self.try_step()

    def on_tau_net(self, msg: JointTorque) -> None:
        ns = stamp_ns(msg.header.stamp)
        try:
            tau = finite_vector(msg.torque, self.n, "/master/tau_net torque")
        except InputError as exc:
            self._bad("tau_net", exc)
            tau = None
        if self.lockstep:
            self.tau_nets[ns] = tau
        elif tau is not None:
            self.latest_tau_net = tau
        self.try_step()

    # -- the control step -------------------------------------------------------
    def _has_ref(self, ns: int) -> bool:
        return ns in self.refs or (self.slave and not self.lockstep)

    def _has_inputs(self, ns: int) -> bool:
        return ns in self.torques and (self.source != "topic" or not self.lockstep
                                       or ns in self.tau_nets)

    def try_step(self) -> None:
        if self.grid is None:
            return
        if not self.lockstep:
            # realtime: only the newest complete sample matters; older ones are stale
            ready = [ns for ns in self.states if self._has_inputs(ns) and self._has_ref(ns)]
            if ready:
                newest = max(ready)
                for ns in [x for x in self.states if x < newest]:
                    self.states.pop(ns)
                    self.torques.pop(ns, None)
        for ns in sorted(self.states):
            if not self._has_inputs(ns):
                break
            if not self._has_ref(ns):
                if self.refs and min(self.refs) > ns:     # its reference will never come
                    why = self._bad("sample", InputError(f"no reference for stamp {ns} ns"))
                    _, _, header = self.states.pop(ns)
                    self.torques.pop(ns, None)
                    self.tau_nets.pop(ns, None)
                    self._publish_zero(header, why)
                    continue
                break
            self._step(ns)
        self._prune()

    def _prune(self) -> None:
        if len(self.states) > _MAX_PENDING:
            for ns in sorted(self.states)[:-_MAX_PENDING]:
                self.states.pop(ns)
        if self.last_k >= 0 and (len(self.torques) > 2 or len(self.tau_nets) > 2):
            cut = self.grid.stamp(self.last_k)
            for pending in (self.torques, self.tau_nets):
                for ns in [x for x in pending if x <= cut]:
                    pending.pop(ns)

    def _step(self, ns: int) -> None:
        q, qd, header = self.states.pop(ns)
        tau_p = self.torques.pop(ns)
        ref = self.refs.pop(ns) if self.lockstep or not self.slave else self._realtime_ref()
        k = self.grid.tick(ns)
        try:      # a future sample taken as the newest would make every real one stale
            future_stamp(ns, self.get_clock().now().nanoseconds, FUTURE_HORIZON_NS, "sample")
        except InputError as exc:
            self._bad("sample", exc)
            return
        if k <= self.last_k:
            self._bad("sample", InputError(f"stale or repeated stamp (sample {k} after {self.last_k})"))
            return
        topic = None
        if self.source == "topic":
            topic = self.tau_nets.pop(ns, None) if self.lockstep else self.latest_tau_net
        tau_net = None if tau_p is None else tau_net_of(self.source, tau_p, topic)
        if tau_p is None or tau_net is None:
            self._publish_zero(header, "human torque" if tau_p is None else "tau_net")
            return
        if self.hold is None:
            self.hold = q.copy()
        if ref is None:                  # slave before the first master motion arrived
            ref = Sample(self.hold, self.zero, self.zero)
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        t = self.grid.time(k)
        step = self.law.update(q, qd, ref, tau_p, tau_net, dt, adapt=t < self.p["adaptation_end"])
        if step.fault and not self.fault_logged:
            self.fault_logged = True
            self.get_logger().error(f"fault latched, command held at zero: {step.fault}")
        cmd = JointTorque(header=header, role="command", name=self.names,
                          torque=step.command.tolist())
        self.pub_cmd.publish(cmd)
        st = ControllerState(header=header, controller=self.law.name, name=self.names)
        st.position_desired = ref.position.tolist()
        st.velocity_desired = ref.velocity.tolist()
        st.acceleration_desired = ref.acceleration.tolist()
        st.position_impedance = step.position_impedance.tolist()
        st.velocity_impedance = step.velocity_impedance.tolist()
        st.impedance_error = step.impedance_error.tolist()
        st.impedance_error_rate = step.impedance_error_rate.tolist()
        st.sliding_error = step.sliding_error.tolist()
        st.tau_net = np.asarray(tau_net, dtype=float).tolist()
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

    def _realtime_ref(self) -> Sample | None:
        """Slave, realtime: the newest master motion, or its position held still when it
        is older than reference_timeout."""
        ref = self.latest_ref
        if self.ref_watch.check(time.monotonic()) == "lost":
            self.get_logger().warning(
                f"peer lost: no /slave/reference for {self.p['reference_timeout'] * 1e3:g} ms; "
                "holding the last master position")
        if self.ref_watch.lost:
            return Sample(ref.position, self.zero, self.zero)
        return ref

    def _prune_realtime(self, ns: int) -> None:
        """Realtime: parts older than the newest state by more than a few periods can never
        be used (only the newest complete sample is stepped); dropping them keeps each
        arrival O(1), where a backlog made every message scan thousands (issue #12)."""
        if self.lockstep or self.grid is None:
            return
        cut = ns - _REALTIME_KEEP * self.grid.period_ns
        for pending in (self.states, self.torques):
            if len(pending) > _REALTIME_KEEP:
                for old in [x for x in pending if x < cut]:
                    pending.pop(old)

    def _publish_zero(self, header, reason: str) -> None:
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
