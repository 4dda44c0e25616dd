"""Child-process helpers for launchers and tests. No ROS."""
from __future__ import annotations

import ctypes
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM):
    """A ``preexec_fn`` that makes the child receive ``sig`` when its parent dies.

    A launcher killed with SIGKILL cannot stop its nodes; with this the kernel does
    (Linux prctl PR_SET_PDEATHSIG; kept across exec, so across rclpy's re-exec too).
    Elsewhere it does nothing.
    """
    def _set() -> None:
        if sys.platform.startswith("linux"):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    return _set
