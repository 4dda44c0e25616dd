"""The realtime loop that owns the clock (telerehab_common.ros.sample_loop, issue #31): one
sleep per sample to the clocked part's deadline, then remote takes, per-sample parts, the
clocked sample and the local deliveries, in that order; the slack's wait only when due.
A fake executor and a fake clock: no ROS, no wall time."""
from __future__ import annotations

from telerehab_common.ros.sample_loop import LONG_WAIT, SampleLoop


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s


class FakeExecutor:
    """Records the calls; ``inbox`` are messages "arrived from another process" by a time."""

    def __init__(self, clock: FakeClock, log: list):
        self.clock, self.log = clock, log
        self.next_cold = 1e9
        self.inbox: list[tuple[float, str]] = []
        self.received: list[str] = []
        self.spins: list[float] = []

    def take_remote(self) -> None:
        got = [m for t, m in self.inbox if t <= self.clock.t]
        self.inbox = [(t, m) for t, m in self.inbox if t > self.clock.t]
        self.received += got
        self.log.append(("take", tuple(got)))

    def run_local(self) -> None:
        self.log.append(("local",))

    def spin_once(self, timeout_sec=None) -> None:
        self.spins.append(timeout_sec)
        self.log.append(("spin", timeout_sec))
        self.next_cold = self.clock.t + 0.05


class Plant:
    """A clocked part: samples every 1 ms from t = 1 s, ``n`` of them."""

    def __init__(self, ex: FakeExecutor, n: int, period: float = 0.001, start: float = 1.0):
        self.ex, self.n, self.period, self.start = ex, n, period, start
        self.k = 0
        self.seen: list[tuple[int, tuple]] = []     # (sample, messages received by then)

    def next_deadline(self):
        return None if self.k >= self.n else self.start + self.k * self.period

    def next_sample(self) -> int:
        return self.k

    def sample(self, wall: float) -> None:
        self.ex.log.append(("sample", self.k))
        self.seen.append((self.k, tuple(self.ex.received)))
        self.k += 1


def _loop(n=5, t0=1.0):
    clock, log = FakeClock(t0), []
    ex = FakeExecutor(clock, log)
    loop = SampleLoop(ex, sleep=clock.sleep, now=clock.now)
    plant = Plant(ex, n)
    loop.add_clocked(plant)
    loop.add_per_sample(lambda: log.append(("release",)))
    return clock, ex, loop, plant, log


def test_one_sleep_per_sample_to_the_absolute_deadline_then_read_update_write():
    clock, ex, loop, plant, log = _loop(n=5)
    while loop.active:
        loop.run_once()
    assert plant.k == 5
    # the first deadline is now (no sleep); each later one is slept to, once per sample
    assert len(clock.sleeps) == 4 and loop.sleeps == 4 and loop.iterations == 5
    assert abs(clock.t - (1.0 + 4 * 0.001)) < 1e-12
    per_iteration = [e[0] for e in log]
    assert per_iteration == ["take", "release", "sample", "local"] * 5
    assert ex.spins == []                       # no wait at all while the slack's is not due


def test_a_message_arriving_mid_period_is_used_at_the_next_deadline_and_none_is_lost():
    clock, ex, loop, plant, log = _loop(n=4)
    # arrivals between deadlines (1.0005 mid-period, two in the next period) and one exactly
    # at a deadline
    ex.inbox = [(1.0005, "a"), (1.0012, "b"), (1.0018, "c"), (1.003, "d")]
    while loop.active:
        loop.run_once()
    assert dict(plant.seen) == {0: (), 1: ("a",), 2: ("a", "b", "c"), 3: ("a", "b", "c", "d")}
    assert ex.received == ["a", "b", "c", "d"]


def test_the_slack_wait_runs_only_when_due_and_never_blocks():
    clock, ex, loop, plant, log = _loop(n=3)
    ex.next_cold = 1.0015               # due between the second and the third deadline
    while loop.active:
        loop.run_once()
    assert ex.spins == [0.0]            # once, zero timeout, after the third sample's work
    i = log.index(("spin", 0.0))
    assert log[i - 1] == ("local",) and log[i - 2] == ("sample", 2)


def test_a_far_deadline_is_waited_for_by_the_executor_and_a_finished_part_leaves():
    clock, ex, loop, plant, log = _loop(n=2, t0=0.0)   # the epoch 1 s ahead
    loop.run_once()
    assert ex.spins == [LONG_WAIT] and plant.k == 0 and clock.sleeps == []
    clock.t = 1.0
    while loop.active:
        loop.run_once()
    assert plant.k == 2 and not loop.active and loop.clocked == []
    loop.run_once()                     # nothing clocked: the executor spins as usual
    assert ex.spins[-1] == 0.1
