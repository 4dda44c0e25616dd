"""Channel parameters -> streams (telerehab_channel/config.py) and the stream timing of
telerehab_channel.laws (ChannelStream, LockstepStream, RealtimeStream, StampJoin), no DDS.

Expected deliveries are computed here from the delays the laws drew (recorded by a wrapper)
with the definitions, not with the code under test: arrival a_i = s_i + T_i; stamp_order
releases at r_i = max(a_i, r_{i-1}) and the receiver sample k carries max{i : r_i <= t_k};
drop_late drops i exactly when some j > i has a_j < a_i, and sample k carries
max{i : a_i <= t_k}.
"""
import math

import numpy as np
import pytest

from telerehab_channel.config import (CHANNEL_PARAMS, RECONFIGURABLE, STREAMS, build_stream,
                                      build_streams, stream_rngs)
from telerehab_channel.laws import (MISSING, BernoulliLoss, BoundedDelay, ChannelStream,
                                    ConstantDelay, GilbertElliottLoss, LockstepStream, NoLoss,
                                    NormalDelay, RealtimeStream, StampJoin, TraceDelay,
                                    UniformDelay, make_delay_law, seconds_to_ns)
from telerehab_common.spec import ParamError, resolve
from telerehab_common.timing import SampleGrid

MS = 1_000_000


def values(**over):
    """Resolved CHANNEL_PARAMS; keyword names use '__' for '.' (m2s__mean=0.2)."""
    return resolve(CHANNEL_PARAMS, {k.replace("__", "."): v for k, v in over.items()}, "channel")


# --------------------------------------------------------------------------- config


def test_defaults_give_two_constant_lossless_streams():
    """Both streams default to a constant 0.1 s delay bounded at 2 s, no loss, stamp order."""
    streams = build_streams(values())
    assert set(streams) == {"m2s", "s2m"}
    for prefix, m in streams.items():
        assert m.name == STREAMS[prefix]
        assert isinstance(m.law, BoundedDelay) and isinstance(m.law.law, ConstantDelay)
        assert m.law.law.delay == 0.1 and m.law.maximum == 2.0 and m.law.minimum == 0.0
        assert isinstance(m.loss, NoLoss)
        assert m.policy == "stamp_order"
    assert STREAMS == {"m2s": "master_to_slave", "s2m": "slave_to_master"}


def test_delay_kinds_and_bounds(tmp_path):
    """kind/mean/jitter/maximum/trace_file map onto the laws, per stream."""
    trace = tmp_path / "t.txt"
    trace.write_text("# time delay\n0 0.05\n1.0 0.15\n")
    s = build_streams(values(m2s__kind="uniform", m2s__mean=0.2, m2s__jitter=0.05,
                             m2s__maximum=0.22, s2m__kind="trace", s2m__trace_file=str(trace)))
    u = s["m2s"].law
    assert isinstance(u.law, UniformDelay) and (u.law.mean, u.law.half_width) == (0.2, 0.05)
    assert u.maximum == 0.22
    t = s["s2m"].law.law
    assert isinstance(t, TraceDelay) and t.sample(0.5) == pytest.approx(0.1)
    n = build_streams(values(s2m__kind="normal", s2m__mean=0.1, s2m__jitter=0.01))["s2m"].law.law
    assert isinstance(n, NormalDelay) and (n.mean, n.std) == (0.1, 0.01)


def test_loss_models():
    """loss picks the model; Gilbert-Elliott takes its four probabilities."""
    s = build_streams(values(m2s__loss="bernoulli", m2s__loss_rate=0.2, s2m__loss="gilbert_elliott",
                             s2m__p_good_to_bad=0.05, s2m__p_bad_to_good=0.3, s2m__loss_good=0.01,
                             s2m__loss_bad=0.9))
    assert isinstance(s["m2s"].loss, BernoulliLoss) and s["m2s"].loss.p == 0.2
    ge = s["s2m"].loss
    assert isinstance(ge, GilbertElliottLoss)
    assert (ge.p_gb, ge.p_bg, ge.loss_good, ge.loss_bad) == (0.05, 0.3, 0.01, 0.9)


@pytest.mark.parametrize("over, match", [
    ({"m2s__mean": -0.1}, "m2s.mean"),
    ({"s2m__maximum": 100.0}, "s2m.maximum"),
    ({"m2s__kind": "pareto"}, "m2s.kind"),
    ({"m2s__loss": "sometimes"}, "m2s.loss"),
    ({"s2m__loss_rate": 1.5}, "s2m.loss_rate"),
    ({"m2s__policy": "fifo"}, "m2s.policy"),
    ({"seed": -1}, "seed"),
])
def test_values_out_of_range_are_refused(over, match):
    """The ParamSpec ranges and choices refuse the value, naming the parameter."""
    with pytest.raises(ParamError, match=match.replace(".", r"\.")):
        build_streams(values(**over))


@pytest.mark.parametrize("over, match", [
    ({"m2s__kind": "uniform", "m2s__mean": 0.01, "m2s__jitter": 0.02}, "m2s: uniform half_width"),
    ({"s2m__kind": "trace"}, "s2m: delay law 'trace' needs trace_file"),
    ({"s2m__kind": "trace", "s2m__trace_file": "/no/such/trace.txt"},
     "s2m: trace file '/no/such/trace.txt': cannot read"),
    ({"joint_names": ["elbow"]}, "joint_names: testbed 'exo' has 2"),
    ({"topics__slave_reference": "slave/reference"}, "topics.slave_reference"),
    ({"topics__stats": "/channel//stats"}, "topics.stats"),
])
def test_configuration_errors_are_one_line(over, match):
    """Cross-parameter and file errors are one ParamError line naming the stream or parameter."""
    with pytest.raises(ParamError) as exc:
        build_streams(values(**over))
    assert str(exc.value).startswith(match) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text, where", [
    ("0 0.1\n1 0.2 3\n", "line 2"),
    ("0 0.1\n0.5 abc\n", "line 2"),
    ("0 0.1\n0 0.2\n", "line 2"),
    ("0 -0.1\n", "line 1"),
    ("# nothing\n", "no data rows"),
])
def test_malformed_trace_file(tmp_path, text, where):
    """A malformed trace is a ParamError naming the stream, the file and the line."""
    f = tmp_path / "bad.txt"
    f.write_text(text)
    with pytest.raises(ParamError) as exc:
        build_streams(values(m2s__kind="trace", m2s__trace_file=str(f)))
    msg = str(exc.value)
    assert msg.startswith("m2s: trace file") and str(f) in msg and where in msg and "\n" not in msg


@pytest.mark.parametrize("kind, law_type", [("constant", ConstantDelay), ("uniform", UniformDelay)])
def test_trace_file_ignored_unless_kind_trace(kind, law_type):
    """A trace_file with another kind is not read (a missing file is no error): the stream
    has that kind's law and draws the delays it draws without the trace_file."""
    over = dict(m2s__kind=kind, m2s__mean=0.2, m2s__jitter=0.05)
    m = build_streams(values(m2s__trace_file="/no/such/file", **over))["m2s"]
    plain = build_streams(values(**over))["m2s"]
    assert type(m.law.law) is law_type and m.description.startswith(f"{kind} 200")
    delays = [m.law.sample(0.001 * i) for i in range(200)]
    assert delays == [plain.law.sample(0.001 * i) for i in range(200)]
    if kind == "constant":
        assert set(delays) == {0.2}
    else:   # U[mean - jitter, mean + jitter], not one value
        assert all(0.15 <= d <= 0.25 for d in delays) and len(set(delays)) == len(delays)


def test_parameter_table():
    """Every parameter is described; numbers have ranges; only delay/loss values are live."""
    for spec in CHANNEL_PARAMS:
        assert spec.description, spec.name
        if spec.kind in ("float", "int"):
            assert spec.low is not None and spec.high is not None, spec.name
    for prefix in STREAMS:
        live = {f"{prefix}.{k}" for k in ("kind", "mean", "jitter", "maximum", "trace_file", "loss",
                                          "loss_rate", "p_good_to_bad", "p_bad_to_good",
                                          "loss_good", "loss_bad")}
        assert live <= RECONFIGURABLE
        assert f"{prefix}.policy" not in RECONFIGURABLE
    assert not {"mode", "period", "seed", "topics.slave_reference"} & RECONFIGURABLE
    names = [s.name for s in CHANNEL_PARAMS]
    assert len(names) == len(set(names))


def draws(model, n=200):
    return [model.law.sample(0.0) for _ in range(n)], [model.loss.lost() for _ in range(n)]


def test_seed_gives_each_stream_its_own_generators():
    """Same seed, same draws; the streams and the delay/loss generators are independent."""
    v = values(m2s__kind="uniform", m2s__jitter=0.05, s2m__kind="uniform", s2m__jitter=0.05,
               m2s__loss="bernoulli", m2s__loss_rate=0.5, s2m__loss="bernoulli",
               s2m__loss_rate=0.5)
    a, b = build_streams(v), build_streams(v)
    da, db = draws(a["m2s"]), draws(b["m2s"])
    assert da == db
    assert draws(a["s2m"])[0] != draws(b["m2s"])[0]
    c = build_streams({**v, "seed": 1})
    assert draws(c["m2s"])[0] != da[0]
    # the delay draws do not depend on the loss model
    nl = build_streams({**v, "m2s.loss": "none"})
    assert draws(nl["m2s"])[0] == da[0]


def test_rebuilt_model_continues_the_stream_generator():
    """build_stream with the stream's rngs continues its sequence (a reconfiguration)."""
    v = values(m2s__kind="uniform", m2s__jitter=0.05)
    rngs = stream_rngs(0)["m2s"]
    first = build_stream(v, "m2s", rngs)
    x = [first.law.sample(0.0) for _ in range(5)]
    again = build_stream(v, "m2s", rngs)
    y = [again.law.sample(0.0) for _ in range(5)]
    ref = build_stream(v, "m2s", stream_rngs(0)["m2s"])
    assert [ref.law.sample(0.0) for _ in range(10)] == x + y


# --------------------------------------------------------------------------- lockstep streams


class Recorder:
    """A delay law that records what the wrapped law draws."""

    def __init__(self, law):
        self.law = law
        self.drawn = []

    @property
    def clipped(self):
        return getattr(self.law, "clipped", 0)

    def sample(self, t_s):
        d = self.law.sample(t_s)
        self.drawn.append(d)
        return d


class LoseThese:
    def __init__(self, lost):
        self.lost_set = set(lost)
        self.i = -1

    def lost(self):
        self.i += 1
        return self.i in self.lost_set


GRID = SampleGrid.of(0, 0.001)


def run_lockstep(law, n_inputs, n_steps, policy="stamp_order", loss=None, grid=GRID,
                 switch=None):
    """Play the loop: output j must be out before input j is sent (like the real graph)."""
    s = ChannelStream("test", law, loss or NoLoss(), policy, grid, floor_ns=grid.period_ns)
    ls = LockstepStream(s, n_steps)
    outs = ls.start()
    assert len(outs) == 1
    for j in range(n_inputs):
        if switch and j == switch[0]:
            s.set_model(switch[1], NoLoss())
        assert len(outs) > j or ls.finished          # output j is out before input j
        r = ls.receive(grid.stamp(j), ("sample", j))
        assert r.reason is None
        outs += r.outputs
        assert len(outs) == min(j + 2, n_steps)      # input j releases exactly output j + 1
    return outs, s, ls


def sent_index(out, grid=GRID):
    return None if out.sent_ns is None else (out.sent_ns - grid.epoch_ns) // grid.period_ns


def test_constant_delay_output_k_carries_input_k_minus_100():
    """0.1 s at 1 ms: output k is stamped t_k and carries exactly the input stamped t_{k-100}."""
    outs, s, _ = run_lockstep(make_delay_law("constant", mean=0.1, maximum=2.0), 450, 400)
    assert [o.stamp_ns for o in outs] == [k * MS for k in range(400)]
    for k, o in enumerate(outs):
        if k < 100:
            assert o.sent_ns is None and o.item is None and not o.new
        else:
            assert o.sent_ns == (k - 100) * MS and o.item == ("sample", k - 100) and o.new
    st = s.stats
    assert (st.received, st.delivered, st.dropped_loss, st.dropped_late) == (399, 300, 0, 0)
    assert st.delay_min == st.delay_max == st.delay_mean == pytest.approx(0.1, abs=1e-12)
    assert len(s.line) == 99


def stamp_order_expected(arrivals, n_steps, kept=None):
    kept = set(range(len(arrivals))) if kept is None else kept
    release, r = {}, -math.inf
    for i, a in enumerate(arrivals):
        if i in kept:
            r = max(r, a)
            release[i] = r
    return [max((i for i, r in release.items() if r <= k * MS), default=None)
            for k in range(n_steps)], release


def test_uniform_jitter_stamp_order():
    """Jitter much larger than the period: delivered in stamp order, each at the first receiver
    sample at or after max(own arrival, arrivals of all older samples)."""
    law = Recorder(make_delay_law("uniform", mean=0.02, jitter=0.015, maximum=2.0,
                                  rng=np.random.default_rng(3)))
    outs, s, _ = run_lockstep(law, 1999, 2000)
    arrivals = [j * MS + seconds_to_ns(d) for j, d in enumerate(law.drawn)]
    assert sum(a > b for a, b in zip(arrivals, arrivals[1:])) > 100    # much reordering
    expected, release = stamp_order_expected(arrivals, 2000)
    got = [sent_index(o) for o in outs]
    assert got == expected
    seen = [g for g in got if g is not None]
    assert seen == sorted(seen)                                        # never out of order
    # a sample not held back by an older one, and not superseded within its receiver sample,
    # comes out at the first receiver sample >= its own arrival
    checked = 0
    for i, r in release.items():
        k = -(-r // MS)
        if r == arrivals[i] and k < 2000 and i + 1 in release and release[i + 1] > k * MS:
            assert got[k] == i and got[k - 1] != i
            checked += 1
    assert checked > 50
    st = s.stats
    delivered = [i for i, r in release.items() if r <= 1999 * MS]
    assert st.delivered == len(delivered) and st.dropped_late == 0
    assert st.delay_max == pytest.approx(max(release[i] - i * MS for i in delivered) * 1e-9)
    assert st.delay_mean == pytest.approx(np.mean([release[i] - i * MS for i in delivered]) * 1e-9)


def test_drop_late_drops_exactly_the_overtaken():
    """drop_late: exactly the samples some newer sample arrived before are dropped; the others
    have exactly their own delay."""
    law = Recorder(make_delay_law("uniform", mean=0.02, jitter=0.015, maximum=2.0,
                                  rng=np.random.default_rng(5)))
    n = 1500
    outs, s, _ = run_lockstep(law, n + 200, n + 200, policy="drop_late")
    arrivals = [j * MS + seconds_to_ns(d) for j, d in enumerate(law.drawn)]
    overtaken = {i for i in range(len(arrivals)) if any(arrivals[j] < arrivals[i]
                                                         for j in range(i + 1, len(arrivals)))}
    assert len(overtaken) > 100
    got = [sent_index(o) for o in outs]
    expected = [max((i for i, a in enumerate(arrivals) if a <= k * MS), default=None)
                for k in range(len(outs))]
    assert got == expected
    assert not overtaken & set(got)
    # count over the samples whose fate is settled by the last output (arrival <= its time)
    t_last = (len(outs) - 1) * MS
    settled = [i for i, a in enumerate(arrivals) if a <= t_last]
    assert s.stats.dropped_late == len(overtaken & set(settled))
    assert s.stats.delivered == len(settled) - s.stats.dropped_late
    assert s.stats.delay_max <= 0.035 + 1e-9 and s.stats.delay_min >= 0.005 - 1e-9


def test_lost_samples_are_never_delivered():
    """A lost sample never comes out; the receiver holds the previous one."""
    lost = {3, 4, 5, 50}
    outs, s, _ = run_lockstep(make_delay_law("constant", mean=0.01), 100, 100, loss=LoseThese(lost))
    got = [sent_index(o) for o in outs]
    for k in range(10, 100):
        i = k - 10
        while i in lost:
            i -= 1
        assert got[k] == i
    assert not [o for o in outs if o.new and sent_index(o) in lost]
    assert s.stats.dropped_loss == 4 and s.stats.received == 99


def test_lockstep_floors_delays_at_one_period():
    """In lockstep T >= period: a zero delay delivers at the next sample, and is counted."""
    outs, s, _ = run_lockstep(make_delay_law("constant", mean=0.0), 20, 20)
    assert [sent_index(o) for o in outs] == [None] + list(range(19))
    assert s.floored == 19 and s.stats.delay_max == pytest.approx(0.001)
    with pytest.raises(ValueError):
        LockstepStream(ChannelStream("x", ConstantDelay(0.1), NoLoss(), "stamp_order", GRID), 10)


def test_clipped_delay_is_bounded_and_counted():
    """A delay above the maximum is applied as the maximum and counted in stats.clipped."""
    outs, s, _ = run_lockstep(make_delay_law("constant", mean=0.5, maximum=0.02), 60, 60)
    assert [sent_index(o) for o in outs][20:] == list(range(40))
    assert s.stats.clipped == 59 and s.stats.delay_max == pytest.approx(0.02)


def test_refused_inputs_still_release_outputs():
    """Refused content, an off-grid stamp: nothing new is delivered, the loop moves on;
    a repeated or older stamp is ignored."""
    s = ChannelStream("t", make_delay_law("constant", mean=0.002), NoLoss(), "stamp_order", GRID,
                      floor_ns=MS)
    ls = LockstepStream(s, 100)
    outs = ls.start()
    outs += ls.receive(0, "a").outputs
    r = ls.receive(1 * MS, None)                   # content refused by the node
    assert r.reason is None and len(r.outputs) == 1
    outs += r.outputs
    r = ls.receive(2 * MS + 300, "off-grid")       # floor index 2, not used
    assert "not on the sample grid" in r.reason and [o.stamp_ns for o in r.outputs] == [3 * MS]
    outs += r.outputs
    r = ls.receive(2 * MS, "older")
    assert "not after the previous input" in r.reason and r.outputs == []
    r = ls.receive(3 * MS, "b")
    outs += r.outputs
    assert [o.item for o in outs] == [None, None, "a", "a", "a"]
    r = ls.receive(6 * MS, "c")                    # a gap: outputs up to 7 at once
    outs += r.outputs
    assert [o.stamp_ns for o in outs] == [k * MS for k in range(8)]
    assert [o.item for o in outs][5:] == ["b", "b", "b"]
    assert s.stats.received == 3 and s.rejected == 3


def test_stops_after_n_steps_outputs():
    """Exactly n_steps outputs; inputs after the end are ignored."""
    outs, s, ls = run_lockstep(make_delay_law("constant", mean=0.005), 30, 10)
    assert len(outs) == 10 and ls.finished
    assert s.stats.received == 9


def test_new_law_applies_to_new_samples_only():
    """A law switched at input 200 (0.1 s -> 0.05 s): samples in flight keep 0.1 s; in stamp
    order the new ones wait behind them."""
    outs, s, _ = run_lockstep(make_delay_law("constant", mean=0.1), 399, 400,
                              switch=(200, make_delay_law("constant", mean=0.05)))
    arrivals = [j * MS + (100 if j < 200 else 50) * MS for j in range(399)]
    expected, _ = stamp_order_expected(arrivals, 400)
    assert [sent_index(o) for o in outs] == expected
    assert expected[298] == 198 and expected[299] == 249 and expected[300] == 250


def test_trace_time_axis_is_time_since_epoch(tmp_path):
    """A trace law is sampled at stamp - epoch."""
    grid = SampleGrid.of(5_000_000_000, 0.001)
    law = Recorder(TraceDelay([0.0, 0.01], [0.002, 0.012]))
    run_lockstep(law, 11, 20, grid=grid)
    assert law.drawn == pytest.approx([0.002 + k * 0.001 for k in range(11)])


# --------------------------------------------------------------------------- realtime


def test_realtime_releases_when_due_and_measures_the_error():
    """tick(now) releases at stamp + T, never before; the output is stamped with the first
    receiver sample at or after now; the release error is now - arrival."""
    grid = SampleGrid.of(1_000_000_000_000, 0.001)
    s = ChannelStream("t", make_delay_law("constant", mean=0.02), NoLoss(), "stamp_order", grid)
    rt = RealtimeStream(s, 1000)
    t0 = grid.stamp(3)
    assert rt.receive(t0, "x").reason is None
    assert rt.tick(t0 + 20 * MS - 1) is None
    out = rt.tick(t0 + 20 * MS + 300_000)
    assert out.item == "x" and out.sent_ns == t0 and out.new
    assert out.stamp_ns == grid.stamp(24)
    assert rt.tick(t0 + 21 * MS) is None                        # nothing new: nothing published
    assert rt.release_error_max_s == pytest.approx(0.0003)
    rt.receive(grid.stamp(4), "y")
    assert rt.tick(grid.stamp(24)) is None                      # due, but sample 24 has x
    assert rt.next_due_ns() == grid.stamp(24) + 1               # the next sample's, not a spin
    late = rt.tick(grid.stamp(24) + 1)
    assert (late.stamp_ns, late.item, late.new) == (grid.stamp(25), "y", True)
    assert rt.release_error_mean_s == pytest.approx((0.0003 + 1e-9) / 2)   # y: 1 ns late
    assert not rt.ended(grid.stamp(999)) and rt.ended(grid.stamp(1000))
    # zero delay is allowed in realtime (no floor)
    z = RealtimeStream(ChannelStream("z", ConstantDelay(0.0), NoLoss(), "drop_late", grid), 10)
    z.receive(grid.stamp(0), "now")
    assert z.tick(grid.stamp(0)).item == "now"


def test_realtime_on_a_loop_gives_each_receiver_sample_one_output_in_order():
    """A process's loop ticks each sample k with the sample given and what is due by its
    stamp, the wall clock a few us either side of it; inputs of a constant 5 ms delay and of
    zero delay arrive after the tick: every receiver sample has exactly one output, in
    order (the samples before the first delivery an empty one), none twice, and a delivery
    due at a sample's stamp is in that sample's output even when the clock reads before it."""
    grid = SampleGrid.of(1_000_000_000_000, 0.001)
    n = 40
    rng = np.random.default_rng(5)
    loop = RealtimeStream(ChannelStream("d", ConstantDelay(0.005), NoLoss(), "stamp_order",
                                        grid), n)
    direct = RealtimeStream(ChannelStream("z", ConstantDelay(0.0), NoLoss(), "drop_late",
                                          grid), n)
    got_loop, got_direct = [], []
    for k in range(n):
        now = grid.stamp(k) + int(rng.integers(-3_000, 3_000))          # the loop's sample
        for rt, got in ((loop, got_loop), (direct, got_direct)):
            o = rt.tick(now, k, upto_ns=grid.stamp(k))
            if o is not None:
                got.append(o)
        loop.receive(grid.stamp(k), k)                                   # its data, after
        direct.receive(grid.stamp(k), k)
    for got in (got_loop, got_direct):
        assert [o.stamp_ns for o in got] == [grid.stamp(k) for k in range(n)]
    # the delayed stream: sample k carries the input of k - 5 (exactly due at k's stamp)
    assert [o.item for o in got_loop] == [None] * 5 + list(range(n - 5))
    assert all(o.new for o in got_loop[5:]) and not any(o.new for o in got_loop[:5])
    # the direct one: the input of k came after sample k's output: sample k + 1's
    assert [o.item for o in got_direct] == [None] + list(range(n - 1))
    # a tick whose sample has its output releases nothing (its items wait for the next)
    loop.receive(grid.stamp(n - 4), "x")
    assert loop.tick(grid.stamp(n - 1), n - 1, upto_ns=grid.stamp(n)) is None


# --------------------------------------------------------------------------- join


def test_join_pairs_by_stamp():
    """Two topics' messages of one stamp come out together, in stamp order."""
    j = StampJoin(2)
    assert j.add(0, 0, "q0") == ([], None)
    assert j.add(1, 0, "d0") == ([(0, ("q0", "d0"))], None)
    assert j.add(1, 1, "d1") == ([], None)                      # the other part may come first
    assert j.add(0, 1, "q1") == ([(1, ("q1", "d1"))], None)
    assert j.add(0, 2, None) == ([], None)
    assert j.add(1, 2, "d2") == ([(2, (None, "d2"))], None)     # refused content stays None


def test_join_resolves_a_missing_part_once_both_topics_moved_past():
    """A stamp one topic never sent is resolved (MISSING) when both topics are past it."""
    j = StampJoin(2)
    j.add(0, 5, "q5")
    assert j.add(0, 6, "q6") == ([], None)                      # the other topic is not past 5
    resolved, _ = j.add(1, 6, "d6")
    assert resolved == [(5, ("q5", MISSING)), (6, ("q6", "d6"))]
    resolved, reason = j.add(1, 5, "d5 late")
    assert resolved == [] and "not after" in reason


def test_join_bounds_its_pending_stamps():
    """With one topic silent, at most max_pending stamps wait; older ones resolve MISSING."""
    j = StampJoin(2, max_pending=3)
    out = []
    for k in range(6):
        out += j.add(0, k, k)[0]
    assert [s for s, _ in out] == [0, 1, 2]
    assert all(v[1] is MISSING for _, v in out)
