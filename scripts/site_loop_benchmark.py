#!/usr/bin/env python3
"""The realtime site loop (issue #31), measured as its issue asks, in one run:

  * the platform's floor: a bare Python loop sleeping to 1 ms deadlines on SCHED_FIFO 50,
    measured before and after the runs (its p99 is the bound of the runs' tick lateness);
  * per scenario (qube-tele, exo-tele; HTR, default options, 1 ms): ``--runs`` realtime runs
    of ``--duration`` s in a row, each with its real-time factor, the share of steps on the
    command of the same sample, watchdog trips, tick lateness, xi_max, CPU and wake-ups per
    sample of each process, and how it ended; plus one lockstep run of the same length,
    whose xi_max the realtime ones are compared with;
  * ``--tp`` qube-tele realtime runs of ``--tp-duration`` s (region F exists: E starts at
    100 s) with direct, scaled and HTR, and their TP_RMSE order;
  * ``--busy N``: the runs again beside N busy-loop processes on the normal scheduler.

    scripts/site_loop_benchmark.py [--scenarios S,..] [--duration S] [--runs N] [--period T]
                                   [--tp] [--tp-duration S] [--busy N] [--json FILE]

Realtime runs use SCHED_FIFO: run this on a machine you watch, nothing else on it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import benchmark  # noqa: E402  (graph, wake_floor)

_BUSY = "import time\nend = time.monotonic() + float(__import__('sys').argv[1])\n" \
        "while time.monotonic() < end:\n    pass\n"


def realtime(scenario: str, duration: float, period: float, domain: int, sets=()) -> dict:
    r = benchmark.graph(scenario, duration, domain, "site", "realtime",
                        (f"/**.period:={period}",) + tuple(sets))
    r["scenario"] = scenario
    return r


def _row(r: dict, lockstep_xi: float | None) -> str:
    if "stopped" in r:
        return f"| {r['scenario']} | stopped: {r['stopped']} |" + " |" * 8
    xi = r["joints"][0]["xi_max_deg"]
    rel = f" ({100 * (xi / lockstep_xi - 1):+.1f} %)" if lockstep_xi else ""
    cpu = ", ".join(f"{k} {v:.0f}" for k, v in r["cpu_us_per_sample"].items() if k != "launcher")
    wake = ", ".join(f"{k} {v:.2f}" for k, v in r.get("wakeups_per_sample", {}).items()
                     if k != "launcher")
    return (f"| {r['scenario']} | {r['real_time_factor']:.3f} | {r.get('command_lag_0', 0):.4f} "
            f"| {r.get('watchdog_trips', 0)} | {r.get('lateness_p99_ms', float('nan')):.3f} "
            f"| {r.get('slipped_samples', 0)} | {xi:.3f}{rel} | {cpu} | {wake} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="qube-tele,exo-tele")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--period", type=float, default=0.001)
    ap.add_argument("--tp", action="store_true", help="also the TP_RMSE order of the strategies")
    ap.add_argument("--tp-duration", type=float, default=130.0)
    ap.add_argument("--busy", type=int, default=0, help="busy-loop processes beside the runs")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    domain = 200 + os.getpid() % 30
    out: dict = {"floor_before": benchmark.wake_floor(args.period)}
    busy = [subprocess.Popen([sys.executable, "-c", _BUSY, "36000"]) for _ in range(args.busy)]
    try:
        out["runs"] = []
        for scenario in [s for s in args.scenarios.split(",") if s]:
            lock = benchmark.graph(scenario, args.duration, domain, "site", "lockstep")
            lock["scenario"] = scenario
            out["runs"].append({"lockstep": lock, "realtime": [
                realtime(scenario, args.duration, args.period, domain) for _ in range(args.runs)]})
        if args.tp:
            out["tp"] = {s: realtime("qube-tele", args.tp_duration, args.period, domain,
                                     (f"synthesis.strategy:={s}",))
                         for s in ("direct", "scaled", "htr")}
    finally:
        for p in busy:
            p.kill()
            p.wait()
    out["floor_after"] = benchmark.wake_floor(args.period)
    floor = max(out["floor_before"]["lateness_p99_ms"], out["floor_after"]["lateness_p99_ms"])
    print(f"bare sleep loop at {args.period * 1e3:g} ms, SCHED_FIFO 50: lateness p99 "
          f"{out['floor_before']['lateness_p99_ms']:.3f} / {out['floor_after']['lateness_p99_ms']:.3f}"
          f" ms (before / after); bound for the runs: {floor + 0.2:.3f} ms"
          + (f"; {args.busy} busy-loop processes beside the runs" if args.busy else ""))
    print("\n| scenario | RTF | command of the same sample | watchdog trips | lateness p99 [ms] "
          "| slipped | xi_max [deg] (vs lockstep) | CPU us/sample | wake-ups/sample |")
    print("|---" * 9 + "|")
    for group in out["runs"]:
        lock = group["lockstep"]
        xi = None if "stopped" in lock else lock["joints"][0]["xi_max_deg"]
        for r in group["realtime"]:
            print(_row(r, xi))
        if xi is not None:
            print(f"| {lock['scenario']} lockstep | | | | | | {xi:.3f} | "
                  + ", ".join(f"{k} {v:.0f}" for k, v in lock["cpu_us_per_sample"].items()
                              if k != "launcher") + " | |")
    if "tp" in out:
        tp = {s: (None if "stopped" in r else r["joints"][0]["tp_rmse_nm"])
              for s, r in out["tp"].items()}
        print(f"\nqube-tele realtime {args.tp_duration:g} s, TP_RMSE [Nm]: " + ", ".join(
            f"{s} {v:.3f}" if v is not None else f"{s} stopped" for s, v in tp.items()))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
