#!/usr/bin/env python3
"""Offline scoring speed next to a bare iteration over the same MCAP file, side by side.

    scripts/scoring_benchmark.py [BAG] [--rounds 3] [--json FILE]

Without BAG it first records one (`telerehab run exo-tele --strategy htr --duration 20`).
Each round times, on the same file and in turn, over the topics the score reads
(/master/joint_states, controller_state, human_torque, tau_refl, /telerehab/start,
/eval/score, /slave/controller_state):
  * bare:    mcap's reader, each message's raw record (no decoding) — the file's ceiling;
  * bare-all: the same over every topic of the file;
  * decode:  mcap's reader with mcap-ros2-support decoding each message;
  * rosbags: rosbags' AnyReader deserialising each message;
  * score:   `telerehab score` (telerehab_eval.offline.score_bag): read and decode those
             topics, join by stamp and compute every metric;
and prints messages/s (median of the rounds) and each as a fraction of the bare rate.
Run it with the venv's Python (scripts/bootstrap.sh first).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _mcap_file(bag: Path) -> Path:
    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else [bag]
    if len(files) != 1:
        raise SystemExit(f"error: {bag}: expected one .mcap file, found {len(files)}")
    return files[0]


def _scored_topics() -> list[str]:
    from telerehab_eval.offline import (CONTROLLER_STATE, HUMAN_TORQUE, SCORE,
                                        SLAVE_CONTROLLER_STATE, START, STATE, TAU_REFL)
    return [STATE, CONTROLLER_STATE, HUMAN_TORQUE, TAU_REFL, START, SCORE,
            SLAVE_CONTROLLER_STATE]


def bare(path: Path, topics: list[str] | None = None) -> int:
    from mcap.reader import make_reader
    n = 0
    with open(path, "rb") as fh:
        for _schema, _channel, message in make_reader(fh).iter_messages(topics=topics):
            n += len(message.data) > 0
    return n


def decode(path: Path) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    n = 0
    with open(path, "rb") as fh:
        for _s, _c, _m, _decoded in make_reader(fh, decoder_factories=[DecoderFactory()]
                                                ).iter_decoded_messages(topics=_scored_topics()):
            n += 1
    return n


def rosbags_read(bag: Path) -> int:
    from telerehab_eval.bag import Bag
    n = 0
    with Bag(bag) as b:
        for _ in b.messages([t for t in _scored_topics() if t in b.topics]):
            n += 1
    return n


def score(bag: Path) -> int:
    from telerehab_eval.bag import Bag
    from telerehab_eval.offline import score_bag
    score_bag(bag)
    with Bag(bag) as b:
        return sum(b.topics[t].count for t in _scored_topics() if t in b.topics)


def _record(out: Path) -> Path:
    cmd = [str(Path(sys.prefix) / "bin" / "telerehab"), "run", "exo-tele", "--strategy", "htr",
           "--duration", "20", "--out", str(out), "--quiet", "--no-progress"]
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=3600)
    return out / "bag"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", nargs="?", help="rosbag2 MCAP folder (default: record one)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--only", nargs="+", choices=("bare", "bare-all", "decode", "rosbags", "score"),
                    help="time only these readers (bare and score are always timed)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(args.bag) if args.bag else _record(Path(tmp) / "run")
        path = _mcap_file(bag)
        ways = {"bare": lambda: bare(path, _scored_topics()), "bare-all": lambda: bare(path),
                "decode": lambda: decode(path),
                "rosbags": lambda: rosbags_read(bag), "score": lambda: score(bag)}
        if args.only:
            ways = {k: v for k, v in ways.items() if k in {"bare", "score", *args.only}}
        rates: dict[str, list[float]] = {k: [] for k in ways}
        seconds: dict[str, list[float]] = {k: [] for k in ways}
        counts: dict[str, int] = {}
        for _ in range(args.rounds):
            for name, fn in ways.items():
                t0 = time.perf_counter()
                counts[name] = fn()
                seconds[name].append(time.perf_counter() - t0)
                rates[name].append(counts[name] / seconds[name][-1])
    med = {k: statistics.median(v) for k, v in rates.items()}
    # the score's time over the bare read's, round by round (side by side, same load)
    ratios = [s / b for s, b in zip(seconds["score"], seconds["bare"])]
    print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB, {counts['bare']} messages on the "
          f"scored topics, median of {args.rounds} rounds")
    print("| reader | messages/s | fraction of bare mcap |")
    print("|---|---|---|")
    for k, v in med.items():
        print(f"| {k} | {v:,.0f} | {v / med['bare']:.3f} |")
    print(f"score / bare read of the same topics, time per round: "
          f"{', '.join(f'{r:.2f}' for r in ratios)} (median {statistics.median(ratios):.2f}; "
          f"score {statistics.median(seconds['score']):.1f} s, bare "
          f"{statistics.median(seconds['bare']):.1f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"messages": counts, "rates": rates,
                                               "seconds": seconds, "ratios": ratios,
                                               "median": med}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
