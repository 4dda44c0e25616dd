"""The live view on real DDS, read by a Foxglove WebSocket client: the advertised channels,
the samples a test node publishes arriving decoded as published, a taken port, a clean stop."""
from __future__ import annotations

import json
import re
import struct
import time

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from websockets.sync.client import connect

from harness import ChildProcess, PeerNode, executable, node_env
from telerehab_common.checks import set_stamp
from telerehab_common.ros.qos import SAMPLE_QOS

# the SDK's server speaks protocol v1 as "foxglove.sdk.v1"; the app offers both names
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01                      # binary opcode: subscription id u32, log time u64, payload
TOPIC = "/master/joint_states"
SERVING = re.compile(r"serving (\d+) topics to Foxglove on ws://127\.0\.0\.1:(\d+)")


class View(ChildProcess):
    """The view node in its own process; ``wait_serving`` gives its port."""

    def __init__(self, domain_id: int, port: int = 0):
        super().__init__([executable("telerehab_eval", "view"), "--ros-args",
                          "-p", f"port:={port}"], node_env(domain_id))

    def wait_serving(self, timeout: float = 30.0) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            found = SERVING.search(self.output)
            if found:
                return int(found.group(2))
            time.sleep(0.02)   # polls the output the pump thread collects
        raise AssertionError(f"view not serving after {timeout} s:\n{self.output}")


def _sample(k: int) -> JointState:
    msg = JointState(name=["elbow", "wrist"], position=[0.25 * k - 1.0, -0.5 * k],
                     velocity=[0.0, 0.0], effort=[0.0, 0.0])
    set_stamp(msg.header.stamp, 1_000_000_000 + k * 1_000_000)
    return msg


def _advertised(ws, topic: str, timeout: float = 10.0) -> dict:
    """The channel of ``topic`` among the server's first text messages."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
        if isinstance(frame, str):
            msg = json.loads(frame)
            for channel in msg.get("channels", []) if msg["op"] == "advertise" else []:
                if channel["topic"] == topic:
                    return channel
    raise AssertionError(f"{topic} not advertised in {timeout} s")


def _data(ws, sub_id: int, timeout: float):
    """The next message data frame of subscription ``sub_id`` as (log time, JointState), or
    None after ``timeout``."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            frame = ws.recv(timeout=left)
        except TimeoutError:
            return None
        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
            sid, t_ns = struct.unpack_from("<IQ", frame, 1)
            assert sid == sub_id
            return t_ns, deserialize_message(frame[13:], JointState)
    return None


def test_view_serves_published_samples_decoded(domain_id):
    """A client subscribes to /master/joint_states (ros2msg schema, CDR) and receives the
    samples a test node publishes, bytes as published, stamped with their receive time;
    SIGINT stops the view with exit code 0."""
    view = View(domain_id)
    peer = PeerNode(domain_id)
    try:
        port = view.wait_serving()
        (pub,) = peer.connect((JointState, TOPIC, SAMPLE_QOS), what="the view's subscription")
        with connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10) as ws:
            channel = _advertised(ws, TOPIC)
            assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (
                "cdr", "ros2msg", "sensor_msgs/msg/JointState")
            assert channel["schema"].startswith("std_msgs/Header header\n")
            assert "MSG: builtin_interfaces/Time" in channel["schema"]
            ws.send(json.dumps({"op": "subscribe",
                                "subscriptions": [{"id": 7, "channelId": channel["id"]}]}))
            # the subscription is live once a probe comes through (no reply op for it)
            deadline = time.monotonic() + 30
            while _data(ws, 7, 0.2) is None:
                assert time.monotonic() < deadline, "no probe sample served in 30 s"
                pub.publish(_sample(-1))
            before = time.time_ns()
            for k in range(5):
                pub.publish(_sample(k))
            got = {}
            while len(got) < 5:
                item = _data(ws, 7, 20.0)
                assert item is not None, f"samples served: {sorted(got)}"
                t_ns, msg = item
                k = msg.header.stamp.nanosec // 1_000_000
                if msg.header.stamp.sec == 1 and 0 <= k < 5:
                    got[k] = (t_ns, msg)
        for k, (t_ns, msg) in got.items():
            assert list(msg.position) == list(_sample(k).position)
            assert list(msg.name) == ["elbow", "wrist"]
            assert before - 1_000_000_000 <= t_ns <= time.time_ns()
        assert view.stop() == 0, view.output
    finally:
        peer.close()
        view.stop()
    assert "Traceback" not in view.output


def test_view_on_a_taken_port_is_one_line(domain_id):
    """A second view on the first one's port ends with exit code 2 (refused before it
    serves, README exit codes; issue #33 item 10: it was 1) and one error line."""
    first = View(domain_id)
    try:
        port = first.wait_serving()
        second = View(domain_id, port)
        code = second.proc.wait(timeout=60)
        second.stop()
    finally:
        first.stop()
    errors = [line for line in second.lines if "error" in line.lower()]
    assert code == 2, second.output
    assert len(errors) == 1, second.output
    assert errors[0].startswith(f"error: view: cannot serve on 127.0.0.1:{port}: ")
    assert "Address already in use" in errors[0] and errors[0].endswith("(--port)")
    assert "Traceback" not in second.output
