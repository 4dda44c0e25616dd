"""Reference node: publishes q_d, q_d', q_d'' (5.49-5.51) ahead of time.

The reference is open loop, so it is sent in chunks (trajectory_msgs/JointTrajectory, one
point per sample, ``time_from_start`` relative to the chunk's stamp) up to ``horizon``
seconds ahead of the graph's clock. It is never a sequential hop of the control loop.
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from telerehab_common.ros.endpoints import publisher, subscription
from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.node_main import run_node
from telerehab_common.ros.qos import LATCHED_QOS, REFERENCE_QOS
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.spec import ParamError
from telerehab_common.timing import SampleGrid

from .config import REFERENCE_PARAMS, build_trajectory


class ReferenceNode(Node):
    def __init__(self, name: str = "reference", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, REFERENCE_PARAMS)
        self.p = p
        self.trajectory = build_trajectory(p)
        if p["horizon"] < 2.0 * p["chunk_length"]:
            raise ParamError(f"{name}.horizon must be at least twice chunk_length")
        self.names = list(p["joint_names"])
        self.pub = publisher(self, JointTrajectory, "/master/reference", REFERENCE_QOS)
        subscription(self, Header, "/telerehab/start", self.on_start, LATCHED_QOS)
        self.grid: SampleGrid | None = None
        self.next_k = 0
        self.n_steps = 0
        self.chunk = max(1, int(round(p["chunk_length"] / p["period"])))
        self.timer = None

    def on_start(self, msg: Header) -> None:
        if self.grid is not None:
            return
        self.grid = SampleGrid.of(stamp_ns(msg.stamp), self.p["period"])
        self.n_steps = self.grid.steps(self.p["duration"]) + 1
        self.publish_ahead()
        self.timer = self.create_timer(self.p["chunk_length"] / 2.0, self.publish_ahead)

    def publish_ahead(self) -> None:
        """Send chunks until the horizon ahead of the node's clock is covered."""
        now = self.get_clock().now().nanoseconds
        limit = self.grid.tick(now) + int(round(self.p["horizon"] / self.p["period"]))
        while self.next_k < self.n_steps and self.next_k <= limit:
            self.pub.publish(self.make_chunk(self.next_k, min(self.chunk, self.n_steps - self.next_k)))
            self.next_k += self.chunk
        if self.next_k >= self.n_steps and self.timer is not None:
            self.timer.cancel()

    def make_chunk(self, k0: int, count: int) -> JointTrajectory:
        msg = JointTrajectory()
        set_stamp(msg.header.stamp, self.grid.stamp(k0))
        msg.joint_names = self.names
        period_ns = self.grid.period_ns
        for i in range(count):
            s = self.trajectory.sample(self.grid.time(k0 + i))
            pt = JointTrajectoryPoint()
            pt.positions = s.position.tolist()
            pt.velocities = s.velocity.tolist()
            pt.accelerations = s.acceleration.tolist()
            set_stamp(pt.time_from_start, i * period_ns)
            msg.points.append(pt)
        return msg


def main(args=None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
