#!/usr/bin/env python3
"""Measures what issue #12 asks of a realtime run on a loaded machine: start N busy loops
(normal scheduler, one per core by default), a heartbeat that records how long the normal
scheduler stalls (a `date` loop), then `telerehab run SCENARIO --mode realtime`; report
how the run ended (kept real time, or stopped itself, after how long and with which line)
and the heartbeat's largest gap.

    python scripts/host_guard_probe.py qube-tele --duration 8 --busy 2

Run it with the venv's Python. Every process it starts is ended before it returns.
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

BUSY = "import time\nend = time.monotonic() + {secs}\nwhile time.monotonic() < end: pass\n"
BEAT = ("import sys, time\nend = time.monotonic() + {secs}\nwhile time.monotonic() < end:\n"
        "    print(time.monotonic(), flush=True)\n    time.sleep(0.05)\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--busy", type=int, default=2, help="busy-loop processes (normal scheduler)")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    limit = args.duration + 120
    out = Path(tempfile.mkdtemp(prefix="guard-probe-"))
    busy = [subprocess.Popen([sys.executable, "-c", BUSY.format(secs=limit)]) for _ in range(args.busy)]
    beat = subprocess.Popen([sys.executable, "-c", BEAT.format(secs=limit)], stdout=subprocess.PIPE,
                            text=True)
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    cmd = [exe, "run", args.scenario, "--mode", "realtime", "--duration", str(args.duration),
           "--out", str(out / "run"), "--no-plot", "--no-progress"]
    for s in args.sets:
        cmd += ["--set", s]
    t0 = time.monotonic()
    started = None
    lines: list[str] = []
    stamps: list[float] = []
    try:
        run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for line in run.stderr:            # the plant's "start:" line is time zero of the run
            lines.append(line.rstrip())
            stamps.append(time.monotonic())
            if started is None and "[master_plant]" in line and "start:" in line:
                started = time.monotonic()
        run.wait(timeout=limit)
        took = time.monotonic() - t0
    finally:
        for p in busy + [beat]:
            p.kill()
        beats = [float(x) for x in beat.communicate()[0].split()]
        for p in busy:
            p.wait()
    inside = [b for b in beats if t0 <= b <= t0 + took]
    gaps = [b - a for a, b in zip(inside, inside[1:])]
    metrics = out / "run" / "metrics.json"
    plant = json.loads(metrics.read_text())["run"]["plant"] if metrics.exists() else {}
    print(json.dumps({
        "scenario": args.scenario, "busy_loops": args.busy, "exit_code": run.returncode,
        "wall_s": round(took, 2),
        "run_s": round(t0 + took - started, 2) if started else None,
        "last_line": next((x for x in reversed(lines) if x.startswith("telerehab:")), ""),
        "real_time_factor": plant.get("real_time_factor"),
        "heartbeat_max_gap_s": round(max(gaps), 3) if gaps else None,
        "heartbeats": len(inside)}, indent=2))
    if os.environ.get("PROBE_TRACE"):
        for t, line in zip(stamps, lines):
            print(f"{t - (started or t0):+8.3f} {line[:150]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
