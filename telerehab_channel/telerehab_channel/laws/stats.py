"""Counters and the applied-delay summary of one channel direction."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["ChannelStats"]


@dataclass
class ChannelStats:
    """Counters and applied-delay summary (release - stamp of delivered items, seconds).

    received counts every message entering the channel (lost ones included), so
    received = delivered + dropped_loss + dropped_late + still pending. ``clipped`` counts
    delays clipped by the bound. Delay fields are NaN before the first delivery.
    """

    received: int = 0
    delivered: int = 0
    dropped_loss: int = 0
    dropped_late: int = 0
    clipped: int = 0
    _sum_ns: int = field(default=0, repr=False)
    _min_ns: Optional[int] = field(default=None, repr=False)
    _max_ns: Optional[int] = field(default=None, repr=False)
    _last_ns: Optional[int] = field(default=None, repr=False)

    def record_delivery(self, stamp_ns: int, release_ns: int) -> None:
        """One delivered item; its applied delay is release_ns - stamp_ns."""
        d = int(release_ns) - int(stamp_ns)
        self.delivered += 1
        self._sum_ns += d
        if self._min_ns is None or d < self._min_ns:
            self._min_ns = d
        if self._max_ns is None or d > self._max_ns:
            self._max_ns = d
        self._last_ns = d

    @staticmethod
    def _s(ns: Optional[int]) -> float:
        return math.nan if ns is None else ns * 1e-9

    @property
    def delay_min(self) -> float:
        return self._s(self._min_ns)

    @property
    def delay_max(self) -> float:
        return self._s(self._max_ns)

    @property
    def delay_last(self) -> float:
        return self._s(self._last_ns)

    @property
    def delay_mean(self) -> float:
        return self._sum_ns * 1e-9 / self.delivered if self.delivered else math.nan

    def as_dict(self) -> dict:
        return {
            "received": self.received,
            "delivered": self.delivered,
            "dropped_loss": self.dropped_loss,
            "dropped_late": self.dropped_late,
            "clipped": self.clipped,
            "delay_min": self.delay_min,
            "delay_mean": self.delay_mean,
            "delay_max": self.delay_max,
            "delay_last": self.delay_last,
        }
