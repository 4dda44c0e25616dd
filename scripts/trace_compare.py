#!/usr/bin/env python3
"""Save and compare the in-process engine's traces and metrics, to show what a change of the
laws' arithmetic does to them (issue #20 item 4: bit-identical where the arithmetic is the
same, and where a faster form changes the last bits, by how much). The metrics (the scores
4.23-4.26 overall and per region, faults, channel statistics) compare equal or not.

    scripts/trace_compare.py save DIR [--duration S]      # before the change
    scripts/trace_compare.py compare DIR [--duration S]   # after: bit-equal or max |diff|

Each run is a scenario of the reproduce table (single and bilateral, both testbeds and
controllers, baseline and case 3) over the first ``--duration`` simulated seconds.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

RUNS = [  # (scenario, controller, strategy, case), as the reproduce table's jobs
    ("qube-single", "arii", None, None),
    ("qube-single", "rbfnn", None, None),
    ("exo-single", "arii", None, None),
    ("exo-single", "rbfnn", None, None),
    ("qube-tele", "arii", "direct", None),
    ("qube-tele", "arii", "htr", None),
    ("qube-tele", "rbfnn", "htr", 3),
    ("exo-tele", "arii", "scaled", None),
    ("exo-tele", "arii", "htr", 3),
    ("exo-tele", "rbfnn", "htr", None),
]


def run(job, duration: float) -> tuple[np.ndarray, str]:
    """The job's trace and its metrics (JSON, keys sorted)."""
    from telerehab_launch.bilateral_sim import simulate_bilateral
    from telerehab_launch.reproduce import job_scenario
    from telerehab_launch.simulate import simulate_single

    sc = job_scenario(job, quick=False)
    sc.set("/**", "duration", duration)
    out = (simulate_bilateral if job.bilateral else simulate_single)(sc, record=True)
    x = out.pop("trace")
    return x, json.dumps(out, sort_keys=True, default=float)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("save", "compare"))
    ap.add_argument("folder", type=pathlib.Path)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    args = ap.parse_args(argv)
    args.folder.mkdir(parents=True, exist_ok=True)
    worst = 0.0
    from telerehab_launch.reproduce import Job
    for scenario, controller, strategy, case in RUNS:
        job = Job(scenario, controller, strategy, case)
        label = job.name
        x, metrics = run(job, args.duration)
        path = args.folder / f"{label}.npy"
        scores = path.with_suffix(".json")
        if args.action == "save":
            np.save(path, x)
            scores.write_text(metrics)
            print(f"{label}: {x.shape[0]} samples saved")
            continue
        if scores.exists() and scores.read_text() != metrics:
            print(f"{label}: metrics differ")
            worst = np.inf
        old = np.load(path)
        if old.shape != x.shape:
            print(f"{label}: shape {x.shape} against {old.shape}")
            worst = np.inf
            continue
        diff = float(np.max(np.abs(x - old)))
        worst = max(worst, diff)
        print(f"{label}: {'bit-identical' if np.array_equal(x, old) else f'max |diff| {diff:.3g}'}")
    if args.action == "compare":
        print(f"worst max |diff| {worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
