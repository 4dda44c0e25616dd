#!/usr/bin/env python3
"""Two sites across a veth link vs one host: one-way delay and realtime loop jitter.

    sudo scripts/two_host_benchmark.py [--duration 5] [--period 0.001] [--probes 500] [--json FILE]

Needs root (two network namespaces joined by a veth pair, as tests/integration/netns.py
makes them; removed at the end). Reports, in one run:
  * DDS probe (rclpy, reliable, a stamped std_msgs/Header every 10 ms): one-way delay
    arrival - stamp (one kernel clock, so no offset) and round trip, on one host (Fast DDS
    default transport and UDPv4) and across the veth (UDPv4, static peers);
  * the realtime bilateral loop (qube-tele, ``--period``): `telerehab run` on one host vs
    `telerehab site master|slave` in the two namespaces: master plant tick jitter, real-time
    factor, late ticks, and what the site heartbeats measured (round trip, clock offset).
Run it with the venv's Python (source scripts/bootstrap.sh first).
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
sys.path.insert(0, str(HERE.parent / "tests" / "integration"))
from netns import TwoHosts, unavailable  # noqa: E402

TELEREHAB = str(Path(sys.prefix) / "bin" / "telerehab")


def _probe_child(role: str, count: int) -> int:
    """ping: publishes stamped headers, collects the echoes; pong: echoes, records one-way."""
    import rclpy
    from std_msgs.msg import Header

    from telerehab_common.checks import set_stamp, stamp_ns
    from telerehab_common.ros.executor import make_executor
    from telerehab_common.ros.qos import SAMPLE_QOS

    rclpy.init()
    node = rclpy.create_node(f"probe_{role}")
    ex = make_executor()
    ex.add_node(node)
    out_t, in_t = ("/probe/ping", "/probe/pong") if role == "ping" else ("/probe/pong", "/probe/ping")
    pub = node.create_publisher(Header, out_t, SAMPLE_QOS)
    oneway, rtt = [], []

    def on_msg(m):
        now = time.time_ns()
        if role == "pong":
            oneway.append((now - stamp_ns(m.stamp)) * 1e-6)
            pub.publish(m)
        else:
            rtt.append((now - stamp_ns(m.stamp)) * 1e-6)

    node.create_subscription(Header, in_t, on_msg, SAMPLE_QOS)
    deadline = time.monotonic() + 60
    while (pub.get_subscription_count() < 1 or node.count_publishers(in_t) < 1) and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    if role == "ping":
        next_t = time.monotonic()
        sent = 0
        while sent < count and time.monotonic() < deadline + 60:
            if time.monotonic() >= next_t:
                h = Header()
                set_stamp(h.stamp, time.time_ns())
                pub.publish(h)
                sent += 1
                next_t += 0.01
            ex.spin_once(timeout_sec=0.001)
        end = time.monotonic() + 2.0
        while len(rtt) < count and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        print(json.dumps({"rtt": rtt}))
    else:
        end = time.monotonic() + 60 + count * 0.02
        while len(oneway) < count and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        print(json.dumps({"oneway": oneway}))
    return 0


def _pct(v: list[float], q: float) -> float:
    v = sorted(v)
    return v[min(len(v) - 1, int(round(q / 100 * (len(v) - 1))))] if v else float("nan")


def _probe(prefix_a, prefix_b, env: dict, count: int) -> dict:
    e = dict(os.environ, **env)
    cmd = [sys.executable, __file__, "--probe-child"]
    pong = subprocess.Popen(prefix_b + cmd + ["pong", str(count)], stdout=subprocess.PIPE, text=True, env=e)
    ping = subprocess.Popen(prefix_a + cmd + ["ping", str(count)], stdout=subprocess.PIPE, text=True, env=e)
    rtt = json.loads(ping.communicate(timeout=300)[0].strip().splitlines()[-1])["rtt"]
    oneway = json.loads(pong.communicate(timeout=300)[0].strip().splitlines()[-1])["oneway"]
    return {"probes": len(rtt), "oneway_p50_ms": _pct(oneway, 50), "oneway_p99_ms": _pct(oneway, 99),
            "rtt_p50_ms": _pct(rtt, 50), "rtt_p99_ms": _pct(rtt, 99)}


def _plant(metrics: dict) -> dict:
    p = metrics["run"]["plant"]
    return {k: p.get(k) for k in ("real_time_factor", "jitter_p99_ms", "jitter_max_ms", "late_ticks",
                                  "watchdog_trips", "lateness_p50_ms", "lateness_p99_ms",
                                  "slipped_samples", "ticks")}


def _realtime(hosts, out: Path, duration: float, period: float, domain: int) -> dict:
    sets = ["--set", "/**.bilateral_start:=[1.0]", "--set", f"/**.period:={period}"]
    common = ["qube-tele", "--mode", "realtime", "--duration", str(duration), "--quiet",
              "--no-progress", "--no-record", *sets]
    res = subprocess.run([TELEREHAB, "run", *common, "--out", str(out / "one"),
                          "--domain-id", str(domain)], capture_output=True, text=True, timeout=600)
    # a run that stopped itself (host guard, RLIMIT_RTTIME, min_rtf) is a result too
    one = ({"stopped": res.stderr.strip().splitlines()[-1]} if res.returncode else
           _plant(json.loads((out / "one" / "metrics.json").read_text())))
    procs = []
    for role, ns, peer in (("master", hosts.a, hosts.addr_b), ("slave", hosts.b, hosts.addr_a)):
        procs.append(subprocess.Popen(hosts.prefix(ns) + [TELEREHAB, "site", role, *common, "--out",
                                      str(out / role), "--peer", peer, "--domain-id", str(domain + 1)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    failed = []
    for p in procs:
        _, err = p.communicate(timeout=600)
        if p.returncode:
            failed.append(err.strip().splitlines()[-1])
    if failed:
        return {"one_host": one, "two_hosts": {"stopped": failed[0]}}
    m = json.loads((out / "master" / "metrics.json").read_text())
    two = dict(_plant(m), **{f"heartbeat_{k}": v for k, v in m["site"]["clock"].items()})
    return {"one_host": one, "two_hosts": two}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per realtime run")
    ap.add_argument("--period", type=float, default=0.001, help="loop period of the realtime runs [s]")
    ap.add_argument("--probes", type=int, default=500, help="DDS probes per configuration")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--probe-child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.probe_child:
        return _probe_child(args.probe_child[0], int(args.probe_child[1]))
    why = unavailable()
    if why:
        print(f"two_host_benchmark: {why}", file=sys.stderr)
        return 2
    domain = 180 + os.getpid() % 40
    results = {}
    with TwoHosts() as hosts, tempfile.TemporaryDirectory() as tmp:
        local = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
        results["probe_one_host_default"] = _probe([], [], local, args.probes)
        results["probe_one_host_udp"] = _probe([], [], dict(local, FASTDDS_BUILTIN_TRANSPORTS="UDPv4"),
                                               args.probes)
        # one static-peer list for both ends (the own address is harmless)
        veth = dict(local, FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
                    ROS_STATIC_PEERS=f"{hosts.addr_a};{hosts.addr_b}")
        results["probe_veth_udp"] = _probe(hosts.prefix(hosts.a), hosts.prefix(hosts.b), veth, args.probes)
        results["realtime_bilateral"] = _realtime(hosts, Path(tmp), args.duration, args.period, domain + 2)
        results["realtime_bilateral"]["period_s"] = args.period
    print(json.dumps(results, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
