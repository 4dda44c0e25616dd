"""Channel node: the delayed, lossy link between the master and the slave site (issue #3).

m2s (T1): /master/joint_states (q_m, q_m') and /master/controller_state (q_d) of a sample
-> /slave/reference (SiteMotion), with ``feedback`` also /master/human_torque ->
/slave/feedback_torque; s2m (T2): /slave/human_torque -> /master/tau_refl. A sample stamped
s arrives at s + T. Statistics: /channel/stats and /diagnostics (docs/topics.md); the m2s.*
/ s2m.* delay and loss parameters can be set at run time.

Decode -> channel_core.ChannelCore (the join, the refusals, the streams' timing: in
lockstep one output per receiver sample and no timer) -> encode (channel_msgs.py). In
realtime one wall timer fires at the next due release (release.ReleaseSchedule).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from telerehab_common.checks import stamp_ns
from telerehab_common.ros.diagnostics import publish_diagnostics
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS, STATUS_QOS, channel_qos
from telerehab_common.ros.sample_loop import sample_loop_of
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError
from telerehab_msgs.msg import ChannelStats as ChannelStatsMsg
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

from . import channel_msgs as msgs
from .channel_core import ChannelCore, Emit
from .config import CHANNEL_PARAMS, build_streams
from .release import ReleaseSchedule


class ChannelNode(Node):
    def __init__(self, name: str = "channel", **kwargs):
        super().__init__(name, **kwargs)
        self.p = declare_params(self, CHANNEL_PARAMS)
        models = build_streams(self.p)
        self.core = ChannelCore(self.p, models, core_host(self))
        self.names, self.lockstep = list(self.p["joint_names"]), self.p["mode"] == "lockstep"
        t, loop = self.core.topics, channel_qos(self.p["mode"])
        self.pub_ref = publisher(self, SiteMotion, t["slave_reference"], SAMPLE_QOS)
        self.pub_refl = publisher(self, JointTorque, t["master_tau_refl"], SAMPLE_QOS)
        self.pub_stats = publisher(self, ChannelStatsMsg, t["stats"], STATUS_QOS)
        self.pub_diag = publisher(self, DiagnosticArray, "/diagnostics", STATUS_QOS)
        inputs = [(JointState, "master_joint_states", msgs.master_state, self.core.master_state),
                  (ControllerState, "master_controller_state", msgs.master_control,
                   self.core.master_control),
                  (JointTorque, "slave_human_torque", msgs.slave_torque, self.core.slave_torque)]
        if self.core.feedback:
            self.pub_feedback = publisher(self, JointTorque, t["slave_feedback_torque"],
                                          SAMPLE_QOS)
            inputs.append((JointTorque, "master_human_torque", msgs.master_torque,
                           self.core.master_torque))
        for msg_type, key, decode, take in inputs:
            subscription(self, msg_type, t[key], self._input(decode, take), loop)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.release_timer = None              # realtime: fires at the next due release
        self.schedule = ReleaseSchedule(int(round(self.p["tick_period"] * 1e9)))
        self.loop = None                       # realtime: the process's SampleLoop, if any
        self.loop_k = -1                       # the last sample on_sample released for
        self.finished = False
        for model in models.values():
            self.get_logger().info(f"{model.prefix} ({model.name}): {model.description}")

    # -- decode ---------------------------------------------------------------
    def on_start(self, msg: Header) -> None:
        if self.core.grid is not None:
            return
        emits = self.core.start(stamp_ns(msg.stamp))
        if not self.lockstep:
            self.loop = loop = sample_loop_of(self)
            if loop is not None:    # the process's loop: what is due, at each of its samples
                loop.add_per_sample(self.on_sample)
                self.core.release_at_input = False
            else:
                self.release_timer = self.create_timer(self.p["tick_period"], self.on_tick,
                                                       clock=self.steady)
            self.create_timer(self.p["stats_period"], self.on_stats_timer, clock=self.steady)
        self._emit(emits)

    def _input(self, decode, take):
        """The callback of one input topic: decode (channel_msgs), the core, encode."""
        n, topics = len(self.names), self.core.topics

        def on_input(msg) -> None:
            self._emit(take(stamp_ns(msg.header.stamp), decode(msg, n, topics)))
        return on_input

    # -- encode ---------------------------------------------------------------
    def _emit(self, emits: list[Emit]) -> None:
        for e in emits:
            if e.kind == "output" and e.prefix == "m2s":
                self.pub_ref.publish(msgs.site_motion(self.names, e.output))
                feel = self.core.feedback_torque(e.output)
                if feel is not None:
                    self.pub_feedback.publish(msgs.feedback_torque(self.names, e.stamp_ns, feel))
            elif e.kind == "output":
                self.pub_refl.publish(msgs.reflected_torque(self.names, e.output))
            elif e.kind == "stats":
                self._publish_stats(e.prefix, e.stamp_ns, final=False)
            else:
                self._stream_done(e.prefix, e.stamp_ns)
        if self.release_timer is not None and not self.finished:   # realtime: a new due release
            self._arm(self.get_clock().now().nanoseconds)

    def _publish_stats(self, prefix: str, ns: int, final: bool) -> None:
        self.pub_stats.publish(msgs.stats_msg(prefix, self.core.streams[prefix].stats, ns, final))

    def _publish_diagnostics(self, final: bool) -> None:
        publish_diagnostics(self, self.pub_diag, "channel", self.core.diagnostics(final), final)

    def _stream_done(self, prefix: str, ns: int) -> None:
        self._publish_stats(prefix, ns, final=True)
        self.get_logger().info(self.core.summary(prefix))
        if self.core.finished:
            self.finished = True
            self._publish_diagnostics(final=True)

    # -- realtime timers ------------------------------------------------------
    def _arm(self, now: int) -> None:
        period = self.schedule.arm(self.core.next_due_ns(), now)
        if period is not None:
            self.release_timer.timer_period_ns = period
            self.release_timer.reset()

    def on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        self.schedule.fired(now)
        if not self.finished:
            self._emit(self.core.tick(now))    # arms the timer again unless the run is over
        if self.finished:
            self.release_timer.cancel()

    def on_sample(self) -> None:
        """Realtime on the process's SampleLoop, before the plant's sample k (the loop's
        due_sample): sample k's output, with what has arrived of what is due by t_k (the
        lockstep rule: the stamps, not the wall clock, which runs behind them by the
        schedule's slip), so what arrived by the deadline is used in it. The samples a late
        iteration's plant caught up get theirs here next, each by its own stamp; the
        inputs are released only here (the stamps of the outputs are the loop's samples)."""
        self._release_upto(self.loop.due_sample)

    def _release_upto(self, k: int) -> None:
        """The outputs of the loop's samples up to ``k``, each by its own stamp; k past the
        last sample ends the streams."""
        if self.finished:
            return
        now, grid = self.get_clock().now().nanoseconds, self.core.grid
        for j in range(self.loop_k + 1, k + 1):
            self._emit(self.core.tick(now, k=j, upto_ns=grid.stamp(j)))
        self.loop_k = max(self.loop_k, k)

    def on_stats_timer(self) -> None:
        if self.loop is not None and not self.loop.active:
            # the plant is done (its last samples may have run in one late iteration)
            self._release_upto(self.core.grid.steps(self.p["duration"]))
        if self.finished:
            return
        now = self.get_clock().now().nanoseconds
        for prefix in self.core.streams:
            self._publish_stats(prefix, now, final=False)
        self._publish_diagnostics(final=False)

    # -- run-time reconfiguration ---------------------------------------------
    def on_set_parameters(self, params) -> SetParametersResult:
        try:
            self.core.set_parameters([(prm.name, prm.value) for prm in params], self.get_name())
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)


def main(args=None) -> int:
    return run_node(ChannelNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
