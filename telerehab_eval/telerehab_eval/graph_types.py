"""The message type of each topic of the graph (docs/topics.md), without ROS: the
recorder's and the viewer's default topics, whose parameter tables the launcher checks in a
process that may have no rclpy (recorder_topics adds the QoS of each)."""
from __future__ import annotations

__all__ = ["GRAPH_TYPES", "DEFAULT_TOPICS"]

_JOINT_TORQUE = "telerehab_msgs/msg/JointTorque"
_CONTROLLER_STATE = "telerehab_msgs/msg/ControllerState"
# type of each topic of the table (docs/topics.md): subscribed at start-up
GRAPH_TYPES: dict[str, str] = {
    "/master/joint_states": "sensor_msgs/msg/JointState",
    "/master/human_torque": _JOINT_TORQUE,
    "/master/command": _JOINT_TORQUE,
    "/master/controller_state": _CONTROLLER_STATE,
    "/master/tau_net": _JOINT_TORQUE,
    "/master/tau_refl": _JOINT_TORQUE,
    "/slave/joint_states": "sensor_msgs/msg/JointState",
    "/slave/human_torque": _JOINT_TORQUE,
    "/slave/command": _JOINT_TORQUE,
    "/slave/controller_state": _CONTROLLER_STATE,
    "/slave/therapist_torque": _JOINT_TORQUE,
    "/slave/reference": "telerehab_msgs/msg/SiteMotion",
    "/slave/feedback_torque": _JOINT_TORQUE,
    "/master/reference": "trajectory_msgs/msg/JointTrajectory",
    "/telerehab/start": "std_msgs/msg/Header",
    "/eval/score": "telerehab_msgs/msg/Score",
    "/channel/stats": "telerehab_msgs/msg/ChannelStats",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}
DEFAULT_TOPICS = list(GRAPH_TYPES)
