"""Reference trajectories of sections 5.4-5.5 (eq. 5.49-5.51, Tables 5.1 and 5.6). No ROS.

Each joint oscillates q_d = A sin(w t - pi/2) + offset for a whole number of periods that
fits the adaptation period (48 s), holds at the trough, then climbs in increments. The
increments are minimum-jerk ramps: the thesis calls them "progressive" and its tracking
errors (a few degrees at most) rule out true steps (docs/assumptions.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["JointProfile", "Trajectory", "Sample"]


@dataclass(frozen=True)
class JointProfile:
    """Timing and shape of one joint's reference (angles in rad, times in s)."""

    amplitude: float = math.pi / 4
    frequency: float = math.pi / 4
    offset: float = math.pi / 4
    oscillation_end: float = 48.0
    step_start: float = 60.0
    step_count: int = 4
    step_size: float = math.radians(22.5)
    step_interval: float = 8.5
    step_ramp: float = 4.0

    @cached_property
    def oscillation_stop(self) -> float:
        """End of the last whole period inside [0, oscillation_end] (q_d at its trough)."""
        period = 2.0 * math.pi / self.frequency
        return math.floor(self.oscillation_end / period + 1e-9) * period


@dataclass
class Sample:
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _min_jerk(s: float) -> tuple[float, float, float]:
    """Position, first and second derivative of 10 s^3 - 15 s^4 + 6 s^5 on [0, 1]."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    return (10 * s**3 - 15 * s**4 + 6 * s**5,
            30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


class Trajectory:
    """q_d(t), q_d'(t), q_d''(t) for every joint; a pure function of time."""

    def __init__(self, profiles: list[JointProfile]):
        if not profiles:
            raise ValueError("a trajectory needs at least one joint profile")
        self.profiles = list(profiles)

    @property
    def n_joints(self) -> int:
        return len(self.profiles)

    @staticmethod
    def _joint(p: JointProfile, t: float) -> tuple[float, float, float]:
        if t < p.oscillation_stop:                                    # (5.49)-(5.51)
            phase = p.frequency * t - math.pi / 2
            return (p.amplitude * math.sin(phase) + p.offset,
                    p.amplitude * p.frequency * math.cos(phase),
                    -p.amplitude * p.frequency**2 * math.sin(phase))
        q, qd, qdd = p.offset - p.amplitude, 0.0, 0.0                 # hold at the trough
        for k in range(p.step_count):
            t0 = p.step_start + k * p.step_interval
            s, ds, dds = _min_jerk((t - t0) / p.step_ramp)
            q += p.step_size * s
            qd += p.step_size * ds / p.step_ramp
            qdd += p.step_size * dds / p.step_ramp**2
        return q, qd, qdd

    def sample(self, t: float) -> Sample:
        q, qd, qdd = zip(*[self._joint(p, t) for p in self.profiles])
        return Sample(np.array(q, dtype=float), np.array(qd, dtype=float),
                      np.array(qdd, dtype=float))

    def samples(self, times) -> list[Sample]:
        """:meth:`sample` of each of ``times`` (a chunk), the same numbers, from one array
        (each Sample's vectors are views into it)."""
        a = np.array([[self._joint(p, t) for p in self.profiles] for t in times], dtype=float)
        return [Sample(r[0], r[1], r[2]) for r in a.reshape(-1, len(self.profiles), 3)
                .transpose(0, 2, 1).copy()]
