"""A plant sample as messages (docs/topics.md): /SITE/joint_states (sensor_msgs/JointState:
q, q', the applied motor torque as effort), /SITE/human_torque (telerehab_msgs/JointTorque:
tau_p measured on the master, tau_t on the slave) and /clock; and their publishers."""
from __future__ import annotations

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from telerehab_common.ros.endpoints import publisher
from telerehab_common.ros.qos import CLOCK_QOS, SAMPLE_QOS
from telerehab_common.wire import maker, stamp_time, stamped_header
from telerehab_msgs.msg import JointTorque

__all__ = ["sample_msgs", "clock_msg", "PlantPublishers"]


_JOINT_STATE, _JOINT_TORQUE, _CLOCK = maker(JointState), maker(JointTorque), maker(Clock)


def sample_msgs(stamp_ns: int, names: list[str], role: str, m) -> tuple[JointState, JointTorque]:
    """The joint state and human torque of measurement ``m`` (plants.Measurement)."""
    header = stamped_header(stamp_ns)
    js = _JOINT_STATE(header=header, name=names, position=m.position.tolist(),
                      velocity=m.velocity.tolist(), effort=m.applied_torque.tolist())
    tau = _JOINT_TORQUE(header=header, role=role, name=names, torque=m.human_torque.tolist())
    return js, tau


def clock_msg(stamp_ns: int) -> Clock:
    return _CLOCK(clock=stamp_time(stamp_ns))


class PlantPublishers:
    """The sample topics of the plant of ``site`` on ``node`` (/clock with ``clock``: the
    master plant in lockstep)."""

    def __init__(self, node, site: str, names: list[str], role: str, clock: bool):
        self.state = publisher(node, JointState, f"/{site}/joint_states", SAMPLE_QOS)
        self.tau = publisher(node, JointTorque, f"/{site}/human_torque", SAMPLE_QOS)
        self.clock = publisher(node, Clock, "/clock", CLOCK_QOS) if clock else None
        self.names, self.role = names, role

    def sample(self, stamp_ns: int, m) -> None:
        js, tau = sample_msgs(stamp_ns, self.names, self.role, m)
        self.state.publish(js)
        self.tau.publish(tau)

    def tick(self, stamp_ns: int) -> None:
        if self.clock is not None:
            self.clock.publish(clock_msg(stamp_ns))
