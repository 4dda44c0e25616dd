"""Reference node: publishes q_d, q_d', q_d'' (5.49-5.51) ahead of time on
/master/reference (trajectory_msgs/JointTrajectory, one point per sample,
``time_from_start`` relative to the chunk's stamp). Which chunks go out when is
reference_core.ReferenceCore; this node encodes them, every chunk_length / 2 on its clock,
or in realtime on its process's SampleLoop after each sample's plant step (a chunk as soon
as it is due, never a backlog of them in the slack's wait every 50 ms, which made one late
sample each, and never before the plant's sample, which it would make late).
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.endpoints import publisher, subscription
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, REFERENCE_QOS
from telerehab_common.ros.sample_loop import sample_loop_of
from telerehab_common.ros.ros_params import declare_params

from .config import REFERENCE_PARAMS, build_trajectory
from .reference_core import ReferenceCore


class ReferenceNode(Node):
    def __init__(self, name: str = "reference", **kwargs):
        super().__init__(name, **kwargs)
        p = self.p = declare_params(self, REFERENCE_PARAMS)
        self.core = ReferenceCore(p, build_trajectory(p), name)
        self.names = list(p["joint_names"])
        self.pub = publisher(self, JointTrajectory, "/master/reference", REFERENCE_QOS)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.timer = None

    def on_start(self, msg: Header) -> None:
        if self.core.start(stamp_ns(msg.stamp)):
            self.publish_ahead()
            loop = sample_loop_of(self) if self.p["mode"] == "realtime" else None
            if loop is not None:
                loop.add_after_sample(self.on_sample)
            else:
                self.timer = self.create_timer(self.p["chunk_length"] / 2.0, self.publish_ahead)

    def on_sample(self) -> None:
        if not self.core.done:
            self.publish_ahead()

    def publish_ahead(self) -> None:
        """Send the chunks that cover the horizon ahead of the node's clock."""
        for chunk in self.core.ahead(self.get_clock().now().nanoseconds):
            self.pub.publish(self.chunk_msg(chunk))
        if self.core.done and self.timer is not None:
            self.timer.cancel()

    def chunk_msg(self, chunk) -> JointTrajectory:
        msg = JointTrajectory(joint_names=self.names)
        base = chunk[0][0]
        set_stamp(msg.header.stamp, base)
        for ns, s in chunk:
            pt = JointTrajectoryPoint(positions=s.position.tolist(),
                                      velocities=s.velocity.tolist(),
                                      accelerations=s.acceleration.tolist())
            set_stamp(pt.time_from_start, ns - base)
            msg.points.append(pt)
        return msg


def main(args=None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
