"""Thesis performance metrics (eq. 4.23-4.26), computed incrementally. No ROS.

The same accumulator scores a run live (evaluator node), offline from a bag and in
in-process runs, so the numbers agree to the last bit when fed the same samples in the
same order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["JointMetrics", "TrackingScore"]


@dataclass
class JointMetrics:
    """Per-joint results in report units (degrees, N m)."""

    name: str
    xi_max_deg: float
    xi_rmse_deg: float
    q_imp_max_deg: float
    q_imp_min_deg: float
    samples: int
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"name": self.name, "xi_max_deg": self.xi_max_deg, "xi_rmse_deg": self.xi_rmse_deg,
             "q_imp_max_deg": self.q_imp_max_deg, "q_imp_min_deg": self.q_imp_min_deg,
             "samples": self.samples}
        d.update(self.extra)
        return d


def impedance_error(q: np.ndarray, q_imp: np.ndarray) -> np.ndarray:
    """xi~ = q - q_d,imp, eq. (5.13)."""
    return np.asarray(q, dtype=float) - np.asarray(q_imp, dtype=float)


class TrackingScore:
    """xi~_max = max |xi~| (4.24) and xi~_RMSE = sqrt(mean xi~^2) (4.23) per joint.

    Fed one sample at a time with the measured position q and the controller's q_d,imp of
    the same stamp; also tracks the range of q_d,imp.
    """

    def __init__(self, names: list[str]):
        self.names = list(names)
        n = len(self.names)
        self.count = 0
        self.sum_sq = np.zeros(n)
        self.abs_max = np.zeros(n)
        self.imp_max = np.full(n, -np.inf)
        self.imp_min = np.full(n, np.inf)

    def update(self, q, q_imp) -> None:
        xi = impedance_error(q, q_imp)
        self.count += 1
        self.sum_sq += xi * xi
        self.abs_max = np.maximum(self.abs_max, np.abs(xi))
        self.imp_max = np.maximum(self.imp_max, q_imp)
        self.imp_min = np.minimum(self.imp_min, q_imp)

    def result(self) -> list[JointMetrics]:
        out = []
        for i, name in enumerate(self.names):
            if self.count:
                rmse = math.sqrt(self.sum_sq[i] / self.count)
                out.append(JointMetrics(name, math.degrees(self.abs_max[i]), math.degrees(rmse),
                                        math.degrees(self.imp_max[i]), math.degrees(self.imp_min[i]),
                                        self.count))
            else:
                nan = float("nan")
                out.append(JointMetrics(name, nan, nan, nan, nan, 0))
        return out
