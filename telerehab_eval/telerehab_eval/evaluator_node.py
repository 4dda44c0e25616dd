"""Evaluation node: scores a run live from the recorded raw signals.

Joins /master/joint_states (q) with /master/controller_state (q_d,imp) by stamp - and in
a bilateral run (``telepresence``) also /master/human_torque (tau_p) and
/master/tau_refl - feeds the metric accumulators (4.23-4.26; the join and the order are
evaluator_core.EvaluatorCore's) and publishes
telerehab_msgs/Score on /eval/score (latched):
every ``publish_period`` while running, and once with ``final`` set when the run's last
sample is in. It is not part of the control loop.
"""
from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from telerehab_common.checks import stamp_ns, vector_or_error
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_common.ros.ros_params import declare_params
from telerehab_msgs.msg import ControllerState, JointScore, JointTorque, RegionScore, Score

from .config import EVAL_PARAMS
from .evaluator_core import EvaluatorCore


_NAN = float("nan")


def _num(x) -> float:
    return _NAN if x is None else float(x)


class EvaluatorNode(Node):
    def __init__(self, name: str = "evaluator", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, EVAL_PARAMS)
        self.p = p
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.bilateral = p["telepresence"]
        self.core = EvaluatorCore(p, core_host(self))
        self.score = self.core.score
        self.final_sent = False
        self.final_timer = None
        self.pub = publisher(self, Score, "/eval/score", LATCHED_QOS)
        subscription(self, JointState, "/master/joint_states", self.on_state, SAMPLE_QOS)
        subscription(self, ControllerState, "/master/controller_state", self.on_ctrl, SAMPLE_QOS)
        if self.bilateral:
            subscription(self, JointTorque, "/master/human_torque",
                         lambda m: self._torque(m, "tau_p", "/master/human_torque"), SAMPLE_QOS)
            subscription(self, JointTorque, "/master/tau_refl",
                         lambda m: self._torque(m, "tau_refl", "/master/tau_refl"), SAMPLE_QOS)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.create_timer(p["publish_period"], self.publish_live)

    def _done(self, done: bool) -> None:
        if done:
            self.publish_final()

    def on_start(self, msg: Header) -> None:
        self._done(self.core.start(stamp_ns(msg.stamp)))

    def on_state(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        if (self.p["mode"] == "realtime" and self.final_timer is None
                and self.core.is_last_sample(ns)):
            # realtime: the controller may skip late samples, so the run ends with the
            # plant's last sample (plus a grace for the last controller states)
            self.final_timer = self.create_timer(0.5, self.publish_final)
        q = vector_or_error(msg.position, self.n, "/master/joint_states position")
        self._done(self.core.part(ns, "q", q))

    def on_ctrl(self, msg: ControllerState) -> None:
        q_imp = vector_or_error(msg.position_impedance, self.n,
                                "/master/controller_state position_impedance")
        self._done(self.core.part(stamp_ns(msg.header.stamp), "q_imp", (q_imp, msg.rejected)))

    def _torque(self, msg: JointTorque, part: str, topic: str) -> None:
        tau = vector_or_error(msg.torque, self.n, f"{topic} torque")
        self._done(self.core.part(stamp_ns(msg.header.stamp), part, tau))

    def make_score(self, final: bool) -> Score:
        msg = Score(scenario=self.p["scenario"], controller=self.p["controller"],
                    strategy=self.p["strategy"], mode=self.p["mode"], seed=self.p["seed"],
                    final=final, rejected_samples=self.score.rejected,
                    unscored_samples=self.score.unscored)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.p["run_id"]     # whose score (a recorder keeps its own)
        msg.duration_s = self.core.duration_s
        tp = (self.score.telepresence.result() if self.score.telepresence is not None
              else [{}] * self.n)
        for m, t in zip(self.score.tracking.result(), tp):
            msg.joints.append(JointScore(
                name=m.name, xi_max_deg=m.xi_max_deg, xi_rmse_deg=m.xi_rmse_deg,
                q_imp_max_deg=m.q_imp_max_deg, q_imp_min_deg=m.q_imp_min_deg,
                tp_max_nm=_num(t.get("tp_max_nm")), tp_rmse_nm=_num(t.get("tp_rmse_nm")),
                region_e_start_s=_num(t.get("region_e_start_s")),
                region_f_start_s=_num(t.get("region_f_start_s")), samples=m.samples))
        if self.score.regions is not None:
            for joint, regions in self.core.regions().items():
                for region, r in regions.items():
                    msg.regions.append(RegionScore(
                        joint=joint, region=region, start_s=_num(r["start_s"]),
                        end_s=_num(r["end_s"]), xi_max_deg=_num(r["xi_max_deg"]),
                        xi_rmse_deg=_num(r["xi_rmse_deg"]), tp_max_nm=_num(r.get("tp_max_nm")),
                        tp_rmse_nm=_num(r.get("tp_rmse_nm")), samples=r["samples"]))
        return msg

    def publish_live(self) -> None:
        if self.core.grid is not None and not self.final_sent and self.score.tracking.count:
            self.pub.publish(self.make_score(final=False))

    def publish_final(self) -> None:
        if self.final_timer is not None:
            self.final_timer.cancel()
        if not self.final_sent:
            self.final_sent = True
            self.pub.publish(self.make_score(final=True))
            extra = (f"; {self.score.rejected} rejected by the controller (zero command), "
                     f"{self.score.unscored} unusable" if self.score.rejected or self.score.unscored
                     else "")
            self.get_logger().info(f"final score published ({self.score.tracking.count} of "
                                   f"{self.core.expected} samples scored{extra})")


def main(args=None) -> int:
    return run_node(EvaluatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
