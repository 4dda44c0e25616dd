"""StampJoin: pairs the messages of several topics that belong to one sample."""
from __future__ import annotations

from typing import Any, Optional

__all__ = ["StampJoin", "MISSING"]

MISSING = object()   # a StampJoin part that never came


class StampJoin:
    """Pairs the messages of ``parts`` topics that carry the same sample stamp.

    Each topic's stamps must increase (a repeated or older one is refused). A stamp is
    resolved, in stamp order, when every topic delivered it, or when the others have moved
    past it: then the absent parts are MISSING. A part value None (refused content) is kept
    as None. ``max_pending`` bounds the unresolved stamps (the oldest are resolved first).
    """

    def __init__(self, parts: int = 2, max_pending: int = 10_000):
        self.parts = parts
        self.max_pending = max_pending
        self._last: list[Optional[int]] = [None] * parts
        self._pending: dict[int, list] = {}

    def add(self, part: int, stamp_ns: int,
            value: Any) -> tuple[list[tuple[int, tuple]], Optional[str]]:
        """Add one message; returns the stamps it resolves [(stamp, parts)] and a refusal reason."""
        reason = self._put(part, int(stamp_ns), value)
        return ([], reason) if reason else (self._resolve(), None)

    def add_all(self, stamp_ns: int, values) -> tuple[list[tuple[int, tuple]], Optional[str]]:
        """Every part of one stamp at once (``values`` in part order), as :meth:`add` takes
        each, resolved once; the reason is the first refused part's."""
        stamp_ns, reasons = int(stamp_ns), []
        for part, value in enumerate(values):
            reason = self._put(part, stamp_ns, value)
            if reason:
                reasons.append(reason)
        return self._resolve(), (reasons[0] if reasons else None)

    def _put(self, part: int, stamp_ns: int, value) -> Optional[str]:
        last = self._last[part]
        if last is not None and stamp_ns <= last:
            return f"stamp {stamp_ns} ns is not after the previous one ({last} ns)"
        self._last[part] = stamp_ns
        self._pending.setdefault(stamp_ns, [MISSING] * self.parts)[part] = value
        return None

    def _resolve(self) -> list[tuple[int, tuple]]:
        out = []
        pending, last = self._pending, self._last
        for stamp in sorted(pending) if len(pending) > 1 else list(pending):
            values = pending[stamp]
            done = True
            for v, lp in zip(values, last):
                if v is MISSING and (lp is None or lp <= stamp):
                    done = False
                    break
            if not done and len(pending) <= self.max_pending:
                break
            out.append((stamp, tuple(pending.pop(stamp))))
        return out
