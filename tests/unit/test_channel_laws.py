"""Delay, loss and reordering math of the channel (telerehab_channel.laws, issue 3).

Distribution tests draw N = 20 000 delays and compare the histogram with the requested law by
a chi-square statistic; the threshold is the 99.9 % chi-square quantile for the degrees of
freedom (Wilson-Hilferty, z from the normal CDF by bisection; no scipy). Each such test has
a negative control (a slightly wrong law) that must exceed the same threshold, which shows
the test can fail. Means/stds are checked within 5 standard errors. Seeds are fixed, so the
outcome is deterministic.
"""
import math

import numpy as np
import pytest

from telerehab_channel.laws import (
    BernoulliLoss,
    BoundedDelay,
    ChannelConfigError,
    ChannelStats,
    ConstantDelay,
    DelayLine,
    GilbertElliottLoss,
    NoLoss,
    NormalDelay,
    TraceDelay,
    UniformDelay,
    make_delay_law,
    seconds_to_ns,
)

N = 20_000


def phi(x):
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def z_quantile(p):
    lo, hi = -10.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if phi(mid) < p else (lo, mid)
    return 0.5 * (lo + hi)


def chi2_quantile(p, k):
    """Wilson-Hilferty: chi2_p(k) ~ k (1 - 2/(9k) + z_p sqrt(2/(9k)))^3."""
    a = 2.0 / (9.0 * k)
    return k * (1.0 - a + z_quantile(p) * math.sqrt(a)) ** 3


def chi2(counts, probs):
    expected = np.asarray(probs) * np.sum(counts)
    assert expected.min() >= 5.0  # chi-square approximation valid
    return float(np.sum((np.asarray(counts) - expected) ** 2 / expected))


def draw(law, n=N):
    return np.array([law.sample(1e-3 * k) for k in range(n)])


def test_quantile_helpers():
    assert z_quantile(0.999) == pytest.approx(3.0902, abs=1e-4)
    assert chi2_quantile(0.999, 10) == pytest.approx(29.588, rel=0.01)  # table value
    assert chi2_quantile(0.95, 19) == pytest.approx(30.144, rel=0.01)


# --------------------------------------------------------------------------- delay laws


def test_constant_exact():
    law = ConstantDelay(0.1)
    assert all(law.sample(t) == 0.1 for t in (0.0, 1.0, 1e6))
    with pytest.raises(ChannelConfigError):
        ConstantDelay(-0.1)


def uniform_chi2(x, lo, hi, bins=20):
    counts, _ = np.histogram(x, bins=bins, range=(lo, hi))
    return chi2(counts, [1.0 / bins] * bins), bins - 1


def test_uniform_histogram_and_moments():
    mean, hw = 0.1, 0.02
    x = draw(UniformDelay(mean, hw, np.random.default_rng(1)))
    assert x.min() >= mean - hw and x.max() <= mean + hw
    stat, df = uniform_chi2(x, mean - hw, mean + hw)
    assert stat < chi2_quantile(0.999, df)
    std = hw / math.sqrt(3.0)
    assert abs(x.mean() - mean) < 5 * std / math.sqrt(N)
    se_var = hw**2 * math.sqrt((1 / 5 - 1 / 9) / N)  # sqrt((mu4 - sigma^4) / N)
    assert abs(x.std() - std) < 5 * se_var / (2 * std)
    # negative control: a 5 % narrower law fails the same test
    y = draw(UniformDelay(mean, 0.95 * hw, np.random.default_rng(1)))
    assert uniform_chi2(y, mean - hw, mean + hw)[0] > chi2_quantile(0.999, df)


def normal_chi2(x, mean, std):
    z = np.linspace(-3.0, 3.0, 13)
    idx = np.searchsorted(mean + std * z, x, side="right")  # 0..13: 14 bins incl. both tails
    counts = np.bincount(idx, minlength=14)
    cdf = [0.0] + [phi(v) for v in z] + [1.0]
    return chi2(counts, np.diff(cdf)), 13


def test_normal_histogram_and_moments():
    mean, std = 0.1, 0.01
    x = draw(NormalDelay(mean, std, np.random.default_rng(2)))
    stat, df = normal_chi2(x, mean, std)
    assert stat < chi2_quantile(0.999, df)
    assert abs(x.mean() - mean) < 5 * std / math.sqrt(N)
    assert abs(x.std() - std) < 5 * std / math.sqrt(2 * N)
    # negative controls: 10 % larger std, or a mean shifted by 0.1 std, fail the same test
    y = draw(NormalDelay(mean, 1.1 * std, np.random.default_rng(2)))
    assert normal_chi2(y, mean, std)[0] > chi2_quantile(0.999, df)
    y = draw(NormalDelay(mean + 0.1 * std, std, np.random.default_rng(2)))
    assert normal_chi2(y, mean, std)[0] > chi2_quantile(0.999, df)


def test_uniform_reaching_negative_delays_is_error():
    with pytest.raises(ChannelConfigError, match="negative"):
        UniformDelay(0.01, 0.02, np.random.default_rng(0))


@pytest.mark.parametrize("kind", ["uniform", "normal"])
def test_same_seed_same_delays(kind):
    a = draw(make_delay_law(kind, mean=0.1, jitter=0.01, rng=np.random.default_rng(7)), 200)
    b = draw(make_delay_law(kind, mean=0.1, jitter=0.01, rng=np.random.default_rng(7)), 200)
    c = draw(make_delay_law(kind, mean=0.1, jitter=0.01, rng=np.random.default_rng(8)), 200)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bounded_clips_and_counts():
    law = BoundedDelay(NormalDelay(0.1, 0.05, np.random.default_rng(3)), minimum=0.0, maximum=0.15)
    x = draw(law, 5000)
    assert x.max() == 0.15 and x.min() == 0.0
    expected = np.count_nonzero(x == 0.15) + np.count_nonzero(x == 0.0)
    assert law.clipped == expected
    # P(N(0.1, 0.05) > 0.15) + P(< 0) = 1 - phi(1) + phi(-2) ~ 0.1814
    p = 1 - phi(1.0) + phi(-2.0)
    assert abs(law.clipped / 5000 - p) < 5 * math.sqrt(p * (1 - p) / 5000)
    # unclipped samples pass through unchanged
    raw = draw(NormalDelay(0.1, 0.05, np.random.default_rng(3)), 5000)
    inside = (raw > 0.0) & (raw < 0.15)
    assert np.array_equal(x[inside], raw[inside])
    with pytest.raises(ChannelConfigError):
        BoundedDelay(ConstantDelay(0.1), minimum=0.2, maximum=0.1)


def test_constant_above_bound_is_clipped_and_reported():
    law = make_delay_law("constant", mean=2.0, maximum=1.1)
    assert law.sample(0.0) == 1.1 and law.sample(1.0) == 1.1
    assert law.clipped == 2


def test_factory_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ChannelConfigError, match="unknown delay law 'gamma'"):
        make_delay_law("gamma", mean=0.1, rng=rng)
    with pytest.raises(ChannelConfigError, match="rng"):
        make_delay_law("normal", mean=0.1, jitter=0.01)
    with pytest.raises(ChannelConfigError, match="trace_file"):
        make_delay_law("trace")


# --------------------------------------------------------------------------- trace


def test_trace_interpolation(tmp_path):
    f = tmp_path / "net.csv"
    f.write_text("# time_s, delay_s\n0.0, 0.1\n\n1.0,0.3   # spike\n3.0 0.1\n")
    law = make_delay_law("trace", trace_file=str(f))
    assert law.sample(-5.0) == 0.1  # held before the first point
    assert law.sample(0.0) == 0.1
    assert law.sample(0.5) == pytest.approx(0.2, abs=1e-15)
    assert law.sample(1.0) == pytest.approx(0.3, abs=1e-15)
    assert law.sample(2.5) == pytest.approx(0.15, abs=1e-15)
    assert law.sample(3.0) == 0.1 and law.sample(100.0) == 0.1  # held after the last
    single = tmp_path / "one.txt"
    single.write_text("2.0 0.25\n")
    assert TraceDelay.from_file(single).sample(0.0) == TraceDelay.from_file(single).sample(9.0) == 0.25


@pytest.mark.parametrize(
    "text, match",
    [
        ("0 0.1\n1 abc\n", r"line 2: not a number"),
        ("# c\n0 0.1\n2 0.1\n1 0.1\n", r"line 4: time 1.0 not > previous time 2.0"),
        ("0 0.1\n0 0.2\n", r"line 2: time"),
        ("0 -0.1\n", r"line 1: negative delay"),
        ("0 0.1 7\n", r"line 1: expected 2 columns"),
        ("0 nan\n", r"line 1: non-finite"),
        ("# only comments\n\n", r"no data rows"),
    ],
)
def test_trace_malformed(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ChannelConfigError, match=match) as exc:
        TraceDelay.from_file(f)
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)


def test_trace_missing_file(tmp_path):
    f = tmp_path / "nope.csv"
    with pytest.raises(ChannelConfigError, match="cannot read") as exc:
        make_delay_law("trace", trace_file=str(f))
    assert str(f) in str(exc.value) and "\n" not in str(exc.value)


# --------------------------------------------------------------------------- loss


def test_no_loss():
    assert not any(NoLoss().lost() for _ in range(1000))


def test_bernoulli_rate():
    n, p = 100_000, 0.1
    loss = BernoulliLoss(p, np.random.default_rng(4))
    rate = np.mean([loss.lost() for _ in range(n)])
    assert abs(rate - p) < 5 * math.sqrt(p * (1 - p) / n)
    with pytest.raises(ChannelConfigError):
        BernoulliLoss(1.5, np.random.default_rng(0))


def runs(seq):
    """(loss rate, mean length of runs of consecutive losses)."""
    x = np.asarray(seq, dtype=bool)
    starts = np.count_nonzero(x[1:] & ~x[:-1]) + int(x[0])
    return x.mean(), x.sum() / starts


def test_gilbert_elliott_closed_forms_by_hand():
    ge = GilbertElliottLoss(0.05, 0.3, 0.0, 1.0, np.random.default_rng(0))
    assert ge.stationary_loss_rate == pytest.approx(0.05 / 0.35)
    assert ge.mean_burst_length == pytest.approx(1 / 0.3)  # pure Gilbert: sojourn in bad
    bern = GilbertElliottLoss(0.2, 0.8, 0.3, 0.3, np.random.default_rng(0))  # memoryless
    assert bern.stationary_loss_rate == pytest.approx(0.3)
    assert bern.mean_burst_length == pytest.approx(1 / 0.7)  # geometric runs
    assert GilbertElliottLoss(0.0, 0.0, 0.0, 1.0, np.random.default_rng(0)).stationary_loss_rate == 0.0


@pytest.mark.parametrize("params", [(0.05, 0.3, 0.0, 1.0), (0.02, 0.2, 0.01, 0.7)])
def test_gilbert_elliott_empirical(params):
    n = 400_000
    ge = GilbertElliottLoss(*params, np.random.default_rng(5))
    rate, burst = runs([ge.lost() for _ in range(n)])
    # correlated samples: the relative spread over 20 seeds at this n is <= 1.2 % (rate) and
    # <= 0.7 % (burst), so 5 % is >= 4 standard deviations; a wrong formula is off by >= 10 %
    assert rate == pytest.approx(ge.stationary_loss_rate, rel=0.05)
    assert burst == pytest.approx(ge.mean_burst_length, rel=0.05)
    # bursts are much longer than an independent loss at the same rate would give
    assert burst > 1.5 / (1 - rate)


def test_gilbert_elliott_same_seed():
    a = GilbertElliottLoss(0.05, 0.3, 0.0, 1.0, np.random.default_rng(9))
    b = GilbertElliottLoss(0.05, 0.3, 0.0, 1.0, np.random.default_rng(9))
    assert [a.lost() for _ in range(500)] == [b.lost() for _ in range(500)]


# --------------------------------------------------------------------------- delay line


def lockstep(line, stamps, delays_ns, horizon_ns, step_ns):
    """Tick the clock on a grid; push each sample when its stamp comes, pop everything due."""
    todo = dict(zip(stamps, delays_ns))
    out = []
    for now in range(0, horizon_ns + 1, step_ns):
        if now in todo:
            line.push(now, todo[now], ("msg", now))
        out += [(now,) + r for r in line.pop_due(now)]
    return out


def event_driven(line, stamps, delays_ns):
    """Like the node: wake at the next stamp to send or at next_release_ns, whichever first."""
    pending = list(zip(stamps, delays_ns))[::-1]
    out = []
    while pending or len(line):
        nxt = line.next_release_ns()
        now = min(t for t in (nxt, pending[-1][0] if pending else None) if t is not None)
        while pending and pending[-1][0] == now:
            stamp, delay = pending.pop()
            line.push(stamp, delay, ("msg", stamp))
        out += [(now,) + r for r in line.pop_due(now)]
    return out


@pytest.mark.parametrize("policy", ["stamp_order", "drop_late"])
def test_constant_delay_exact_in_lockstep(policy):
    period, delay = 1_000_000, seconds_to_ns(0.1)
    stamps = list(range(0, 500 * period, period))
    line = DelayLine(policy)
    out = lockstep(line, stamps, [delay] * len(stamps), 700 * period, period)
    assert [s for _, _, s, _ in out] == stamps
    for now, release, stamp, item in out:
        assert release == stamp + delay == now  # integer ns, exactly at stamp + delay
        assert item == ("msg", stamp)
    assert line.dropped_late == 0 and len(line) == 0


def test_never_released_early():
    line = DelayLine("drop_late")
    line.push(1_000, 250, "a")
    assert line.next_release_ns() == 1_250
    assert line.pop_due(1_249) == []
    assert line.pop_due(1_250) == [(1_250, 1_000, "a")]
    assert line.next_release_ns() is None


def test_event_driven_by_next_release():
    """The node's timer fires at next_release_ns: every item leaves exactly at its release."""
    line = DelayLine("drop_late")
    for k in range(200):
        line.push(k * 1_000_000, seconds_to_ns(0.1), k)
    while (t := line.next_release_ns()) is not None:
        for release, stamp, _ in line.pop_due(t):
            assert release == t == stamp + 100_000_000
    assert len(line) == 0


DECREASING = ([0, 5_000_000, 10_000_000], [50_000_000, 40_000_000, 30_000_000])  # releases 50, 45, 40 ms


def test_drop_late_drops_overtaken():
    line = DelayLine("drop_late")
    out = lockstep(line, *DECREASING, 100_000_000, 1_000_000)
    assert [(now, r, s) for now, r, s, _ in out] == [(40_000_000, 40_000_000, 10_000_000)]
    assert line.dropped_late == 2 and len(line) == 0


def test_stamp_order_holds_instead_of_dropping():
    line = DelayLine("stamp_order")
    out = lockstep(line, *DECREASING, 100_000_000, 1_000_000)
    # the 10 ms and 5 ms items wait for the 0 ms one (released at 50 ms): effective delay grows
    assert [(now, r, s) for now, r, s, _ in out] == [
        (50_000_000, 50_000_000, 0),
        (50_000_000, 50_000_000, 5_000_000),
        (50_000_000, 50_000_000, 10_000_000),
    ]
    assert line.dropped_late == 0


def test_stamp_order_next_release_and_late_input():
    line = DelayLine("stamp_order")
    line.push(0, 50, "a")
    line.push(10, 5, "b")  # due at 15 but waits for "a"
    assert line.next_release_ns() == 50
    assert line.pop_due(49) == []
    assert line.pop_due(50) == [(50, 0, "a"), (50, 10, "b")]
    line.push(5, 0, "old")  # older than the delivered stamp 10: dropped at once
    assert line.dropped_late == 1 and len(line) == 0


@pytest.mark.parametrize("policy", ["stamp_order", "drop_late"])
def test_jitter_policies_invariants(policy):
    rng = np.random.default_rng(12)
    law = make_delay_law("normal", mean=0.02, jitter=0.01, rng=rng)
    period = 1_000_000
    stamps = list(range(0, 2000 * period, period))
    delays = [seconds_to_ns(law.sample(s * 1e-9)) for s in stamps]
    line = DelayLine(policy)
    out = event_driven(line, stamps, delays)
    got = [s for _, _, s, _ in out]
    assert all(a < b for a, b in zip(got, got[1:]))  # stamp order always
    requested = dict(zip(stamps, delays))
    for now, release, stamp, _ in out:
        assert release == now
        if policy == "drop_late":
            assert release == stamp + requested[stamp]
        else:
            assert release >= stamp + requested[stamp]
    assert len(out) + line.dropped_late == len(stamps) and len(line) == 0
    if policy == "stamp_order":
        assert line.dropped_late == 0
    else:
        assert line.dropped_late > 100  # std 10 ms jitter at a 1 ms period reorders a lot


def test_bad_policy_and_delay():
    with pytest.raises(ChannelConfigError, match="policy"):
        DelayLine("fifo")
    with pytest.raises(ValueError):
        DelayLine("drop_late").push(0, -1, "x")


# --------------------------------------------------------------------------- stats


def test_channel_stats_by_hand():
    st = ChannelStats()
    assert math.isnan(st.as_dict()["delay_mean"])
    st.received = 5
    st.dropped_loss, st.dropped_late, st.clipped = 1, 1, 2
    for stamp, release in [(0, 100_000_000), (10_000_000, 310_000_000), (20_000_000, 220_000_000)]:
        st.record_delivery(stamp, release)
    d = st.as_dict()
    assert d["received"] == 5 and d["delivered"] == 3
    assert d["dropped_loss"] == 1 and d["dropped_late"] == 1 and d["clipped"] == 2
    assert d["delay_min"] == pytest.approx(0.1, abs=1e-12)
    assert d["delay_max"] == pytest.approx(0.3, abs=1e-12)
    assert d["delay_mean"] == pytest.approx(0.2, abs=1e-12)
    assert d["delay_last"] == pytest.approx(0.2, abs=1e-12)
