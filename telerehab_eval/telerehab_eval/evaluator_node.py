"""Evaluation node: scores a run live from the recorded raw signals.

Joins /master/joint_states (q) with /master/controller_state (q_d,imp) by stamp - and in
a bilateral run (``telepresence``) also /master/human_torque (tau_p) and
/master/tau_refl - feeds the metric accumulators (4.23-4.26) and publishes
telerehab_msgs/Score on /eval/score (latched):
every ``publish_period`` while running, and once with ``final`` set when the run's last
sample is in. It is not part of the control loop.
"""
from __future__ import annotations

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from telerehab_common.endpoints import publisher, subscription
from telerehab_common.checks import InputError, finite_vector, stamp_ns
from telerehab_common.node_main import run_node
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_common.ros_params import declare_params
from telerehab_common.spec import joint_vector
from telerehab_common.timing import SampleGrid
from telerehab_msgs.msg import ControllerState, JointScore, JointTorque, Score

from .config import EVAL_PARAMS
from .metrics import BAD, RunScore, SampleJoin, TelepresenceScore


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
        self.score = RunScore(self.names, TelepresenceScore(
            self.names, joint_vector(p, "bilateral_start", self.n), p["region_f_threshold"])
            if self.bilateral else None)
        # parts of one sample, joined by stamp: q, q_d,imp (+ tau_p, tau_refl)
        self.join = SampleJoin(("q", "q_imp") + (("tau_p", "tau_refl") if self.bilateral else ()))
        self.complete: dict[int, dict] = {}      # joined, waiting for the epoch
        self.grid: SampleGrid | None = None
        self.expected = 0
        self.final_sent = False
        self.rejected = 0
        self.final_timer = None
        self.last_ns = None                  # stamp of the newest scored sample
        self.log_rejected = KeyedThrottle(self.get_logger().error)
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

    def on_start(self, msg: Header) -> None:
        if self.grid is None:
            self.grid = SampleGrid.of(stamp_ns(msg.stamp), self.p["period"])
            self.expected = self.grid.steps(self.p["duration"])
            for ns in sorted(self.complete):
                self._score(ns, self.complete.pop(ns))

    def _vector(self, values, what: str):
        """Checked array of one joint vector, or BAD (logged, counted) when unusable."""
        try:
            return finite_vector(values, self.n, what)
        except InputError as exc:
            self.rejected += 1
            self.log_rejected(exc.kind, f"rejected {exc}")
            return BAD

    def _join(self, ns: int, part: str, value) -> None:
        """Keep ``value`` until every part of sample ``ns`` is in, then score it."""
        got = self.join.add(ns, part, value)
        if got is None:
            return
        if self.grid is None:
            self.complete[ns] = got
        else:
            self._score(ns, got)

    def _score(self, ns: int, got: dict) -> None:
        if self.last_ns is not None and ns <= self.last_ns:
            self.log_rejected("order", f"sample at {ns} ns completed after {self.last_ns} ns: "
                                       "not scored")
            return
        self.last_ns = ns
        self.score.update(self.grid.time(self.grid.tick(ns)), got)
        if self.expected and self.score.count >= self.expected:
            self.publish_final()

    def on_state(self, msg: JointState) -> None:
        ns = stamp_ns(msg.header.stamp)
        if (self.grid is not None and self.p["mode"] == "realtime" and self.final_timer is None
                and self.grid.tick(ns) >= self.expected - 1):
            # realtime: the controller may skip late samples, so the run ends with the
            # plant's last sample (plus a grace for the last controller states)
            self.final_timer = self.create_timer(0.5, self.publish_final)
        self._join(ns, "q", self._vector(msg.position, "/master/joint_states position"))

    def on_ctrl(self, msg: ControllerState) -> None:
        q_imp = self._vector(msg.position_impedance, "/master/controller_state position_impedance")
        self._join(stamp_ns(msg.header.stamp), "q_imp", (q_imp, msg.rejected))

    def _torque(self, msg: JointTorque, part: str, topic: str) -> None:
        self._join(stamp_ns(msg.header.stamp), part, self._vector(msg.torque, f"{topic} torque"))

    def make_score(self, final: bool) -> Score:
        msg = Score(scenario=self.p["scenario"], controller=self.p["controller"],
                    strategy=self.p["strategy"], mode=self.p["mode"], seed=self.p["seed"],
                    final=final, rejected_samples=self.score.rejected,
                    unscored_samples=self.score.unscored)
        msg.header.stamp = self.get_clock().now().to_msg()
        # simulated time covered: up to the end of the newest scored sample (in realtime
        # the controller may skip samples, so this is not count * period)
        msg.duration_s = (self.grid.time(self.grid.tick(self.last_ns) + 1)
                          if self.last_ns is not None else 0.0)
        tp = (self.score.telepresence.result() if self.score.telepresence is not None
              else [{}] * self.n)
        for m, t in zip(self.score.tracking.result(), tp):
            msg.joints.append(JointScore(
                name=m.name, xi_max_deg=m.xi_max_deg, xi_rmse_deg=m.xi_rmse_deg,
                q_imp_max_deg=m.q_imp_max_deg, q_imp_min_deg=m.q_imp_min_deg,
                tp_max_nm=_num(t.get("tp_max_nm")), tp_rmse_nm=_num(t.get("tp_rmse_nm")),
                region_e_start_s=_num(t.get("region_e_start_s")),
                region_f_start_s=_num(t.get("region_f_start_s")), samples=m.samples))
        return msg

    def publish_live(self) -> None:
        if self.grid is not None and not self.final_sent and self.score.tracking.count:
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
                                   f"{self.expected} samples scored{extra})")


def main(args=None) -> int:
    return run_node(EvaluatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
