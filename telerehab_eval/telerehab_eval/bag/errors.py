"""The one error of the bag package and its one-line messages."""
from __future__ import annotations

__all__ = ["BagError", "first_line"]


class BagError(Exception):
    """A bag that cannot be written, read or repaired (message is one line)."""


def first_line(exc: BaseException) -> str:
    """First line of an exception's message (its type name if it has none)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
