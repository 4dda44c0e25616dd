"""The configuration error of the channel laws (one-line messages)."""
from __future__ import annotations

__all__ = ["ChannelConfigError", "check"]


class ChannelConfigError(ValueError):
    """Bad channel configuration (law parameters, trace file, policy); one-line message."""


def check(cond: bool, msg: str) -> None:
    """Raise ChannelConfigError(msg) unless cond."""
    if not cond:
        raise ChannelConfigError(msg)
