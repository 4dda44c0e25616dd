"""Helpers of the integration tests: node processes and a test-side ROS node."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import rclpy

from telerehab_common.ros.executor import make_executor
from telerehab_common.process import die_with_parent

REPO = Path(__file__).resolve().parents[2]


def executable(package: str, name: str) -> str:
    return str(Path(sys.prefix) / "lib" / package / name)


def telerehab(*args, timeout: float = 600.0, env_extra: dict | None = None):
    """Run the telerehab CLI of this venv; returns CompletedProcess (text)."""
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run([str(Path(sys.prefix) / "bin" / "telerehab"), *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


class ChildProcess:
    """A child process in its own session (it dies with the tests), output collected."""

    def __init__(self, argv: list[str], env: dict | None = None):
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True,
                                     env=dict(os.environ) if env is None else env,
                                     preexec_fn=die_with_parent())
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def stop(self) -> int:
        """SIGINT the process group, SIGKILL after 10 s; returns the exit code."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._t.join(timeout=2)
        return self.proc.returncode


class NodeProcess(ChildProcess):
    """A node started as its own process, output collected.

    The test usually plays all of the node's peers from one test node, which the graph
    check (telerehab_common.identity) would fault on: it is off unless ``graph_check``.
    """

    def __init__(self, package: str, exe: str, domain_id: int, args: list[str],
                 graph_check: bool = False):
        check = [] if graph_check else ["-p", "graph_check:=false"]
        super().__init__([executable(package, exe), "--ros-args", *args, *check],
                         node_env(domain_id))


def node_env(domain_id: int) -> dict:
    """The environment of a node process on ``domain_id``."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
                RCUTILS_COLORIZED_OUTPUT="0")


class PeerNode:
    """A node in the test process on its own context/domain; spin until a condition holds."""

    def __init__(self, domain_id: int, name: str = "test_harness"):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = make_executor(context=self.context)
        self.executor.add_node(self.node)

    def collect(self, msg_type, topic: str, qos) -> list:
        """Subscribe to ``topic``; the returned list fills with the messages."""
        out: list = []
        self.node.create_subscription(msg_type, topic, out.append, qos)
        return out

    def connect(self, *endpoints, timeout: float = 30.0, what: str = "the node's subscriptions"):
        """Publishers for (type, topic, qos) tuples, returned once each has a subscriber."""
        pubs = [self.node.create_publisher(t, topic, qos) for t, topic, qos in endpoints]
        self.spin_until(lambda: all(p.get_subscription_count() for p in pubs), timeout, what)
        return pubs

    def spin_until(self, predicate, timeout: float, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# Reads a bag with rosbags alone (types from the definitions embedded in the bag)
READER = r"""
import json, sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML
path = Path(sys.argv[1])
counts, stamps = {}, {}
with AnyReader([path]) as reader:
    for conn, t, raw in reader.messages():
        msg = reader.deserialize(raw, conn.msgtype)
        counts[conn.topic] = counts.get(conn.topic, 0) + 1
        header = getattr(msg, "header", None)
        if header is not None:
            stamps.setdefault(conn.topic, set()).add(header.stamp.sec * 10**9 + header.stamp.nanosec)
meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
topics = [(t["topic_metadata"], t["message_count"]) for t in meta["topics_with_message_count"]]
print(json.dumps({
    "counts": counts,
    "distinct_stamps": {k: len(v) for k, v in stamps.items()},
    "meta": {t["name"]: count for t, count in topics},
    "qos": {t["name"]: t["offered_qos_profiles"] for t, _ in topics},
    "types": {t["name"]: t["type"] for t, _ in topics},
}))
"""


def read_in_other_process(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", READER, str(path)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)
