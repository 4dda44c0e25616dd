"""The realtime loop's absolute deadlines and its lateness statistics (telerehab_common.timing)."""
from __future__ import annotations

import pytest

from telerehab_common.timing import DeadlineSchedule, LoopTimer, RealTimeFactorWatch

T = 0.001


def _run(schedule, wakeups, loop=None):
    """Run a loop that wakes at the given wall times; returns (sample, wall) per sample."""
    k, done = 0, []
    for wall in wakeups:
        for _ in range(schedule.due(wall, k)):
            if loop is not None:
                loop.tick(wall, schedule.deadline(k))
            done.append((k, wall))
            k += 1
    return done


def test_on_time_wakeups_run_one_sample_each():
    s = DeadlineSchedule(10.0, T, max_burst=11)
    done = _run(s, [10.0 + i * T + 5e-5 for i in range(100)])
    assert [k for k, _ in done] == list(range(100))
    assert s.slipped == 0 and s.slip == 0.0


def test_a_wakeup_before_its_deadline_runs_nothing():
    s = DeadlineSchedule(10.0, T)
    assert s.due(9.9995, 0) == 0
    assert s.due(10.0, 0) == 1


def test_a_late_wakeup_catches_up_and_the_clock_does_not_drift():
    s = DeadlineSchedule(0.0, T, max_burst=11)
    wake = [i * T for i in range(50)] + [0.0555] + [(56 + i) * T for i in range(44)]
    done = _run(s, wake)
    # 5.5 ms late at sample 50: samples 50..55 run back to back, then on time again
    assert [k for k, w in done if w == 0.0555] == [50, 51, 52, 53, 54, 55]
    assert len(done) == 100 and s.slipped == 0          # 100 samples in 100 periods: RTF 1


def test_a_stall_longer_than_the_burst_slips_the_schedule():
    s = DeadlineSchedule(0.0, T, max_burst=11)
    # a stall after sample 9: at 49.5 ms samples 10..49 (40) are due, 11 run, 29 never do
    done = _run(s, [i * T for i in range(10)] + [0.0495])
    assert len(done) == 21 and s.slipped == 29
    assert s.slip == pytest.approx(29 * T)
    # the 11 that ran end the burst on the shifted schedule: sample 21 is due at 50 ms
    assert s.deadline(21) == pytest.approx(0.050)
    assert s.due(0.0499, 21) == 0 and s.due(0.0501, 21) == 1


def test_burst_of_one_is_a_timer_that_never_catches_up():
    s = DeadlineSchedule(0.0, T, max_burst=1)
    # 3.5 ms: samples 1..3 are due, only sample 1 runs; sample 2 is then due at 4 ms
    done = _run(s, [0.0, 0.0035, 0.0045])
    assert len(done) == 3 and s.slipped == 2


def test_lateness_statistics_are_against_the_deadline():
    s = DeadlineSchedule(0.0, T, max_burst=11)
    loop = LoopTimer(T)
    wake = [i * T + 1e-4 for i in range(200)]
    wake[100] += 0.0025            # one wake-up 2.5 ms late: samples 100, 101, 102 at once
    wake = sorted(set(w for i, w in enumerate(wake) if i not in (101, 102)))
    _run(s, wake, loop)
    st = loop.summary()
    assert st["ticks"] == 200
    # a percentile is the middle of its histogram bin: within one bin of the exact value
    assert st["lateness_p50_ms"] == pytest.approx(0.1, abs=LoopTimer.RESOLUTION * 1e3)
    assert st["lateness_max_ms"] == pytest.approx(2.6, abs=1e-6)
    # sample 100 started 2.6 ms late, 101 1.6 ms late (both > 1 period); 102 0.6 ms
    assert st["late_ticks"] == 2


def test_bad_schedule_is_refused():
    with pytest.raises(ValueError):
        DeadlineSchedule(0.0, 0.0)
    with pytest.raises(ValueError):
        DeadlineSchedule(0.0, T, max_burst=0)


def test_real_time_factor_watch_judges_whole_windows_after_the_grace():
    """A loop that advances 0.5 ms of simulated time per wall millisecond has a real-time
    factor of 0.5: below 0.7 once a whole 2 s window has passed after the grace, never
    before; a loop at full speed never."""
    slow = RealTimeFactorWatch(period=0.001, window=2.0, minimum=0.7, grace_until=1.0)
    full = RealTimeFactorWatch(period=0.001, window=2.0, minimum=0.7, grace_until=1.0)
    got = []
    for i in range(0, 5001, 50):                 # every 50 ms of wall time, 5 s
        wall = i * 1e-3
        got.append((wall, slow.below(wall, i // 2)))
        assert full.below(wall, i) is None
    first = next(w for w, low in got if low is not None)
    assert first == pytest.approx(3.0)           # the grace ends at 1 s, a window is 2 s
    assert all(low is None for w, low in got if w < first)
    rtf, span = got[-1][1]
    assert rtf == pytest.approx(0.5, abs=0.02) and span == pytest.approx(2.0, abs=0.06)
    assert RealTimeFactorWatch(0.001, 2.0, 0.0, 0.0).below(10.0, 0) is None   # 0: never


def test_loop_statistics_match_the_whole_record_in_fixed_memory():
    """The running statistics give what the whole record of ticks gives (numpy over every
    instant), and tick after tick the timer holds the same objects: memory does not grow
    with the number of ticks (issue #34)."""
    import numpy as np
    rng = np.random.default_rng(3)
    wall = np.cumsum(T + rng.normal(0.0, 2e-4, 5000))
    deadline = wall - np.abs(rng.normal(0.0, 3e-4, wall.size))
    loop = LoopTimer(T)
    sizes = []
    for i, (w, d) in enumerate(zip(wall.tolist(), deadline.tolist())):
        loop.tick(w, d)
        if i in (999, 4999):
            sizes.append(sorted((k, len(v) if hasattr(v, "__len__") else 0)
                                for k, v in vars(loop).items()))
    assert sizes[0] == sizes[1]
    st = loop.summary()
    dt = np.diff(wall)
    jitter, late = np.abs(dt - T), wall - deadline
    res = LoopTimer.RESOLUTION * 1e3
    assert st["period_mean_ms"] == pytest.approx(dt.mean() * 1e3)
    assert st["period_std_ms"] == pytest.approx(dt.std() * 1e3)
    assert st["period_max_ms"] == pytest.approx(dt.max() * 1e3)
    assert st["jitter_mean_ms"] == pytest.approx(jitter.mean() * 1e3)
    assert st["jitter_max_ms"] == pytest.approx(jitter.max() * 1e3)
    assert st["lateness_max_ms"] == pytest.approx(late.max() * 1e3)
    # percentiles: within one bin of the value of their rank (np.percentile interpolates
    # between two neighbouring values, about one bin apart here)
    assert st["jitter_p99_ms"] == pytest.approx(np.percentile(jitter, 99) * 1e3, abs=2 * res)
    assert st["lateness_p50_ms"] == pytest.approx(np.percentile(late, 50) * 1e3, abs=2 * res)
    assert st["lateness_p99_ms"] == pytest.approx(np.percentile(late, 99) * 1e3, abs=2 * res)
    assert st["late_ticks"] == int(np.count_nonzero(late > T))
