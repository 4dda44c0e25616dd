"""Sample grid of a run and loop-timing statistics. No ROS."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SampleGrid", "Histogram", "LoopTimer", "DeadlineSchedule", "RealTimeFactorWatch"]


@dataclass(frozen=True)
class SampleGrid:
    """Sample k of a run is stamped epoch + k * period (integer nanoseconds everywhere).

    Every node derives stamps and times from the same integers, so a stamp identifies a
    sample exactly (no float comparisons) and t_k = k * period is bit-identical in the
    plant, the reference, the controller and an in-process run.
    """

    epoch_ns: int
    period_ns: int
    # derived once (every core reads them several times a sample)
    period: float = field(init=False, repr=False, compare=False)    # seconds
    _origin: int = field(init=False, repr=False, compare=False)     # epoch - period / 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", self.period_ns * 1e-9)
        object.__setattr__(self, "_origin", self.epoch_ns - self.period_ns // 2)

    @classmethod
    def of(cls, epoch_ns: int, period_s: float) -> "SampleGrid":
        return cls(int(epoch_ns), int(round(period_s * 1e9)))

    def stamp(self, k: int) -> int:
        return self.epoch_ns + k * self.period_ns

    def tick(self, stamp_ns: int) -> int:
        """Nearest sample index of a stamp."""
        return (stamp_ns - self._origin) // self.period_ns

    def time(self, k: int) -> float:
        """t_k of sample k in seconds since the epoch."""
        return k * self.period

    def steps(self, duration_s: float) -> int:
        return int(round(duration_s / self.period))


class DeadlineSchedule:
    """Absolute deadlines of a realtime loop, as 1 kHz control stacks keep them.

    Sample k is due at ``start + k * period`` (plus the slip so far) on the wall clock. At
    each wake-up :meth:`due` says how many samples are due now; a loop that was late runs
    them back to back (up to ``max_burst``), so the simulated time does not drift behind
    the wall clock because of one late wake-up. When more than ``max_burst`` are due, the
    surplus is never run: the schedule slips by it (``slipped`` counts those samples) and
    the real-time factor falls below 1; a loop that cannot keep up on average slips
    steadily. ``max_burst`` 1: one sample per wake-up, every late wake-up slips.
    """

    def __init__(self, start: float, period: float, max_burst: int = 1):
        if period <= 0 or max_burst < 1:
            raise ValueError("period must be > 0 and max_burst >= 1")
        self.start = float(start)
        self.period = float(period)
        self.max_burst = int(max_burst)
        self.slip = 0.0
        self.slipped = 0

    def deadline(self, k: int) -> float:
        """Wall time sample k is due at."""
        return self.start + self.slip + k * self.period

    def due(self, now: float, k: int) -> int:
        """Samples to run now, the next being sample k."""
        late = now - self.deadline(k)
        if late < 0:
            return 0
        n = int(late // self.period) + 1
        if n > self.max_burst:
            surplus = n - self.max_burst
            self.slip += surplus * self.period
            self.slipped += surplus
            n = self.max_burst
        return n


class Histogram:
    """Counts of non-negative values in bins of ``resolution`` seconds up to ``limit``
    (beyond it: one overflow bin): percentiles of a run of any length in fixed memory.
    A percentile is the middle of the bin that holds its rank (within one resolution of
    the exact value, a value on a bin edge may fall either side); a rank in the overflow bin is the largest value seen. The bins are
    allocated zeroed and only the pages of bins hit are touched."""

    def __init__(self, resolution: float, limit: float):
        self.resolution = resolution
        self.bins = int(math.ceil(limit / resolution))
        self.counts = np.zeros(self.bins + 1, dtype=np.int32)
        self.count = 0
        self.max = -math.inf

    def add(self, value: float) -> None:
        i = int(value / self.resolution) if value > 0.0 else 0
        self.counts[i if i < self.bins else self.bins] += 1
        self.count += 1
        if value > self.max:
            self.max = value

    def percentiles(self, *qs: float) -> list[float]:
        """The q-th percentiles (0-100) of the values added (nan if none)."""
        if not self.count:
            return [math.nan] * len(qs)
        upto = np.cumsum(self.counts)
        out = []
        for q in qs:
            i = int(np.searchsorted(upto, max(1, math.ceil(q / 100.0 * self.count))))
            out.append(self.max if i >= self.bins else min((i + 0.5) * self.resolution, self.max))
        return out


class LoopTimer:
    """Statistics of the wall-clock tick instants of a periodic loop, kept as running sums,
    extremes, counts and histograms: memory does not grow with the number of ticks (a
    session of an hour, issue #34), and :meth:`summary` costs the same at any time.

    A tick is *late* when it comes more than 1.5 periods after the previous one (a missed
    deadline); jitter is |measured period - nominal period|. Given each tick's deadline
    (``tick(wall, deadline)``, :class:`DeadlineSchedule`), it also reports the lateness
    against the wall clock (start of the sample minus its deadline), and a tick is late
    when it started more than one period after its deadline. Percentiles are within
    :data:`RESOLUTION` (:class:`Histogram`).
    """

    RESOLUTION = 1e-6          # bin width of the jitter and lateness percentiles [s]
    LIMIT = 0.05               # percentiles above this are the maximum [s]

    def __init__(self, nominal_period: float):
        self.nominal = nominal_period
        self.ticks = 0
        self.last: float | None = None
        self.dt_mean = self.dt_m2 = self.jitter_sum = 0.0     # Welford's running moments
        self.dt_max = -math.inf
        self.missed = 0                     # gaps over 1.5 periods
        self.jitter = Histogram(self.RESOLUTION, self.LIMIT)
        self.lateness = Histogram(self.RESOLUTION, self.LIMIT)
        self.late = 0                       # started more than one period after the deadline

    def tick(self, wall_s: float, deadline_s: float | None = None) -> None:
        if self.last is not None:
            dt = wall_s - self.last
            step = dt - self.dt_mean
            self.dt_mean += step / self.ticks           # self.ticks - 1 periods so far + 1
            self.dt_m2 += step * (dt - self.dt_mean)
            if dt > self.dt_max:
                self.dt_max = dt
            j = abs(dt - self.nominal)
            self.jitter_sum += j
            self.jitter.add(j)
            self.missed += dt > 1.5 * self.nominal
        self.last = wall_s
        self.ticks += 1
        if deadline_s is not None:
            late = wall_s - deadline_s
            self.lateness.add(late)
            self.late += late > self.nominal

    def summary(self) -> dict:
        """Mean/std/max of the measured periods, jitter statistics and late ticks."""
        if self.ticks < 3:
            return {"ticks": self.ticks}
        n = self.ticks - 1
        out = {
            "ticks": self.ticks,
            "period_mean_ms": float(self.dt_mean * 1e3),
            "period_std_ms": float(math.sqrt(self.dt_m2 / n) * 1e3),
            "period_max_ms": float(self.dt_max * 1e3),
            "jitter_mean_ms": float(self.jitter_sum / n * 1e3),
            "jitter_p99_ms": float(self.jitter.percentiles(99)[0] * 1e3),
            "jitter_max_ms": float(self.jitter.max * 1e3),
            "late_ticks": int(self.missed),
        }
        if self.lateness.count == self.ticks:
            p50, p99 = self.lateness.percentiles(50, 99)
            out.update({
                "lateness_p50_ms": float(p50 * 1e3),
                "lateness_p99_ms": float(p99 * 1e3),
                "lateness_max_ms": float(self.lateness.max * 1e3),
                "late_ticks": int(self.late),
            })
        return out


class RealTimeFactorWatch:
    """The real-time factor of a realtime loop over the last ``window`` wall seconds:
    simulated time advanced / wall time passed, from marks (wall, sample index). It is
    judged only once a whole window has passed, and not before ``grace_until`` (start-up).
    """

    def __init__(self, period: float, window: float, minimum: float, grace_until: float):
        self.period = period
        self.window = window
        self.minimum = minimum
        self.grace_until = grace_until
        self.marks: deque[tuple[float, int]] = deque()

    def below(self, wall: float, k: int) -> tuple[float, float] | None:
        """(factor, seconds it spans) when the factor is below ``minimum`` (0: never),
        else None."""
        self.marks.append((wall, k))
        while len(self.marks) > 2 and wall - self.marks[1][0] >= self.window:
            self.marks.popleft()
        then, k_then = self.marks[0]
        if self.minimum <= 0 or wall - then < self.window or then < self.grace_until:
            return None
        rtf = (k - k_then) * self.period / (wall - then)
        return (rtf, wall - then) if rtf < self.minimum else None
