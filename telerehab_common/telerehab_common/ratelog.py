"""Rate-limited error logging keyed by the kind of problem. No ROS."""
from __future__ import annotations

import time

__all__ = ["KeyedThrottle"]


class KeyedThrottle:
    """Log each kind of message at most once per ``period`` (a new kind always logs).

    rclpy's ``throttle_duration_sec`` throttles per call site, which would hide a second,
    different reason behind the first one.
    """

    def __init__(self, log, period: float = 1.0):
        self.log = log
        self.period = period
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, key: str, message: str) -> None:
        now = time.monotonic()
        if now - self.last.get(key, -1e9) >= self.period:
            extra = self.suppressed.pop(key, 0)
            self.log(message + (f" ({extra} more since the last report)" if extra else ""))
            self.last[key] = now
        else:
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
