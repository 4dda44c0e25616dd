"""`telerehab run --view` and `telerehab replay --view`: the live view of the command's own
domain, read by a Foxglove WebSocket client as test_view.py reads `telerehab view`; its
address printed once, the view ended with the command, a taken port refused up front."""
from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from websockets.sync.client import connect

from harness import die_with_parent
from test_view import SUBPROTOCOLS, TOPIC, _advertised, _data

TELEREHAB = str(Path(sys.prefix) / "bin" / "telerehab")


class Command:
    """A telerehab command in its own session, its output line by line on a queue."""

    def __init__(self, argv: list[str]):
        self.proc = subprocess.Popen([TELEREHAB, *argv], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True, preexec_fn=die_with_parent())
        self.lines: list[str] = []
        self._q: queue.Queue = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self._q.put(line.rstrip("\n"))
        self._q.put(None)

    def wait_line(self, prefix: str, timeout: float = 120.0) -> str:
        """The first output line starting with ``prefix`` (AssertionError if the command
        ends or ``timeout`` passes first)."""
        while True:
            try:
                line = self._q.get(timeout=timeout)
            except queue.Empty:
                raise AssertionError(f"no '{prefix}' line:\n" + "\n".join(self.lines)) from None
            if line is None:
                raise AssertionError(f"ended without '{prefix}':\n" + "\n".join(self.lines))
            self.lines.append(line)
            if line.startswith(prefix):
                return line

    def interrupt(self, timeout: float = 60.0) -> int:
        """SIGINT the command's own process (not its group: it must end its view itself)."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGINT)
        code = self.proc.wait(timeout=timeout)
        while (line := self._q.get(timeout=timeout)) is not None:
            self.lines.append(line)
        return code

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def _one_sample_served(url: str) -> None:
    """A client subscribes to /master/joint_states and gets a message data frame."""
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=30) as ws:
        channel = _advertised(ws, TOPIC, timeout=60.0)
        assert channel["schemaName"] == "sensor_msgs/msg/JointState"
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": 3, "channelId": channel["id"]}]}))
        got = _data(ws, 3, 120.0)
        assert got is not None, "no sample served"
        assert len(got[1].position) == 1                      # qube-single: one joint


def _closed(url: str) -> bool:
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    with socket.socket() as s:
        return s.connect_ex((host, int(port))) != 0


def _check_view_lifetime(cmd: Command, url: str, domain_id: int) -> None:
    _one_sample_served(url)
    cmd.interrupt()
    assert sum(line.startswith("view: ws://") for line in cmd.lines) == 1, cmd.lines
    assert f"(ROS_DOMAIN_ID {domain_id};" in cmd.lines[[l.startswith("view:") for l in
                                                        cmd.lines].index(True)]
    assert _closed(url), "the view outlived the command"
    assert not any("Traceback" in line for line in cmd.lines), "\n".join(cmd.lines)


def test_run_view_serves_the_runs_own_domain_and_ends_with_it(tmp_path, domain_id):
    """`telerehab run --view 0`: the address once, the run's samples on it, nothing left
    listening after the run (interrupted here once a sample came through)."""
    cmd = Command(["run", "qube-single", "--duration", "600", "--view", "0", "--domain-id",
                   str(domain_id), "--out", str(tmp_path / "run"), "--no-record", "--no-plot",
                   "--quiet", "--no-progress"])
    try:
        url = cmd.wait_line("view: ").split()[1]
        _check_view_lifetime(cmd, url, domain_id)
    finally:
        cmd.kill()


def test_replay_view_serves_the_replayed_bag(tmp_path, domain_id):
    rec = subprocess.run([TELEREHAB, "run", "qube-single", "--duration", "2", "--out",
                          str(tmp_path / "rec"), "--no-plot", "--quiet", "--no-progress",
                          "--domain-id", str(domain_id)], capture_output=True, text=True)
    assert rec.returncode == 0, rec.stderr[-2000:]
    cmd = Command(["replay", str(tmp_path / "rec" / "bag"), "--rate", "0.02", "--view", "0",
                   "--domain-id", str(domain_id), "--no-progress"])
    try:
        url = cmd.wait_line("view: ").split()[1]
        _check_view_lifetime(cmd, url, domain_id)
    finally:
        cmd.kill()


@pytest.mark.parametrize("command", ["run", "replay"])
def test_a_taken_port_refuses_the_command_before_it_starts(tmp_path, command):
    """One line naming the port and the option, exit code 2 (refused before the start,
    README exit codes; issue #33 item 10: it was 1), and nothing ran (no run folder; the
    replay published nothing: it never opened the bag)."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        target = (["run", "qube-single", "--duration", "1", "--out", str(tmp_path / "run")]
                  if command == "run" else ["replay", str(tmp_path / "no-such-bag")])
        res = subprocess.run([TELEREHAB, *target, "--view", str(port)], capture_output=True,
                             text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"telerehab: error: --view: cannot serve on 127.0.0.1:{port}: ")
    assert "Address already in use" in lines[0] and lines[0].endswith("(--view PORT)")
    assert res.stdout == ""
    assert not (tmp_path / "run").exists()


def test_view_exit_codes_follow_the_readme_table(domain_id):
    """Issue #33 item 10: `telerehab view --port` on a taken port gave 1 (the table says 2:
    refused before the start), and SIGTERM ended it with 0 (the table says 143)."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = subprocess.run([TELEREHAB, "view", "--port", str(port), "--domain-id",
                              str(domain_id)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().startswith(f"telerehab: error: view: cannot serve on 127.0.0.1:{port}")
    cmd = Command(["view", "--port", "0", "--domain-id", str(domain_id)])
    try:
        cmd.wait_line("[INFO]")       # the node is up once it logs
        os.kill(cmd.proc.pid, signal.SIGTERM)
        code = cmd.proc.wait(timeout=60)
        while (line := cmd._q.get(timeout=60)) is not None:
            cmd.lines.append(line)
    finally:
        cmd.kill()
    assert code == 143, cmd.lines
    assert cmd.lines[-1] == "telerehab: error: interrupted (SIGTERM)", cmd.lines
