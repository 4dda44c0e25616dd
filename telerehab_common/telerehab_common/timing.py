"""Sample grid of a run and loop-timing statistics. No ROS."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SampleGrid", "LoopTimer"]


@dataclass(frozen=True)
class SampleGrid:
    """Sample k of a run is stamped epoch + k * period (integer nanoseconds everywhere).

    Every node derives stamps and times from the same integers, so a stamp identifies a
    sample exactly (no float comparisons) and t_k = k * period is bit-identical in the
    plant, the reference, the controller and an in-process run.
    """

    epoch_ns: int
    period_ns: int

    @classmethod
    def of(cls, epoch_ns: int, period_s: float) -> "SampleGrid":
        return cls(int(epoch_ns), int(round(period_s * 1e9)))

    @property
    def period(self) -> float:
        return self.period_ns * 1e-9

    def stamp(self, k: int) -> int:
        return self.epoch_ns + k * self.period_ns

    def tick(self, stamp_ns: int) -> int:
        """Nearest sample index of a stamp."""
        return (stamp_ns - self.epoch_ns + self.period_ns // 2) // self.period_ns

    def time(self, k: int) -> float:
        """t_k of sample k in seconds since the epoch."""
        return k * self.period

    def steps(self, duration_s: float) -> int:
        return int(round(duration_s / self.period))


class LoopTimer:
    """Collects wall-clock tick instants of a periodic loop; reports period and jitter.

    A tick is *late* when it comes more than 1.5 periods after the previous one (a missed
    deadline); jitter is |measured period - nominal period|.
    """

    def __init__(self, nominal_period: float):
        self.nominal = nominal_period
        self.instants: list[float] = []

    def tick(self, wall_s: float) -> None:
        self.instants.append(wall_s)

    def summary(self) -> dict:
        """Mean/std/max of the measured periods, jitter statistics and late ticks."""
        t = np.asarray(self.instants)
        if t.size < 3:
            return {"ticks": int(t.size)}
        dt = np.diff(t)
        jitter = np.abs(dt - self.nominal)
        return {
            "ticks": int(t.size),
            "period_mean_ms": float(dt.mean() * 1e3),
            "period_std_ms": float(dt.std() * 1e3),
            "period_max_ms": float(dt.max() * 1e3),
            "jitter_mean_ms": float(jitter.mean() * 1e3),
            "jitter_p99_ms": float(np.percentile(jitter, 99) * 1e3),
            "jitter_max_ms": float(jitter.max() * 1e3),
            "late_ticks": int(np.count_nonzero(dt > 1.5 * self.nominal)),
        }
