#!/usr/bin/env python3
"""The node graph next to the middleware's ceiling, measured side by side in one run.

    scripts/benchmark.py [--duration 10] [--round-trips 5000] [--rt-duration 10] [--json FILE]
                         [--pingpong-only] [--scenarios A,B] [--layouts none,site,all]
                         [--intra both|on|off] [--relay both|on|off] [--no-lockstep]
                         [--rt-periods 0.001,0.005]
                         [--no-wake-costs] [--no-codec]

Reports, in one run on this machine:
  * DDS ping-pong: round trips/s of two bare rclpy processes exchanging a 2-joint
    sensor_msgs/JointState (reliable, the graph's QoS), with every executor candidate:
    `raw` (a loop over one rcl wait set, no executor: the ceiling), `waitset`
    (telerehab_common.ros.executor.WaitSetExecutor), `events` (rclpy's experimental
    EventsExecutor), `single` (rclpy's SingleThreadedExecutor); before and after the graphs;
  * lockstep steps/s of `telerehab run` for every scenario in every layout (`--compose
    none|site|all`, each with the recorder as in every run), read from the master plant's
    own loop statistics, with the intra-process path on and off (``--intra``;
    telerehab_common.ros.intra), and the same loops in-process without middleware; the
    graph's CPU per sample (all node processes) as a multiple of the in-process time per
    sample of the same run;
  * what one loop message costs (``--no-codec`` skips it): rclpy's typed and raw publish
    and take, serialize and deserialize, against the wire codec's encode and decode and a
    publish on the local path;
  * per run: messages published and deliveries (message x subscriber) per sample, from the
    bag's counts and the graph's subscriber counts, and CPU microseconds per sample of every
    process (from /proc, start to the last sample);
  * realtime in the default layout at each of ``--rt-periods``: real-time factor, tick
    lateness against the wall clock, late ticks, watchdog trips (or the reason it stopped),
    the answered fraction and the command lag, CPU per sample;
  * what one wake-up costs here (``--no-wake-costs`` skips it): CPU per tick of a bare Python
    loop sleeping to deadlines, of an empty rclpy timer on our executor, and of one rcl wait
    that finds nothing (on 40 subscriptions and on 1), normal scheduler and SCHED_FIFO; and the publishing thread's CPU per
    write with no reader, one in the same process, one or two in other processes;
and the graph rates as fractions of the ceiling. Run it with the venv's Python
(scripts/bootstrap.sh first).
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

    from telerehab_common.ros.executor import make_executor

    from telerehab_common.ros.endpoints import publisher, subscription
    from telerehab_common.ros.qos import SAMPLE_QOS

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


def _ros_env(domain: int) -> dict:
    """The environment of a benchmark child: its own domain, discovery on this host."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def pingpong(count: int, domain: int, executor: str = "waitset") -> dict:
    env = _ros_env(domain)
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


def graph(scenario: str, duration: float, domain: int, compose: str, mode: str = "lockstep",
          sets=(), intra: bool = True, env: dict | None = None) -> dict:
    """One `telerehab run` (in ``env``, else this environment); its plant statistics, CPU and
    message counts per sample."""
    import yaml
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(Path(sys.prefix) / "bin" / "telerehab"), "run", scenario, "--duration", str(duration),
               "--out", tmp, "--domain-id", str(domain), "--quiet", "--no-progress", "--no-plot",
               "--mode", mode, "--compose", compose,
               "--set", f"/**.intra_process:={'true' if intra else 'false'}"]
        for s in sets:
            cmd += ["--set", s]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=3600, env=env)
        if res.returncode != 0:
            lines = [l for l in res.stderr.splitlines() if l.startswith("telerehab: error")]
            return {"stopped": (lines or res.stderr.splitlines()[-1:] or ["?"])[-1]}
        metrics = json.loads((Path(tmp) / "metrics.json").read_text())
        meta = yaml.safe_load((Path(tmp) / "bag" / "metadata.yaml").read_text())
    run = metrics["run"]
    plant = run["plant"]
    keys = ("steps_per_s", "wall_time_s", "real_time_factor", "period_mean_ms", "jitter_p99_ms",
            "jitter_max_ms", "late_ticks", "ticks", "watchdog_trips", "samples", "lateness_p50_ms",
            "lateness_p99_ms", "lateness_max_ms", "slipped_samples", "command_lag_0",
            "command_lag_1", "command_lag_2_plus")
    out = {k: plant[k] for k in keys if k in plant}
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    n = max(1, plant.get("samples", 1))
    subs = run.get("subscribers", {})
    out["messages_per_sample"] = sum(counts.get(t, 0) for t in subs) / n
    out["deliveries_per_sample"] = sum(counts.get(t, 0) * k for t, k in subs.items()) / n
    out["cpu_us_per_sample"] = run.get("cpu_us_per_sample", {})
    out["wakeups_per_sample"] = run.get("wakeups_per_sample", {})
    # the fraction of the plant's samples its controller answered (realtime: a sample the
    # command of which came too late ran on the previous one, zero-order hold)
    out["answered"] = {site: counts.get(f"/{site}/command", 0) / n for site in ("master", "slave")
                       if f"/{site}/command" in counts}
    out["layout"] = run.get("compose")
    out["joints"] = [{k: j.get(k) for k in ("xi_max_deg", "tp_rmse_nm")} for j in metrics["joints"]]
    return out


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


SCENARIOS = ("qube-single", "exo-single", "qube-tele", "exo-tele")

_CODEC_COST = """
import sys, time
from telerehab_common.ros.intra import setup_process
N, MODE = int(sys.argv[1]), sys.argv[2]     # dds: rclpy and the codec; local: the local path
setup_process(MODE == "local")   # the participant ignores its own readers on the local path
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from telerehab_common.ros.endpoints import publisher, subscription
from telerehab_common.ros.executor import WaitSetExecutor
from telerehab_common.ros.qos import SAMPLE_QOS
from telerehab_common.wire import codec_for
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion
import json
names = ["elbow", "wrist"]
msgs = {
    "JointTorque": JointTorque(role="patient", name=names, torque=[0.1, 0.2]),
    "JointState": JointState(name=names, position=[0.1, 0.2], velocity=[0.3, 0.4], effort=[0.5, 0.6]),
    "SiteMotion": SiteMotion(name=names, position=[0.1, 0.2], velocity=[0.3, 0.4],
                             desired_position=[0.5, 0.6]),
    "ControllerState": ControllerState(controller="arii", name=names, estimate_names=["a1", "a2", "a3"],
                                       estimates=[1.0, 2.0, 3.0], **{f: [0.1, 0.2] for f in (
        "position_desired", "velocity_desired", "acceleration_desired", "position_impedance",
        "velocity_impedance", "impedance_error", "impedance_error_rate", "sliding_error",
        "tau_net", "command_unsaturated", "command")}),
}
rclpy.init()
out = {}
def per_call(fn, n=N):
    t = time.thread_time()
    for _ in range(n):
        fn()
    return (time.thread_time() - t) / n * 1e6
for kind, msg in msgs.items():
    cls = type(msg)
    topic = "/bench/" + kind.lower()
    if MODE == "local":   # one typed subscription in the same executor: publish + delivery
        local = WaitSetExecutor(intra_process=True)
        lnode = rclpy.create_node("codec_cost_local_" + kind.lower())
        lpub = publisher(lnode, cls, topic, SAMPLE_QOS)
        subscription(lnode, cls, topic, lambda m: None, SAMPLE_QOS)
        local.add_node(lnode)
        lpub.publish(msg)
        local.spin_once(0.0)
        def publish_and_deliver():
            lpub.publish(msg)
            local._follow(local._entities)
        out[kind] = {"local_publish_and_deliver": per_call(publish_and_deliver)}
        local.shutdown()
        lnode.destroy_node()
        continue
    node = rclpy.create_node("codec_cost_" + kind.lower())
    codec = codec_for(cls)
    data = serialize_message(msg)
    row = {"bytes": len(codec.encode(msg)),
           "rclpy_serialize": per_call(lambda: serialize_message(msg)),
           "rclpy_deserialize": per_call(lambda: deserialize_message(data, cls)),
           "codec_encode": per_call(lambda: codec.encode(msg)),
           "codec_decode": per_call(lambda: codec.decode(data))}
    # DDS to two readers in this process (the path off): the publisher's and the reader's side
    off = WaitSetExecutor(intra_process=False)
    off.add_node(node)
    pub = node.create_publisher(cls, topic, SAMPLE_QOS)
    other = rclpy.create_node("codec_cost_reader_" + kind.lower())
    subs = [other.create_subscription(cls, topic, lambda m: None, SAMPLE_QOS, raw=raw)
            for raw in (False, True)]
    row["publish_typed_dds"] = per_call(lambda: pub.publish(msg), N // 4)
    row["publish_raw_dds"] = per_call(lambda: pub.publish(data), N // 4)
    def take(sub, raw):
        with sub.handle:
            return sub.handle.take_message(cls, raw)
    for name, sub, raw in (("take_typed", subs[0], False), ("take_raw", subs[1], True)):
        got = 0
        t = time.thread_time()
        while take(sub, raw) is not None:
            got += 1
        row[name] = (time.thread_time() - t) / max(1, got) * 1e6
    other.destroy_node()
    off.shutdown()
    node.destroy_node()
    out[kind] = row
print(json.dumps(out))
rclpy.shutdown()
"""


def codec_costs(domain: int, n: int = 3000) -> dict:
    """CPU microseconds per call of one loop message's way (see ``_CODEC_COST``), by type."""
    rows: dict = {}
    for mode in ("dds", "local"):
        res = subprocess.run([sys.executable, "-c", _CODEC_COST, str(n), mode],
                             capture_output=True, text=True, timeout=600, env=_ros_env(domain),
                             check=True)
        for kind, row in json.loads(res.stdout.splitlines()[-1]).items():
            rows.setdefault(kind, {}).update(row)
    return rows

_WAKE = """
import os, sys, time
fifo = int(sys.argv[2])
if fifo:
    from telerehab_common.process import set_fifo_priority
    set_fifo_priority(fifo)
T, n = float(sys.argv[1]), int(sys.argv[3])
t0 = time.monotonic() + 0.01
late = []
c0 = time.process_time()
for k in range(n):
    d = t0 + k * T
    now = time.monotonic()
    if d > now:
        time.sleep(d - now)          # CPython: clock_nanosleep to an absolute deadline
    late.append(time.monotonic() - d)
cpu_us = (time.process_time() - c0) / n * 1e6
late.sort()
print(late[len(late) // 2] * 1e3, late[int(len(late) * 0.99)] * 1e3, late[-1] * 1e3, cpu_us)
"""


_WAKE_COST = """
import sys, time
kind, period, fifo = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
if fifo:
    from telerehab_common.process import set_fifo_priority
    set_fifo_priority(fifo)
n = int(2.0 / period)
import rclpy
from rclpy.clock import Clock, ClockType
from telerehab_common.ros.executor import WaitSetExecutor
rclpy.init()
node = rclpy.create_node("wake_cost")
if kind == "timer":                       # an empty timer callback on our executor
    ticks = [0]
    node.create_timer(period, lambda: ticks.__setitem__(0, ticks[0] + 1),
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
    ex = WaitSetExecutor()
    ex.add_node(node)
    c0, t0 = time.process_time(), time.monotonic()
    while ticks[0] < n:
        ex.spin_once(0.1)
    print((time.process_time() - c0) / ticks[0] * 1e6)
else:                                     # one rcl wait on 40 (or 1) subscriptions, none ready
    from rclpy._rclpy_pybind11 import WaitSet
    from sensor_msgs.msg import JointState
    subs = [node.create_subscription(JointState, f"wake_cost_{i}", lambda m: None, 10)
            for i in range(40 if kind == "wait0" else 1)]
    ws = WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)
    c0 = time.process_time()
    for _ in range(n):
        ws.clear_entities()
        for sub in subs:
            ws.add_subscription(sub.handle)
        ws.wait(0)
    print((time.process_time() - c0) / n * 1e6)
rclpy.shutdown()
"""


def wake_costs(domain: int, priority: int = 50) -> list[dict]:
    """CPU microseconds per wake-up, at 1 and 5 ms, on the normal scheduler and SCHED_FIFO
    ``priority`` (each a fresh process): the bare loop of :func:`wake_floor` and the two
    rclpy loops of ``_WAKE_COST``."""
    env = _ros_env(domain)
    rows = []
    for kind in ("sleep", "timer", "wait0", "wait1"):
        for period in ((0.001,) if kind.startswith("wait") else (0.001, 0.005)):
            row = {"kind": kind, "period_ms": period * 1e3}
            for name, fifo in (("normal", 0), ("fifo", priority)):
                if kind == "sleep":
                    row[name] = wake_floor(period, fifo, int(2.0 / period))["cpu_us_per_tick"]
                    continue
                res = subprocess.run([sys.executable, "-c", _WAKE_COST, kind, str(period), str(fifo)],
                                     capture_output=True, text=True, timeout=120, env=env, check=True)
                row[name] = float(res.stdout.split()[-1])
            rows.append(row)
    return rows


_PUBLISH_COST = """
import sys, time
import rclpy
from sensor_msgs.msg import JointState
from telerehab_common.ros.endpoints import publisher, subscription
from telerehab_common.ros.executor import WaitSetExecutor
from telerehab_common.ros.qos import SAMPLE_QOS
role, readers, local = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("publish_cost_" + role)
ex = WaitSetExecutor()
ex.add_node(node)
if role == "sink":                        # a reader in another process, spinning
    subscription(node, JointState, "/bench/cost", lambda m: None, SAMPLE_QOS)
    try:
        while rclpy.ok():
            ex.spin_once(0.1)
    except Exception:                     # terminated: rclpy's shutdown ends the spin
        pass
    raise SystemExit
pub = publisher(node, JointState, "/bench/cost", SAMPLE_QOS)
if local:                                 # a reader in this process (the site layouts)
    subscription(node, JointState, "/bench/cost", lambda m: None, SAMPLE_QOS)
while pub.get_subscription_count() < readers + local:
    ex.spin_once(0.05)
ex.spin_once(0.5)
msg = JointState(name=["elbow", "wrist"], position=[0.1, 0.2], velocity=[0.3, 0.4],
                 effort=[0.0, 0.0])
n, spent, t = 2000, 0.0, time.monotonic()
for _ in range(n):                        # at 1 kHz; only the write is timed (thread CPU)
    c0 = time.thread_time()
    pub.publish(msg)
    spent += time.thread_time() - c0
    ex.spin_once(0.0)
    t += 0.001
    if t > time.monotonic():
        time.sleep(t - time.monotonic())
print(spent / n * 1e6)
rclpy.shutdown()
"""


def publish_costs(domain: int) -> list[dict]:
    """CPU microseconds of the publishing thread per JointState write at 1 kHz, by where its
    readers are: none, one in the same process, one or two in other processes."""
    env = _ros_env(domain)
    rows = []
    for remote, local in ((0, 0), (0, 1), (1, 0), (2, 0)):
        sinks = [subprocess.Popen([sys.executable, "-c", _PUBLISH_COST, "sink", "0", "0"], env=env)
                 for _ in range(remote)]
        try:
            res = subprocess.run([sys.executable, "-c", _PUBLISH_COST, "source", str(remote),
                                  str(local)], capture_output=True, text=True, timeout=120,
                                 env=env, check=True)
        finally:
            for p in sinks:
                p.terminate()
                p.wait(timeout=10)
        rows.append({"remote_readers": remote, "local_readers": local,
                     "publish_cpu_us": float(res.stdout.split()[-1])})
    return rows


_WAKE_KINDS = {"sleep": "bare Python loop sleeping to deadlines (no ROS)",
               "timer": "empty rclpy timer callback, WaitSetExecutor",
               "wait0": "one rcl wait finding nothing, 40 subscriptions (no period)",
               "wait1": "one rcl wait finding nothing, 1 subscription (no period)"}


def wake_floor(period: float = 0.001, priority: int = 50, samples: int = 5000) -> dict:
    """The platform's floor for tick lateness: a bare Python loop that sleeps to absolute
    deadlines at ``period`` on SCHED_FIFO ``priority`` (0: the normal scheduler; no ROS, no
    work), and its CPU per tick."""
    res = subprocess.run([sys.executable, "-c", _WAKE, str(period), str(priority), str(samples)],
                         capture_output=True, text=True, timeout=120, check=True)
    p50, p99, mx, cpu = (float(x) for x in res.stdout.split())
    return {"lateness_p50_ms": p50, "lateness_p99_ms": p99, "lateness_max_ms": mx,
            "cpu_us_per_tick": cpu}


def _pingpongs(count: int, domain: int, rounds: int = 3) -> dict:
    """Every candidate ``rounds`` times, interleaved; the round with the median rate."""
    runs = {kind: [] for kind in EXECUTOR_CANDIDATES}
    for _ in range(rounds):
        for kind in EXECUTOR_CANDIDATES:
            runs[kind].append(pingpong(count, domain, kind))
    return {kind: sorted(r, key=lambda x: x["round_trips_per_s"])[len(r) // 2]
            for kind, r in runs.items()}


def _cpu_text(cpu: dict) -> str:
    return ", ".join(f"{k} {v:.0f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]) if v >= 1)


def _table(columns: list[str], rows: list[dict], cells) -> None:
    """A Markdown table of benchmark rows: ``cells(row)`` after scenario and layout, or
    'stopped: why' for a run that was stopped."""
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        rest = f"stopped: {r['stopped']} |" + " |" * (len(columns) - 3) if "stopped" in r else (
            f"{cells(r)} |")
        print(f"| {r['scenario']} | {r['layout']} | {rest}")


def _lockstep_cells(r: dict) -> str:
    extra = (f"{r['messages_per_sample']:.1f} | {r['deliveries_per_sample']:.1f} | "
             f"{_cpu_text(r['cpu_us_per_sample'])} | {r['x_in_process']:.2f}"
             if "messages_per_sample" in r else " | | | 1")
    return f"{r['steps_per_s']:.0f} | {r['fraction_of_ceiling']:.2f} | {extra}"


def nodes_cpu_us(r: dict) -> float:
    """CPU microseconds per sample of a run's node processes (all but the launcher)."""
    return sum(v for k, v in r.get("cpu_us_per_sample", {}).items() if k != "launcher")


_LAGS = ("command_lag_0", "command_lag_1", "command_lag_2_plus")


def _realtime_cells(r: dict) -> str:
    late = r.get("late_ticks", 0) / max(1, r.get("ticks", 1))
    xi = "/".join(f"{j['xi_max_deg']:.2f}" for j in r["joints"])
    return (f"{r.get('real_time_factor', 0):.3f} | "
            f"{r.get('lateness_p50_ms', 0):.2f} / {r.get('lateness_p99_ms', 0):.2f} / "
            f"{r.get('lateness_max_ms', 0):.1f} | {r.get('late_ticks', 0)} ({late:.1%}) | "
            f"{r.get('slipped_samples', 0)} | {r.get('watchdog_trips', 0)} | {xi} | "
            f"{' / '.join(f'{v:.2f}' for v in r.get('answered', {}).values())} | "
            f"{' / '.join(f'{r[k]:.2f}' for k in _LAGS if k in r)} | "
            f"{_cpu_text(r['cpu_us_per_sample'])}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per lockstep run")
    ap.add_argument("--round-trips", type=int, default=5000, help="ping-pong round trips")
    ap.add_argument("--rt-duration", type=float, default=10.0, help="seconds per realtime run")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenarios")
    ap.add_argument("--layouts", default="none,site,all", help="comma-separated --compose layouts")
    ap.add_argument("--rt-layout", default="auto", help="--compose layout of the realtime runs")
    ap.add_argument("--intra", choices=("both", "on", "off"), default="both",
                    help="lockstep runs of the layouts site/one/all with the intra-process "
                         "path on, off or both (none: one process per node, no local path)")
    ap.add_argument("--relay", choices=("both", "on", "off"), default="both",
                    help="lockstep runs of the bilateral scenarios in layout site with the "
                         "sites' record relays on, off or both (off: the recorder in the master "
                         "site's process; docs/design.md \"The "
                         "record relay\")")
    ap.add_argument("--no-codec", action="store_true", help="skip the per-message costs")
    ap.add_argument("--rt-periods", default="0.001",
                    help="comma-separated sample periods [s] of the realtime runs (CPU per sample "
                         "against the period: what a wake-up costs)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--laws", action="store_true",
                    help="also the in-process engine with the laws compiled and interpreted "
                         "side by side, and the laws' own CPU per sample per core "
                         "(scripts/laws_benchmark.py)")
    ap.add_argument("--no-wake-costs", action="store_true", help="skip the wake-up costs")
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep runs")
    ap.add_argument("--pingpong-only", action="store_true",
                    help="only the ping-pong of every executor candidate")
    ap.add_argument("--child", choices=("ping", "pong"), help=argparse.SUPPRESS)
    ap.add_argument("--executor", choices=EXECUTOR_CANDIDATES, default="waitset",
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return _pingpong_child(args.child, args.round_trips, args.executor)
    base = 220 + os.getpid() % 10   # DDS domain ids end at 232
    scenarios = [s for s in args.scenarios.split(",") if s]
    layouts = [l for l in args.layouts.split(",") if l]
    results = {"machine": {"cpus": os.cpu_count()}, "duration_s": args.duration}
    results["pingpong"] = _pingpongs(args.round_trips, base)
    if not args.pingpong_only:
        rows = []
        intras = {"both": (True, False), "on": (True,), "off": (False,)}[args.intra]
        for scenario in ([] if args.no_lockstep else scenarios):
            before = in_process(scenario, args.duration)
            graphs = []
            relays = ({"both": (True, False), "on": (True,), "off": (False,)}[args.relay]
                      if scenario.endswith("-tele") else (True,))
            for layout in layouts:
                for intra in ((True,) if layout == "none" else intras):
                    for relay in (relays if layout == "site" else (True,)):
                        label = (f"--compose {layout}"
                                 + ("" if intra or layout == "none" else ", intra_process off")
                                 + ("" if relay else ", record relay off"))
                        sets = () if relay else ("recorder.relayed_topics:=['']",)
                        graphs.append((label, graph(scenario, args.duration, base, layout,
                                                    sets=sets, intra=intra)))
            after = in_process(scenario, args.duration)
            # the in-process time per sample, measured before and after the graphs
            us = 0.5e6 * (1 / before["steps_per_s"] + 1 / after["steps_per_s"])
            for label, r in graphs:
                if "stopped" not in r:
                    r["x_in_process"] = nodes_cpu_us(r) / us
                rows.append((scenario, label, r))
            rows.append((scenario, "in-process, no DDS", {
                "steps_per_s": 1e6 / us, "wall_time_s": before["wall_time_s"],
                "us_per_sample": us}))
        results["lockstep"] = [{"scenario": s, **r, "layout": l} for s, l, r in rows]
        results["wake_floor"] = wake_floor()
        results["realtime"] = [
            {"scenario": s, **graph(s, args.rt_duration, base, args.rt_layout, "realtime",
                                    (f"/**.period:={T}",)), "period_ms": float(T) * 1e3}
            for T in args.rt_periods.split(",") for s in scenarios]
        for r in results["realtime"]:
            r["layout"] = f"{r.get('layout') or args.rt_layout}, {r['period_ms']:g} ms"
        results["pingpong_after"] = _pingpongs(args.round_trips, base)
        if not args.no_codec:
            results["codec"] = codec_costs(base)
        if not args.no_wake_costs:
            results["wake_costs"] = wake_costs(base)
            results["publish_costs"] = publish_costs(base)
    both = [results["pingpong"]] + ([results["pingpong_after"]] if "pingpong_after" in results else [])
    rate = {k: sum(p[k]["round_trips_per_s"] for p in both) / len(both) for k in EXECUTOR_CANDIDATES}
    ceiling = max(rate.values())
    results["ceiling_round_trips_per_s"] = ceiling
    print("DDS ping-pong, 2 rclpy processes, JointState (median of 3 interleaved rounds; mean of before/after):")
    print("| executor | round trips/s | rtt p50 [ms] | fraction of the ceiling |")
    print("|---|---|---|---|")
    for k in EXECUTOR_CANDIDATES:
        print(f"| {k} | {rate[k]:.0f} | {results['pingpong'][k]['rtt_p50_ms']:.3f} | {rate[k] / ceiling:.2f} |")
    if args.pingpong_only:
        _dump(args, results)
        return 0
    if args.laws:
        import laws_benchmark
        results["laws"] = laws_benchmark.measure(scenarios, min(args.duration, 5.0))
        laws_benchmark.print_tables(results["laws"])
    if results["lockstep"]:
        print(f"lockstep, {args.duration:g} s simulated (ceiling {ceiling:.0f} round trips/s):")
        for r in results["lockstep"]:
            if "stopped" not in r:
                r["fraction_of_ceiling"] = r["steps_per_s"] / ceiling
        _table(["scenario", "layout", "steps/s", "fraction of ceiling", "messages/sample",
                "deliveries/sample", "CPU us/sample per process",
                "node CPU / in-process time"], results["lockstep"], _lockstep_cells)
    w = results["wake_floor"]
    print(f"realtime, {args.rt_duration:g} s per run, --compose {args.rt_layout}; "
          f"lateness = start of sample k - its deadline. Platform floor (bare Python loop sleeping "
          f"to 1 ms deadlines, SCHED_FIFO 50): p50 {w['lateness_p50_ms']:.3f} ms, p99 "
          f"{w['lateness_p99_ms']:.3f} ms, max {w['lateness_max_ms']:.2f} ms")
    _table(["scenario", "layout", "RTF", "lateness p50 / p99 / max [ms]", "late ticks",
            "slipped samples", "watchdog trips", "xi_max [deg]", "answered m / s",
            "master command lag 0 / 1 / 2+", "CPU us/sample per process"], results["realtime"],
           _realtime_cells)
    if "codec" in results:
        print("One loop message, CPU us per call (2 joints; DDS: one process, two readers):")
        cols = ("bytes", "rclpy_serialize", "codec_encode", "rclpy_deserialize", "codec_decode",
                "publish_typed_dds", "publish_raw_dds", "take_typed", "take_raw",
                "local_publish_and_deliver")
        print("| message | " + " | ".join(c.replace("_", " ") for c in cols) + " |")
        print("|---" * (len(cols) + 1) + "|")
        for kind, row in results["codec"].items():
            print(f"| {kind} | " + " | ".join(f"{row[c]:.0f}" if c == "bytes" else f"{row[c]:.1f}"
                                            for c in cols) + " |")
    if "wake_costs" in results:
        print("CPU per wake-up [us] (one process each; 2 s):")
        print("| loop | period [ms] | normal scheduler | SCHED_FIFO 50 |")
        print("|---|---|---|---|")
        for w in results["wake_costs"]:
            period = f"{w['period_ms']:g}" if not w["kind"].startswith("wait") else "-"
            print(f"| {_WAKE_KINDS[w['kind']]} | {period} | {w['normal']:.1f} | {w['fifo']:.1f} |")
        print("CPU of one JointState write at 1 kHz [us] (publishing thread), by its readers:")
        print("| readers in this process | readers in other processes | publish CPU [us] |")
        print("|---|---|---|")
        for w in results["publish_costs"]:
            print(f"| {w['local_readers']} | {w['remote_readers']} | {w['publish_cpu_us']:.1f} |")
    _dump(args, results)
    return 0


def _dump(args, results) -> None:
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    raise SystemExit(main())
