"""Channel node: the delayed, lossy link between the master and the slave site (issue #3).

Two streams, each with its own delay law, loss model, policy and statistics (config.py):
  master_to_slave (T1): /master/joint_states (q_m, q_m') and /master/controller_state
    (position_desired = q_d) of the same sample, joined by stamp -> /slave/reference
    (SiteMotion; empty arrays and sent = 0 while nothing has arrived);
  slave_to_master (T2): /slave/human_torque -> /master/tau_refl (JointTorque, role
    'reflected'; zeros mean that nothing has arrived yet).
A sample stamped s arrives at s + T; the receiver's sample k uses the newest sample (by the
policy) that arrived by t_k. Statistics go to /channel/stats (ChannelStats, per stream,
every ``stats_period`` and once at the end with header.frame_id 'final'); the refused inputs,
lockstep floors and the realtime release error go to /diagnostics. Topic names are parameters.

Decode, core, encode: the join, the refusals and the streams' timing are
channel_core.ChannelCore; this node turns messages into numbers and Emit records into
messages, and arms the realtime release timer.
lockstep: delays are floored at one period (T >= period) and each stream publishes exactly
one output per receiver sample k, stamped t_k, as soon as its input stamped t_{k-1} is in
(laws.LockstepStream); no timer, so the outputs depend only on the inputs and ``seed``.
realtime: one wall timer, re-armed for the next due release (at most once per
``tick_period``; a fixed 2 kHz tick alone costs ~40 % of a core in rclpy), releases due
samples; an output is published only when something new was delivered, stamped with the
first receiver sample at or after now.
The m2s.* / s2m.* delay and loss parameters can be set at run time; samples in flight keep
their delay.
"""
from __future__ import annotations


from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS, STATUS_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError, check_value
from telerehab_msgs.msg import ChannelStats as ChannelStatsMsg
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

from .channel_core import ChannelCore, Emit
from .config import CHANNEL_PARAMS, RECONFIGURABLE, STREAMS, build_streams

_SPECS = {s.name: s for s in CHANNEL_PARAMS}


class ChannelNode(Node):
    def __init__(self, name: str = "channel", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, CHANNEL_PARAMS)
        self.p = p
        self.models = build_streams(p)
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.lockstep = p["mode"] == "lockstep"
        t = {key[len("topics."):]: v for key, v in p.items() if key.startswith("topics.")}
        self.topics = t
        self.pub_ref = publisher(self, SiteMotion, t["slave_reference"], SAMPLE_QOS)
        self.pub_refl = publisher(self, JointTorque, t["master_tau_refl"], SAMPLE_QOS)
        self.pub_stats = publisher(self, ChannelStatsMsg, t["stats"], STATUS_QOS)
        self.pub_diag = publisher(self, DiagnosticArray, "/diagnostics", STATUS_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointState, t["master_joint_states"], self.on_master_state, loop)
        subscription(self, ControllerState, t["master_controller_state"], self.on_master_control,
                     loop)
        subscription(self, JointTorque, t["slave_human_torque"], self.on_slave_torque, loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.core = ChannelCore(p, self.models, core_host(self))
        self.streams = self.core.streams
        self.release_timer = None              # realtime: fires at the next due release
        self.armed_ns: int | None = None
        self.last_tick_ns = 0
        self.finished = False
        for model in self.models.values():
            self.get_logger().info(f"{model.prefix} ({model.name}): {model.description}")

    # -- decode ---------------------------------------------------------------
    def _vector(self, values, topic: str, field: str):
        try:
            return finite_vector(values, self.n, f"{topic} {field}").tolist()
        except InputError as exc:
            return exc

    def on_start(self, msg: Header) -> None:
        if self.core.grid is not None:
            return
        emits = self.core.start(stamp_ns(msg.stamp))
        if not self.lockstep:
            self.tick_ns = int(round(self.p["tick_period"] * 1e9))
            self.release_timer = self.create_timer(self.p["tick_period"], self.on_tick,
                                                   clock=self.steady)
            self.create_timer(self.p["stats_period"], self.on_stats_timer, clock=self.steady)
        self._emit(emits)
        if not self.lockstep:
            self._arm(self.get_clock().now().nanoseconds)

    def on_master_state(self, msg: JointState) -> None:
        topic = self.topics["master_joint_states"]
        q = self._vector(msg.position, topic, "position")
        value = q if isinstance(q, InputError) else self._vector(msg.velocity, topic, "velocity")
        if not isinstance(value, InputError):
            value = (q, value)
        self._emit(self.core.master_state(stamp_ns(msg.header.stamp), value))

    def on_master_control(self, msg: ControllerState) -> None:
        value = self._vector(msg.position_desired, self.topics["master_controller_state"],
                             "position_desired")
        self._emit(self.core.master_control(stamp_ns(msg.header.stamp), value))

    def on_slave_torque(self, msg: JointTorque) -> None:
        value = self._vector(msg.torque, self.topics["slave_human_torque"], "torque")
        self._emit(self.core.slave_torque(stamp_ns(msg.header.stamp), value))

    # -- outputs --------------------------------------------------------------
    def _publish(self, prefix: str, out) -> None:
        if prefix == "m2s":
            msg = SiteMotion(name=self.names)
            set_stamp(msg.header.stamp, out.stamp_ns)
            if out.item is not None:
                set_stamp(msg.sent, out.sent_ns)
                msg.position, msg.velocity, msg.desired_position = out.item
            self.pub_ref.publish(msg)
        else:
            msg = JointTorque(role="reflected", name=self.names,
                              torque=out.item if out.item is not None else [0.0] * self.n)
            set_stamp(msg.header.stamp, out.stamp_ns)
            self.pub_refl.publish(msg)

    def _emit(self, emits: list[Emit]) -> None:
        for e in emits:
            if e.kind == "output":
                self._publish(e.prefix, e.output)
            elif e.kind == "stats":
                self._publish_stats(e.prefix, e.stamp_ns, final=False)
            else:
                self._stream_done(e.prefix, e.stamp_ns)
        if self.release_timer is not None and not self.finished:   # realtime: a new due release
            self._arm(self.get_clock().now().nanoseconds)

    # -- realtime -------------------------------------------------------------
    def _arm(self, now: int) -> None:
        """Let the release timer fire at the next due release (or the end of the run), but
        not sooner than tick_period after its last firing."""
        due = max(self.core.next_due_ns(), self.last_tick_ns + self.tick_ns)
        if self.armed_ns is not None and self.armed_ns <= due:
            return
        self.release_timer.timer_period_ns = max(due - now, 1_000)
        self.release_timer.reset()
        self.armed_ns = due

    def on_tick(self) -> None:
        self.armed_ns = None
        if self.finished:
            self.release_timer.cancel()
            return
        now = self.get_clock().now().nanoseconds
        self.last_tick_ns = now
        self._emit(self.core.tick(now))
        if self.finished:
            self.release_timer.cancel()
        else:
            self._arm(now)

    def on_stats_timer(self) -> None:
        if self.finished:
            return
        now = self.get_clock().now().nanoseconds
        for prefix in self.streams:
            self._publish_stats(prefix, now, final=False)
        self._publish_diagnostics(final=False)

    # -- statistics -----------------------------------------------------------
    def _publish_stats(self, prefix: str, ns: int, final: bool) -> None:
        s = self.streams[prefix].stats
        msg = ChannelStatsMsg(stream=STREAMS[prefix], received=s.received, delivered=s.delivered,
                              dropped_loss=s.dropped_loss, dropped_late=s.dropped_late,
                              clipped=s.clipped, delay_min_s=s.delay_min,
                              delay_mean_s=s.delay_mean, delay_max_s=s.delay_max,
                              delay_last_s=s.delay_last)
        set_stamp(msg.header.stamp, ns)
        msg.header.frame_id = "final" if final else ""
        self.pub_stats.publish(msg)

    def _publish_diagnostics(self, final: bool) -> None:
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_name(),
                                  hardware_id="channel",
                                  message="run finished" if final else "running")
        values = {f"{prefix}.{k}": v for prefix in self.streams
                  for k, v in self.core.extras(prefix).items()}
        values["final"] = final
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def _stream_done(self, prefix: str, ns: int) -> None:
        self._publish_stats(prefix, ns, final=True)
        self.get_logger().info(self.core.summary(prefix))
        if self.core.finished:
            self.finished = True
            self._publish_diagnostics(final=True)

    # -- run-time reconfiguration ---------------------------------------------
    def on_set_parameters(self, params) -> SetParametersResult:
        changed = {}
        for prm in params:
            if prm.name not in RECONFIGURABLE:
                continue
            spec = _SPECS[prm.name]
            value = prm.value
            if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            try:
                changed[prm.name] = check_value(spec, value, self.get_name())
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if not changed:
            return SetParametersResult(successful=True)
        try:
            lines = self.core.reconfigure(changed)
        except ParamError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        for line in lines:
            self.get_logger().info(line)
        return SetParametersResult(successful=True)


def main(args=None) -> int:
    return run_node(ChannelNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
