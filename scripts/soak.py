#!/usr/bin/env python3
"""A therapy session's worth of realtime run (issue #34): `telerehab run SCENARIO --mode
realtime` for N minutes at a given period, recorded, while every process of the run is
sampled; then what a session must keep flat, read from the samples, the bag and the run's
own files:

* per process the RSS every ``--interval`` seconds and its slope after the first minute
  (and its growth from minute 2 to the end);
* per process the CPU per sample, per minute (does it drift?);
* the real-time factor of every minute (the master plant's /diagnostics in the bag) and
  its minimum; the watchdog trips of both plants;
* the bag's message count of every per-sample topic against the steps of its site's plant;
* whether `telerehab score BAG` gives the live score (metrics.json) exactly;
* the size of the bag and of the logs.

    python scripts/soak.py exo-tele --minutes 60 --period 0.002 --strategy htr

Run it with the venv's Python. Realtime runs use SCHED_FIFO: stay with it; Ctrl-C stops
the run (the bag is closed) and reports what was measured. Every process it starts is
ended before it returns. Writes OUT/soak.json beside the run folder OUT/run.
"""
from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

from telerehab_eval.bag.reader import Bag
from telerehab_eval.recorder_core import STAMPED_STREAMS

PLANTS = {"master_plant": "/master/", "slave_plant": "/slave/"}


def _name(proc: psutil.Process) -> str:
    """A process of the run by what it runs: the site containers by their plant."""
    argv = proc.cmdline()
    nodes = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--node"]
    for plant in PLANTS:
        if plant in nodes:
            return plant.split("_")[0] + "_site"
    if nodes:
        return "+".join(nodes)
    if "-c" in argv:                     # a helper of the launcher (host guard, heartbeat)
        code = " ".join(argv[argv.index("-c") + 1:]).split()
        return "python -c " + " ".join(code)[:40]
    words = [a for a in argv[1:] if not a.startswith("-")] if len(argv) > 1 else argv
    return Path(words[0] if words else argv[0]).name


class Sampler:
    """RSS and CPU time of the process ``pid`` and its descendants, every ``interval`` s."""

    def __init__(self, pid: int, interval: float):
        self.root = psutil.Process(pid)
        self.interval = interval
        self.rows: list[dict] = []          # {t: system time, procs: {name: (rss, cpu_s)}}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _take(self) -> None:
        procs = {}
        try:
            members = [self.root] + self.root.children(recursive=True)
        except psutil.Error:
            return
        for p in members:
            try:
                with p.oneshot():
                    cpu = p.cpu_times()
                    name = "launcher" if p is self.root else _name(p)
                    while name in procs:
                        name += "'"
                    procs[name] = (p.memory_info().rss, cpu.user + cpu.system)
            except psutil.Error:
                continue
        self.rows.append({"t": time.time(), "procs": procs})

    def _run(self) -> None:
        while True:
            self._take()
            if self.stop.wait(self.interval):
                return

    def start(self) -> "Sampler":
        self.thread.start()
        return self

    def finish(self) -> None:
        self.stop.set()
        self.thread.join()


def _diagnostics(bag: Path) -> dict[str, list[dict]]:
    """Per plant, its /diagnostics values (numbers parsed) with the header time [s]."""
    out: dict[str, list[dict]] = {p: [] for p in PLANTS}
    with Bag(bag) as b:
        for _, _, msg in b.messages(["/diagnostics"]):
            for st in msg.status:
                if st.name in out:
                    row = {"t": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9}
                    for kv in st.values:
                        try:
                            row[kv.key] = float(kv.value)
                        except ValueError:
                            row[kv.key] = kv.value
                    out[st.name].append(row)
    return out


def _per_minute_rtf(diag: list[dict]) -> list[float]:
    """The real-time factor of every whole minute of the plant's wall time."""
    wall = np.array([d["wall_time_s"] for d in diag])
    sim = np.array([d["sim_time_s"] for d in diag])
    out = []
    for m in range(int(wall[-1] // 60) if wall.size else 0):
        sims = np.interp([60.0 * m, 60.0 * (m + 1)], wall, sim)
        out.append(float((sims[1] - sims[0]) / 60.0))
    return out


def _memory(rows: list[dict], t0: float) -> dict[str, dict]:
    """Per process: RSS [MB] at every sample, slope after the first minute [MB/min],
    growth from minute 2 to the last sample [MB]."""
    out = {}
    names = sorted({n for r in rows for n in r["procs"]})
    for name in names:
        pts = [(r["t"] - t0, r["procs"][name][0] / 1e6) for r in rows if name in r["procs"]]
        t = np.array([p[0] for p in pts])
        rss = np.array([p[1] for p in pts])
        late = t >= 60.0
        slope = float(np.polyfit(t[late], rss[late], 1)[0] * 60.0) if late.sum() >= 2 else None
        from2 = rss[t >= 120.0]
        out[name] = {"rss_mb": [[round(a, 1), round(b, 2)] for a, b in pts],
                     "slope_after_minute_1_mb_per_min": slope,
                     "growth_from_minute_2_mb": (float(from2[-1] - from2[0]) if from2.size >= 2
                                                 else None)}
    return out


def _cpu_per_sample(rows: list[dict], t0: float, diag: list[dict], period: float) -> dict:
    """Per process, per minute of the run: CPU time per plant sample [us]."""
    if len(diag) < 2:
        return {}
    k_of = lambda t: np.interp(t, [d["t"] for d in diag], [d["sim_time_s"] / period for d in diag])
    out: dict[str, list] = {}
    for a, b in zip(rows, rows[1:]):
        if a["t"] < t0:                  # start-up, before the plant's first sample
            continue
        minute = int(((a["t"] + b["t"]) / 2 - t0) // 60)
        steps = float(k_of(b["t"]) - k_of(a["t"]))
        for name, (_, cpu) in b["procs"].items():
            if name in a["procs"] and steps > 0:
                acc = out.setdefault(name, {}).setdefault(minute, [0.0, 0.0])
                acc[0] += cpu - a["procs"][name][1]
                acc[1] += steps
    return {name: [round(c / s * 1e6, 1) for _, (c, s) in sorted(per.items())]
            for name, per in out.items()}


def _bag_counts(bag: Path, steps: dict[str, int | None]) -> dict[str, dict]:
    """Every per-sample topic's bag count against its site's plant steps."""
    with Bag(bag) as b:
        topics = b.topics
    out = {}
    for name in sorted(STAMPED_STREAMS - {"/clock"}):
        site = next((p for p, prefix in PLANTS.items() if name.startswith(prefix)), None)
        count = topics[name].count if name in topics else 0
        out[name] = {"count": count, "plant_steps": steps.get(site),
                     "equal": count == steps.get(site)}
    return out


def _score_equals_live(exe: str, run: Path) -> tuple[bool, str]:
    res = subprocess.run([exe, "score", str(run / "bag"), "--json"], capture_output=True,
                         text=True)
    if res.returncode != 0:
        return False, res.stderr.strip()
    offline, live = json.loads(res.stdout), json.loads((run / "metrics.json").read_text())
    for key in ("joints", "regions", "rejected_samples", "unscored_samples"):
        if offline.get(key) != live.get(key):
            return False, f"{key}: score {offline.get(key)} != live {live.get(key)}"
    return True, ""


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.exists() else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="exo-tele")
    ap.add_argument("--minutes", type=float, default=60.0, help="session length [min]")
    ap.add_argument("--period", type=float, default=0.002, help="every node's period [s]")
    ap.add_argument("--strategy", default="htr", choices=("direct", "scaled", "htr"))
    ap.add_argument("--controller", default="arii", choices=("arii", "rbfnn"))
    ap.add_argument("--interval", type=float, default=30.0, help="RSS/CPU sampling [s]")
    ap.add_argument("--out", type=Path, help="folder for the run and soak.json (new)")
    ap.add_argument("--set", action="append", default=[], dest="sets", metavar="NODE.PARAM:=V")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="soak-"))
    out.mkdir(parents=True, exist_ok=True)
    run = out / "run"
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    cmd = [exe, "run", args.scenario, "--mode", "realtime", "--strategy", args.strategy,
           "--controller", args.controller, "--duration", str(args.minutes * 60.0),
           "--set", f"/**.period:={args.period}", "--out", str(run), "--no-plot"]
    for s in args.sets:
        cmd += ["--set", s]
    print("soak: " + " ".join(cmd[1:]), file=sys.stderr, flush=True)
    t0 = time.time()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = Sampler(proc.pid, args.interval).start()
    lines: list[str] = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if not line.startswith("["):           # the launcher's lines, not the nodes'
                print(line, end="", file=sys.stderr, flush=True)
        proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    finally:
        sampler.finish()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    report: dict = {"command": cmd[1:], "exit_code": proc.returncode,
                    "last_line": next((x.strip() for x in reversed(lines)
                                       if x.startswith("telerehab:")), "")}
    metrics = run / "metrics.json"
    live = json.loads(metrics.read_text()) if metrics.exists() else {}
    diag = _diagnostics(run / "bag") if (run / "bag").exists() else {p: [] for p in PLANTS}
    start = (diag["master_plant"][0]["t"] - diag["master_plant"][0]["wall_time_s"]
             if diag["master_plant"] else t0)
    rtf = _per_minute_rtf(diag["master_plant"]) if diag["master_plant"] else []
    final = {p: (d[-1] if d else {}) for p, d in diag.items()}
    steps = {p: (int(f["samples"]) if "samples" in f else None) for p, f in final.items()}
    report.update({
        "memory": _memory(sampler.rows, start),
        "cpu_us_per_sample_per_minute": _cpu_per_sample(sampler.rows, start,
                                                        diag["master_plant"], args.period),
        "rtf_per_minute": [round(x, 4) for x in rtf],
        "rtf_min": min(rtf) if rtf else None,
        "watchdog_trips": {p: (int(f["watchdog_trips"]) if "watchdog_trips" in f else None)
                           for p, f in final.items()},
        "plant_steps": steps,
        "bag_counts": _bag_counts(run / "bag", steps) if (run / "bag").exists() else {},
        "bag_bytes": _size(run / "bag"), "log_bytes": _size(run / "logs"),
    })
    if live:
        report["score_equals_live"], report["score_difference"] = _score_equals_live(exe, run)
    (out / "soak.json").write_text(json.dumps(report, indent=2))
    _print(report, args.interval)
    print(f"soak: {out / 'soak.json'}", file=sys.stderr)
    return 0 if proc.returncode == 0 else 1


def _print(r: dict, interval: float) -> None:
    print(f"exit code {r['exit_code']}" + (f": {r['last_line']}" if r["last_line"] else ""))
    print(f"\n| process | RSS every {interval:g} s [MB] | slope after minute 1 [MB/min] | "
          "growth from minute 2 [MB] | CPU per sample per minute [us] |\n|---|---|---|---|---|")
    cpu = r["cpu_us_per_sample_per_minute"]
    for name, m in r["memory"].items():
        slope, grow = m["slope_after_minute_1_mb_per_min"], m["growth_from_minute_2_mb"]
        print(f"| {name} | {' '.join(f'{x:.1f}' for _, x in m['rss_mb'])} | "
              f"{'-' if slope is None else f'{slope:+.3f}'} | "
              f"{'-' if grow is None else f'{grow:+.2f}'} | "
              f"{' '.join(str(x) for x in cpu.get(name, []))} |")
    print(f"\nreal-time factor per minute: {r['rtf_per_minute']} (min {r['rtf_min']})")
    print(f"watchdog trips: {r['watchdog_trips']}; plant steps: {r['plant_steps']}")
    bad = {t: c for t, c in r["bag_counts"].items() if not c["equal"]}
    print(f"bag: every per-sample topic's count == its plant's steps: {not bad}"
          + "".join(f"\n  {t}: {c['count']} of {c['plant_steps']}" for t, c in bad.items()))
    if "score_equals_live" in r:
        print(f"score == live: {r['score_equals_live']} {r['score_difference']}".rstrip())
    print(f"bag {r['bag_bytes'] / 1e6:.1f} MB, logs {r['log_bytes'] / 1e3:.1f} kB")


if __name__ == "__main__":
    raise SystemExit(main())
