"""Child-process helpers for launchers and tests. No ROS."""
from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import resource
import signal
import struct
import sys
import threading

__all__ = ["freeze_garbage_collector", "collector_frozen", "FULL_COLLECTION_THRESHOLD",
           "die_with_parent",
           "fifo_allowed", "set_fifo_priority", "limit_rttime", "set_normal_scheduler",
           "RTTIME_EXIT_CODE", "hold_cpu_latency", "CPU_LATENCY_DEVICE"]

_PR_SET_PDEATHSIG = 1
_REALTIME = {getattr(os, "SCHED_FIFO", 1), getattr(os, "SCHED_RR", 2)}
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)

RTTIME_EXIT_CODE = 128 + int(getattr(signal, "SIGXCPU", 24))
"""Exit code of a process whose SIGXCPU handler (installed by :func:`limit_rttime`) stopped
it: 152 on Linux, what a shell reports for a process killed by SIGXCPU."""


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


FULL_COLLECTION_THRESHOLD = 1_000_000
"""Generation-2 threshold once frozen: full collections wait for a million young ones
(hours at 1 kHz), so none falls inside a run."""


def freeze_garbage_collector() -> int:
    """Collect once, then move every object this process holds into the collector's
    permanent generation (:func:`gc.freeze`) and keep full collections out of the run
    (:data:`FULL_COLLECTION_THRESHOLD`). The young generations still collect the cycles of
    short-lived objects. Returns the number of frozen objects.

    Why: a full collection walks every tracked object (a site container holds ~100 000 after
    importing rclpy, numpy and the laws) and took 28-65 ms in a realtime bilateral run,
    dozens of 1 ms samples (docs/design.md "Garbage collection"). Objects frozen here are
    never freed, which is what start-up objects of a node process are anyway.
    """
    gc.collect()
    gc.freeze()
    young0, young1, _ = gc.get_threshold()
    gc.set_threshold(young0, young1, FULL_COLLECTION_THRESHOLD)
    return gc.get_freeze_count()


@contextlib.contextmanager
def collector_frozen():
    """For one in-process run (also a decorator): the objects the process holds when it
    begins go to the collector's permanent generation and come back when it ends, so no
    collection inside the run walks them. Why: after numba and the laws are loaded a full
    collection walks ~110 000 objects, 32-38 ms (docs/design.md "Garbage collection").
    Nothing is kept: unlike :func:`freeze_garbage_collector` it
    neither collects first nor raises a threshold, and in a process that froze its heap
    already (a node process) it leaves it as it is."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def fifo_allowed() -> bool:
    """Whether this process may use SCHED_FIFO (tried at priority 1 on the calling thread,
    then put back on the normal scheduler)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, OSError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def set_fifo_priority(priority: int, rttime_soft: float | None = 0.5,
                      rttime_hard: float | None = 1.0) -> str | None:
    """Put every thread of this process (the executor and the middleware's receive
    threads) under SCHED_FIFO at ``priority``, as ros2_control's controller_manager does
    for its loop. Returns None on success, else a one-line reason (no privilege, not
    Linux); the process then keeps the normal scheduler.

    Before that it caps, with :func:`limit_rttime`, how long a realtime thread of this
    process may run without a blocking system call: ``rttime_soft`` seconds (SIGXCPU: the
    process demotes itself to the normal scheduler, writes one ``error:`` line on stderr
    and exits with :data:`RTTIME_EXIT_CODE`) and ``rttime_hard`` seconds (SIGKILL from the
    kernel, for a loop that never returns to Python). None leaves that limit as it is.

    What this catches: a thread that spins without ever blocking (a ``while`` loop around
    a non-blocking poll, ``time.sleep(0)``, ``os.sched_yield()``: none of them blocks).
    What it does not: a node that blocks briefly every tick (its wait set, a 0.1 ms sleep)
    but still takes ~100 % of the cores because its loop cannot keep up. Every blocking
    call resets the RLIMIT_RTTIME counter, so such a node runs forever, and Linux's
    realtime cap (sched_rt_runtime_us 95 %, the fair server on newer kernels) does not save
    the host: measured on 2 cores, a normal process then waited up to 1.8 s at a time for
    the CPU (load > 100 was seen). That is what
    :class:`telerehab_common.host_guard.HostGuard` in the launcher is for.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    reason = limit_rttime(rttime_soft, rttime_hard)
    if reason:
        return reason            # never realtime without the safety net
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


def limit_rttime(soft: float | None = 0.5, hard: float | None = 1.0) -> str | None:
    """Set RLIMIT_RTTIME of this process: the CPU time (here in seconds) a thread under a
    realtime policy may use without a blocking system call. Returns None, or a one-line
    reason when the limit cannot be set (not Linux).

    The hard limit only ever goes down: one above the current hard limit (which only
    CAP_SYS_RESOURCE could raise) is clamped to it, and the soft limit to the hard one.
    At the soft limit the kernel sends SIGXCPU (again every second while the thread still
    runs realtime), at the hard limit SIGKILL. Called from the main thread, and unless
    SIGXCPU already has a handler, it installs one that demotes every thread of the
    process to SCHED_OTHER (the machine is fair again, the hard limit no longer applies),
    writes one line ``error: a realtime thread ran S s of CPU without blocking
    (RLIMIT_RTTIME) ...`` on stderr and raises ``SystemExit(RTTIME_EXIT_CODE)`` in the main
    thread, so the node shuts down through its ``finally`` blocks. The handler runs when
    the main thread next executes Python; a thread that never does gets the kernel's
    SIGKILL at ``hard``. Limits are inherited by forked children.
    """
    if soft is None and hard is None:
        return None
    if not hasattr(resource, "RLIMIT_RTTIME"):
        return "RLIMIT_RTTIME is not available on this platform"
    inf = resource.RLIM_INFINITY
    cur_soft, cur_hard = resource.getrlimit(resource.RLIMIT_RTTIME)
    new_hard = cur_hard if hard is None else _us(hard)
    if cur_hard != inf and (new_hard == inf or new_hard > cur_hard):
        new_hard = cur_hard
    new_soft = cur_soft if soft is None else _us(soft)
    if new_hard != inf and (new_soft == inf or new_soft > new_hard):
        new_soft = new_hard
    try:
        resource.setrlimit(resource.RLIMIT_RTTIME, (new_soft, new_hard))
    except (OSError, ValueError) as exc:
        return f"RLIMIT_RTTIME ({new_soft}, {new_hard}) us refused ({exc})"
    if (soft is not None and threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGXCPU) in (signal.SIG_DFL, None)):
        seconds = new_soft / 1e6

        def _on_xcpu(signum, frame) -> None:
            set_normal_scheduler()
            os.write(2, (f"error: a realtime thread ran {seconds:g} s of CPU without blocking "
                         "(RLIMIT_RTTIME: its loop never waits); demoted to the normal "
                         "scheduler and stopping\n").encode())
            signal.signal(signal.SIGXCPU, signal.SIG_DFL)
            raise SystemExit(RTTIME_EXIT_CODE)
        signal.signal(signal.SIGXCPU, _on_xcpu)
    return None


def _us(seconds: float) -> int:
    us = int(round(float(seconds) * 1e6))
    if us <= 0:
        raise ValueError(f"RLIMIT_RTTIME must be positive, got {seconds!r} s")
    return us


def set_normal_scheduler(pid: int = 0, skip: tuple[int, ...] | frozenset[int] = ()) -> int:
    """Put every thread of process ``pid`` (0: this process) that runs SCHED_FIFO or
    SCHED_RR back on SCHED_OTHER, except the thread ids in ``skip``. Rescans until no
    realtime thread is left (a thread created meanwhile by a still realtime thread
    inherits its policy). Never raises: a process or thread that is gone is skipped.
    Returns the number of realtime threads it could not demote (0 on success; >0 only
    without the privilege to change another user's process).
    """
    pid = pid or os.getpid()
    skip = frozenset(skip)
    failed: set[int] = set()
    for _ in range(8):
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:
            return 0              # the process is gone (or this is not Linux)
        changed = False
        for tid in tids:
            if tid in skip or tid in failed:
                continue
            try:
                if (os.sched_getscheduler(tid) & ~_RESET_ON_FORK) not in _REALTIME:
                    continue
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                changed = True
            except ProcessLookupError:
                continue
            except OSError:
                failed.add(tid)
        if not changed:
            break
    return len(failed)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
_held_latency: list[int] = []     # the open requests of this process (closed at its exit)


def hold_cpu_latency(microseconds: int, device: str = CPU_LATENCY_DEVICE) -> str | None:
    """Ask Linux's PM QoS for a CPU wake-up latency of at most ``microseconds`` while this
    process lives, as cyclictest and realtime ROS 2 setups do: with 0 an idle CPU polls
    instead of halting (here a VM's vCPU halts on idle, and a loop that sleeps between its
    samples then needed 1.4-1.6x the CPU per sample: docs/results.md "Issue #20"). The
    request holds while its file stays open, so it ends with the process however it
    ends. Returns None on success, else a one-line reason (no such device, no permission);
    nothing changes then."""
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return (f"cpu_latency_us: cannot open {device} ({exc.strerror}); CPUs keep their "
                "idle states")
    try:
        os.write(fd, struct.pack("i", int(microseconds)))
    except OSError as exc:
        os.close(fd)
        return f"cpu_latency_us: {device} refused {microseconds} ({exc.strerror})"
    _held_latency.append(fd)
    return None
