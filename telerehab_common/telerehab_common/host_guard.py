"""Host guard: stop a realtime run whose SCHED_FIFO nodes hold the machine's cores. No ROS.

A realtime node that blocks briefly every tick (its wait set) but whose loop cannot keep
up takes ~100 % of a core under SCHED_FIFO; RLIMIT_RTTIME (``process.set_fifo_priority``)
never fires for it, because every blocking call resets that counter. Two such nodes on
a 2-core host leave everything on the normal scheduler (shell, ssh, the launcher) the
gaps in which they block: measured here, a normal process then waits up to 1.8 s at a
time for the CPU.

:class:`HostGuard` watches them from above: a guard loop under SCHED_FIFO at a priority
above the nodes wakes every ``interval`` from a blocking wait, reads the CPU time of the
node processes from ``/proc/<pid>/stat`` and feeds a :class:`CpuShareWindow`; when the
realtime nodes took more than ``limit`` cores over the sliding ``window`` (by default:
they left less than ``headroom`` = 0.25 core to the rest of the machine) for ``hold``
seconds, it demotes every thread of every node to SCHED_OTHER (the machine is fair again
and the nodes can still handle SIGINT and shut down cleanly) and calls
``on_trip(reason)`` once with one line.

The loop runs in a small helper process by default (``process=True``): a thread of the
launcher would share the launcher's GIL, and a launcher thread that the load starves
while it holds the GIL holds the guard up with it (measured: guard samples up to 0.9 s
late with a busy launcher, trips 0.8-1.4 s instead of 0.6 s after the load starts; worse
on a host with many starving tasks). With
``process=False`` it is a daemon thread of this process that puts only itself (Linux:
``sched_setscheduler(0)`` acts on the calling thread) under SCHED_FIFO.
"""
from __future__ import annotations

import json
import os
import resource
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass
from typing import Callable, Iterable, Union

from .process import die_with_parent, limit_rttime, set_normal_scheduler

__all__ = ["HostGuard", "CpuShareWindow", "ProcStat", "read_proc_stat", "guard_priority",
           "main_thread_wakeups"]

_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_REALTIME = {getattr(os, "SCHED_FIFO", 1), getattr(os, "SCHED_RR", 2)}
# the directory holding the telerehab_common package, for the helper process (-I -S)
_PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

Pids = Union[Iterable[int], Callable[[], Iterable[int]]]


def guard_priority(node_priority: int) -> int:
    """The guard's SCHED_FIFO priority for nodes at ``node_priority``: 10 above, at most 99."""
    return max(1, min(int(node_priority) + 10, 99))


@dataclass(frozen=True)
class ProcStat:
    """The fields of ``/proc/<pid>/stat`` (or ``/proc/<pid>/task/<tid>/stat``) we use."""
    pid: int              # field 1: the process id (the thread id for a task file)
    state: str            # field 3: R, S, D, Z, ...
    cpu_seconds: float    # fields 14 + 15, utime + stime: every thread of a process, past ones too
    start_ticks: int      # field 22: start time since boot, clock ticks; tells a reused pid apart
    rt_priority: int      # field 40
    policy: int           # field 41: os.SCHED_* of the (main) thread


def read_proc_stat(pid: int, tid: int | None = None) -> ProcStat | None:
    """``/proc/<pid>/stat`` (with ``tid``: that thread's) parsed, or None when the process
    (thread) is gone or there is no /proc. Never raises."""
    path = f"/proc/{int(pid)}/stat" if tid is None else f"/proc/{int(pid)}/task/{int(tid)}/stat"
    try:
        with open(path, "rb") as f:
            data = f.read()
        # comm (field 2) is in parentheses and may itself hold spaces and ')'
        head, _, tail = data.rpartition(b")")
        rest = tail.split()
        return ProcStat(pid=int(head.split(b" (", 1)[0]), state=rest[0].decode(),
                        cpu_seconds=(int(rest[11]) + int(rest[12])) / _CLK_TCK,
                        start_ticks=int(rest[19]), rt_priority=int(rest[37]),
                        policy=int(rest[38]))
    except (OSError, ValueError, IndexError):
        return None


def main_thread_wakeups(pid: int) -> int | None:
    """How often the main thread of process ``pid`` has blocked and been woken so far: the
    kernel's ``voluntary_ctxt_switches`` of /proc/<pid>/task/<pid>/status (a sleep, a wait
    or a blocking read that gave the CPU up); None when the process is gone. Never raises."""
    try:
        with open(f"/proc/{int(pid)}/task/{int(pid)}/status", "rb") as f:
            for line in f:
                if line.startswith(b"voluntary_ctxt_switches:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class CpuShareWindow:
    """The decision, without I/O: feed ``add(t, cpu_seconds)`` with a time and the
    cumulative CPU seconds of the guarded processes (never decreasing). ``share`` is the
    number of cores they used over the sliding ``window`` (None until one full window of
    samples exists). It trips (``tripped``, sticky) once ``share`` stayed above ``limit``
    for ``hold`` seconds; ``held_share`` / ``held_for`` then give the mean cores used since
    it first went above and for how long.
    """

    def __init__(self, limit: float, window: float = 0.4, hold: float = 0.2,
                 max_stall: float = 0.25):
        if limit <= 0 or window <= 0 or hold < 0:
            raise ValueError("need limit > 0, window > 0, hold >= 0 "
                             f"(got {limit}, {window}, {hold})")
        self.limit = float(limit)
        self.window = float(window)
        self.hold = float(hold)
        self.max_stall = float(max_stall)
        self.stall: float | None = None
        self._samples: deque[tuple[float, float]] = deque()
        self.share: float | None = None
        self.over_since: float | None = None
        self._over_cpu = 0.0
        self.tripped = False
        self.held_share: float | None = None
        self.held_for: float | None = None

    def add(self, t: float, cpu_seconds: float, stall: float | None = None) -> bool:
        """One sample; returns ``tripped``. ``stall``: how long the normal scheduler has
        not run (a :class:`StallProbe`); when given, a share above ``limit`` counts only
        while ``stall`` >= ``max_stall`` (nodes that use the cores but leave the host
        responsive are not stopped)."""
        if self.tripped:
            return True
        if self._samples:
            t_last, c_last = self._samples[-1]
            if t <= t_last:
                return False                       # time did not advance: nothing to learn
            if cpu_seconds < c_last:               # a counter that went back: start over
                self._samples.clear()
                self.over_since = None
        self._samples.append((t, cpu_seconds))
        # keep as base the newest sample at least one window old
        edge = t - self.window + 1e-9                # (sums of float intervals)
        while len(self._samples) >= 2 and self._samples[1][0] <= edge:
            self._samples.popleft()
        t0, c0 = self._samples[0]
        if t0 > edge:
            self.share = None
            self.over_since = None
            return False
        self.share = (cpu_seconds - c0) / (t - t0)
        self.stall = stall
        if self.share <= self.limit or (stall is not None and stall < self.max_stall):
            self.over_since = None
            return False
        if self.over_since is None:
            self.over_since, self._over_cpu = t, cpu_seconds
        held = t - self.over_since
        if held >= self.hold:
            self.held_for = held
            self.held_share = (cpu_seconds - self._over_cpu) / held if held > 0 else self.share
            self.tripped = True
        return self.tripped


_PROBE = ("import os, time\n"
          "while True:\n"
          "    os.write(1, b'.')\n"
          "    time.sleep({interval})\n")


def _normal_scheduler() -> None:
    """preexec_fn: the probe runs on the normal scheduler, whatever its parent runs on."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass                  # already there (a parent without the privilege never left it)


class StallProbe:
    """A tiny process on the normal scheduler that writes a byte every ``interval``: the
    time since its last byte arrived is how long the normal scheduler (the shell, ssh, the
    launcher) has not been able to run. That, not CPU share alone, tells a graph that
    starves the host from one that is merely busy (measured: qube-single at 2 ms took 1.8
    of 2 cores with a normal-scheduler heartbeat never late by more than 0.08 s)."""

    def __init__(self, interval: float = 0.05):
        self.proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", _PROBE.format(interval=float(interval))],
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            close_fds=True, preexec_fn=_normal_scheduler)
        os.set_blocking(self.proc.stdout.fileno(), False)
        self.last = time.monotonic()

    def stall(self, now: float | None = None) -> float:
        """Seconds since the probe last ran (its newest byte), at ``now``."""
        now = time.monotonic() if now is None else now
        try:
            while os.read(self.proc.stdout.fileno(), 4096):
                self.last = now
        except BlockingIOError:
            pass
        except (OSError, ValueError):
            return 0.0
        return max(0.0, now - self.last)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.proc.stdout.close()


class HostGuard:
    """Watches the CPU the realtime node processes take and stops a run that holds the
    host (module docstring). In a launcher, after forking the nodes::

        guard = HostGuard(lambda: [c.proc.pid for c in children],
                          priority=guard_priority(node_priority)).start()
        if guard.warning: print(guard.warning)
        ...   # main loop: if guard.tripped: stop the run, report guard.reason
        guard.stop()

    ``pids``: the processes to watch, an iterable or a callable returning one, read again
    every interval (also settable as ``guard.pids``); a pid that is gone is skipped, a pid
    reused by another process (other start time) starts a new baseline. By default only
    CPU time a process spent while its main thread was SCHED_FIFO/RR counts
    (``realtime_only``): nodes on the normal scheduler are the kernel's business.

    ``limit``: cores the guarded processes may hold (default ``cores - headroom``, with
    ``cores`` the CPUs this process may run on). ``window``/``hold``: it trips once the
    share over the last ``window`` seconds stayed above ``limit`` for ``hold`` seconds:
    0.6 s after a full load starts with the defaults. A process on the normal scheduler
    gets next to no CPU until then (it only runs while the nodes block), so every tenth of
    a second here is a tenth of a second the shell stalls; the window is still 40 clock
    ticks per core, enough to tell 1.75 from 2 cores. The guard loop goes SCHED_FIFO at ``priority``
    (None: it stays on the normal scheduler); after ``start()``, ``priority_obtained``
    tells what it got and ``warning`` why not (or that the guard process died).

    ``on_trip(reason)`` is called once, after the demotion, from a thread of the guard
    (SCHED_FIFO with ``process=False``): keep it short (store, set an event, print the
    line). After the trip the guard keeps every guarded thread on the normal scheduler
    until ``stop()``.
    """

    def __init__(self, pids: Pids, on_trip: Callable[[str], object] | None = None, *,
                 priority: int | None = 60, interval: float = 0.05, window: float = 0.4,
                 hold: float = 0.2, headroom: float = 0.25, cores: float | None = None,
                 limit: float | None = None, realtime_only: bool = True, process: bool = True,
                 max_stall: float | None = 0.25):
        if interval <= 0:
            raise ValueError(f"interval must be > 0, got {interval}")
        if cores is None:
            try:
                cores = len(os.sched_getaffinity(0))
            except (AttributeError, OSError):
                cores = os.cpu_count() or 1
        self.cores = float(cores)
        self.limit = float(limit) if limit is not None else self.cores - float(headroom)
        self.pids = pids
        self.on_trip = on_trip
        self.priority = priority
        self.interval = float(interval)
        self.realtime_only = bool(realtime_only)
        self.process = bool(process)
        # max_stall None: CPU share alone (no probe)
        self.max_stall = max_stall
        self.window = CpuShareWindow(self.limit, window, hold,
                                     0.0 if max_stall is None else max_stall)  # raises on a bad limit
        self.probe: StallProbe | None = None
        self.tripped = False
        self.reason: str | None = None
        self.tripped_at: float | None = None      # time.monotonic() of the trip
        self.priority_obtained: int | None = None
        self.warning: str | None = None
        self._share: float | None = None
        self._last: dict[tuple[int, int], tuple[float, bool]] = {}
        self._cpu = 0.0
        self._tid: int | None = None
        self._stop = threading.Event()
        self._done = threading.Event()
        self._ready = threading.Event()
        self._threads: list[threading.Thread] = []
        self._proc: subprocess.Popen | None = None
        self._write_lock = threading.Lock()
        self._started = False

    # -- the launcher's side ---------------------------------------------------------

    @property
    def share(self) -> float | None:
        """Cores the guarded realtime processes used over the last window (None: too
        early). From the guard process: updated every 0.5 s."""
        return self._share

    @property
    def alive(self) -> bool:
        """The guard loop is running (False before start(), after stop() or if it died)."""
        if self._proc is not None:
            return self._proc.poll() is None
        return any(t.is_alive() for t in self._threads)

    def start(self) -> "HostGuard":
        """Start the guard loop; returns once it has set its own priority (at most 2 s)."""
        if self._started:
            raise RuntimeError("HostGuard already started")
        self._started = True
        if self.process:
            self._start_process()
        else:
            self._spawn(self._run, "host-guard")
        self._ready.wait(2.0)
        return self

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the guard loop and join its threads (and process). The guarded processes
        are left as they are."""
        self._stop.set()
        proc = self._proc
        if proc is not None:
            with self._write_lock:
                try:
                    proc.stdin.write("stop\n")
                    proc.stdin.close()
                except (OSError, ValueError):
                    pass
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout)
        if self.probe is not None:
            self.probe.close()
        if proc is not None and proc.stdout is not None:
            proc.stdout.close()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the guard tripped and ``on_trip`` returned (True) or ``timeout``
        passed (False). ``tripped`` and ``reason`` are set before ``on_trip`` runs."""
        return self._done.wait(timeout)

    def __enter__(self) -> "HostGuard":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- one step of the guard loop (tests call it directly) -------------------------

    def sample(self, now: float | None = None) -> bool:
        """Read the guarded processes once, feed the window, trip if it says so (in this
        process). Returns ``tripped``."""
        if self.tripped:
            return True
        now = time.monotonic() if now is None else now
        last: dict[tuple[int, int], tuple[float, bool]] = {}
        delta = 0.0
        for pid in self._pid_list():
            st = read_proc_stat(pid)
            if st is None:
                continue
            rt = st.policy in _REALTIME
            key = (pid, st.start_ticks)
            prev = self._last.get(key)
            if prev is not None and (rt or prev[1] or not self.realtime_only):
                delta += max(0.0, st.cpu_seconds - prev[0])
            last[key] = (st.cpu_seconds, rt)
        self._last = last
        self._cpu += delta
        stall = self.probe.stall(now) if self.probe is not None else None
        tripped = self.window.add(now, self._cpu, stall)
        self._share = self.window.share
        if tripped:
            self._trip(now)
        return self.tripped

    # -- internals -------------------------------------------------------------------

    def _pid_list(self) -> list[int]:
        try:
            pids = self.pids() if callable(self.pids) else self.pids
            return sorted({int(p) for p in (pids or ()) if p is not None and int(p) > 0})
        except Exception:        # a caller's list that cannot be read now: nothing to watch
            return []

    def _demote_all(self) -> int:
        failed = 0
        me = os.getpid()
        for pid in self._pid_list():
            failed += set_normal_scheduler(pid, skip={self._tid} if pid == me and self._tid else ())
        return failed

    def _trip(self, now: float) -> None:
        failed = self._demote_all()
        w = self.window
        starved = (f" and the normal scheduler had not run for {w.stall:.2f} s"
                   if w.stall is not None else "")
        reason = (f"host guard: realtime nodes took {w.held_share:.2f} of {self.cores:g} cores "
                  f"for {w.held_for:.1f} s{starved} (loop cannot keep up); demoted to the "
                  "normal scheduler and stopping the run")
        if failed:
            reason += f" ({failed} threads could not be demoted)"
        self._tripped(now, reason)

    def _tripped(self, now: float, reason: str) -> None:
        self.reason = reason
        self.tripped_at = now
        self.tripped = True
        try:
            if self.on_trip is not None:
                self.on_trip(reason)
        except Exception:
            traceback.print_exc()
        finally:
            self._done.set()

    def _go_realtime(self) -> None:
        """SCHED_FIFO for the calling thread (the guard thread or the guard process)."""
        if not self.priority:
            return
        wanted = [int(self.priority)]
        try:
            cap = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
            if cap != resource.RLIM_INFINITY and 0 < cap < wanted[0]:
                wanted.append(int(cap))        # an rtprio limit (limits.conf) below ours
        except (AttributeError, OSError, ValueError):
            pass
        err = None
        for prio in wanted:
            try:
                # pid 0 is the calling thread on Linux: only the guard goes realtime
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
                self.priority_obtained = prio
                if prio != wanted[0]:
                    self.warning = (f"host guard: SCHED_FIFO priority {wanted[0]} refused, "
                                    f"running at {prio} (RLIMIT_RTPRIO)")
                return
            except (AttributeError, OSError) as exc:
                err = getattr(exc, "strerror", None) or str(exc)
        self.warning = (f"host guard: SCHED_FIFO priority {wanted[0]} refused ({err}); it runs "
                        "on the normal scheduler and may be late while realtime nodes hold "
                        "the cores")

    def _step(self, reported: list) -> None:
        try:
            if self.tripped:
                self._demote_all()     # keep them fair until the run has stopped
            else:
                self.sample()
        except Exception as exc:       # never die silently, never spam
            if not reported:
                print(f"host guard: error: {exc!r}", file=sys.stderr, flush=True)
                reported.append(exc)

    def _spawn(self, target, name: str) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        t.start()

    # thread mode

    def _start_probe(self) -> None:
        if self.max_stall is not None and self.probe is None:
            try:
                self.probe = StallProbe(self.interval)
            except OSError as exc:       # CPU share alone then
                self.warning = f"host guard: no stall probe ({exc}); CPU share alone decides"

    def _run(self) -> None:
        self._tid = threading.get_native_id()
        try:
            self._start_probe()
            self._go_realtime()
        finally:
            self._ready.set()
        reported: list = []
        while not self._stop.is_set():
            self._step(reported)
            self._stop.wait(self.interval)  # a blocking wait: the guard never spins

    # process mode: this side starts the helper, feeds it the pids, reads its events

    def _config(self) -> dict:
        return dict(priority=self.priority, interval=self.interval, window=self.window.window,
                    hold=self.window.hold, cores=self.cores, limit=self.limit,
                    max_stall=self.max_stall,
                    realtime_only=self.realtime_only, pids=self._pid_list())

    def _start_process(self) -> None:
        code = (f"import sys; sys.path.insert(0, {_PACKAGE_ROOT!r}); "
                "from telerehab_common.host_guard import _serve; _serve()")
        self._sent = self._pid_list()
        # its own process group: a signal to the run's group (Ctrl-C, SIGTERM to the group)
        # is the launcher's to act on, which then stops the guard; the guard ending first
        # said "the run is unguarded" before "interrupted (SIGTERM)". It still ends with
        # the launcher (stdin end of file, and the parent-death signal).
        self._proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", code, json.dumps(self._config())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1,
            close_fds=True, start_new_session=True, preexec_fn=die_with_parent())
        self._spawn(self._read_events, "host-guard-events")
        self._spawn(self._feed_pids, "host-guard-pids")

    def _read_events(self) -> None:
        proc = self._proc
        for line in proc.stdout:
            kind, _, rest = line.rstrip("\n").partition(" ")
            if kind == "ready":
                prio, _, warning = rest.partition(" ")
                self.priority_obtained = int(prio) or None
                self.warning = warning or None
                self._ready.set()
            elif kind == "share":
                self._share = None if rest == "None" else float(rest)
            elif kind == "trip":
                t, _, reason = rest.partition(" ")
                self._tripped(float(t), reason)
        self._ready.set()
        rc = proc.wait()
        if not self._stop.is_set():
            self.warning = (f"host guard: the guard process ended (exit code {rc}); "
                            "the run is unguarded")
            print(self.warning, file=sys.stderr, flush=True)

    def _feed_pids(self) -> None:
        while not self._stop.wait(max(self.interval, 0.1)):
            pids = self._pid_list()
            if pids != self._sent:
                with self._write_lock:
                    try:
                        self._proc.stdin.write("pids " + " ".join(map(str, pids)) + "\n")
                        self._proc.stdin.flush()
                    except (OSError, ValueError):
                        return
                self._sent = pids


def _serve() -> None:
    """The guard process: ``python -c ... _serve() CONFIG_JSON``. One thread, SCHED_FIFO;
    commands on stdin (``pids P ...``, ``stop``; end of file: the launcher is gone),
    events on stdout (``ready PRIO [WARNING]``, ``share X`` every 0.5 s, ``trip T REASON``)."""
    cfg = json.loads(sys.argv[1])
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C is the launcher's business
    limit_rttime(0.5, 1.0)                            # and a runaway guard is the kernel's
    state = {"pids": cfg.pop("pids")}
    os.set_blocking(1, False)                         # never stall on a slow reader...

    def emit(line: str, must: bool = False) -> None:
        data = (line + "\n").encode()
        try:
            if must:                                  # ...except for what has to arrive
                os.set_blocking(1, True)
            os.write(1, data)
        except BlockingIOError:
            pass
        except BrokenPipeError:
            os._exit(0)
        finally:
            if must:
                os.set_blocking(1, False)

    guard = HostGuard(lambda: state["pids"],
                      lambda reason: emit(f"trip {time.monotonic()!r} {reason}", True),
                      process=False, **cfg)
    guard._start_probe()
    guard._go_realtime()
    emit(f"ready {guard.priority_obtained or 0} {guard.warning or ''}".rstrip(), True)
    reported: list = []
    buf = b""
    next_t = time.monotonic()
    last_share = -1.0
    try:
        while True:
            ready, _, _ = select.select([0], [], [], max(0.0, next_t - time.monotonic()))
            if ready:
                chunk = os.read(0, 4096)
                if not chunk:
                    return                                # the launcher closed or died
                buf += chunk
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    cmd, *args = line.decode().split() or [""]
                    if cmd == "stop":
                        return
                    if cmd == "pids":
                        state["pids"] = [int(a) for a in args]
                continue
            now = time.monotonic()
            guard._step(reported)
            if not guard.tripped and now - last_share >= 0.5:
                emit(f"share {guard.share!r}")
                last_share = now
            next_t = now + guard.interval
    finally:
        if guard.probe is not None:
            guard.probe.close()
