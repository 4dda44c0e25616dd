"""The channel node as its own process; the test plays the master and slave sites.

Lockstep tests play the loop as the real graph does: input j is sent only after output j
of both streams came back, so they also show that the channel cannot stall the loop.
Expected outputs follow from the definitions (output k carries the newest sample stamped s
with s + T <= t_k), computed here, never recorded from a run.
"""
from __future__ import annotations

import math
import statistics
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import NodeProcess, PeerNode
from telerehab_common.checks import set_stamp, stamp_ns
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS, STATUS_QOS
from telerehab_msgs.msg import ChannelStats, ControllerState, JointTorque, SiteMotion

MS = 1_000_000
NAMES = ["elbow", "wrist"]


def _channel(domain_id, *params):
    args = ["-r", "__node:=channel"]
    for p in params:
        args += ["-p", p]
    return NodeProcess("telerehab_channel", "channel", domain_id, args)


def q_m(j):
    return [0.001 * j, -0.002 * j]


def qd_m(j):
    return [0.01 * j, 0.5]


def q_d(j):
    return [0.5 + 0.001 * j, 0.25]


def tau(j):
    return [1.0 + 0.1 * j, -1.0 - 0.05 * j]


class Sites:
    """The test's side of the channel: master and slave inputs, the channel's outputs."""

    def __init__(self, t: PeerNode, mode="lockstep"):
        n = t.node
        self.t = t
        self.refs, self.refl, self.stats, self.diag = [], [], [], []
        self.recv_ref, self.recv_refl = [], []
        n.create_subscription(SiteMotion, "/slave/reference", self._on_ref, SAMPLE_QOS)
        n.create_subscription(JointTorque, "/master/tau_refl", self._on_refl, SAMPLE_QOS)
        n.create_subscription(ChannelStats, "/channel/stats", self.stats.append, STATUS_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, STATUS_QOS)
        self.start = n.create_publisher(Header, "/telerehab/start", LATCHED_QOS)
        self.js = n.create_publisher(JointState, "/master/joint_states", SAMPLE_QOS)
        self.cs = n.create_publisher(ControllerState, "/master/controller_state", SAMPLE_QOS)
        self.tau = n.create_publisher(JointTorque, "/slave/human_torque", SAMPLE_QOS)
        t.spin_until(lambda: all(p.get_subscription_count() for p in (self.start, self.js, self.cs,
                                                                          self.tau))
                     and n.count_publishers("/slave/reference")
                     and n.count_publishers("/master/tau_refl")
                     and n.count_publishers("/channel/stats"), 30, "the channel's endpoints")

    def _on_ref(self, msg):
        self.recv_ref.append(time.time_ns())
        self.refs.append(msg)

    def _on_refl(self, msg):
        self.recv_refl.append(time.time_ns())
        self.refl.append(msg)

    def begin(self, epoch_ns=0):
        h = Header()
        set_stamp(h.stamp, epoch_ns)
        self.start.publish(h)

    def send(self, stamp, j, bad_state=False, bad_torque=False):
        h = Header()
        set_stamp(h.stamp, stamp)
        pos = [math.nan, 0.0] if bad_state else q_m(j)
        self.js.publish(JointState(header=h, name=NAMES, position=pos, velocity=qd_m(j),
                                   effort=[0.0, 0.0]))
        self.cs.publish(ControllerState(header=h, name=NAMES, position_desired=q_d(j)))
        self.tau.publish(JointTorque(header=h, role="therapist", name=NAMES,
                                     torque=[math.inf, 0.0] if bad_torque else tau(j)))

    def final(self):
        return {s.stream: s for s in self.stats if s.header.frame_id == "final"}

    def loop(self, n_inputs, bad_state=(), bad_torque=(), before=None):
        """Input j only after output j of both streams is in (the loop of the real graph)."""
        for j in range(n_inputs):
            self.t.spin_until(lambda: len(self.refs) > j and len(self.refl) > j, 10,
                              f"output {j} of both streams")
            if before:
                before(j)
            self.send(j * MS, j, bad_state=j in bad_state, bad_torque=j in bad_torque)


def check_reference(refs, expected):
    """/slave/reference output k carries master sample expected[k] (None: nothing yet)."""
    assert [stamp_ns(m.header.stamp) for m in refs] == [k * MS for k in range(len(expected))]
    for k, (m, i) in enumerate(zip(refs, expected)):
        assert list(m.name) == NAMES
        if i is None:
            assert stamp_ns(m.sent) == 0 and not m.position and not m.velocity \
                and not m.desired_position, k
        else:
            assert stamp_ns(m.sent) == i * MS, k
            assert (list(m.position), list(m.velocity), list(m.desired_position)) == \
                (q_m(i), qd_m(i), q_d(i)), k


def test_lockstep_loop_delivers_exact_delays(domain_id):
    """m2s 0.1 s, s2m 0.05 s at 1 ms: output k carries input k-100 / k-50; bad inputs are
    dropped (the receiver holds the previous sample) without stalling the loop."""
    n_steps = 400
    ch = _channel(domain_id, "duration:=0.4", "m2s.mean:=0.1", "s2m.mean:=0.05",
                  "stats_period:=0.1")
    t = PeerNode(domain_id)
    try:
        sites = Sites(t)
        sites.begin(0)
        sites.loop(n_steps - 1, bad_state={30}, bad_torque={10})
        t.spin_until(lambda: len(sites.refs) >= n_steps and len(sites.refl) >= n_steps
                     and len(sites.final()) == 2, 10, "the last outputs and the final stats")
        # exactly one output per receiver sample, stamped t_k, in order
        held = {30: 29}
        check_reference(sites.refs, [None if k < 100 else held.get(k - 100, k - 100)
                                     for k in range(n_steps)])
        assert [stamp_ns(m.header.stamp) for m in sites.refl] == [k * MS for k in range(n_steps)]
        for k, m in enumerate(sites.refl):
            i = k - 50
            assert m.role == "reflected" and list(m.name) == NAMES
            assert list(m.torque) == ([0.0, 0.0] if i < 0 else tau(9 if i == 10 else i)), k
        final = sites.final()
        m2s, s2m = final["master_to_slave"], final["slave_to_master"]
        # inputs 0..398, one refused per stream; delivered: stamps <= t_299 / t_349
        assert (m2s.received, m2s.delivered, m2s.dropped_loss, m2s.dropped_late, m2s.clipped) \
            == (398, 299, 0, 0, 0)
        assert (s2m.received, s2m.delivered) == (398, 349)
        for s, delay in ((m2s, 0.1), (s2m, 0.05)):
            assert [s.delay_min_s, s.delay_mean_s, s.delay_max_s, s.delay_last_s] == \
                pytest.approx([delay] * 4, abs=1e-12)
        assert stamp_ns(m2s.header.stamp) == 399 * MS
        # periodic statistics every 0.1 s of simulated time
        periodic = [s for s in sites.stats if s.header.frame_id != "final"]
        at = {(s.stream, stamp_ns(s.header.stamp)): s for s in periodic}
        assert sorted(at) == sorted((st, k * 100 * MS) for st in final for k in (1, 2, 3))
        first = at[("master_to_slave", 100 * MS)]
        assert (first.received, first.delivered) == (99, 1)        # inputs 0..99 but 30
        first = at[("slave_to_master", 100 * MS)]
        assert (first.received, first.delivered) == (99, 50)       # stamps 0..50 but 10
        assert ch.proc.poll() is None
    finally:
        t.close()
        ch.stop()
    assert "rejected" in ch.output and "non-finite value" in ch.output
    assert "Traceback" not in ch.output


def test_realtime_release_within_a_millisecond(domain_id):
    """Realtime, 0.02 s each way: measured on the receiving side, receive time - stamp is
    never below 0.02 s and its median is within a few ms of it (2 ms samples, to keep the
    load of this test and the node below what a noisy 2-core machine sustains)."""
    n_inputs, period = 300, 2 * MS
    ch = _channel(domain_id, "mode:=realtime", "period:=0.002", "duration:=0.7",
                  "m2s.mean:=0.02", "s2m.mean:=0.02")
    t = PeerNode(domain_id)
    try:
        sites = Sites(t)
        epoch = time.time_ns() + 100 * MS
        sites.begin(epoch)
        sent = {"k": 0}
        source_late = []    # this process's own wake-up lateness: the machine's floor now

        def source():       # the sites' samples, each sent when its stamp has come
            while sent["k"] < n_inputs and time.time_ns() >= epoch + sent["k"] * period:
                source_late.append((time.time_ns() - epoch - sent["k"] * period) * 1e-9)
                sites.send(epoch + sent["k"] * period, sent["k"])
                sent["k"] += 1

        def final_diagnostics():
            return [st for a in sites.diag for st in a.status if st.name == "channel"
                    and any(kv.key == "final" and kv.value == "True" for kv in st.values)]

        t.node.create_timer(0.001, source)
        t.spin_until(lambda: len(sites.final()) == 2 and final_diagnostics(), 30,
                     "the final statistics")
    finally:
        t.close()
        ch.stop()
    d_ref = [(r - stamp_ns(m.sent)) * 1e-9 for r, m in zip(sites.recv_ref, sites.refs)]
    d_refl = [(r - epoch - round((m.torque[0] - 1.0) / 0.1) * period) * 1e-9
              for r, m in zip(sites.recv_refl, sites.refl)]
    for name, d in (("m2s", d_ref), ("s2m", d_refl)):
        q = statistics.quantiles(d, n=100)
        print(f"\n{name}: {len(d)} outputs, receive - stamp min {min(d) * 1e3:.3f} median "
              f"{statistics.median(d) * 1e3:.3f} p90 {q[89] * 1e3:.3f} max {max(d) * 1e3:.3f} ms")
        assert len(d) >= 30             # ~270 on an idle machine; a busy one skips inputs
        assert min(d) >= 0.02 - 1e-6                    # never released early
        # released on time: late by no more than a few wake-ups of this very machine (the
        # test's own timer, measured in this run; no fixed wall-clock bound, which failed on a
        # fresh clone of a slower machine at 27 ms); the release precision itself is a
        # benchmark figure (docs/results.md)
        floor = statistics.median(source_late)
        assert statistics.median(d) - 0.02 <= 0.005 + 4 * floor, (floor, statistics.median(d))
    values = {kv.key: kv.value for kv in final_diagnostics()[-1].values}
    print("channel release error (ms): " + ", ".join(
        f"{k} {float(v):.3f}" for k, v in values.items() if "release_error" in k))
    assert float(values["m2s.release_error_mean_ms"]) < 20.0     # a sanity bound only
    for s in sites.final().values():
        # every input enters the channel (keep-last 64 in realtime: qos.CHANNEL_QOS_REALTIME)
        assert 30 <= s.delivered == s.received <= n_inputs
        assert s.delay_max_s == pytest.approx(0.02, abs=1e-12)
    assert "Traceback" not in ch.output


@pytest.mark.parametrize("content, match", [
    (None, "cannot read"),
    ("0 0.1\n1.0 oops\n", "line 2: not a number"),
])
def test_bad_trace_file_exits_2_with_one_line(domain_id, tmp_path, content, match):
    """A missing or malformed trace file: exit code 2, one line naming the file, no traceback."""
    f = tmp_path / "trace.txt"
    if content is not None:
        f.write_text(content)
    ch = _channel(domain_id, "s2m.kind:=trace", f"s2m.trace_file:={f}")
    try:
        rc = ch.proc.wait(timeout=60)
    finally:
        ch.stop()
    lines = [x for x in ch.lines if x.strip()]
    assert rc == 2
    assert len(lines) == 1, ch.output
    assert lines[0].startswith("error: s2m: trace file")
    assert str(f) in lines[0] and match in lines[0]


def _set(t: PeerNode, client, name, value):
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    future = client.call_async(req)
    t.spin_until(future.done, 10, f"the answer to setting {name}")
    return future.result().results[0]


def test_runtime_reconfiguration(domain_id):
    """m2s.mean set from 0.1 to 0.05 s before input 200: samples in flight keep 0.1 s, the new
    ones get 0.05 s (in stamp order they wait behind the old ones); bad values are refused
    with a reason and change nothing."""
    n_steps = 400
    ch = _channel(domain_id, "duration:=0.4", "m2s.mean:=0.1", "s2m.mean:=0.05")
    t = PeerNode(domain_id)
    try:
        sites = Sites(t)
        client = t.node.create_client(SetParameters, "/channel/set_parameters")
        t.spin_until(client.service_is_ready, 30, "the channel's parameter service")
        answers = {}

        def before(j):
            if j == 200:
                answers["negative"] = _set(t, client, "m2s.mean", -1.0)
                answers["kind"] = _set(t, client, "m2s.kind", "pareto")
                answers["trace"] = _set(t, client, "m2s.kind", "trace")
                answers["policy"] = _set(t, client, "m2s.policy", "drop_late")
                answers["ok"] = _set(t, client, "m2s.mean", 0.05)

        sites.begin(0)
        sites.loop(n_steps - 1, before=before)
        t.spin_until(lambda: len(sites.refs) >= n_steps and len(sites.final()) == 2, 10,
                     "the last outputs")
        assert answers["ok"].successful
        for key in ("negative", "kind", "trace", "policy"):
            assert not answers[key].successful and answers[key].reason, key
        assert "m2s.kind" in answers["kind"].reason
        assert "needs trace_file" in answers["trace"].reason
        # stamp order: release r_i = max(s_i + T_i, r_{i-1}); output k carries max{i: r_i <= t_k}
        release, r = [], 0
        for i in range(n_steps - 1):
            r = max(r, i + (100 if i < 200 else 50))
            release.append(r)
        expected = [max((i for i, ri in enumerate(release) if ri <= k), default=None)
                    for k in range(n_steps)]
        check_reference(sites.refs, expected)
        assert expected[298] == 198 and expected[299] == 249 and expected[399] == 349
        m2s = sites.final()["master_to_slave"]
        assert m2s.delay_max_s == pytest.approx(0.1) and m2s.delay_min_s == pytest.approx(0.05)
        assert m2s.delivered == 350
    finally:
        t.close()
        ch.stop()
    assert "m2s: now constant 50 ms" in ch.output
    assert "Traceback" not in ch.output
