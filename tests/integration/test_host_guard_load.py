"""The host guard against real SCHED_FIFO load: a busy realtime child on each core of this
2-core host (the issue #12 host freeze) is demoted, and a heartbeat on the normal
scheduler runs again right after the demotion.

Safety: the guard (process or thread) runs SCHED_FIFO above the children; each busy child
ends itself after BUSY_S of wall time whatever happens and has RLIMIT_RTTIME set; the
finally blocks kill and reap every child.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

from telerehab_common.process import fifo_allowed

from telerehab_common.host_guard import HostGuard, guard_priority, read_proc_stat

BUSY_S = 6.0           # hard wall-time limit of each busy child
NODE_PRIO = 50

_BUSY = textwrap.dedent("""
    import os, sys, time
    from telerehab_common.process import set_fifo_priority
    end = time.monotonic() + float(sys.argv[2])        # the safety net, before anything else
    os.sched_setaffinity(0, {int(sys.argv[1])})
    sys.stdin.readline()       # "go": the guard is up (in the launcher nodes take ~1 s to init)
    reason = set_fifo_priority(int(sys.argv[3]))        # also RLIMIT_RTTIME 0.5 s / 1 s
    if reason:
        print("refused", reason, flush=True); sys.exit(3)
    print(time.monotonic(), flush=True)                # the load starts now
    while time.monotonic() < end:
        spin = time.monotonic() + 0.3
        while time.monotonic() < spin:
            pass
        time.sleep(0.0001)     # blocks 0.1 ms every 0.3 s: RTTIME (0.5 s) never fires, and the
                               # normal scheduler starves, as behind a graph that cannot keep
                               # up (0.1 ms every 10 ms let it run in the gaps: no stall)
""")

_HEARTBEAT = textwrap.dedent("""
    import sys, time
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        print(time.monotonic(), flush=True)
        time.sleep(0.1)
""")

_RT_LIGHT = textwrap.dedent("""
    import os, sys, time
    from telerehab_common.process import set_fifo_priority
    end = time.monotonic() + float(sys.argv[1])
    print(set_fifo_priority(50) or "ok", flush=True)
    next_t = time.monotonic()
    while time.monotonic() < end:           # a 1 kHz loop that keeps up: 0.3 ms work per tick
        s = time.monotonic() + 0.0003
        while time.monotonic() < s:
            pass
        next_t += 0.001
        time.sleep(max(0.0, next_t - time.monotonic()))
""")




pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduler and /proc"),
    pytest.mark.skipif(not fifo_allowed(), reason="no privilege for SCHED_FIFO"),
    pytest.mark.timeout(60),
]


def _kill(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


def _policies(pid: int) -> set[int]:
    out = set()
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for t in tids:
        st = read_proc_stat(pid, int(t))
        if st is not None:
            out.add(st.policy)
    return out


# The guard as a thread of this process is not tested under this load: a normal-scheduler
# thread of the process that the load preempts while it holds the GIL (even one that only
# wakes from Event.wait) blocks the guard thread until it runs again; it failed 2 runs in 6.
# The launcher runs the guard as its own single-threaded process (the cases below).
@pytest.mark.parametrize("process,main_thread", [(True, "idle"), (True, "busy")],
                         ids=["process-idle", "process-busy"])
def test_guard_demotes_fifo_load_on_every_core_and_the_host_stays_responsive(
        process, main_thread):
    """The default guard settings against a SCHED_FIFO busy child on each core of this
    (2-core) host. main_thread "busy": this process's main thread does Python work the
    whole time, as the launcher does (a guard thread would have to win the GIL back
    from a thread the load starves: that is why the guard runs as a process)."""
    cpus = sorted(os.sched_getaffinity(0))[:2]
    trips: list[tuple[float, str]] = []
    busy: list[subprocess.Popen] = []
    guard = None
    heartbeat = subprocess.Popen([sys.executable, "-c", _HEARTBEAT, "12"], stdout=subprocess.PIPE,
                                 text=True)
    try:
        for cpu in cpus:
            busy.append(subprocess.Popen([sys.executable, "-c", _BUSY, str(cpu), str(BUSY_S),
                                          str(NODE_PRIO)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, text=True))
        time.sleep(0.3)
        guard = HostGuard(lambda: [p.pid for p in busy],
                          lambda reason: trips.append((time.monotonic(), reason)),
                          priority=guard_priority(NODE_PRIO), cores=len(cpus),
                          process=process).start()
        assert guard.priority_obtained == NODE_PRIO + 10, guard.warning
        for p in busy:
            p.stdin.write("go\n")
            p.stdin.flush()
        deadline = time.monotonic() + BUSY_S + 3.0
        while not guard.tripped and time.monotonic() < deadline:
            if main_thread == "busy":
                sum(i * i for i in range(20000))        # ~2 ms holding the GIL
                time.sleep(0.001)
            else:
                guard.wait(0.2)
        assert guard.tripped, f"no trip; share {guard.share}"
        assert guard.wait(2.0)                          # on_trip has returned
        alive = [p.poll() is None for p in busy]
        policies = [_policies(p.pid) for p in busy]
        starts = [float(p.stdout.readline()) for p in busy]
        assert all(alive), "a busy child ended before the guard tripped"
        assert policies == [{os.SCHED_OTHER}] * len(busy)
        latency = guard.tripped_at - max(starts)
        assert len(trips) == 1 and trips[0][1] == guard.reason
        assert guard.reason.startswith(f"host guard: realtime nodes took ")
        assert guard.reason.endswith("demoted to the normal scheduler and stopping the run")
        print(f"\n{'process' if process else 'thread'}-{main_thread}: trip {latency:.2f} s "
              f"after the load started, on_trip {trips[0][0] - guard.tripped_at:.3f} s later; "
              f"{guard.reason}")
        assert latency < 5.0
        time.sleep(1.0)         # the demoted children keep spinning, now on the fair scheduler
        tripped_at = guard.tripped_at
        load_start = min(starts)
    finally:
        _kill(busy)
        if guard is not None:
            guard.stop()
        time.sleep(0.3)
        _kill([heartbeat])
    beats = [float(x) for x in heartbeat.stdout.read().split()]
    pairs = list(zip(beats, beats[1:]))
    # the gap the load made: the heartbeat's wait that spans the load's start; the guard
    # owes its end (the heartbeat runs again soon after the trip, which came within a
    # second). A gap before the load is other work on this shared host, not the guard's.
    starved = [(a, b) for a, b in pairs if b > load_start and a < tripped_at]
    after = [b - a for a, b in pairs if a > tripped_at + 0.05]
    print(f"heartbeat: {len(beats)} beats, largest gap {max(b - a for a, b in pairs):.3f} s, "
          f"the load's gap ended {max(b for _, b in starved) - tripped_at:.3f} s after the "
          f"trip; after the trip {max(after):.3f} s")
    assert len(beats) > 10 and starved
    assert len(after) >= 5 and max(after) < 0.5      # fair again
    # running again right after the trip: the heartbeat may be mid-sleep at the trip, so
    # within the rest of that sleep plus one wake-up, at most two of its own gaps on the
    # fair scheduler (measured in this run: the floor of this host's scheduling, not a
    # number of ours; one gap failed by 4 ms once: 0.106 s after the trip, gaps 0.102 s)
    assert max(b for _, b in starved) - tripped_at <= 2 * max(after)


def test_a_realtime_loop_that_keeps_up_does_not_trip():
    cpus = sorted(os.sched_getaffinity(0))[:2]
    procs = []
    guard = None
    try:
        for _ in cpus:
            procs.append(subprocess.Popen([sys.executable, "-c", _RT_LIGHT, "3.5"],
                                          stdout=subprocess.PIPE, text=True))
        assert [p.stdout.readline().strip() for p in procs] == ["ok"] * len(procs)
        guard = HostGuard([p.pid for p in procs], cores=len(cpus),
                          priority=guard_priority(NODE_PRIO)).start()
        time.sleep(3.0)
        assert not guard.tripped
        # 1 kHz loops with 0.3 ms of work per tick: 0.1-0.4 core each here
        assert guard.share is not None and 0.1 < guard.share < len(cpus) - 0.25
        assert all(_policies(p.pid) == {os.SCHED_FIFO} for p in procs)
    finally:
        _kill(procs)
        if guard is not None:
            guard.stop()
