#!/usr/bin/env python3
"""Lockstep graph speed next to the middleware's ceiling, measured side by side in one run.

    scripts/benchmark.py [--duration 10] [--round-trips 5000] [--rt-duration 5] [--json FILE]

Reports, in one run on this machine:
  * DDS ping-pong: round trips/s of two bare rclpy processes exchanging a 2-joint
    sensor_msgs/JointState (SingleThreadedExecutor, reliable, same QoS as the graph);
  * lockstep steps/s of `telerehab run` for the single-system scenarios (4 nodes) and the
    bilateral ones (qube-tele, exo-tele: 9 nodes), each with the recorder the launcher adds
    (as in every run), as separate processes and --compose,
    read from the master plant's own loop statistics;
  * the same loops in-process without middleware (telerehab_launch.simulate, bilateral_sim);
  * the realtime loop at the default 1 ms period, single system vs bilateral graph: the
    plant's tick jitter and real-time factor;
and the graph rates as fractions of the ping-pong rate. Run it with the venv's Python
(scripts/bootstrap.sh first) or via `scripts/telerehab`'s environment.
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

HERE = Path(__file__).resolve().parent


def _pingpong_child(role: str, count: int, executor: str) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    from telerehab_common.executor import make_executor

    from telerehab_common.endpoints import publisher, subscription
    from telerehab_common.qos import SAMPLE_QOS

    rclpy.init()
    node = rclpy.create_node(f"bench_{role}")
    ex = make_executor("waitset" if executor == "raw" else executor)
    ex.add_node(node)
    out_topic, in_topic = ("/bench/ping", "/bench/pong") if role == "ping" else ("/bench/pong", "/bench/ping")
    pub = publisher(node, JointState, out_topic, SAMPLE_QOS)
    state = {"n": 0, "t": [], "sent": 0.0}
    msg = JointState(name=["elbow", "wrist"], position=[0.1, 0.2], velocity=[0.3, 0.4], effort=[0.0, 0.0])

    def on_msg(m):
        if role == "pong":
            pub.publish(m)
            return
        now = time.perf_counter()
        state["t"].append(now - state["sent"])
        state["n"] += 1
        if state["n"] < count:
            state["sent"] = time.perf_counter()
            pub.publish(msg)

    sub = subscription(node, JointState, in_topic, on_msg, SAMPLE_QOS)
    try:
        if role == "ping":
            while pub.get_subscription_count() < 1 or node.count_publishers(in_topic) < 1:
                ex.spin_once(timeout_sec=0.05)
            ex.spin_once(timeout_sec=0.5)   # let the pong side match our subscription
            t0 = time.perf_counter()
            state["sent"] = t0
            pub.publish(msg)
            if executor == "raw":
                _raw_loop(node, sub, on_msg, state, count)
            while state["n"] < count:
                ex.spin_once(timeout_sec=1.0)
            wall = time.perf_counter() - t0
            rtt = sorted(state["t"])
            print(json.dumps({"round_trips_per_s": count / wall,
                              "rtt_p50_ms": rtt[len(rtt) // 2] * 1e3,
                              "rtt_p99_ms": rtt[int(len(rtt) * 0.99)] * 1e3}), flush=True)
        elif executor == "raw":
            _raw_loop(node, sub, on_msg, state, None)
        else:
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _raw_loop(node, sub, on_msg, state, count) -> None:
    """The ceiling: one rcl wait set built once, no executor; take from the ready
    subscription and answer (what any executor adds is measured against this)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    ctx = node.context
    with ctx.handle:
        ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, ctx.handle)
    h = sub.handle
    while (state["n"] < count) if count is not None else ctx.ok():
        ws.clear_entities()
        ws.add_subscription(h)
        ws.wait(1_000_000_000)
        if ws.get_ready_entities("subscription"):
            taken = h.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                on_msg(taken[0])


EXECUTOR_CANDIDATES = ("raw", "waitset", "events", "single")


def pingpong(count: int, domain: int, executor: str = "waitset") -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    me = [sys.executable, str(Path(__file__).resolve())]
    ex = ["--executor", executor]
    pong = subprocess.Popen(me + ["--child", "pong"] + ex, env=env)
    try:
        res = subprocess.run(me + ["--child", "ping", "--round-trips", str(count)] + ex, env=env,
                             capture_output=True, text=True, timeout=600, check=True)
    finally:
        pong.terminate()
        pong.wait(timeout=10)
    return json.loads(res.stdout.strip().splitlines()[-1])


def graph(scenario: str, duration: float, domain: int, compose: bool, mode: str = "lockstep") -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(Path(sys.prefix) / "bin" / "telerehab"), "run", scenario, "--duration", str(duration),
               "--out", tmp, "--domain-id", str(domain), "--quiet", "--no-progress", "--mode", mode]
        if compose:
            cmd.append("--compose")
        subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=3600)
        plant = json.loads((Path(tmp) / "metrics.json").read_text())["run"]["plant"]
    keys = ("steps_per_s", "wall_time_s", "real_time_factor", "period_mean_ms", "jitter_p99_ms",
            "jitter_max_ms", "late_ticks")
    return {k: plant[k] for k in keys if k in plant}


def in_process(scenario: str, duration: float) -> dict:
    from telerehab_launch.bilateral_sim import simulate_bilateral
    from telerehab_launch.scenario import load
    from telerehab_launch.simulate import simulate_single

    sc = load(scenario)
    sc.set("/**", "duration", duration)
    t0 = time.perf_counter()
    (simulate_bilateral if "synthesis" in sc.nodes else simulate_single)(sc)
    wall = time.perf_counter() - t0
    steps = duration / float(sc.shared.get("period", 0.001))
    return {"steps_per_s": steps / wall, "wall_time_s": wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per graph run")
    ap.add_argument("--round-trips", type=int, default=5000, help="ping-pong round trips")
    ap.add_argument("--rt-duration", type=float, default=5.0, help="seconds per realtime run")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--child", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--executor", choices=EXECUTOR_CANDIDATES, default="waitset",
                    help=argparse.SUPPRESS)
    ap.add_argument("--pingpong-only", action="store_true",
                    help="only the ping-pong of every executor candidate")
    args = ap.parse_args()
    if args.child:
        return _pingpong_child(args.child, args.round_trips, args.executor)
    base = 220 + os.getpid() % 10   # DDS domain ids end at 232
    results = {"machine": {"cpus": os.cpu_count()}, "duration_s": args.duration}
    results["pingpong"] = pingpong(args.round_trips, base)
    rows = []
    for scenario in ("qube-single", "exo-single", "qube-tele", "exo-tele"):
        nodes = 9 if scenario.endswith("tele") else 4
        for compose in (False, True):
            r = graph(scenario, args.duration, base, compose)
            rows.append((scenario, "1 process (--compose)" if compose
                         else f"{nodes} processes + recorder", r))
        rows.append((scenario, "in-process, no DDS", in_process(scenario, args.duration)))
    results["realtime"] = [{"scenario": s, **graph(s, args.rt_duration, base, False, "realtime")}
                           for s in ("qube-single", "qube-tele")]
    results["pingpong_after"] = pingpong(args.round_trips, base)
    ceiling = 0.5 * (results["pingpong"]["round_trips_per_s"] + results["pingpong_after"]["round_trips_per_s"])
    results["runs"] = [{"scenario": s, "layout": l, **r, "fraction_of_pingpong": r["steps_per_s"] / ceiling}
                       for s, l, r in rows]
    print(f"DDS ping-pong (2 rclpy processes, JointState): {results['pingpong']['round_trips_per_s']:.0f} "
          f"round trips/s before, {results['pingpong_after']['round_trips_per_s']:.0f} after "
          f"(rtt p50 {results['pingpong']['rtt_p50_ms']:.2f} ms, p99 {results['pingpong']['rtt_p99_ms']:.2f} ms)")
    print("| scenario | layout | lockstep steps/s | fraction of ping-pong |")
    print("|---|---|---|---|")
    for r in results["runs"]:
        print(f"| {r['scenario']} | {r['layout']} | {r['steps_per_s']:.0f} | {r['fraction_of_pingpong']:.2f} |")
    print(f"realtime, {args.rt_duration:g} s at the default 1 ms period (master plant's timer):")
    print("| scenario | real-time factor | period mean [ms] | jitter p99 [ms] | jitter max [ms] | late ticks |")
    print("|---|---|---|---|---|---|")
    for r in results["realtime"]:
        print(f"| {r['scenario']} | {r.get('real_time_factor', 0):.2f} | {r.get('period_mean_ms', 0):.3f} | "
              f"{r.get('jitter_p99_ms', 0):.3f} | {r.get('jitter_max_ms', 0):.2f} | {r.get('late_ticks', 0)} |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    raise SystemExit(main())
