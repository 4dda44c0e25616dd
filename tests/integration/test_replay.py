"""telerehab replay on real DDS: a recorded run comes back message for message, with its
QoS and /clock, fast enough, and the evaluator scores it as it scored the live run."""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import NodeProcess, PeerNode, telerehab
from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.qos import CLOCK_QOS, LATCHED_QOS, SAMPLE_QOS
from telerehab_eval.bag import Bag, BagError, BagSink, TopicSummary, make_qos
from telerehab_eval.replay import CLOCK_PERIOD_NS, _select, qos_profile
from telerehab_msgs.msg import JointTorque, Score

KEYS = ("name", "xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "q_imp_min_deg", "samples")
SAMPLES = 1000       # of the recorded run: 1 s. Its readers' caches (the evaluator's: keep-last
                     # 1000) hold a whole topic, so a reader slower than --rate 0 loses nothing
LOCAL = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
CLOCK_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)


def _deep(qos: QoSProfile, depth: int = 10000) -> QoSProfile:
    """``qos`` with a reader cache deep enough for a whole replay (depth is not matched)."""
    return QoSProfile(history=qos.history, depth=depth, reliability=qos.reliability,
                      durability=qos.durability)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A recorded 1 s lockstep run: its folder (bag/, metrics.json, params.yaml)."""
    out = tmp_path_factory.mktemp("replay") / "run"
    domain = 101 + (os.getpid() + 65) % 130
    res = telerehab("run", "qube-single", "--duration", str(SAMPLES / 1000), "--out", str(out),
                    "--quiet", "--no-progress", "--no-plot", "--domain-id", str(domain),
                    env_extra=LOCAL)
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def _recorded(run: Path, topic: str) -> list[bytes]:
    with Bag(run / "bag") as bag:
        return [bytes(data) for _, _, _, data in bag.raw_messages([topic])]


def _replay(bag, domain_id: int, *args: str):
    res = telerehab("replay", str(bag), "--domain-id", str(domain_id), "--no-progress", *args,
                    timeout=120, env_extra=LOCAL)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


def _drain(peer: PeerNode, *lists: list) -> None:
    """Run the callbacks of what the peer has received already (until the lists stop
    growing)."""
    while True:
        before = sum(map(len, lists))
        for _ in range(100):
            peer.executor.spin_once(timeout_sec=0)
        if sum(map(len, lists)) == before:
            return


def _clock_ns(raw: list) -> list[int]:
    return [stamp_ns(m.clock) for m in raw]


# ----------------------------------------------------------------------- no DDS

def test_qos_is_the_first_recorded_profile_or_the_graphs():
    first = make_qos("keep_last", 7, "best_effort", "volatile")
    other = make_qos("keep_last", 1000, "reliable", "transient_local")
    qos, note = qos_profile("/master/joint_states", (first, other))
    assert (qos.history, qos.depth, qos.reliability, qos.durability) == (
        HistoryPolicy.KEEP_LAST, 7, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert "first of 2" in note
    qos, _ = qos_profile("/master/joint_states", ())
    assert qos == SAMPLE_QOS
    unknown = make_qos("unknown", 0, "unknown", "unknown")
    qos, _ = qos_profile("/eval/score", (unknown,))
    assert qos == LATCHED_QOS


def test_unknown_types_skipped_unless_asked_for():
    topics = {"/a": TopicSummary("/a", "std_msgs/msg/Header", 1, ()),
              "/b": TopicSummary("/b", "nosuch_msgs/msg/Thing", 1, ()),
              "/clock": TopicSummary("/clock", "rosgraph_msgs/msg/Clock", 1, ())}
    classes, warnings, clock = _select(topics, None, True)
    assert set(classes) == {"/a", "/clock"} and clock == "recorded"
    assert len(warnings) == 1 and "nosuch_msgs/msg/Thing" in warnings[0]
    with pytest.raises(BagError, match="/b .*nosuch_msgs/msg/Thing"):
        _select(topics, ["/b"], True)
    classes, _, clock = _select(topics, ["/a"], True)        # /clock goes along
    assert set(classes) == {"/a", "/clock"}
    classes, _, clock = _select(topics, ["/a"], False)
    assert set(classes) == {"/a"} and clock == "off"



def test_a_clock_topic_without_messages_is_no_recorded_clock():
    """Issue #33 item 18: a realtime run's bag lists /clock with no message; its replay said
    `/clock recorded` beside `/clock 0`. It is synthesised, as for a bag without /clock."""
    topics = {"/a": TopicSummary("/a", "std_msgs/msg/Header", 5, ()),
              "/clock": TopicSummary("/clock", "rosgraph_msgs/msg/Clock", 0, ())}
    classes, _, clock = _select(topics, None, True)
    assert set(classes) == {"/a"} and clock == "synthesised"


def test_a_replay_short_of_its_rate_says_so():
    """Issue #33 item 18: --rate 5 reached 2.44x, --rate 100 34.86x, without a word."""
    from telerehab_eval.replay import ReplayStats
    stats = ReplayStats(counts={"/a": 1000}, wall_s=2.0, span_s=4.88)
    assert stats.short_of(5.0) == ("replay reached 2.44x recorded speed, not the 5x asked "
                                   "(--rate): publishing 1000 messages took 2.00 s")
    assert stats.short_of(2.5) is None and stats.short_of(0.0) is None


# ----------------------------------------------------------------------- CLI, bad input

def test_bad_inputs_are_one_line_and_exit_2(run, tmp_path):
    """Missing path, not a bag, unknown topic (the line lists the bag's), bad rate."""
    not_bag = tmp_path / "notes.txt"
    not_bag.write_text("x")
    cases = [([str(tmp_path / "missing")], "no such bag"),
             ([str(not_bag)], "not a rosbag2 bag"),
             ([str(tmp_path)], "not a rosbag2 bag"),
             ([str(run / "bag"), "--topics", "/nope"], "/nope: not in the bag (its topics: "
                                                       "/clock, /diagnostics,"),
             ([str(run / "bag"), "--rate", "-1"], "must be a number >= 0")]
    for args, text in cases:
        res = telerehab("replay", *args, "--no-progress", timeout=60)
        assert res.returncode == 2, (args, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and text in lines[0], (args, res.stderr)
        assert res.stdout == ""


# ----------------------------------------------------------------------- DDS

def test_rate0_replays_the_chosen_topics_unchanged_in_order(run, domain_id):
    """--rate 0 --topics /master/joint_states --no-clock: every joint state reaches a
    reader that subscribed before the replay, byte for byte, in order, with the
    recorded QoS; the other topics stay silent."""
    recorded = _recorded(run, "/master/joint_states")
    with Bag(run / "bag") as bag:
        qos, _ = qos_profile("/master/joint_states", bag.topics["/master/joint_states"].offered_qos)
    assert len(recorded) == SAMPLES and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    peer = PeerNode(domain_id)
    try:
        got: list[bytes] = []
        peer.node.create_subscription(JointState, "/master/joint_states", got.append, _deep(qos),
                                      raw=True)
        commands = peer.collect(JointTorque, "/master/command", _deep(SAMPLE_QOS))
        clock = peer.collect(Clock, "/clock", CLOCK_SUB)
        res = _replay(run / "bag", domain_id, "--rate", "0", "--no-clock",
                      "--topics", "/master/joint_states")
        peer.spin_until(lambda: len(got) >= len(recorded), 30, "the replayed joint states")
        _drain(peer, commands, clock)
    finally:
        peer.close()
    assert got == recorded and commands == [] and clock == []
    stamps = [stamp_ns(deserialize_message(g, JointState).header.stamp) for g in got]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    summary = res.stdout.strip().splitlines()[-1]
    assert summary.endswith(f"/clock off): /master/joint_states {SAMPLES}"), summary


def test_recorded_clock_goes_along(run, domain_id):
    """The recorded /clock (simulated time) is replayed with any --topics: monotone,
    over the recorded span; --rate 20 is not faster than 20 times the recording."""
    recorded = _clock_ns(deserialize_message(c, Clock) for c in _recorded(run, "/clock"))
    peer = PeerNode(domain_id)
    try:
        clock = peer.collect(Clock, "/clock", CLOCK_SUB)
        start = peer.collect(Header, "/telerehab/start", LATCHED_QOS)
        res = _replay(run / "bag", domain_id, "--rate", "20", "--topics", "/telerehab/start")
        n = len(recorded)
        peer.spin_until(lambda: clock and stamp_ns(clock[-1].clock) >= recorded[-1 - n // 10],
                        10, "the last ticks of /clock")
        peer.spin_until(lambda: start, 10, "the start signal")
        _drain(peer, clock)
    finally:
        peer.close()
    ticks = _clock_ns(clock)
    assert ticks == sorted(ticks) and set(ticks) <= set(recorded)
    # best effort, as recorded: a tick may be lost, but not many
    assert len(ticks) >= 0.9 * n and ticks[0] <= recorded[n // 10]
    summary = res.stdout.strip().splitlines()[-1]
    speed = float(re.search(r", ([0-9.]+)x recorded speed", summary).group(1))
    assert summary.endswith(f": /clock {n}, /telerehab/start 1") and speed <= 20.5, summary


LOG_START_NS = 1_700_000_000_000_000_000
LOG_END_NS = LOG_START_NS + 2499 * 400_000


def _synthetic_bag(path: Path, n: int = 2500, step_ns: int = 400_000, **split) -> list[bytes]:
    """A bag of n joint states over 1 s of log time, without /clock and without
    recorded QoS (so the graph's: keep-last 1000); returns their CDR. ``split``: BagSink's
    max_duration_ns / max_size."""
    out = []
    with BagSink(path, **split) as sink:
        for k in range(n):
            msg = JointState(name=["joint1"], position=[0.001 * k])
            set_stamp(msg.header.stamp, k * 1_000_000)
            out.append(serialize_message(msg))
            sink.write("/master/joint_states", "sensor_msgs/msg/JointState", out[-1],
                       LOG_START_NS + k * step_ns)
    return out


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("synthetic") / "bag"
    return path, _synthetic_bag(path)


def _replay_synthetic(synthetic, domain_id, *args):
    path, recorded = synthetic
    peer = PeerNode(domain_id)
    try:
        got: list[bytes] = []
        peer.node.create_subscription(JointState, "/master/joint_states", got.append,
                                      _deep(SAMPLE_QOS), raw=True)
        # reliable (the replay's own /clock is): the newest tick always arrives
        clock = peer.collect(Clock, "/clock", _deep(CLOCK_QOS))
        res = _replay(path, domain_id, *args)
        peer.spin_until(lambda: len(got) >= len(recorded), 30, "the replayed joint states")
        if "--no-clock" not in args:
            peer.spin_until(lambda: clock and stamp_ns(clock[-1].clock) == LOG_END_NS, 10,
                            "the last /clock")
    finally:
        peer.close()
    assert got == recorded
    return _clock_ns(clock), res.stdout.strip().splitlines()[-1]


def test_clock_is_synthesised_from_the_log_times(synthetic, domain_id):
    """A bag without /clock: the replay publishes the log time every 10 ms of it, from
    the first message to the last; at --rate 0 the 2500 messages, more than their
    history depth of 1000, all arrive."""
    ticks, summary = _replay_synthetic(synthetic, domain_id, "--rate", "0")
    assert ticks == sorted(ticks) and ticks[-1] == LOG_END_NS
    assert ticks[0] <= LOG_START_NS + 100_000_000 and len(ticks) >= 50
    assert all((t - LOG_START_NS) % CLOCK_PERIOD_NS == 0 for t in ticks[:-1])
    assert "/clock synthesised" in summary and "/master/joint_states 2500" in summary


def test_a_split_bag_replays_as_one(tmp_path, domain_id):
    """Issue #34: a bag split in pieces of 0.1 s of log time replays every message of every
    piece, in order, with one synthesised /clock over the whole."""
    path = tmp_path / "split"
    recorded = _synthetic_bag(path, max_duration_ns=100_000_000)
    assert len(list(path.glob("*.mcap"))) >= 5
    ticks, summary = _replay_synthetic((path, recorded), domain_id, "--rate", "0")
    assert ticks == sorted(ticks) and ticks[-1] == LOG_END_NS
    assert "/master/joint_states 2500" in summary


def test_rate_1_takes_the_recorded_time(synthetic, domain_id):
    """--rate 1 on 1 s of log time takes about 1 s (a loose lower bound: the host is
    noisy); --no-clock publishes no /clock."""
    ticks, summary = _replay_synthetic(synthetic, domain_id, "--rate", "1", "--no-clock")
    wall = float(re.search(r" in ([0-9.]+) s", summary).group(1))
    assert wall >= 0.75, summary
    assert ticks == [] and "/clock off" in summary and "/clock 0" not in summary


def test_evaluator_scores_a_replay_like_the_live_run(run, domain_id):
    """The evaluator (use_sim_time) fed by a --rate 0 replay of the run's inputs
    publishes the final score the live run wrote into metrics.json."""
    live = json.loads((run / "metrics.json").read_text())
    inputs = ["/telerehab/start", "/master/joint_states", "/master/controller_state"]
    with Bag(run / "bag") as bag:
        counts = {t: bag.topics[t].count for t in inputs}
    if counts != {inputs[0]: 1, inputs[1]: SAMPLES, inputs[2]: SAMPLES}:
        # the evaluator's final score needs every sample; a replay cannot add what the
        # recording lost (the recorder's known end-of-run loss under load)
        pytest.skip(f"the recording itself is incomplete: {counts}")
    peer = PeerNode(domain_id)
    evaluator = NodeProcess("telerehab_eval", "evaluator", domain_id,
                            ["-r", "__node:=evaluator", "--params-file", str(run / "params.yaml"),
                             "-p", "use_sim_time:=true"])
    try:
        scores = peer.collect(Score, "/eval/score", LATCHED_QOS)
        peer.spin_until(lambda: all(peer.node.count_subscribers(t) for t in inputs), 30,
                        "the evaluator's subscriptions")
        res = _replay(run / "bag", domain_id, "--rate", "0", "--topics", *inputs)
        try:
            peer.spin_until(lambda: any(s.final for s in scores), 30, "the final score")
        except AssertionError as exc:
            raise AssertionError(f"{exc}\nreplay: {res.stdout}{res.stderr}\nevaluator: "
                                 f"{evaluator.output[-2000:]}") from None
    finally:
        evaluator.stop()
        peer.close()
    final = next(s for s in scores if s.final)
    got = [{k: getattr(j, k) for k in KEYS} for j in final.joints]
    assert got == [{k: j[k] for k in KEYS} for j in live["joints"]], evaluator.output
    assert math.isclose(final.duration_s, live["duration_s"])
