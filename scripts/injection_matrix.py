#!/usr/bin/env python3
"""Injection matrix of issue #12: for every topic of docs/topics.md, start a run, let a
stray node publish absurd messages on that topic (stamps 100 s in the future, 1e9 N m
torques, 1e9 rad positions) once the run has started, and report how the run ended and
what the plants applied, from the run's own bag.

    python scripts/injection_matrix.py                       # lockstep qube-tele
    python scripts/injection_matrix.py --scenario qube-single --mode realtime \
        --set /**.period:=0.002

Prints a markdown table (docs/results.md, "Faults"). Run it with the venv's Python.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from std_msgs.msg import Header

from telerehab_common.ros.executor import make_executor
from telerehab_common.identity import LOOP_PUBLISHERS
from telerehab_common.ros.qos import CLOCK_QOS, LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS

BIG = 1e9
READ = r"""
import json, sys
from pathlib import Path
from rosbags.highlevel import AnyReader
out = {}
with AnyReader([Path(sys.argv[1])]) as r:
    starts = [r.deserialize(raw, c.msgtype).stamp for c, _, raw in
              r.messages([c for c in r.connections if c.topic == "/telerehab/start"])]
    epoch = min(s.sec * 10**9 + s.nanosec for s in starts)
    for conn, t, raw in r.messages():
        if conn.topic not in ("/master/joint_states", "/slave/joint_states", "/slave/human_torque"):
            continue
        m = r.deserialize(raw, conn.msgtype)
        ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if ns > epoch + 50 * 10**9:
            continue      # the stray's own messages (stamped 100 s ahead): not the plant's
        o = out.setdefault(conn.topic, {"n": 0, "effort": 0.0, "q_min": 1e99, "q_max": -1e99})
        o["n"] += 1
        vals = list(getattr(m, "effort", [])) or list(getattr(m, "torque", []))
        o["effort"] = max([o["effort"]] + [abs(float(x)) for x in vals])
        for x in getattr(m, "position", []):
            o["q_min"], o["q_max"] = min(o["q_min"], float(x)), max(o["q_max"], float(x))
print(json.dumps(out))
"""


def _absurd(topic: str, n: int, stamp_ns: int):
    """A message of the topic's type with absurd content, stamped ``stamp_ns``."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from telerehab_msgs.msg import ControllerState, JointTorque, Score, SiteMotion
    names = ["joint1"] if n == 1 else ["elbow", "wrist"]
    big = [BIG] * n
    h = Header()
    h.stamp.sec, h.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    if topic == "/telerehab/start":
        return Header(stamp=h.stamp, frame_id="stray-run"), LATCHED_QOS
    if topic == "/clock":
        return Clock(clock=Time(sec=h.stamp.sec, nanosec=h.stamp.nanosec)), CLOCK_QOS
    if topic == "/eval/score":
        return Score(header=h, scenario="stray", final=True), LATCHED_QOS
    if topic == "/master/reference":
        pt = JointTrajectoryPoint(positions=big, velocities=big, accelerations=big)
        return JointTrajectory(header=h, joint_names=names, points=[pt]), REFERENCE_QOS
    if topic.endswith("joint_states"):
        return JointState(header=h, name=names, position=big, velocity=big, effort=big), SAMPLE_QOS
    if topic.endswith("controller_state"):
        return ControllerState(header=h, name=names, position_impedance=big,
                               position_desired=big, command=big), SAMPLE_QOS
    if topic == "/slave/reference":
        return SiteMotion(header=h, name=names, position=big, velocity=big,
                          desired_position=big), SAMPLE_QOS
    return JointTorque(header=h, role="stray", name=names, torque=big), SAMPLE_QOS


def one(topic: str, args, domain: int, out: Path) -> dict:
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    cmd = [exe, "run", args.scenario, "--mode", args.mode, "--duration", str(args.duration),
           "--out", str(out), "--domain-id", str(domain), "--no-plot", "--no-progress", "--quiet"]
    for s in args.sets:
        cmd += ["--set", s]
    run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("stray_injector", context=ctx)
    ex = make_executor(context=ctx)
    ex.add_node(node)
    started: list = []
    node.create_subscription(Header, "/telerehab/start", started.append, LATCHED_QOS)
    n = 1 if args.scenario.startswith("qube") else 2
    sent = 0
    try:
        deadline = time.monotonic() + 120
        while not started and run.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        if started:
            epoch = started[0].stamp.sec * 10**9 + started[0].stamp.nanosec
            msg, qos = _absurd(topic, n, epoch + 100 * 10**9)
            pub = node.create_publisher(type(msg), topic, qos)
            end = time.monotonic() + 2.0
            while time.monotonic() < end and run.poll() is None:
                pub.publish(msg)
                sent += 1
                ex.spin_once(timeout_sec=0.01)
        _, err = run.communicate(timeout=600)
    finally:
        if run.poll() is None:
            run.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    line = next((x for x in reversed(err.strip().splitlines()) if x.startswith("telerehab:")), "")
    bag = {}
    if (out / "bag" / "metadata.yaml").exists():
        res = subprocess.run([sys.executable, "-c", READ, str(out / "bag")], capture_output=True,
                             text=True, timeout=120)
        bag = json.loads(res.stdout) if res.returncode == 0 else {}
    return {"topic": topic, "sent": sent, "exit": run.returncode, "line": line, "bag": bag}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="qube-tele")
    ap.add_argument("--mode", default="lockstep")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--domain-id", type=int, default=90)
    ap.add_argument("--topics", nargs="*", default=list(LOOP_PUBLISHERS))
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    work = Path(tempfile.mkdtemp(prefix="inject-"))
    print(f"| topic ({args.scenario}, {args.mode}) | injected | exit | how it ended | max applied "
          "motor torque m / s [N m] | max therapist torque [N m] | joint range m / s [deg] |")
    print("|---|---|---|---|---|---|---|")
    for i, topic in enumerate(args.topics):
        r = one(topic, args, args.domain_id, work / f"t{i}")
        b = r["bag"]

        def eff(t):
            return f"{b[t]['effort']:.3f}" if t in b else "-"

        def rng(t):
            return (f"{b[t]['q_min'] * 57.29578:.1f}…{b[t]['q_max'] * 57.29578:.1f}" if t in b
                    else "-")
        why = r["line"].replace("telerehab: error: ", "").replace("|", "/")[:140]
        print(f"| {topic} | {r['sent']} | {r['exit']} | {why} | {eff('/master/joint_states')} / "
              f"{eff('/slave/joint_states')} | {eff('/slave/human_torque')} | "
              f"{rng('/master/joint_states')} / {rng('/slave/joint_states')} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
