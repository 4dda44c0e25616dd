"""The recorder node on real DDS: nothing dropped, a complete bag on SIGINT, a repairable one
after SIGKILL, and offline scores equal to the live evaluator's."""
from __future__ import annotations

import errno
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import rclpy.duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import ChildProcess, NodeProcess, PeerNode, node_env, read_in_other_process
from telerehab_common.checks import set_stamp
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_eval.bag import Bag, BagError, repair
from telerehab_eval.offline import score_bag
from telerehab_msgs.msg import ControllerState, JointTorque, Score

TOPICS = [(JointState, "/master/joint_states"), (JointTorque, "/master/human_torque"),
          (ControllerState, "/master/controller_state"), (JointTorque, "/master/tau_refl")]
NAMES = ["elbow", "wrist"]
EPOCH_NS = 1_000_000_000_000
PERIOD_NS = 1_000_000
BLOCK = 750          # messages per topic between two ack waits: within the writers' 1000-deep
                     # history, so a sample the transport lost can always be resent

class Recorder(ChildProcess):
    """The recorder started with ``python -m`` (its lib/ wrapper exists only after bootstrap)."""

    def __init__(self, domain_id: int, output: Path, topics: list[str], *extra: str):
        args = ["-p", f"output:={output}", "-p", f"topics:=[{','.join(topics)}]", *extra]
        super().__init__([sys.executable, "-m", "telerehab_eval.recorder_node", "--ros-args",
                          *args], node_env(domain_id))

    def kill(self) -> int:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._t.join(timeout=2)
        return self.proc.returncode


def _message(cls, k: int, rng):
    """Sample k of a topic (stamp on the grid, two joints)."""
    if cls is JointState:
        msg = JointState(name=NAMES, position=rng.normal(size=2).tolist(), velocity=[0.0, 0.0],
                         effort=[0.0, 0.0])
    elif cls is ControllerState:
        msg = ControllerState(controller="arii", name=NAMES,
                              position_impedance=(0.3 * np.sin([k * 1e-3, k * 2e-3])).tolist())
    else:
        msg = JointTorque(role="patient", name=NAMES, torque=rng.normal(size=2).tolist())
    set_stamp(msg.header.stamp, EPOCH_NS + k * PERIOD_NS)
    return msg


def _acked(peer: PeerNode, pubs) -> None:
    for p in pubs:
        assert p.wait_for_all_acked(rclpy.duration.Duration(seconds=20)), "publisher not acked"


def _publish(peer, pubs, classes, start, stop, rng, edit=None):
    """Samples [start, stop) on every topic at full speed, an ack wait every BLOCK."""
    for k in range(start, stop):
        for pub, cls in zip(pubs, classes):
            msg = _message(cls, k, rng)
            if edit is not None and not edit(k, pub.topic_name, msg):
                continue
            pub.publish(msg)
        if (k + 1 - start) % BLOCK == 0 or k == start:
            _acked(peer, pubs)
    _acked(peer, pubs)


def test_recorder_records_every_message(domain_id, tmp_path):
    """3000 messages on each of 4 topics at full speed: all in the bag after SIGINT, read back
    by rosbags alone in another process; metadata counts and offered QoS as published."""
    out = tmp_path / "bag"
    rec = Recorder(domain_id, out, [t for _, t in TOPICS])
    peer = PeerNode(domain_id)
    n = 3000
    try:
        pubs = peer.connect(*[(c, t, SAMPLE_QOS) for c, t in TOPICS],
                            what="the recorder's subscriptions")
        _publish(peer, pubs, [c for c, _ in TOPICS], 0, n, np.random.default_rng(1))
        assert rec.stop() == 0, rec.output
    finally:
        peer.close()
        rec.stop()
    got = read_in_other_process(out)
    want = {t: n for _, t in TOPICS}
    assert got["counts"] == want, rec.output
    assert got["meta"] == want and got["distinct_stamps"] == want
    assert got["types"]["/master/controller_state"] == "telerehab_msgs/msg/ControllerState"
    qos = got["qos"]["/master/joint_states"][0]
    assert (qos["reliability"], qos["durability"], qos["history"], qos["depth"]) == (
        "reliable", "transient_local", "keep_last", 1000)
    assert f"recorded {4 * n} messages on 4 topics" in rec.output
    assert "Traceback" not in rec.output


def test_recorder_killed_mid_way_is_repairable(domain_id, tmp_path):
    """SIGKILL once a chunk is on disk: no metadata.yaml; repair rebuilds a bag whose every
    message decodes and whose metadata counts equal the file's (0 < count <= published).
    Before the kill the bag is one being written, after it one to repair."""
    out = tmp_path / "bag"
    rec = Recorder(domain_id, out, [t for _, t in TOPICS])
    peer = PeerNode(domain_id)
    rng = np.random.default_rng(2)
    mcap = out / "bag.mcap"
    published = 0
    try:
        pubs = peer.connect(*[(c, t, SAMPLE_QOS) for c, t in TOPICS],
                            what="the recorder's subscriptions")
        classes = [c for c, _ in TOPICS]
        # publish until the first 1 MiB chunk has been written to the file, then kill
        while not (mcap.exists() and mcap.stat().st_size > 2**20):
            assert published < 40 * BLOCK, "no chunk was ever written"
            _publish(peer, pubs, classes, published, published + BLOCK, rng)
            published += BLOCK
        # issue #33 item 15: while the recorder lives, its bag is being written, not broken
        with pytest.raises(BagError, match=r"process \d+ is still writing this bag") as err:
            Bag(out).open()
        assert "repair" not in str(err.value)
        assert rec.kill() == -signal.SIGKILL
    finally:
        peer.close()
        rec.stop()
    assert not (out / "metadata.yaml").exists()
    try:
        Bag(out).open()
        raise AssertionError("an unclosed bag must not open")
    except BagError as exc:
        assert "repair" in str(exc)
    result = repair(out)
    got = read_in_other_process(out)
    assert got["counts"] == got["meta"] == result.counts
    assert set(got["counts"]) == {t for _, t in TOPICS}
    assert all(0 < c <= published for c in got["counts"].values())
    assert got["distinct_stamps"] == got["counts"]


def test_offline_score_equals_the_live_evaluator(domain_id, tmp_path):
    """Evaluator and recorder on the same samples (some unusable): score_bag of the bag equals
    the evaluator's final score to the last bit."""
    n = 1200
    params = {"joint_names": NAMES, "period": 0.001, "duration": n * 1e-3, "telepresence": True,
              "bilateral_start": [0.3, 0.5]}
    ev = NodeProcess("telerehab_eval", "evaluator", domain_id, [
        "-p", "joint_names:=[elbow,wrist]", "-p", "period:=0.001", "-p", f"duration:={n * 1e-3}",
        "-p", "telepresence:=true", "-p", "bilateral_start:=[0.3,0.5]", "-p", "scenario:=synthetic",
        "-p", "controller:=arii", "-p", "strategy:=htr", "-p", "seed:=5"])
    out = tmp_path / "bag"
    rec = Recorder(domain_id, out, [t for _, t in TOPICS] + ["/telerehab/start", "/eval/score"])
    peer = PeerNode(domain_id)
    rng = np.random.default_rng(3)
    try:
        scores = peer.collect(Score, "/eval/score", LATCHED_QOS)
        start = peer.node.create_publisher(Header, "/telerehab/start", LATCHED_QOS)
        pubs = [peer.node.create_publisher(c, t, SAMPLE_QOS) for c, t in TOPICS]
        # both the evaluator and the recorder subscribed (the recorder also to /eval/score)
        peer.spin_until(lambda: all(p.get_subscription_count() >= 2 for p in pubs + [start])
                        and len(peer.node.get_subscriptions_info_by_topic("/eval/score")) >= 2,
                        30, "the evaluator's and the recorder's subscriptions")
        msg = Header(frame_id="lockstep")
        set_stamp(msg.stamp, EPOCH_NS)
        start.publish(msg)

        def edit(k, topic, m):
            if k == 100 and topic == "/master/joint_states":
                m.position = [math.nan, 0.0]          # unusable: sample 100 counted, not scored
            if k == 200 and topic == "/master/controller_state":
                return False                          # missing: sample 200 never completes
            if k == 300 and topic == "/master/tau_refl":
                m.torque = [0.0]                      # wrong length: unusable too
            return True

        _publish(peer, pubs, [c for c, _ in TOPICS], 0, n + 10, rng, edit)
        peer.spin_until(lambda: any(s.final for s in scores), 30, "the final score")
        assert rec.stop() == 0, rec.output
    finally:
        peer.close()
        rec.stop()
        ev.stop()
    live = next(s for s in scores if s.final)
    got = score_bag(out, params)

    def num(x):
        return None if not math.isfinite(x) else x

    assert got["joints"] == [{
        "name": j.name, "xi_max_deg": num(j.xi_max_deg), "xi_rmse_deg": num(j.xi_rmse_deg),
        "q_imp_max_deg": num(j.q_imp_max_deg), "q_imp_min_deg": num(j.q_imp_min_deg),
        "tp_max_nm": num(j.tp_max_nm), "tp_rmse_nm": num(j.tp_rmse_nm),
        "region_e_start_s": num(j.region_e_start_s), "region_f_start_s": num(j.region_f_start_s),
        "samples": int(j.samples)} for j in live.joints]
    assert got["joints"][0]["samples"] == n - 2 and got["joints"][0]["tp_max_nm"] is not None
    assert got["unscored_samples"] == live.unscored_samples == 2
    assert got["duration_s"] == live.duration_s
    assert (got["scenario"], got["controller"], got["strategy"], got["mode"], got["seed"]) == (
        "synthetic", "arii", "htr", "lockstep", 5)


def test_existing_output_is_refused(domain_id, tmp_path):
    """An output folder that exists already: one line on stderr and exit code 2."""
    (tmp_path / "bag").mkdir()
    rec = Recorder(domain_id, tmp_path / "bag", ["/master/joint_states"])
    assert rec.proc.wait(timeout=30) == 2
    rec.stop()
    assert "output:" in rec.output and "exists already" in rec.output
    assert "Traceback" not in rec.output
    assert list((tmp_path / "bag").iterdir()) == []


class _FullDisk:
    """A rosbags-Writer stand-in whose writes fail like a full disk."""

    def open(self):
        pass

    def add_connection(self, topic, msgtype, **kwargs):
        return object()

    def write(self, conn, t_ns, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def abort(self):
        pass


def test_write_error_stops_the_recorder_with_code_1(domain_id, tmp_path):
    """A full disk while recording (the node in-process, its sink failing): the node ends with
    NodeExit(1) and one line naming the error."""
    from telerehab_common.ros.executor import make_executor
    from telerehab_common.ros.node_main import NodeExit
    from telerehab_eval.bag import BagSink
    from telerehab_eval.recorder_node import RecorderNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = RecorderNode(context=context, cli_args=[
        "--ros-args", "-p", f"output:={tmp_path / 'bag'}", "-p", "topics:=[/master/human_torque]"])
    node.sink.abort()
    node.sink = BagSink(tmp_path / "full", node.typestore, writer=_FullDisk())
    executor = make_executor(context=context)
    executor.add_node(node)
    peer = PeerNode(domain_id)
    try:
        pub = peer.node.create_publisher(JointTorque, "/master/human_torque", SAMPLE_QOS)
        msg = _message(JointTorque, 0, np.random.default_rng(4))
        deadline = time.monotonic() + 20
        with pytest.raises(NodeExit) as done:
            while time.monotonic() < deadline:
                pub.publish(msg)
                executor.spin_once(timeout_sec=0.05)
        assert done.value.code == 1
        assert "write failed on /master/human_torque: No space left on device (ENOSPC)" in \
            done.value.reason and "\n" not in done.value.reason
    finally:
        peer.close()
        executor.remove_node(node)
        node.destroy_node()                 # closes nothing more: the sink has failed
        executor.shutdown()
        rclpy.try_shutdown(context=context)


# ----------------------------------------------------------------------- subscribed at start-up

def _wait_for_line(proc: ChildProcess, text: str, timeout: float = 30.0) -> None:
    """Until ``text`` is in the process's output (it ends: its output is in the message)."""
    deadline = time.monotonic() + timeout
    while text not in proc.output:
        assert proc.proc.poll() is None, proc.output
        assert time.monotonic() < deadline, f"no '{text}' within {timeout} s: {proc.output}"
        time.sleep(0.02)


def test_graph_table_has_a_type_for_every_topic():
    """Every default topic is subscribed at start-up: its type is in the table, importable
    and in the bag's typestore."""
    from telerehab_eval.bag import make_typestore
    from telerehab_eval.recorder_topics import (DEFAULT_TOPICS, GRAPH_QOS, GRAPH_TYPES,
                                                OFFERED_QOS, message_class)
    assert set(GRAPH_TYPES) == set(GRAPH_QOS) == set(OFFERED_QOS) == set(DEFAULT_TOPICS)
    store = make_typestore()
    for topic, msgtype in GRAPH_TYPES.items():
        assert message_class(msgtype) is not None, topic
        assert msgtype in store.fielddefs, topic


def test_publisher_started_after_the_recorder_is_recorded(domain_id, tmp_path):
    """The recorder starts alone, then a node publishes joint states and goes away: every
    message is in the bag. Discovery is made slow (10 s) so only the subscription the
    recorder made at start-up can have taken them."""
    out = tmp_path / "bag"
    rec = Recorder(domain_id, out, ["/master/joint_states"], "-p", "discover_period:=10.0")
    peer = None
    n = 25
    rng = np.random.default_rng(5)
    try:
        _wait_for_line(rec, "recording 1 topics")
        peer = PeerNode(domain_id)            # starts after the recorder
        pub, = peer.connect((JointState, "/master/joint_states", SAMPLE_QOS), timeout=5.0,
                            what="the recorder's start-up subscription")
        sent = [_message(JointState, k, rng) for k in range(n)]
        for msg in sent:
            pub.publish(msg)
        _acked(peer, [pub])
        peer.close()                          # the publisher is gone before the recorder stops
        peer = None
        assert rec.stop() == 0, rec.output
    finally:
        if peer is not None:
            peer.close()
        rec.stop()
    got = read_in_other_process(out)
    assert got["counts"] == got["meta"] == {"/master/joint_states": n}, rec.output
    assert got["distinct_stamps"] == {"/master/joint_states": n}
    assert got["types"] == {"/master/joint_states": "sensor_msgs/msg/JointState"}
    with Bag(out) as bag:
        positions = [list(m.position) for _, _, m in bag.messages(["/master/joint_states"])]
    assert positions == [list(m.position) for m in sent]
    assert f"recorded {n} messages on 1 topics" in rec.output
    assert "Traceback" not in rec.output


def test_topic_without_publisher_is_in_the_bag_with_0_messages(domain_id, tmp_path):
    """Topics of the graph's table nobody publishes: in metadata.yaml with their type, the
    offered QoS of the graph's publishers and 0 messages; the bag reads (rosbags alone)."""
    out = tmp_path / "bag"
    topics = ["/master/joint_states", "/clock", "/diagnostics", "/eval/score"]
    rec = Recorder(domain_id, out, topics)
    try:
        _wait_for_line(rec, f"recording {len(topics)} topics")
        assert rec.stop() == 0, rec.output
    finally:
        rec.stop()
    got = read_in_other_process(out)
    assert got["counts"] == {}
    assert got["meta"] == {t: 0 for t in topics}
    assert got["types"] == {"/master/joint_states": "sensor_msgs/msg/JointState",
                            "/clock": "rosgraph_msgs/msg/Clock",
                            "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                            "/eval/score": "telerehab_msgs/msg/Score"}
    expect = {"/master/joint_states": ("reliable", "transient_local", "keep_last", 1000),
              "/clock": ("reliable", "volatile", "keep_last", 1),      # the plant's CLOCK_QOS
              "/diagnostics": ("reliable", "volatile", "keep_last", 10),
              "/eval/score": ("reliable", "transient_local", "keep_last", 1)}
    for topic, want in expect.items():
        qos, = got["qos"][topic]
        assert (qos["reliability"], qos["durability"], qos["history"], qos["depth"]) == want, topic
    with Bag(out) as bag:
        assert {t: s.count for t, s in bag.topics.items()} == {t: 0 for t in topics}
    assert "recorded 0 messages on 4 topics" in rec.output
    assert "nothing received on " + ", ".join(topics) in rec.output
    assert "Traceback" not in rec.output


def test_other_type_on_a_table_topic_is_logged_and_not_recorded(domain_id, tmp_path):
    """A publisher of another type on a topic of the table: one warning; the bag keeps the
    table's type (with 0 messages here)."""
    out = tmp_path / "bag"
    rec = Recorder(domain_id, out, ["/master/joint_states"], "-p", "discover_period:=0.05")
    peer = PeerNode(domain_id)
    try:
        _wait_for_line(rec, "recording 1 topics")
        pub = peer.node.create_publisher(Header, "/master/joint_states", SAMPLE_QOS)
        pub.publish(Header(frame_id="not a joint state"))
        _wait_for_line(rec, "not recording /master/joint_states as std_msgs/msg/Header")
        assert rec.stop() == 0, rec.output
    finally:
        peer.close()
        rec.stop()
    got = read_in_other_process(out)
    assert got["meta"] == {"/master/joint_states": 0}
    assert got["types"] == {"/master/joint_states": "sensor_msgs/msg/JointState"}
    assert rec.output.count("not recording /master/joint_states") == 1
    assert "Traceback" not in rec.output
