"""Therapist input: a device axis -> the therapist torque, and the clip of every published
tau_t. No ROS."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

__all__ = ["AxisMap", "axis_torques", "clip_torque", "out_of_range"]


@dataclass(frozen=True)
class AxisMap:
    """Raw axis value -> therapist torque: [minimum, maximum] -> [-1, 1], dead zone,
    sign, gain [Nm at full deflection], clip to +-torque_max."""

    gain: float
    torque_max: float
    sign: float = 1.0
    dead_zone: float = 0.0
    minimum: float = -1.0
    maximum: float = 1.0

    def with_range(self, minimum: float, maximum: float) -> "AxisMap":
        return replace(self, minimum=float(minimum), maximum=float(maximum))

    def accepts(self, raw) -> bool:
        """Whether ``raw`` is a deflection: a finite value within [minimum, maximum]. Outside
        the device's range (1e30 on a Joy axis) it is refused like NaN, never full gain."""
        x = float(raw)
        return math.isfinite(x) and self.minimum <= x <= self.maximum

    def deflection(self, raw) -> float:
        """Deflection in [-1, 1]: zero inside the dead zone, rescaled outside so that it is
        continuous and reaches +-1 at the range ends; zero for a missing, non-finite or
        out-of-range value (:meth:`accepts`)."""
        if raw is None or self.maximum <= self.minimum or not self.accepts(raw):
            return 0.0
        x = float(raw)
        u = min(1.0, max(-1.0, 2.0 * (x - self.minimum) / (self.maximum - self.minimum) - 1.0))
        a = abs(u)
        if a <= self.dead_zone:
            return 0.0
        return math.copysign((a - self.dead_zone) / (1.0 - self.dead_zone), u)

    def torque(self, raw) -> float:
        """sign * gain * deflection, within +-torque_max."""
        tau = self.sign * self.gain * self.deflection(raw)
        return min(self.torque_max, max(-self.torque_max, tau))


def axis_torques(maps: Sequence[AxisMap], raw: Sequence) -> np.ndarray:
    """Torque per joint of the raw axis values (None: no value yet -> 0)."""
    return np.array([m.torque(v) for m, v in zip(maps, raw)], dtype=float)


def out_of_range(maps: Sequence[AxisMap], raw: Sequence) -> list[int]:
    """Indices of the raw values (not None) that ``maps`` refuse (AxisMap.accepts)."""
    return [i for i, (m, v) in enumerate(zip(maps, raw)) if v is not None and not m.accepts(v)]


def clip_torque(tau, torque_max) -> np.ndarray:
    """``tau`` within +-torque_max, non-finite entries zero: what may be published. (np.clip's
    arithmetic on plain floats: this runs every sample, on one or two joints.)"""
    tau = np.asarray(tau, dtype=float)
    limits = np.asarray(torque_max, dtype=float)
    if limits.shape != tau.shape:
        limits = np.broadcast_to(limits, tau.shape)
    return np.array([min(max(x, -m), m) if math.isfinite(x) else 0.0
                     for x, m in zip(tau.ravel().tolist(), limits.ravel().tolist())],
                    dtype=float).reshape(tau.shape)
