"""The wire codec (telerehab_common.wire) against rclpy's serialization and rosbags' CDR."""
from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from telerehab_common.wire import ENCAPSULATION, CodecError, TopicLayout, codec_for
from telerehab_eval.bag import make_typestore
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

STORE = make_typestore()

names = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
floats = st.floats(allow_nan=False, width=64)
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))


def _header(stamp, frame) -> Header:
    h = Header(frame_id=frame)
    h.stamp.sec, h.stamp.nanosec = stamp
    return h


@st.composite
def joint_states(draw):
    n = draw(st.integers(0, 4))
    return JointState(header=_header(draw(stamps), draw(names)),
                      name=draw(st.lists(names, min_size=n, max_size=n)),
                      position=draw(st.lists(floats, min_size=n, max_size=n)),
                      velocity=draw(st.lists(floats, max_size=4)),
                      effort=draw(st.lists(floats, max_size=4)))


@st.composite
def joint_torques(draw):
    n = draw(st.integers(0, 4))
    return JointTorque(header=_header(draw(stamps), draw(names)),
                       role=draw(st.sampled_from(["patient", "therapist", "command", "net",
                                                  "reflected", "feedback", ""]) | names),
                       name=draw(st.lists(names, min_size=n, max_size=n)),
                       torque=draw(st.lists(floats, min_size=n, max_size=n)))


@st.composite
def site_motions(draw):
    n = draw(st.integers(0, 3))
    vec = st.lists(floats, min_size=n, max_size=n)
    m = SiteMotion(header=_header(draw(stamps), draw(names)), name=draw(st.lists(
        names, min_size=n, max_size=n)), position=draw(vec), velocity=draw(vec),
        desired_position=draw(vec))
    m.sent.sec, m.sent.nanosec = draw(stamps)
    return m


@st.composite
def controller_states(draw):
    n = draw(st.integers(1, 3))
    vec = st.lists(floats, min_size=n, max_size=n)
    m = ControllerState(header=_header(draw(stamps), draw(names)),
                        controller=draw(st.sampled_from(["arii", "rbfnn"])),
                        name=draw(st.lists(names, min_size=n, max_size=n)),
                        adapting=draw(st.booleans()), saturated=draw(st.booleans()),
                        fault=draw(st.booleans()), fault_reason=draw(names),
                        rejected=draw(st.booleans()), rejected_reason=draw(names),
                        estimate_names=draw(st.lists(names, max_size=10)),
                        estimates=draw(st.lists(floats, max_size=10)))
    for field in ("position_desired", "velocity_desired", "acceleration_desired",
                  "position_impedance", "velocity_impedance", "impedance_error",
                  "impedance_error_rate", "sliding_error", "tau_net", "command_unsaturated",
                  "command"):
        setattr(m, field, draw(vec))
    return m


ANY_LOOP_MESSAGE = st.one_of(joint_states(), joint_torques(), site_motions(), controller_states())


def _same_values(a: bytes, b: bytes) -> bool:
    """Equal in every byte that is not alignment padding: the codec zeroes padding, rclpy
    leaves it as it was in memory, and serialize_message returns the type support's size
    estimate (more than the data after empty sequences)."""
    return len(b) >= len(a) and all(x == y or x == 0 for x, y in zip(a, b[:len(a)]))


@settings(max_examples=300, deadline=None)
@given(ANY_LOOP_MESSAGE)
def test_codec_bytes_are_rosbags_cdr_and_rclpy_reads_them(msg):
    """The codec writes what rosbags' CDR serializer writes (padding zeroed), rclpy's
    deserializer reads the codec's bytes back to the same message, and rclpy's own bytes
    carry the same values."""
    codec = codec_for(type(msg))
    data = codec.encode(msg)
    assert data[:4] == ENCAPSULATION
    ours_via_rosbags = STORE.serialize_cdr(STORE.deserialize_cdr(data, codec.type_name),
                                           codec.type_name)
    assert data == bytes(ours_via_rosbags)
    assert deserialize_message(data, type(msg)) == msg
    assert _same_values(data, serialize_message(msg))


@settings(max_examples=300, deadline=None)
@given(ANY_LOOP_MESSAGE)
def test_codec_decodes_rclpy_bytes_to_the_same_message(msg):
    """decode(rclpy's bytes) == the message, with rclpy's own field types (array('d'))."""
    codec = codec_for(type(msg))
    back = codec.decode(serialize_message(msg))
    assert back == msg
    # rclpy's bytes of the decoded message carry the same values (its padding and the
    # tail of its size estimate are whatever was in memory: compared as _same_values does)
    assert _same_values(codec.encode(msg), serialize_message(back))
    assert type(getattr(back, next(iter(type(msg).get_fields_and_field_types())))) is \
        type(getattr(msg, next(iter(type(msg).get_fields_and_field_types()))))


def test_nested_sequences_and_durations_round_trip():
    """A reference chunk (JointTrajectory: a sequence of points with a Duration each)."""
    jt = JointTrajectory(joint_names=["elbow", "wrist"])
    for i in range(5):
        p = JointTrajectoryPoint(positions=[0.1 * i, -0.2], velocities=[1.0, 2.0],
                                 accelerations=[], effort=[3.0])
        p.time_from_start.sec, p.time_from_start.nanosec = i, 1000 * i
        jt.points.append(p)
    codec = codec_for(JointTrajectory)
    assert codec.decode(serialize_message(jt)) == jt
    assert deserialize_message(codec.encode(jt), JointTrajectory) == jt


def test_non_finite_values_keep_their_bits():
    """NaN and infinities are carried, not refused: the nodes' input checks name them."""
    msg = JointTorque(role="command", name=["a", "b", "c"],
                      torque=[math.nan, math.inf, -math.inf])
    back = codec_for(JointTorque).decode(codec_for(JointTorque).encode(msg))
    assert math.isnan(back.torque[0]) and back.torque[1] == math.inf and back.torque[2] == -math.inf


@pytest.mark.parametrize("cut", [0, 3, 4, 10, 30, 75])
def test_a_cut_message_is_refused_never_half_read(cut):
    """Every truncation of a message is a CodecError naming the type."""
    data = codec_for(JointTorque).encode(JointTorque(role="net", name=["elbow", "wrist"],
                                                     torque=[1.0, 2.0]))
    assert len(data) == 76
    with pytest.raises(CodecError, match="JointTorque"):
        codec_for(JointTorque).decode(data[:cut])


def test_lengths_past_the_end_and_bad_strings_are_refused():
    codec = codec_for(JointTorque)
    data = bytearray(codec.encode(JointTorque(role="net", name=["a"], torque=[1.0])))
    big = bytearray(data)
    struct.pack_into("<I", big, 4 + 16, 10**9)        # the role's length (after the header)
    with pytest.raises(CodecError, match="past the end|not terminated"):
        codec.decode(bytes(big))
    unterminated = bytearray(data)
    unterminated[4 + 20 + 3] = ord("x")               # 'net\0' -> 'netx'
    with pytest.raises(CodecError, match="not terminated"):
        codec.decode(bytes(unterminated))
    latin = bytearray(data)
    latin[4 + 20] = 0xff
    with pytest.raises(CodecError, match="UTF-8"):
        codec.decode(bytes(latin))
    with pytest.raises(CodecError, match="little-endian"):
        codec.decode(b"\x00\x00\x00\x00" + bytes(data[4:]))


def test_a_value_the_type_cannot_hold_is_not_encoded():
    msg = JointState()
    msg.header.stamp.sec = 2**31         # int32 overflow
    with pytest.raises(CodecError, match="JointState"):
        codec_for(JointState).encode(msg)


def test_topic_layout_refuses_what_is_not_well_formed_and_counts_what_leaves_it():
    """Malformed bytes are refused and counted; a well-formed message of another joint count
    is delivered (the node's input check refuses it by name) and counted off the layout."""
    codec = codec_for(JointTorque)
    layout = TopicLayout("/master/command", codec)
    two = codec.encode(JointTorque(role="command", name=["a", "b"], torque=[1.0, 2.0]))
    three = codec.encode(JointTorque(role="command", name=["a", "b", "c"], torque=[1.0, 2.0, 3.0]))
    assert layout.decode(two).torque.tolist() == [1.0, 2.0]
    assert layout.decode(three).torque.tolist() == [1.0, 2.0, 3.0]
    assert layout.off_layout == 1 and not layout.refused
    assert layout.decode(two[:20]) is None
    assert layout.refused == {"message": 1} and "ends early" in layout.last_reason
    assert layout.last_reason.startswith("/master/command: ")
    assert layout.decode(two) is not None and layout.off_layout == 1


def test_an_empty_sequence_fits_any_layout_and_the_first_length_fixes_it():
    """SiteMotion is empty until the first master sample arrives (docs/topics.md)."""
    codec = codec_for(SiteMotion)
    layout = TopicLayout("/slave/reference", codec)
    empty = codec.encode(SiteMotion(name=["a", "b"]))
    full = codec.encode(SiteMotion(name=["a", "b"], position=[1.0, 2.0], velocity=[0.0, 0.0],
                                   desired_position=[3.0, 4.0]))
    one = codec.encode(SiteMotion(name=["a", "b"], position=[1.0], velocity=[0.0],
                                  desired_position=[3.0]))
    for data in (empty, full, empty):
        assert layout.decode(data) is not None
    assert layout.off_layout == 0 and layout.shape == [2, 2, 2, 2]
    assert layout.decode(one) is not None and layout.off_layout == 1


def test_the_codec_needs_no_rclpy():
    """The codec is plain Python over the generated classes: importing it and coding a loop
    message in a fresh interpreter loads no rclpy."""
    import subprocess
    import sys
    code = ("import sys; from telerehab_common.wire import codec_for; "
            "from telerehab_msgs.msg import JointTorque; "
            "c = codec_for(JointTorque); c.decode(c.encode(JointTorque(name=['a'], torque=[1.0]))); "
            "print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]


@pytest.mark.parametrize("size", [1, 2, 4, 8])
def test_alignment_counts_from_the_header(size):
    """cdr.aligned (the one alignment rule of the wire codec and the bag's field reader):
    the next offset whose distance from the end of the 4-byte header is a multiple of
    ``size``, never a step back, less than ``size`` forward."""
    from telerehab_common.cdr import HEADER, aligned
    rule = eval(f"lambda o: {aligned(size)}")
    for o in range(HEADER, HEADER + 40):
        got = rule(o)
        assert (got - HEADER) % size == 0 and o <= got < o + size, (o, got)
