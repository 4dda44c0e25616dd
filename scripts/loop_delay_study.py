#!/usr/bin/env python3
"""How many samples of loop delay a scenario tolerates (in-process, no middleware).

    scripts/loop_delay_study.py exo-single --controller arii --delays 0 1 2 4 --duration 20

Holds each command back by d samples (telerehab_launch.simulate) and prints the tracking
metrics and whether the controller's safety fault tripped. Explains the realtime results
of docs/results.md: the realtime graph's loop delay is the DDS round trip.
"""
from __future__ import annotations

import argparse

from telerehab_launch.scenario import load
from telerehab_launch.simulate import simulate_single


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--controller", choices=("arii", "rbfnn"), default="arii")
    ap.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2, 4, 8])
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    print(f"| {args.scenario} {args.controller} | delay [samples] | " +
          " | ".join("xi_max / rmse [deg]" for _ in range(1)) + " | fault |")
    print("|---|---|---|---|")
    for d in args.delays:
        sc = load(args.scenario)
        sc.set("master_controller", "controller", args.controller)
        sc.set("/**", "duration", args.duration)
        r = simulate_single(sc, command_delay=d)
        cells = ", ".join(f"{j['xi_max_deg']:.2f} / {j['xi_rmse_deg']:.3f}" for j in r["joints"])
        print(f"| | {d} | {cells} | {r['fault'] or r['fault_plant'] or '-'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
