"""The record relay's batches (telerehab_eval.relay_core): what goes in comes out, in
order, byte for byte; a batch that does not describe its bytes is refused whole."""
from __future__ import annotations

import pytest

from telerehab_eval.relay_core import BatchError, BatchReader, RelayBuffer, unpack_batch


def _batch_bytes(buf: RelayBuffer, run_id: str = "run-a") -> bytes:
    from telerehab_common.wire import codec_for, maker, stamped_header
    from telerehab_msgs.msg import RecordBatch
    topics, times, sizes, data = buf.take()
    msg = maker(RecordBatch)(header=stamped_header(1, run_id), source="record_relay",
                             topics=topics, receive_times=times, sizes=sizes, data=data)
    return codec_for(RecordBatch).encode(msg)


def test_a_batch_gives_back_every_message_in_order():
    buf = RelayBuffer()
    sent = [("/slave/joint_states", 10 + k, bytes([k]) * (k + 3)) for k in range(5)]
    sent.append(("/slave/command", 99, b""))
    for m in sent:
        buf.add(*m)
    assert len(buf) == 6
    topics, times, sizes, data = buf.take()
    assert list(unpack_batch(topics, times, sizes, data)) == sent
    assert len(buf) == 0 and buf.relayed == 6 and buf.batches == 1


def test_a_batch_whose_fields_disagree_is_refused_before_anything_is_given():
    with pytest.raises(BatchError, match="add up to 5 bytes, the batch holds 4"):
        list(unpack_batch(["/a", "/b"], [1, 2], [2, 3], b"abcd"))
    with pytest.raises(BatchError, match="2 topics, 1 receive times"):
        list(unpack_batch(["/a", "/b"], [1], [2, 2], b"abcd"))


def test_the_recorder_reads_the_codecs_bytes_and_refuses_what_is_not_relayed_to_it():
    """BatchReader: the messages of the allowed topics; a topic relayed to nobody here and a
    cut batch are counted, logged once and named."""
    logged = []
    reader = BatchReader("/telerehab/record/slave", logged.append)
    buf = RelayBuffer()
    buf.add("/slave/joint_states", 5, b"\x00\x01\x00\x00abcd")
    buf.add("/master/command", 6, b"\x00\x01\x00\x00ef")
    data = _batch_bytes(buf)
    got = reader.messages(data, {"/slave/joint_states"})
    assert got == [("/slave/joint_states", 5, b"\x00\x01\x00\x00abcd")]
    assert reader.messages(data[:-3], {"/slave/joint_states"}) == []
    assert reader.messages_in == 1
    assert len(logged) == 2 and "not relayed here (/master/command)" in logged[0]
    report = reader.report()
    assert report.startswith("1 relayed messages of topics not relayed here")
    assert "1 batches refused" in report


def test_the_relay_holds_its_batches_until_a_recorder_is_matched():
    """The run starts when the recorder listens as the master site sees it; a slave site may
    discover it later, and a batch sent before that would be lost: the relay keeps it."""
    import os
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent("""
        import time
        import rclpy
        from rclpy.node import Node
        from telerehab_common.ros.qos import RELAY_QOS
        from telerehab_eval.record_relay_node import RecordRelayNode
        from telerehab_msgs.msg import RecordBatch
        rclpy.init()
        relay = RecordRelayNode()
        relay.buffer.add("/slave/command", 1, b"abcd")
        relay.flush()
        held = len(relay.buffer)
        got = []
        peer = Node("recorder_stand_in")
        peer.create_subscription(RecordBatch, relay.p["relay_topic"], got.append, RELAY_QOS)
        deadline = time.monotonic() + 20
        while relay.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(peer, timeout_sec=0.05)
        relay.flush()
        while not got and time.monotonic() < deadline:
            rclpy.spin_once(peer, timeout_sec=0.05)
        print(held, len(relay.buffer), len(got), list(got[0].topics) if got else None)
        relay.destroy_node(); peer.destroy_node(); rclpy.try_shutdown()
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "ROS_DOMAIN_ID": "96",
                                           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert out.returncode == 0, out.stderr[-800:]
    assert out.stdout.split()[:3] == ["1", "0", "1"] and "/slave/command" in out.stdout
