"""bag.fields.FieldDecoder: the wanted fields of a message from its CDR bytes, as the ROS
serializer wrote them (rclpy.serialization), every other field stepped over."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from telerehab_eval.bag.fields import FieldDecoder
from telerehab_eval.bag.typestore import make_typestore
from telerehab_msgs.msg import ControllerState, JointTorque

STORE = make_typestore()
ARRAYS = ("position_desired", "velocity_desired", "acceleration_desired", "position_impedance",
          "velocity_impedance", "impedance_error", "impedance_error_rate", "sliding_error",
          "tau_net", "command_unsaturated", "command")


def _state(n: int, text: str, k: int) -> ControllerState:
    """A ControllerState with ``n`` joints, strings of odd lengths (alignment) and flags."""
    msg = ControllerState(controller=text, name=[text * (i + 1) for i in range(n)],
                          saturated=k % 2 == 0, fault=False, fault_reason=text[:k % 3],
                          rejected=k % 3 == 0, rejected_reason="x" * k,
                          estimate_names=["a1"] * (k % 4), estimates=[0.5] * (k % 4))
    for j, field in enumerate(ARRAYS):
        setattr(msg, field, [k + 0.1 * j + 0.01 * i for i in range(n)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = k, 1000 * k + 7
    msg.header.frame_id = "f" * k
    return msg


@pytest.mark.parametrize("n, text", [(1, "arii"), (2, "rbfnn"), (0, "a"), (3, "")])
@pytest.mark.parametrize("k", [0, 1, 2, 5])
def test_controller_state_fields_equal_the_serialized_ones(n, text, k):
    """position_impedance, saturated and rejected behind eleven arrays and five strings of
    every length (empty arrays, which CDR does not align, included)."""
    msg = _state(n, text, k)
    got = FieldDecoder(STORE, "telerehab_msgs/msg/ControllerState",
                       ("header", "position_impedance", "saturated", "rejected"))(
        serialize_message(msg))
    assert (got.header.stamp.sec, got.header.stamp.nanosec, got.header.frame_id) == (
        k, 1000 * k + 7, "f" * k)
    assert np.array_equal(got.position_impedance, np.array(msg.position_impedance))
    assert (got.saturated, got.rejected) == (msg.saturated, msg.rejected)
    assert not hasattr(got, "command") and not hasattr(got, "controller")


def test_every_field_decodes_when_none_is_named():
    msg = _state(2, "rbfnn", 5)
    got = FieldDecoder(STORE, "telerehab_msgs/msg/ControllerState")(serialize_message(msg))
    for field in ARRAYS + ("estimates",):
        assert list(getattr(got, field)) == list(getattr(msg, field)), field
    assert (got.estimate_names, got.rejected_reason, got.name) == (
        msg.estimate_names, msg.rejected_reason, list(msg.name))


@pytest.mark.parametrize("msgtype, msg, field, value", [
    ("sensor_msgs/msg/JointState",
     JointState(name=["elbow", "wrist"], position=[0.25, -0.5], velocity=[1.0], effort=[]),
     "position", [0.25, -0.5]),
    ("telerehab_msgs/msg/JointTorque",
     JointTorque(role="reflected", name=["elbow"], torque=[1.5]), "torque", [1.5]),
])
def test_joint_state_and_torque_fields(msgtype, msg, field, value):
    got = FieldDecoder(STORE, msgtype, ("header", field))(serialize_message(msg))
    assert list(getattr(got, field)) == value


def test_a_field_the_type_lacks_is_left_unset():
    """A bag recorded before a field existed: the field is absent, the rest decodes."""
    got = FieldDecoder(STORE, "sensor_msgs/msg/JointState", ("position", "no_such_field"))(
        serialize_message(JointState(position=[1.0])))
    assert list(got.position) == [1.0] and not hasattr(got, "no_such_field")
