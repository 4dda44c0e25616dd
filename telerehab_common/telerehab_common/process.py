"""Child-process helpers for launchers and tests. No ROS."""
from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["die_with_parent", "set_fifo_priority"]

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


def set_fifo_priority(priority: int) -> str | None:
    """Put every thread of this process (the executor and the middleware's receive
    threads) under SCHED_FIFO at ``priority``, as ros2_control's controller_manager does
    for its loop. Returns None on success, else a one-line reason (no privilege, not
    Linux); the process then keeps the normal scheduler.

    Linux caps realtime threads at sched_rt_runtime_us (95 % by default), so a runaway
    loop cannot freeze the machine.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    param = os.sched_param(int(priority))
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:
            continue              # a thread that ended meanwhile
        except OSError as exc:
            return f"SCHED_FIFO priority {priority} refused ({exc.strerror}); " \
                   "grant CAP_SYS_NICE or an rtprio limit (limits.conf) for a realtime loop"
    return None
