"""The delay line of one channel direction: holds items until stamp + delay and releases
them by a reordering policy."""
from __future__ import annotations

import heapq
import itertools
from typing import Any, Optional

from .errors import check

__all__ = ["DelayLine", "POLICIES"]

POLICIES = ("stamp_order", "drop_late")


class DelayLine:
    """Holds items until stamp + delay (integer ns) and releases them by a reordering policy.

    * ``'drop_late'``: an item is due at its own release = stamp + delay. Due items come out
      in release order (ties by stamp); an item whose stamp is older than the last delivered
      stamp (it was overtaken) is dropped and counted in ``dropped_late``. Every delivered
      item has exactly its requested delay.
    * ``'stamp_order'``: an item is due when its own release has passed *and* every
      earlier-stamped item pushed so far has been released; its release is then
      max(own release, release of its predecessor), so delivery order = stamp order and the
      effective delay can exceed the requested one. No drops, except an item pushed with a
      stamp older than one already delivered (input out of order), which is dropped late.

    ``pop_due`` returns (release_ns, stamp_ns, item) with that release (= stamp + delay, the
    arrival time); the receiver sample that uses it is the first t_k >= release_ns
    (``LockstepStream``), and in realtime the node's timer fires at ``next_release_ns()``.
    """

    def __init__(self, policy: str):
        check(policy in POLICIES, f"unknown reordering policy {policy!r}, expected one of {POLICIES}")
        self.policy = policy
        self._heap: list[tuple[int, int, int, int, int, Any]] = []  # key0, key1, seq, release, stamp, item
        self._seq = itertools.count()
        self.last_stamp_ns: Optional[int] = None
        self.last_release_ns: Optional[int] = None
        self.dropped_late = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, stamp_ns: int, delay_ns: int, item: Any) -> int:
        """Schedule item at stamp_ns + delay_ns (delay_ns >= 0); returns the requested release.

        With 'stamp_order', an item older than the last delivered stamp is dropped here.
        """
        if delay_ns < 0:
            raise ValueError(f"delay_ns must be >= 0, got {delay_ns}")
        stamp_ns, release = int(stamp_ns), int(stamp_ns) + int(delay_ns)
        if self.policy == "stamp_order" and self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.dropped_late += 1  # can never be delivered in stamp order: drop now, block nothing
            return release
        key = (release, stamp_ns) if self.policy == "drop_late" else (stamp_ns, release)
        heapq.heappush(self._heap, (key[0], key[1], next(self._seq), release, stamp_ns, item))
        return release

    def next_release_ns(self) -> Optional[int]:
        """Earliest time at which pop_due can return something (None if empty)."""
        if not self._heap:
            return None
        release = self._heap[0][3]
        if self.policy == "stamp_order" and self.last_release_ns is not None:
            release = max(release, self.last_release_ns)
        return release

    def pop_due(self, now_ns: int) -> list[tuple[int, int, Any]]:
        """Everything due at now_ns, in delivery order; overtaken items are dropped (counted)."""
        out: list[tuple[int, int, Any]] = []
        heap = self._heap
        while heap and heap[0][3] <= now_ns:
            _, _, _, release, stamp, item = heapq.heappop(heap)
            if self.last_stamp_ns is not None and stamp < self.last_stamp_ns:
                self.dropped_late += 1
                continue
            if self.policy == "stamp_order" and self.last_release_ns is not None:
                release = max(release, self.last_release_ns)
            self.last_stamp_ns = stamp
            self.last_release_ns = release
            out.append((release, stamp, item))
        return out
