#!/usr/bin/env python3
"""What a plain rclpy subscriber in another process sees of a run (issue #31): `telerehab run
ARGS` is started, and this process's own node, on rclpy's SingleThreadedExecutor with none
of the project's executor or intra-process path, subscribes to every per-sample topic of the
graph (reliable, keep-last 1000, transient-local: the loop topics' QoS). When the run has
ended, per topic: the distinct stamps received against the plant's steps (metrics.json),
and the receive time minus the stamp, p50 / p99 [ms] (the publisher's lateness after the
sample's deadline plus the transport to this process).

    python scripts/plain_reader_check.py exo-tele --mode realtime --duration 20

Run it with the venv's Python; --domain-id and --out are chosen here (a fresh domain and a
temporary folder). The run's own exit code is reported; the run is ended before this exits.
"""
from __future__ import annotations

import argparse
import json
import os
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

from telerehab_eval.graph_types import GRAPH_TYPES
from telerehab_eval.recorder_core import cdr_stamp
from telerehab_eval.recorder_topics import message_class

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PER_SAMPLE = [t for t in GRAPH_TYPES if t.startswith(("/master/", "/slave/"))
              and t != "/master/reference"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("run_args", nargs=argparse.REMAINDER, help="further `telerehab run` arguments")
    ap.add_argument("--domain-id", type=int, default=77)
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

    for topic in PER_SAMPLE:
        node.create_subscription(message_class(GRAPH_TYPES[topic]), topic, reader(topic), QOS,
                                 raw=True)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(0.05) for _ in iter(stop.is_set, True)])
    spinner.start()
    argv = [str(Path(sys.prefix) / "bin" / "telerehab"), "run", args.scenario, *args.run_args,
            "--domain-id", str(args.domain_id), "--out", str(out), "--quiet", "--no-plot"]
    run = subprocess.Popen(argv)
    try:
        rc = run.wait()
    finally:
        if run.poll() is None:
            run.terminate()
            run.wait()
    time.sleep(1.0)                     # what is still in flight; the run has ended
    stop.set()
    spinner.join()
    node.destroy_node()
    rclpy.try_shutdown()
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {}
    steps = metrics.get("run", {}).get("plant", {}).get("samples")
    print(f"run exit code {rc}; plant steps {steps}")
    print("| topic | stamps received | receive - stamp p50 [ms] | p99 [ms] |")
    print("|---|---|---|---|")
    for topic, seen in got.items():
        if not seen:
            print(f"| {topic} | 0 | | |")
            continue
        lat = (np.array(list(seen.values())) - np.array(list(seen.keys()))) * 1e-6
        print(f"| {topic} | {len(seen)} | {np.percentile(lat, 50):.3f} | {np.percentile(lat, 99):.3f} |")
    return 0 if rc == 0 and steps and all(len(s) == steps for s in got.values() if s) else 1


if __name__ == "__main__":
    raise SystemExit(main())
