"""What a per-sample core needs from whoever runs it, a node or the in-process engine. No ROS.

A core (ControllerCore, SynthesisCore, ...) owns a node's sample sequencing: the stamp
join, stale and bad-sample rejection, dt, the hold before anything arrived, the sources,
gates and peer-lost handling, and the call of the law. It is handed decoded inputs and
returns what to publish; the clocks and the log come from its :class:`Host`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["Host"]


def _drop(*_args) -> None:
    return None


@dataclass
class Host:
    """Clocks and log of a core.

    ``now_ns``: the node's clock (simulated time in lockstep), for the future-stamp check;
    ``wall``: steady seconds, for peer liveness; ``rejected(key, text)``: a refused input
    (the node throttles per key); ``info``, ``warning``, ``error``: one line each.
    """

    now_ns: Callable[[], int]
    wall: Callable[[], float] = time.monotonic
    rejected: Callable[[str, str], None] = _drop
    info: Callable[[str], None] = _drop
    warning: Callable[[str], None] = _drop
    error: Callable[[str], None] = _drop
    lines: list = field(default_factory=list)

    @classmethod
    def collecting(cls, now_ns: Callable[[], int], wall: Callable[[], float] = time.monotonic):
        """A host that keeps every line in ``lines`` (the engine, tests)."""
        host = cls(now_ns, wall)
        host.rejected = lambda key, text: host.lines.append(("rejected", text))
        host.info = lambda text: host.lines.append(("info", text))
        host.warning = lambda text: host.lines.append(("warning", text))
        host.error = lambda text: host.lines.append(("error", text))
        return host
