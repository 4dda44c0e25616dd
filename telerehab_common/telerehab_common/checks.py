"""Validation of incoming message contents. No ROS."""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["InputError", "finite_vector", "stamp_ns", "set_stamp"]


class InputError(ValueError):
    """An incoming message that cannot be used (message is one line, ``kind`` a short key)."""

    def __init__(self, message: str, kind: str = "invalid"):
        super().__init__(message)
        self.kind = kind


def finite_vector(values: Sequence[float], n: int, what: str) -> np.ndarray:
    """``values`` as a float array of length ``n`` with finite entries, or InputError."""
    if len(values) != n:
        raise InputError(f"{what}: expected {n} values, got {len(values)}", "length")
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: non-finite value {arr.tolist()}", "non-finite")
    return arr


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def set_stamp(time_msg, ns: int) -> None:
    """Integer nanoseconds -> builtin_interfaces/Time (or Duration), in place."""
    time_msg.sec, time_msg.nanosec = divmod(int(ns), 1_000_000_000)
