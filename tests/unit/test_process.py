"""Scheduling helper of the realtime nodes (telerehab_common.process)."""
from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from telerehab_common.process import RTTIME_EXIT_CODE, fifo_allowed, set_normal_scheduler

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduler")

_CHILD = textwrap.dedent("""
    import os, threading
    from telerehab_common.process import set_fifo_priority
    gate = threading.Event()
    t = threading.Thread(target=gate.wait)     # a thread started before the call, like DDS's
    t.start()
    reason = set_fifo_priority({prio})
    policies = {{os.sched_getscheduler(int(tid)) for tid in os.listdir("/proc/self/task")}}
    gate.set(); t.join()
    print(reason if reason else "ok", sorted(policies) == [os.SCHED_FIFO])
""")


def _child(prio: int) -> str:
    res = subprocess.run([sys.executable, "-c", _CHILD.format(prio=prio)], capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def test_every_thread_goes_fifo_or_one_line_reason():
    out = _child(10)
    if fifo_allowed():
        assert out == "ok True"
    else:
        assert "refused" in out and "\n" not in out


def test_out_of_range_priority_is_refused_with_a_reason():
    out = _child(200)            # above sched_get_priority_max(SCHED_FIFO) == 99
    assert "refused" in out and "\n" not in out


# -- RLIMIT_RTTIME: the safety net of a realtime loop that never blocks ------------------

_LIMITS = textwrap.dedent("""
    import resource, signal
    from telerehab_common.process import set_fifo_priority
    {before}
    reason = set_fifo_priority(10{args})
    print(reason or "ok", *resource.getrlimit(resource.RLIMIT_RTTIME),
          callable(signal.getsignal(signal.SIGXCPU)))
""")


def _limits(args: str = "", before: str = "") -> str:
    res = subprocess.run([sys.executable, "-c", _LIMITS.format(args=args, before=before)],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def test_rttime_limits_are_set_by_default_with_a_sigxcpu_handler():
    assert _limits().split()[1:] == ["500000", "1000000", "True"]


def test_rttime_limits_are_parameters_and_only_ever_go_down():
    assert _limits(", rttime_soft=0.2, rttime_hard=0.4").split()[1:] == ["200000", "400000", "True"]
    lowered = "resource.setrlimit(resource.RLIMIT_RTTIME, (300000, 300000))"
    assert _limits(before=lowered).split()[1:] == ["300000", "300000", "True"]
    inf = str(resource.RLIM_INFINITY)
    assert _limits(", rttime_soft=None, rttime_hard=None").split()[1:] == [inf, inf, "False"]


_SPIN = textwrap.dedent("""
    import os, signal, sys, time
    from telerehab_common.process import set_fifo_priority
    cpu = max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {{cpu}})          # one core: the other stays free meanwhile
    end = time.monotonic() + {seconds}        # the test's own safety net
    reason = set_fifo_priority(10)
    if reason:
        print(reason); sys.exit(3)
    {setup}
    t0 = time.monotonic()
    while time.monotonic() < end:
        {body}
    print("survived", round(time.monotonic() - t0, 2))
""")


def _spin(body: str, seconds: float = 3.0, setup: str = ""):
    """Run `body` in a SCHED_FIFO loop pinned to one core; (result, wall seconds)."""
    t0 = time.monotonic()
    code = _SPIN.format(body=body, seconds=seconds, setup=setup)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    return res, time.monotonic() - t0


needs_fifo = pytest.mark.skipif(not fifo_allowed(), reason="no privilege for SCHED_FIFO")


@needs_fifo
def test_a_loop_that_never_blocks_stops_at_the_soft_limit_with_one_line():
    res, took = _spin("pass")                 # time.monotonic() alone never blocks
    assert res.returncode == RTTIME_EXIT_CODE == 152, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: a realtime thread ran 0.5 s of CPU "
                                                   "without blocking (RLIMIT_RTTIME")
    assert "survived" not in res.stdout
    assert took < 2.5


@needs_fifo
def test_sleep_zero_and_sched_yield_do_not_block():
    res, _ = _spin("time.sleep(0); os.sched_yield()")
    assert res.returncode == RTTIME_EXIT_CODE, (res.returncode, res.stdout, res.stderr)


@needs_fifo
def test_a_loop_that_ignores_sigxcpu_is_killed_at_the_hard_limit():
    res, took = _spin("pass", setup="signal.signal(signal.SIGXCPU, signal.SIG_IGN)")
    assert res.returncode == -signal.SIGKILL, (res.returncode, res.stdout, res.stderr)
    assert took < 2.5


@needs_fifo
def test_a_busy_loop_that_blocks_briefly_is_not_caught_by_rttime():
    # ~99 % of a core but a 0.1 ms sleep every 10 ms: RLIMIT_RTTIME never fires (the host
    # guard's case)
    body = ("s = time.monotonic() + 0.01\n"
            "    while time.monotonic() < s: pass\n"
            "    time.sleep(0.0001)")
    res, _ = _spin(body, seconds=1.5)
    assert res.returncode == 0, (res.returncode, res.stdout, res.stderr)
    assert res.stdout.startswith("survived 1.5")


_THREADS = textwrap.dedent("""
    import sys, threading, time
    from telerehab_common.process import set_fifo_priority
    for _ in range(3):
        threading.Thread(target=time.sleep, args=(30,), daemon=True).start()
    print(set_fifo_priority(20) or "ok", flush=True)
    time.sleep(30)
""")


@needs_fifo
def test_set_normal_scheduler_demotes_every_thread_of_another_process():
    child = subprocess.Popen([sys.executable, "-c", _THREADS], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ok"
        tids = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        assert len(tids) >= 4 and {os.sched_getscheduler(t) for t in tids} == {os.SCHED_FIFO}
        assert set_normal_scheduler(child.pid, skip={tids[-1]}) == 0
        assert os.sched_getscheduler(tids[-1]) == os.SCHED_FIFO          # skipped
        assert {os.sched_getscheduler(t) for t in tids[:-1]} == {os.SCHED_OTHER}
        assert set_normal_scheduler(child.pid) == 0
        assert {os.sched_getscheduler(t) for t in tids} == {os.SCHED_OTHER}
    finally:
        child.kill()
        child.wait()
    assert set_normal_scheduler(child.pid) == 0                          # gone: no error


_GC_CHILD = textwrap.dedent("""
    import gc, weakref
    from telerehab_common.process import FULL_COLLECTION_THRESHOLD, freeze_garbage_collector
    kept = [[i] for i in range(50_000)]          # start-up objects
    frozen = freeze_garbage_collector()
    events = []
    gc.callbacks.append(lambda phase, info: phase == "start" and events.append(info["generation"]))
    class Node:
        pass
    freed, survivors = [], []
    for i in range(300_000):                      # a run's short-lived cycles, and a few
        if i % 3 == 0:                            # objects it keeps (a score's samples)
            survivors.append([i])
        a, b = Node(), Node()
        a.other, b.other = b, a
        if i == 0:
            weakref.finalize(a, freed.append, True)
        del a, b
    print(frozen >= 50_000, gc.get_threshold()[2] == FULL_COLLECTION_THRESHOLD,
          bool(freed), 0 in events, 2 in events)
""")


def test_frozen_collector_frees_young_cycles_without_a_full_collection():
    out = subprocess.run([sys.executable, "-c", _GC_CHILD], capture_output=True, text=True,
                         check=True, timeout=60).stdout.split()
    frozen, threshold, freed, young, full = out
    assert frozen == "True" and threshold == "True"
    assert freed == "True" and young == "True"        # cycles of the run are still collected
    assert full == "False"                             # ... by young collections only


def test_cpu_latency_request_is_written_and_held_open(tmp_path):
    """hold_cpu_latency writes the request as PM QoS reads it (a native int) and keeps the
    file open (the request lasts while it is open); a device that cannot be opened is one
    line naming it, and nothing is held."""
    import struct
    from telerehab_common import process
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    held = len(process._held_latency)
    assert process.hold_cpu_latency(0, str(dev)) is None
    assert struct.unpack("i", dev.read_bytes()) == (0,)
    assert len(process._held_latency) == held + 1
    os.fstat(process._held_latency[-1])          # still open
    reason = process.hold_cpu_latency(0, str(tmp_path / "missing"))
    assert reason.startswith("cpu_latency_us: cannot open") and "missing" in reason
    assert len(process._held_latency) == held + 1
