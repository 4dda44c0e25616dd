#!/usr/bin/env python3
"""What a plain rclpy subscriber in another process sees of a run (issue #31): `telerehab run
ARGS` is started, and this process's own node, on rclpy's SingleThreadedExecutor with none
of the project's executor or intra-process path, subscribes to every per-sample topic of the
graph (reliable, keep-last 1000, transient-local: the loop topics' QoS). With ``--reader
view``, `telerehab view` runs instead, in its own process on the run's domain, and a
Foxglove WebSocket client here subscribes to every per-sample channel before the run starts;
the run is told to wait for the view (``--set master_plant.observer_nodes:=[view]``, what `telerehab
run --view` sets for its own view) before time starts (one reader at a time: each takes every sample of 13 topics, ~13 000 messages a second at
1 kHz, and both beside a 1 kHz run are more than two cores). When the run has ended, per
topic: the distinct stamps received against the plant's steps
(metrics.json), and the receive time minus the stamp, p50 / p99 [ms] (the publisher's
lateness after the sample's deadline plus the transport to this process; for the view, the
view's receive time it serves with each message).

    python scripts/plain_reader_check.py exo-tele --mode realtime --duration 20
    python scripts/plain_reader_check.py --reader view exo-tele --mode realtime --duration 20

(this script's options before the scenario: what follows it goes to `telerehab run`).

Run it with the venv's Python; --domain-id and --out are chosen here (a fresh domain and a
temporary folder). The run's own exit code is reported; the run is ended before this exits.
"""
from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from websockets.sync.client import connect

from telerehab_eval.graph_types import GRAPH_TYPES
from telerehab_eval.recorder_core import cdr_stamp
from telerehab_eval.recorder_topics import message_class
from telerehab_launch.live_view import LiveView

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PER_SAMPLE = [t for t in GRAPH_TYPES if t.startswith(("/master/", "/slave/"))
              and t != "/master/reference"]
MESSAGE_DATA = 0x01              # Foxglove WebSocket binary opcode: sub id u32, log time u64, payload


class ViewReader:
    """The live view in its own process on ``domain_id`` (telerehab_launch.live_view, as
    `run --view` starts it) and a Foxglove WebSocket client subscribed to every per-sample
    channel: ``got`` is, per topic, stamp -> the log time the view served it with [ns]."""

    def __init__(self, domain_id: int):
        self.view = LiveView(domain_id, port=0).__enter__()    # serving once this returns
        self.ws = connect(self.view.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                          max_size=None)
        self.got: dict[str, dict[int, int]] = {t: {} for t in PER_SAMPLE}
        self.status: list[str] = []       # the server's status messages (a dropping backlog)
        channels: dict[str, int] = {}
        while len(channels) < len(PER_SAMPLE):     # advertised at the view's start
            frame = self.ws.recv(timeout=30)
            if isinstance(frame, str) and (msg := json.loads(frame))["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in msg["channels"]
                                 if c["topic"] in self.got})
        self.topic_of = dict(enumerate(PER_SAMPLE))
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[t]} for i, t in self.topic_of.items()]}))
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                    sid, t_ns = struct.unpack_from("<IQ", frame, 1)
                    stamp = cdr_stamp(frame[13:])
                    if stamp is not None:
                        self.got[self.topic_of[sid]].setdefault(stamp, t_ns)
                elif isinstance(frame, str) and (msg := json.loads(frame))["op"] == "status":
                    self.status.append(msg.get("message", ""))
        except Exception:                # the connection closed with the view
            return

    def close(self) -> None:
        self.ws.close()
        self.view.stop()
        self.thread.join(timeout=10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("run_args", nargs=argparse.REMAINDER, help="further `telerehab run` arguments")
    ap.add_argument("--domain-id", type=int, default=77)
    ap.add_argument("--reader", choices=("plain", "view"), default="plain",
                    help="a plain rclpy subscriber here, or `telerehab view` read by a "
                         "Foxglove WebSocket client here")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="plain-reader-")) / "run"
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    node = rclpy.create_node("plain_reader")
    got: dict[str, dict[int, int]] = {t: {} for t in PER_SAMPLE}

    def reader(topic):
        def on(data):
            stamp = cdr_stamp(bytes(data))
            if stamp is not None:
                got[topic].setdefault(stamp, time.time_ns())
        return on

    for topic in PER_SAMPLE if args.reader == "plain" else ():
        node.create_subscription(message_class(GRAPH_TYPES[topic]), topic, reader(topic), QOS,
                                 raw=True)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    view = ViewReader(args.domain_id) if args.reader == "view" else None
    argv = [str(Path(sys.prefix) / "bin" / "telerehab"), "run", args.scenario, *args.run_args,
            "--domain-id", str(args.domain_id), "--out", str(out), "--quiet", "--no-plot"]
    if view is not None:     # time starts once the view listens, as for `telerehab run --view`
        argv += ["--set", "master_plant.observer_nodes:=[view]"]
    run = subprocess.Popen(argv)
    try:
        rc = run.wait()
    finally:
        if run.poll() is None:
            run.terminate()
            run.wait()
    time.sleep(1.0)                     # what is still in flight; the run has ended
    stop.set()
    if view is not None:
        view.close()
    spinner.join()
    node.destroy_node()
    rclpy.try_shutdown()
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {}
    steps = metrics.get("run", {}).get("plant", {}).get("samples")
    print(f"run exit code {rc}; plant steps {steps}")
    reader, got = ("telerehab view", view.got) if view else ("plain rclpy", got)
    print("| reader | topic | stamps received | receive - stamp p50 [ms] | p99 [ms] |")
    print("|---|---|---|---|---|")
    for topic, seen in got.items():
        if not seen:
            print(f"| {reader} | {topic} | 0 | | |")
            continue
        lat = (np.array(list(seen.values())) - np.array(list(seen.keys()))) * 1e-6
        print(f"| {reader} | {topic} | {len(seen)} | {np.percentile(lat, 50):.3f} | "
              f"{np.percentile(lat, 99):.3f} |")
    first = min((min(x) for x in got.values() if x), default=0)
    last = max((max(x) for x in got.values() if x), default=0)
    for topic, seen in got.items():
        if seen and steps and len(seen) != steps:    # where the missing samples are
            k = np.array(sorted(seen))
            gaps = np.diff(k) > 1.5 * np.median(np.diff(k))
            print(f"{reader} {topic}: {steps - len(seen)} missing; its first stamp "
                  f"{(k[0] - first) * 1e-6:.0f} ms after the first of any topic, its last "
                  f"{(last - k[-1]) * 1e-6:.0f} ms before the last, {int(gaps.sum())} gaps "
                  "between")
    for line in sorted(set(view.status)) if view else ():
        print(f"view status: {line} (x{view.status.count(line)})")
    every = all(len(s) == steps for s in got.values() if s)
    return 0 if rc == 0 and steps and every else 1


if __name__ == "__main__":
    raise SystemExit(main())
