"""The run's child processes: a node or a site container each, its output prefixed, logged
and kept for the reason it ended; their stop in order; their CPU time.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

from telerehab_common.host_guard import main_thread_wakeups, read_proc_stat
from telerehab_common.process import die_with_parent

from .errors import RunError
from .layout import RECORDER

__all__ = ["Child", "stop_children", "cpu_seconds", "wakeups", "executable"]

_ERROR_LINES = ("[ERROR]", "[FATAL]", "error:")


class Child:
    """One node process with a prefixed, logged output stream."""

    def __init__(self, name: str, argv: list[str], env: dict, log_path: Path, echo: bool,
                 members: tuple = ()):
        self.name = name
        self.members = tuple(members) or (name,)    # the nodes of this process
        self.log = open(log_path, "w", buffering=1)
        self.tail: deque[str] = deque(maxlen=10)
        self.last_error = ""       # (a traceback after it can push it out of the tail)
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, text=True, bufsize=1,
                                     start_new_session=True, preexec_fn=die_with_parent())
        self.thread = threading.Thread(target=self._pump, args=(echo,), daemon=True)
        self.thread.start()

    def _pump(self, echo: bool) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.log.write(line + "\n")
            self.tail.append(line)
            if line.startswith(_ERROR_LINES):
                self.last_error = line
            if echo:
                print(f"[{self.name}] {line}", file=sys.stderr, flush=True)

    def exit_reason(self, rc: int) -> str:
        """One line of how the node ended: the signal that killed it, or its exit code and
        its last error line (its last line when it logged no error)."""
        if rc < 0:
            try:
                sig = signal.Signals(-rc).name
            except ValueError:
                sig = f"signal {-rc}"
            return f"node {self.name} was killed by {sig}" + (
                " (RLIMIT_RTTIME: it ran SCHED_FIFO without blocking)" if sig == "SIGXCPU" else "")
        lines = [l for l in self.tail if l.strip()]
        last = self.last_error or (lines or [""])[-1]
        return f"node {self.name} exited with code {rc}" + (f": {last}" if last else "")

    @property
    def has_plant(self) -> bool:
        return any(n.endswith("_plant") for n in self.members)

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        self.thread.join(timeout=2.0)
        self.log.close()


def stop_children(children: list[Child], grace: float = 5.0, fault: bool = False,
                   started: bool = True) -> None:
    """Stop every node. At the end of a run the recorder first: while the publishers are
    still alive nothing they sent is lost in flight, and the recorder drains its reader
    cache before it closes the bag (stopping it last lost the final sample under load).
    After a fault the plants first (zero torque now), the recorder last (it then keeps
    what the others sent until they stopped). Before the run's time started (``started``
    False) SIGTERM, which a node still importing ends on silently (SIGINT there is a
    KeyboardInterrupt traceback per node) and a spinning one takes as SIGINT (rclpy's
    shutdown, the containers' flag); once time runs SIGINT, which stops a node between
    two callbacks."""
    sig = signal.SIGINT if started else signal.SIGTERM
    if fault:      # (a site process with a plant and the recorder: with the plants)
        plants = [c for c in children if c.has_plant]
        recorder = [c for c in children if RECORDER in c.members and c not in plants]
        groups = [plants, [c for c in children if c not in plants + recorder], recorder]
    else:
        recorder = [c for c in children if RECORDER in c.members]
        groups = [recorder, [c for c in children if c not in recorder]]
    for group in groups:
        for c in group:
            c.signal(sig)
        deadline = time.monotonic() + grace
        for c in group:
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.proc.wait()
    for c in children:
        c.close()


def wakeups(children: list[Child]) -> dict:
    """How often the main thread of every child process, and of this one under
    ``launcher``, has blocked and been woken so far (host_guard.main_thread_wakeups): a
    realtime site's loop thread wakes once per sample (issue #31)."""
    out = {"launcher": main_thread_wakeups(os.getpid())}
    for c in children:
        out[c.name] = main_thread_wakeups(c.proc.pid)
    return {k: v for k, v in out.items() if v is not None}


def cpu_seconds(children: list[Child]) -> dict:
    """CPU seconds (user + system, all threads) so far of every child process, and of this
    one under ``launcher`` (with ``--compose all`` it runs the nodes)."""
    out = {"launcher": sum(os.times()[:2])}
    for c in children:
        st = read_proc_stat(c.proc.pid)
        if st is not None:
            out[c.name] = st.cpu_seconds
    return out


def executable(kind) -> str:
    prefix = os.environ.get("AMENT_PREFIX_PATH", "")
    candidates = []
    try:
        from ament_index_python.packages import get_package_prefix
        candidates.append(Path(get_package_prefix(kind.package)) / "lib" / kind.package / kind.executable)
    except Exception:
        pass
    candidates.append(Path(sys.prefix) / "lib" / kind.package / kind.executable)
    for c in candidates:
        if c.exists():
            return str(c)
    raise RunError(f"executable {kind.package}/{kind.executable} not found "
                   f"(AMENT_PREFIX_PATH={prefix or 'unset'}); run scripts/bootstrap.sh")

