"""``--view [PORT]`` of ``telerehab run`` and ``telerehab replay``: the Foxglove live view
(telerehab_eval.view_node, as ``telerehab view`` runs it) for the command's own
ROS_DOMAIN_ID, in its own process, started before the run and ended with it.

The view binds its port before the run starts: a port that is taken (or any other reason
the view cannot serve) refuses the command with the view's one line and nothing runs, so a
run asked for with a view never goes ahead without one. Its address is printed once.
"""
from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading

__all__ = ["LiveView", "ViewStartError", "DEFAULT_PORT"]

DEFAULT_PORT = 8765
_SERVING = re.compile(r"serving \d+ topics to Foxglove on (ws://\S+)")
_ERROR = re.compile(r"^error: (?:view: )?(.*)$")


class ViewStartError(RuntimeError):
    """The view could not start (the message is its one line)."""


class LiveView:
    """The view process on ``domain_id`` at ``host``:``port`` (0: any free port), as a
    context manager: entering waits until it serves (``url``) or raises ViewStartError;
    leaving stops it with SIGINT."""

    def __init__(self, domain_id: int, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 stop_timeout_s: float = 10.0):
        self.domain_id, self.port, self.host = domain_id, port, host
        self.stop_timeout_s = stop_timeout_s
        self.url = ""
        self.proc: subprocess.Popen | None = None
        self._lines: queue.Queue = queue.Queue()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)                      # end of output: the process is gone

    def __enter__(self) -> "LiveView":
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id), PYTHONUNBUFFERED="1",
                   RCUTILS_COLORIZED_OUTPUT="0")
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")     # as `telerehab run`
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "telerehab_eval.view_node", "--ros-args",
             "-p", f"port:={self.port}", "-p", f"host:={self.host}"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        threading.Thread(target=self._pump, daemon=True, name="view-output").start()
        seen = []
        while True:
            line = self._lines.get()               # the view's output, line by line
            if line is None:
                self.proc.wait()
                errors = [m.group(1) for m in map(_ERROR.match, seen) if m]
                why = errors[-1] if errors else (seen[-1] if seen else "no output")
                raise ViewStartError(f"--view: {why.replace('(--port)', '(--view PORT)')}")
            seen.append(line)
            found = _SERVING.search(line)
            if found:
                self.url = found.group(1)
                threading.Thread(target=self._drain, daemon=True, name="view-drain").start()
                return self

    def _drain(self) -> None:
        """Keep reading the view's output (a full pipe would stall it); print its errors."""
        while (line := self._lines.get()) is not None:
            if "[ERROR]" in line or line.startswith("error:"):
                print(f"[view] {line}", file=sys.stderr, flush=True)

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

    def stop(self) -> int | None:
        """SIGINT the view and wait for it (kill after ``stop_timeout_s``); its exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=self.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode
