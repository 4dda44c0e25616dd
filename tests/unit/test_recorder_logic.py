"""The recorder's decisions without a graph: QoS of its subscriptions and bag connections
(telerehab_eval.recorder_topics), which topics it subscribes and when, receive times, the
stop's settling (telerehab_eval.recorder_core)."""
from __future__ import annotations

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosHistory, QosReliability

from telerehab_common.ros.qos import CLOCK_QOS, SAMPLE_QOS
from telerehab_common.spec import ParamError
from telerehab_eval.recorder_core import (RECORDER_PARAMS, TopicPlan, checked_params,
                                          receive_time, summary, wait_quiet)
from telerehab_eval.recorder_topics import (DEFAULT_TOPICS, GRAPH_QOS, GRAPH_TYPES, OTHER_QOS,
                                            found_qos, offered_record, start_qos,
                                            subscription_qos)

BE, REL = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
VOL, TL = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
JS = "sensor_msgs/msg/JointState"


def _qos(reliability=REL, durability=TL, depth=10, history=HistoryPolicy.KEEP_LAST):
    return QoSProfile(history=history, depth=depth, reliability=reliability,
                      durability=durability)


# ----------------------------------------------------------------------- QoS

@pytest.mark.parametrize("offered, reliability, durability", [
    ([], REL, TL),
    ([_qos()], REL, TL),
    ([_qos(BE)], BE, TL),
    ([_qos(durability=VOL)], REL, VOL),
    ([_qos(), _qos(BE, VOL)], BE, VOL),              # one relaxed publisher relaxes it all
    ([_qos(BE), _qos(durability=VOL)], BE, VOL),
])
def test_subscription_qos_is_relaxed_to_match_every_publisher(offered, reliability, durability):
    """Best effort / volatile as soon as one publisher offers only that (rosbag2)."""
    q = subscription_qos(_qos(depth=5), offered, 0)
    assert (q.reliability, q.durability) == (reliability, durability)
    assert (q.history, q.depth) == (HistoryPolicy.KEEP_LAST, 5)


@pytest.mark.parametrize("base_depth, depth, expected", [(5, 100, 100), (1000, 10, 1000),
                                                          (7, 0, 7)])
def test_subscription_depth_is_at_least_the_queue_depth(base_depth, depth, expected):
    assert subscription_qos(_qos(depth=base_depth), [], depth).depth == expected


@pytest.mark.filterwarnings("ignore:A zero depth with KEEP_LAST")
@pytest.mark.parametrize("history, depth", [(HistoryPolicy.SYSTEM_DEFAULT, 10),
                                            (HistoryPolicy.UNKNOWN, 10),
                                            (HistoryPolicy.KEEP_LAST, 0)])
def test_offered_record_takes_unknown_history_from_the_fallback(history, depth):
    """Discovery does not report history and depth: the fallback's go into the bag."""
    rec = offered_record(_qos(BE, VOL, depth=depth, history=history),
                         _qos(depth=1000, history=HistoryPolicy.KEEP_LAST))
    assert (rec.history, rec.depth) == (QosHistory.KEEP_LAST, 1000)
    assert (rec.reliability, rec.durability) == (QosReliability.BEST_EFFORT,
                                                 QosDurability.VOLATILE)


def test_offered_record_keeps_a_known_history():
    rec = offered_record(_qos(depth=3), _qos(depth=1000))
    assert (rec.history, rec.depth) == (QosHistory.KEEP_LAST, 3)
    rec = offered_record(_qos(depth=0, history=HistoryPolicy.KEEP_ALL), _qos(depth=1000))
    assert rec.history == QosHistory.KEEP_ALL


def test_start_qos_of_clock_subscribes_best_effort_and_records_the_plants_profile():
    """/clock: the recorder's subscription is best effort, the bag says what the plant
    offers (reliable, depth 1)."""
    sub, records = start_qos("/clock", 10000)
    assert (sub.reliability, sub.depth) == (BE, 10000)
    assert len(records) == 1
    assert (records[0].reliability, records[0].depth) == (QosReliability.RELIABLE,
                                                          CLOCK_QOS.depth)


def test_start_qos_of_a_sample_topic_is_the_graphs():
    sub, (rec,) = start_qos("/master/joint_states", 1)
    assert (sub.reliability, sub.durability, sub.depth) == (REL, TL, SAMPLE_QOS.depth)
    assert (rec.durability, rec.depth) == (QosDurability.TRANSIENT_LOCAL, SAMPLE_QOS.depth)


def test_found_qos_of_another_topic():
    """A topic outside the table: OTHER_QOS, relaxed to its publishers, one record each;
    without publishers, OTHER_QOS's record."""
    sub, records = found_qos("/other", [_qos(BE, VOL, depth=0, history=HistoryPolicy.UNKNOWN),
                                        _qos(depth=4)], 10)
    assert (sub.reliability, sub.durability, sub.depth) == (BE, VOL, OTHER_QOS.depth)
    assert [(r.reliability, r.depth) for r in records] == [
        (QosReliability.BEST_EFFORT, OTHER_QOS.depth), (QosReliability.RELIABLE, 4)]
    sub, (rec,) = found_qos("/other", [], 10)
    assert (sub.reliability, sub.durability) == (REL, TL)
    assert (rec.durability, rec.depth) == (QosDurability.TRANSIENT_LOCAL, OTHER_QOS.depth)


def test_default_topics_are_the_table_and_the_parameter_default():
    assert DEFAULT_TOPICS == list(GRAPH_TYPES) == list(GRAPH_QOS)
    spec = next(s for s in RECORDER_PARAMS if s.name == "topics")
    assert spec.default == DEFAULT_TOPICS


# ----------------------------------------------------------------------- which topics

def _plan(topics, known=lambda t: t != "pkg/msg/Unknown"):
    return TopicPlan(topics, {"/a": JS, "/b": "pkg/msg/Unknown"}, known)


def test_table_topics_are_subscribed_at_start_the_others_wait():
    """Only a table topic with a known type is subscribed before it appears; a listed
    topic twice counts once."""
    plan = _plan(["/a", "/b", "/c", "/a"])
    assert plan.wanted == ["/a", "/b", "/c"]
    assert plan.at_start() == [("/a", JS)]
    assert plan.types == {"/a": JS} and plan.early == {"/a"}
    assert plan.pending()


def test_discovery_subscribes_what_appears_once():
    plan = _plan(["/a", "/c"])
    plan.at_start()
    assert plan.discover({}).subscribe == []
    found = plan.discover({"/c": ["std_msgs/msg/Header"]})
    assert found.subscribe == [("/c", "std_msgs/msg/Header")] and found.warnings == []
    assert plan.discover({"/c": ["std_msgs/msg/Header"]}).subscribe == []
    assert plan.types == {"/a": JS, "/c": "std_msgs/msg/Header"}


def test_unknown_or_ambiguous_types_are_skipped_with_one_warning():
    """A table topic whose type is not importable here is looked for like any other and
    skipped when it appears; so is a topic with several types. Each warns once."""
    plan = _plan(["/b", "/c"])
    assert plan.at_start() == []
    graph = {"/b": ["pkg/msg/Unknown"], "/c": ["x/msg/A", "x/msg/B"]}
    found = plan.discover(graph)
    assert found.subscribe == []
    assert found.warnings == ["not recording /b: type pkg/msg/Unknown is unknown",
                              "not recording /c: published with several types (x/msg/A, "
                              "x/msg/B)"]
    assert plan.skipped == {"/b", "/c"} and not plan.pending()
    assert plan.discover(graph).warnings == []


def test_a_table_topic_offered_with_another_type_warns_once():
    plan = _plan(["/a"])
    plan.at_start()
    assert plan.discover({"/a": [JS]}).warnings == []
    assert plan.pending()                             # still watched
    found = plan.discover({"/a": [JS, "x/msg/Other"]})
    assert found.subscribe == []
    assert found.warnings == [f"not recording /a as x/msg/Other: the graph's type of /a is "
                              f"{JS} (only that is recorded)"]
    assert not plan.pending()
    assert plan.discover({"/a": ["x/msg/Other"]}).warnings == []


def test_silent_topics_are_the_listed_ones_without_messages_not_the_skipped():
    plan = _plan(["/a", "/b", "/c"])
    plan.at_start()
    plan.discover({"/b": ["pkg/msg/Unknown"]})
    assert plan.silent({"/a": 3}) == ["/c"]
    assert plan.silent({"/a": 0, "/c": 1}) == ["/a"]


# ----------------------------------------------------------------------- times, stop

@pytest.mark.parametrize("info, now, expected", [
    ({"received_timestamp": 900, "source_timestamp": 1}, 1000, (900, 100)),
    ({"received_timestamp": 0}, 1000, (1000, 0)),
    ({}, 1000, (1000, 0)),
    (None, 1000, (1000, 0)),
])
def test_receive_time_is_the_middlewares_else_now(info, now, expected):
    assert receive_time(info, now) == expected


def test_checked_params(tmp_path):
    assert checked_params("rec", str(tmp_path / "bag"), ["/a"]) == tmp_path / "bag"
    with pytest.raises(ParamError, match=r"^rec.output: required"):
        checked_params("rec", "", ["/a"])
    with pytest.raises(ParamError, match=r"exists already \(a bag is never overwritten\)"):
        checked_params("rec", str(tmp_path), ["/a"])
    with pytest.raises(ParamError, match=r"^rec.topics: 'b' is not an absolute name$"):
        checked_params("rec", str(tmp_path / "bag"), ["/a", "b"])


class _FakeTime:
    """Each step 0.25 s passes (exact in binary); a message arrives at the times listed."""

    def __init__(self, arrivals):
        self.now, self.count, self.arrivals, self.steps = 0.0, 0, arrivals, 0

    def step(self):
        self.now += 0.25
        self.steps += 1
        self.count += sum(1 for t in self.arrivals if self.now - 0.25 < t <= self.now)


def test_wait_quiet_waits_until_nothing_arrived_for_the_quiet_time():
    t = _FakeTime([0.5, 0.75, 1.5])
    wait_quiet(t.step, lambda: t.count, 0.5, 10.0, clock=lambda: t.now)
    assert t.count == 2                               # 1.5 comes after 0.5 s of quiet
    assert t.now == 1.25                              # last arrival at 0.75, quiet for 0.5


def test_wait_quiet_ends_at_the_timeout():
    t = _FakeTime([k * 0.25 for k in range(1, 100)])  # never quiet
    wait_quiet(t.step, lambda: t.count, 0.5, 2.0, clock=lambda: t.now)
    assert t.now == 2.0


def test_wait_quiet_with_no_quiet_time_does_not_step():
    t = _FakeTime([])
    wait_quiet(t.step, lambda: t.count, 0.0, 1.0, clock=lambda: t.now)
    assert t.steps == 0


def test_summary_line(tmp_path):
    assert summary(5, 2, tmp_path, 0, []) == f"recorded 5 messages on 2 topics into {tmp_path}"
    assert summary(5, 2, tmp_path, 12_400_000, ["/a", "/b"]) == (
        f"recorded 5 messages on 2 topics into {tmp_path} (longest wait before writing 12 ms)"
        "; nothing received on /a, /b")
    assert summary(5, 2, tmp_path, 0, [], files=3) == (
        f"recorded 5 messages on 2 topics into {tmp_path} (3 files)")


def test_the_split_parameters_are_in_the_table_with_their_ranges():
    """recorder.max_bag_duration [s] and recorder.max_bag_size [bytes]: 0 (no split) by
    default, negative values refused as every parameter's out-of-range value is."""
    from telerehab_common.spec import check_value
    from telerehab_eval.recorder_core import RECORDER_PARAMS
    specs = {s.name: s for s in RECORDER_PARAMS}
    duration, size = specs["max_bag_duration"], specs["max_bag_size"]
    assert (duration.default, duration.kind, size.default, size.kind) == (0.0, "float", 0, "int")
    assert check_value(duration, 600, "recorder") == 600.0
    assert check_value(size, 2 * 10**9, "recorder") == 2 * 10**9
    for spec, bad in ((duration, -1.0), (size, -1)):
        with pytest.raises(ParamError, match=rf"recorder.{spec.name}: -1 is outside \[0, "):
            check_value(spec, bad, "recorder")
