"""The host guard's decision (synthetic numbers), its /proc reader and its thread."""
from __future__ import annotations

import ctypes
import os
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from telerehab_common.process import fifo_allowed

from telerehab_common import host_guard
from telerehab_common.host_guard import (CpuShareWindow, HostGuard, ProcStat, guard_priority,
                                         read_proc_stat)

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc and scheduler")




def _feed(w: CpuShareWindow, cores: float, t0: float, t1: float, cpu0: float, dt: float = 0.1):
    """Samples every dt from t0 to t1 of processes using `cores`; returns (t, cpu) at the end
    and the time of the first sample that tripped (None)."""
    t, cpu, first = t0, cpu0, None
    while t <= t1 + 1e-9:
        if w.add(t, cpu) and first is None:
            first = t
        t = round(t + dt, 9)
        cpu += cores * dt
    return t, cpu, first


# -- CpuShareWindow ----------------------------------------------------------------------

def test_no_share_before_one_full_window():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=0.0)
    for i in range(10):                      # 0.0 .. 0.9 s: not one window yet
        assert w.add(i * 0.1, i * 0.2) is False
        assert w.share is None
    assert w.add(1.0, 2.0) is True           # 2 cores over exactly 1 s, hold 0
    assert w.share == pytest.approx(2.0)


def test_trips_after_window_plus_hold_and_reports_the_held_share():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=2.0)
    _, _, first = _feed(w, 1.9, 0.0, 5.0, 0.0)
    # the 1 s window shows 1.9 from t = 1.0 on; 2 s later it trips
    assert first == pytest.approx(3.0)
    assert w.tripped and w.held_for == pytest.approx(2.0)
    assert w.held_share == pytest.approx(1.9)


def test_load_starting_mid_run_trips_once_the_window_is_over_the_limit():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=2.0)
    t, cpu, first = _feed(w, 0.3, 0.0, 3.0, 0.0)          # a normal run
    assert first is None and w.share == pytest.approx(0.3)
    _, _, first = _feed(w, 1.98, t, t + 5.0, cpu)
    # window share > 1.75 once ~0.9 s of it is loaded, then hold 2 s: < 3.1 s after the start
    assert first is not None and 2.8 <= first - t <= 3.1


def test_a_dip_below_the_limit_restarts_the_hold():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=2.0)
    t, cpu, first = _feed(w, 1.9, 0.0, 2.5, 0.0)          # over for 1.5 s
    assert first is None and w.over_since is not None
    t, cpu, first = _feed(w, 1.0, t, t + 0.5, cpu)        # a 0.5 s dip: the window drops below
    assert first is None and w.over_since is None
    t2, cpu, first = _feed(w, 1.9, t, t + 2.5, cpu)       # over again, but not for 2 s yet
    assert first is None
    _, _, first = _feed(w, 1.9, t2, t2 + 1.0, cpu)
    assert first is not None


def test_exactly_at_the_limit_or_below_never_trips():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=2.0)
    _, _, first = _feed(w, 1.74, 0.0, 30.0, 0.0)
    assert first is None and not w.tripped
    assert w.share == pytest.approx(1.74)


def test_irregular_and_late_samples_still_give_the_right_share():
    w = CpuShareWindow(limit=1.75, window=1.0, hold=1.0)
    times = [0.0, 0.05, 0.4, 1.3, 1.35, 2.9, 3.0, 3.2]      # a late guard: 1.55 s gap
    for t in times:
        w.add(t, 1.8 * t)
    assert w.share == pytest.approx(1.8)
    assert w.tripped


def test_time_not_advancing_or_counter_going_back_is_harmless():
    w = CpuShareWindow(limit=1.0, window=1.0, hold=0.5)
    assert not w.add(1.0, 5.0)
    assert not w.add(1.0, 9.0)               # same time: ignored
    assert not w.add(0.5, 9.0)               # time going back: ignored
    assert not w.add(2.0, 1.0)               # counter went back: a new start, no negative share
    assert w.share is None
    _, _, first = _feed(w, 1.5, 2.1, 5.0, 1.15)
    assert first is not None


def test_tripped_is_sticky():
    w = CpuShareWindow(limit=0.5, window=1.0, hold=0.0)
    _feed(w, 1.0, 0.0, 1.0, 0.0)
    assert w.tripped
    assert w.add(10.0, 0.0) is True


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        CpuShareWindow(limit=0.0)
    with pytest.raises(ValueError):
        HostGuard([], cores=1, headroom=1.0)
    assert guard_priority(50) == 60 and guard_priority(95) == 99 and guard_priority(0) == 10


# -- read_proc_stat ----------------------------------------------------------------------

@linux
def test_proc_stat_of_this_process_follows_its_cpu_time():
    before, t0 = read_proc_stat(os.getpid()), os.times()
    end = time.process_time() + 0.3
    while time.process_time() < end:
        pass
    after, t1 = read_proc_stat(os.getpid()), os.times()
    assert before.pid == os.getpid() and after.start_ticks == before.start_ticks
    assert after.state == "R"
    assert after.policy == os.sched_getscheduler(0)
    used = (t1.user + t1.system) - (t0.user + t0.system)
    assert after.cpu_seconds - before.cpu_seconds == pytest.approx(used, abs=0.03)
    assert after.cpu_seconds - before.cpu_seconds >= 0.25


@linux
def test_proc_stat_of_a_thread_with_a_hostile_name():
    got, ready, gate = {}, threading.Event(), threading.Event()

    def named():
        ctypes.CDLL(None).prctl(15, b"a) b (c) 1 2", 0, 0, 0)    # PR_SET_NAME
        got["tid"] = threading.get_native_id()
        ready.set()
        gate.wait()
    t = threading.Thread(target=named)
    t.start()
    try:
        ready.wait(5)
        raw = open(f"/proc/self/task/{got['tid']}/stat", "rb").read()
        assert b"(a) b (c) 1 2)" in raw
        st = read_proc_stat(os.getpid(), got["tid"])
        assert st.pid == got["tid"] and st.state in ("R", "S")
        assert st.policy == os.SCHED_OTHER and st.rt_priority == 0
        assert st.start_ticks >= read_proc_stat(os.getpid()).start_ticks
    finally:
        gate.set()
        t.join()


@linux
def test_proc_stat_of_a_vanished_process_is_none():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    assert read_proc_stat(p.pid) is None or read_proc_stat(p.pid).pid == p.pid   # reused: rare
    pid_max = int(open("/proc/sys/kernel/pid_max").read())
    assert read_proc_stat(pid_max + 1) is None


# -- HostGuard with synthetic processes --------------------------------------------------

class _FakeProc:
    """read_proc_stat for made-up pids: each uses `cores` while realtime."""

    def __init__(self, monkeypatch):
        self.procs: dict[int, dict] = {}
        self.demoted: list[tuple[int, frozenset]] = []
        monkeypatch.setattr(host_guard, "read_proc_stat", self.read)
        monkeypatch.setattr(host_guard, "set_normal_scheduler", self.demote)

    def add(self, pid, cores, rt=True, start=1000):
        self.procs[pid] = dict(cores=cores, rt=rt, start=start, cpu=0.0)

    def run(self, dt):
        for p in self.procs.values():
            p["cpu"] += p["cores"] * dt

    def read(self, pid, tid=None):
        p = self.procs.get(pid)
        if p is None:
            return None
        return ProcStat(pid, "R", p["cpu"], p["start"], 50 if p["rt"] else 0,
                        os.SCHED_FIFO if p["rt"] else os.SCHED_OTHER)

    def demote(self, pid, skip=()):
        self.demoted.append((pid, frozenset(skip)))
        if pid in self.procs:
            self.procs[pid]["rt"] = False
        return 0


def _drive(guard, fake, t0, t1, dt=0.1):
    t = t0
    while t <= t1 + 1e-9:
        guard.sample(now=t)
        fake.run(dt)
        t = round(t + dt, 9)
    return t


def test_guard_trips_once_demotes_every_pid_and_names_the_cause(monkeypatch):
    fake = _FakeProc(monkeypatch)
    fake.add(11, 0.97)
    fake.add(12, 0.96)
    fake.add(13, 0.01)
    calls = []
    g = HostGuard([11, 12, 13, 99], calls.append, cores=2, window=1.0, hold=2.0)
    _drive(g, fake, 0.0, 2.9)
    assert not g.tripped and calls == [] and g.share == pytest.approx(1.94)
    _drive(g, fake, 3.0, 6.0)
    assert g.tripped and g.tripped_at == pytest.approx(3.0) and g.wait(0)
    assert sorted(p for p, _ in fake.demoted) == [11, 12, 13, 99]
    assert calls == [g.reason]
    assert g.reason == ("host guard: realtime nodes took 1.94 of 2 cores for 2.0 s (loop cannot "
                        "keep up); demoted to the normal scheduler and stopping the run")
    assert "\n" not in g.reason


def test_guard_ignores_nodes_on_the_normal_scheduler(monkeypatch):
    fake = _FakeProc(monkeypatch)
    fake.add(21, 1.0, rt=False)
    fake.add(22, 1.0, rt=False)
    g = HostGuard([21, 22], cores=2, window=1.0, hold=1.0)
    _drive(g, fake, 0.0, 10.0)
    assert not g.tripped and g.share == 0.0
    g_all = HostGuard([21, 22], cores=2, window=1.0, hold=1.0, realtime_only=False)
    _drive(g_all, fake, 20.0, 25.0)
    assert g_all.tripped


def test_guard_survives_vanishing_and_reused_pids_and_a_pid_callable(monkeypatch):
    fake = _FakeProc(monkeypatch)
    fake.add(31, 1.0)
    fake.add(32, 0.9)
    live = [31, 32]
    g = HostGuard(lambda: list(live), cores=2, window=1.0, hold=1.0)
    _drive(g, fake, 0.0, 1.5)
    del fake.procs[32]                        # exited: its past CPU must not count as negative
    _drive(g, fake, 1.6, 4.0)
    assert not g.tripped and g.share == pytest.approx(1.0)
    fake.add(32, 0.9, start=5000)              # pid reused by a new process: new baseline
    fake.procs[32]["cpu"] = 1e6
    g.sample(now=4.1)
    assert g.share < 2.0
    _drive(g, fake, 4.2, 7.0)
    assert g.tripped
    live.append("x")                           # a broken list never raises in the guard
    assert g._pid_list() == []


def test_on_trip_exception_does_not_kill_the_guard(monkeypatch, capsys):
    fake = _FakeProc(monkeypatch)
    fake.add(41, 2.0)

    def boom(reason):
        raise RuntimeError("callback broke")
    g = HostGuard([41], boom, cores=2, window=1.0, hold=0.0)
    _drive(g, fake, 0.0, 1.5)
    assert g.tripped
    assert "callback broke" in capsys.readouterr().err


# -- the guard thread itself -------------------------------------------------------------

@linux
@pytest.mark.skipif(not fifo_allowed(), reason="no privilege for SCHED_FIFO")
def test_only_the_guard_thread_goes_fifo_and_stop_joins_it():
    g = HostGuard([], priority=61, process=False).start()
    try:
        assert g.priority_obtained == 61 and g.warning is None
        st = read_proc_stat(os.getpid(), g._tid)
        assert st.policy == os.SCHED_FIFO and st.rt_priority == 61
        assert os.sched_getscheduler(0) == os.SCHED_OTHER          # this (main) thread
        others = [int(t) for t in os.listdir("/proc/self/task") if int(t) != g._tid]
        assert all(read_proc_stat(os.getpid(), t).policy == os.SCHED_OTHER for t in others)
    finally:
        g.stop()
    assert not g.alive and not any(t.is_alive() for t in g._threads)


@linux
def test_guard_thread_without_privilege_warns_and_still_samples(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    g = HostGuard([os.getpid()], priority=60, interval=0.02, process=False).start()
    try:
        time.sleep(0.2)
        assert g.priority_obtained is None and "refused" in g.warning
        assert g._last                              # it read this process
    finally:
        g.stop()


@linux
@pytest.mark.skipif(not fifo_allowed(), reason="no privilege for SCHED_FIFO")
def test_the_guard_process_alone_goes_fifo_and_stops_with_the_guard():
    g = HostGuard([], priority=62).start()
    try:
        assert g.alive and g.priority_obtained == 62 and g.warning is None
        st = read_proc_stat(g._proc.pid)
        assert st.policy == os.SCHED_FIFO and st.rt_priority == 62
        mine = [read_proc_stat(os.getpid(), int(t)) for t in os.listdir("/proc/self/task")]
        assert {s.policy for s in mine if s} == {os.SCHED_OTHER}
        time.sleep(0.7)
        assert g.share == 0.0                     # it samples and reports
    finally:
        g.stop()
    assert not g.alive and g._proc.returncode == 0
    assert not any(t.is_alive() for t in g._threads)


@linux
@pytest.mark.parametrize("process", [True, False])
def test_a_refused_priority_is_a_warning_not_an_error(process):
    g = HostGuard([], priority=200, process=process).start()   # above SCHED_FIFO's 99
    try:
        assert g.alive and g.priority_obtained is None
        assert g.warning.startswith("host guard: SCHED_FIFO priority 200 refused")
    finally:
        g.stop()


@linux
def test_a_dead_guard_process_is_reported(capsys):
    g = HostGuard([], priority=None).start()
    try:
        g._proc.kill()
        g._proc.wait()
        for _ in range(50):
            if g.warning:
                break
            time.sleep(0.02)
        assert not g.alive and "the guard process ended" in g.warning
        assert "unguarded" in capsys.readouterr().err
    finally:
        g.stop()


@linux
def test_the_guard_process_is_out_of_the_runs_process_group(capsys):
    """Issue #33 item 11: SIGTERM to a realtime run's process group ended the guard first:
    'the guard process ended (exit code -15); the run is unguarded' before 'interrupted
    (SIGTERM)'. The guard is in a group of its own (the launcher stops it) and ends with
    the launcher still (end of its stdin)."""
    g = HostGuard([], priority=None).start()
    try:
        assert os.getpgid(g._proc.pid) != os.getpgrp()
        g._proc.stdin.close()                  # the launcher gone: end of file
        assert g._proc.wait(timeout=10) is not None
    finally:
        g.stop()


_RT_CHILD = textwrap.dedent("""
    import os, sys, threading, time
    from telerehab_common.process import set_fifo_priority
    threads = [threading.Thread(target=time.sleep, args=(30,), daemon=True) for _ in range(3)]
    for t in threads: t.start()
    print(set_fifo_priority(20) or "ok", flush=True)
    time.sleep(30)
""")


@linux
@pytest.mark.skipif(not fifo_allowed(), reason="no privilege for SCHED_FIFO")
def test_trip_demotes_every_thread_of_a_real_process(monkeypatch):
    child = subprocess.Popen([sys.executable, "-c", _RT_CHILD], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ok"
        tids = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        assert len(tids) >= 4 and all(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)
        real = read_proc_stat
        clock = {"t": 0.0}

        def loaded(pid, tid=None):      # the real process, as if it used 1 core
            st = real(pid, tid)
            return st and ProcStat(st.pid, st.state, clock["t"], st.start_ticks,
                                   st.rt_priority, st.policy)
        monkeypatch.setattr(host_guard, "read_proc_stat", loaded)
        g = HostGuard([child.pid], cores=1, window=0.5, hold=0.5, priority=None)
        while not g.tripped and clock["t"] < 5:
            g.sample(now=clock["t"])
            clock["t"] = round(clock["t"] + 0.1, 9)
        assert g.tripped and g.reason.startswith("host guard: realtime nodes took 1.00 of 1 cores")
        assert all(os.sched_getscheduler(t) == os.SCHED_OTHER
                   for t in map(int, os.listdir(f"/proc/{child.pid}/task")))
    finally:
        child.kill()
        child.wait()


def test_a_busy_graph_that_leaves_the_host_responsive_is_not_stopped():
    """With a stall probe, a share over the limit trips only while the normal scheduler
    is starved (stall >= max_stall): 1.9 of 2 cores with the shell running is no fault."""
    w = CpuShareWindow(limit=1.75, window=0.4, hold=0.2, max_stall=0.25)
    t, cpu = 0.0, 0.0
    for _ in range(40):                     # 2 s at 1.9 cores, the probe never late
        t, cpu = t + 0.05, cpu + 0.05 * 1.9
        assert not w.add(t, cpu, stall=0.03)
    for _ in range(3):                      # the probe stops running: 0.25 s ... 0.35 s
        t, cpu = t + 0.05, cpu + 0.05 * 1.9
        w.add(t, cpu, stall=0.25 + (t - 2.0))
    assert not w.tripped                    # over for 0.1 s only
    for _ in range(4):
        t, cpu = t + 0.05, cpu + 0.05 * 1.9
        w.add(t, cpu, stall=0.25 + (t - 2.0))
    assert w.tripped and w.stall >= 0.25


def test_stall_probe_runs_on_the_normal_scheduler_and_is_prompt_here():
    """The probe is a SCHED_OTHER process; on this (not starved) host it is never late
    by much more than its interval."""
    from telerehab_common.host_guard import StallProbe
    probe = StallProbe(0.02)
    try:
        time.sleep(0.3)
        assert os.sched_getscheduler(probe.proc.pid) == os.SCHED_OTHER
        assert probe.stall() < 0.25
    finally:
        probe.close()
