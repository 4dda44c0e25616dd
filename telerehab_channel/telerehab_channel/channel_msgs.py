"""The channel node's messages: decoded into the numbers ChannelCore takes, and its
outputs and statistics encoded."""
from __future__ import annotations

from telerehab_common.checks import InputError, set_stamp, vector_or_error
from telerehab_common.wire import maker, stamp_time, stamped_header
from telerehab_msgs.msg import ChannelStats as ChannelStatsMsg
from telerehab_msgs.msg import JointTorque, SiteMotion

from .config import STREAMS
from .laws import ChannelStats

__all__ = ["vector", "master_state", "master_control", "master_torque", "slave_torque",
           "site_motion", "feedback_torque", "reflected_torque", "stats_msg"]

_JOINT_TORQUE, _SITE_MOTION = maker(JointTorque), maker(SiteMotion)   # per-sample outputs


def vector(values, n: int, topic: str, field: str):
    """``values`` as a list of ``n`` finite numbers, or the InputError that refuses them."""
    v = vector_or_error(values, n, f"{topic} {field}")
    return v if isinstance(v, InputError) else v.tolist()


def master_state(msg, n: int, topics: dict):
    """(q_m, q_m') of the master's JointState, or the InputError of its first bad field."""
    topic = topics["master_joint_states"]
    q = vector(msg.position, n, topic, "position")
    if isinstance(q, InputError):
        return q
    dq = vector(msg.velocity, n, topic, "velocity")
    return dq if isinstance(dq, InputError) else (q, dq)


def master_control(msg, n: int, topics: dict):
    """q_d of the master's ControllerState, or the InputError that refuses it."""
    return vector(msg.position_desired, n, topics["master_controller_state"], "position_desired")


def master_torque(msg, n: int, topics: dict):
    """The master's measured patient torque tau_p (JointTorque), or the InputError."""
    return vector(msg.torque, n, topics["master_human_torque"], "torque")


def feedback_torque(names: list, stamp_ns: int, torque: list) -> JointTorque:
    """What the therapist is to feel (role 'feedback'), stamped with the slave sample."""
    return _JOINT_TORQUE(header=stamped_header(stamp_ns), role="feedback", name=names,
                         torque=torque)


def slave_torque(msg, n: int, topics: dict):
    """The slave's measured therapist torque (JointTorque), or the InputError that refuses it."""
    return vector(msg.torque, n, topics["slave_human_torque"], "torque")


def site_motion(names: list, out) -> SiteMotion:
    """m2s output: empty arrays and sent = 0 while nothing has arrived."""
    if out.item is None:
        return _SITE_MOTION(header=stamped_header(out.stamp_ns), name=names)
    position, velocity, desired = out.item[:3]
    return _SITE_MOTION(header=stamped_header(out.stamp_ns), sent=stamp_time(out.sent_ns),
                        name=names, position=position, velocity=velocity,
                        desired_position=desired)


def reflected_torque(names: list, out) -> JointTorque:
    """s2m output: zeros while nothing has arrived."""
    torque = out.item if out.item is not None else [0.0] * len(names)
    return _JOINT_TORQUE(header=stamped_header(out.stamp_ns), role="reflected", name=names,
                         torque=torque)


def stats_msg(prefix: str, s: ChannelStats, ns: int, final: bool) -> ChannelStatsMsg:
    """The statistics of stream ``prefix``, stamped ``ns``; frame_id 'final' at the end."""
    msg = ChannelStatsMsg(stream=STREAMS[prefix], received=s.received, delivered=s.delivered,
                          dropped_loss=s.dropped_loss, dropped_late=s.dropped_late,
                          clipped=s.clipped, delay_min_s=s.delay_min, delay_mean_s=s.delay_mean,
                          delay_max_s=s.delay_max, delay_last_s=s.delay_last)
    set_stamp(msg.header.stamp, ns)
    msg.header.frame_id = "final" if final else ""
    return msg
