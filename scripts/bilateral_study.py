#!/usr/bin/env python3
"""Bilateral tables of the thesis, in process (the laws of the lockstep graph, no middleware).

    scripts/bilateral_study.py --jobs 2 --out bilateral.json

Runs qube-tele and exo-tele for both controllers with the three strategies (Tables 5.10,
5.12, 6.7, 6.9) and the five HTR case studies (Tables 7.2, 7.4, 7.5), 150 s each, in
parallel processes, and prints one markdown row per run. A lockstep graph run of the same
scenario gives the same numbers (tests/integration/test_bilateral_graph.py).
"""
from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

from tqdm import tqdm

from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load, parse_set


# (scenario, controller, strategy, case) -> table, per joint (xi_max, xi_rmse, TP_max,
# TP_RMSE) as printed. QUBE rows are the thesis' hardware experiments (context only); the
# exoskeleton rows are simulations.
_A1 = {"qube-tele": [(1.0, 0.2)], "exo-tele": [(1.0, 0.4), (0.6, 0.3)]}
_A3 = {"qube-tele": [(1.0, 0.9)], "exo-tele": [(1.0, 0.9), (0.6, 0.5)]}
_XI = {  # tracking per (scenario, controller, strategy-or-case)
    ("qube-tele", "arii"): {"direct": [(2.8, 1.1)], "scaled": [(2.7, 1.0)], "htr": [(2.8, 1.1)],
                            1: [(3.1, 1.2)], 2: [(3.2, 1.2)], 3: [(4.2, 1.4)], 4: [(3.0, 1.1)],
                            5: [(3.0, 1.1)]},
    ("qube-tele", "rbfnn"): {"direct": [(2.4, 0.8)], "scaled": [(2.4, 0.9)], "htr": [(2.4, 1.0)],
                             1: [(2.7, 1.0)], 2: [(2.5, 1.0)], 3: [(3.9, 1.1)], 4: [(2.5, 1.0)],
                             5: [(2.4, 1.0)]},
    ("exo-tele", "arii"): {"direct": [(0.5, 0.1), (0.1, 0.0)], "scaled": [(0.4, 0.1), (0.1, 0.0)],
                           "htr": [(0.5, 0.1), (0.1, 0.0)], 1: [(0.5, 0.2), (0.1, 0.0)],
                           2: [(0.6, 0.2), (0.1, 0.0)], 3: [(1.8, 0.2), (0.3, 0.1)],
                           4: [(0.5, 0.1), (0.1, 0.0)], 5: [(0.5, 0.1), (0.1, 0.0)]},
    ("exo-tele", "rbfnn"): {"direct": [(0.3, 0.1), (0.1, 0.0)], "scaled": [(0.3, 0.1), (0.1, 0.0)],
                            "htr": [(0.3, 0.1), (0.1, 0.0)], 1: [(0.3, 0.1), (0.1, 0.0)],
                            2: [(0.3, 0.1), (0.1, 0.0)], 3: [(0.4, 0.1), (0.1, 0.0)],
                            4: [(0.3, 0.1), (0.1, 0.0)], 5: [(0.3, 0.1), (0.1, 0.0)]},
}
_TABLES = {("qube-tele", "arii"): ("5.10", "7.2"), ("qube-tele", "rbfnn"): ("6.7", "7.2"),
           ("exo-tele", "arii"): ("5.12", "7.4/7.5"), ("exo-tele", "rbfnn"): ("6.9", "7.4/7.5")}


def thesis(scenario, controller, strategy, case):
    """(table, [(xi_max, xi_rmse, tp_max, tp_rmse) per joint]) as printed in the thesis."""
    key = case if case else strategy
    xi = _XI[(scenario, controller)][key]
    tp = {"direct": _A1, "scaled": _A3}.get(strategy if not case else "htr", None)
    tp = tp[scenario] if tp else [(0.0, 0.0)] * len(xi)
    table = _TABLES[(scenario, controller)][1 if case else 0]
    return table, [x + t for x, t in zip(xi, tp)]


def _run(job):
    scenario, controller, strategy, case = job
    sc = load(scenario)
    sets = list(sc.launcher["cases"][str(case)]["set"]) if case else []
    sets += [f"master_controller.controller:={controller}",
             f"slave_controller.controller:={controller}", f"synthesis.strategy:={strategy}"]
    for text in sets:
        sc.set(*parse_set(text))
    r = simulate_bilateral(sc)
    return {"scenario": scenario, "controller": controller, "strategy": strategy, "case": case,
            "fault": r["fault_master"] or r["fault_slave"], "joints": r["joints"]}


def _num(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scenarios", nargs="+", default=["qube-tele", "exo-tele"])
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument("--tables", metavar="JSON", help="print the tables of an earlier --out file "
                    "instead of running")
    args = ap.parse_args()
    if args.tables:
        with open(args.tables) as fh:
            _print(json.load(fh))
        return 0
    jobs = [(s, c, st, None) for s in args.scenarios for c in ("arii", "rbfnn")
            for st in ("direct", "scaled", "htr")]
    jobs += [(s, c, "htr", case) for s in args.scenarios for c in ("arii", "rbfnn")
             for case in range(1, 6)]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(tqdm(pool.map(_run, jobs), total=len(jobs), unit="run"))
    _print(rows)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


def _print(rows) -> None:
    print("| scenario | controller | strategy | case | joint | xi_max [deg] | xi_rmse [deg] | "
          "TP_max [Nm] | TP_RMSE [Nm] | E / F start [s] | fault |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for j in r["joints"]:
            f = j["region_f_start_s"]
            print(f"| {r['scenario']} | {r['controller']} | {r['strategy']} | {r['case'] or '-'} | "
                  f"{j['name']} | {j['xi_max_deg']:.2f} | {j['xi_rmse_deg']:.2f} | "
                  f"{_num(j['tp_max_nm'])} | {_num(j['tp_rmse_nm'])} | {j['region_e_start_s']:.0f} / "
                  f"{'-' if f is None else f'{f:.1f}'} | {r['fault'] or '-'} |")
    print()
    print("| table | run | joint | ξ̃_max thesis → ours [°] | ξ̃_RMSE thesis → ours [°] | "
          "TP_max thesis → ours [Nm] | TP_RMSE thesis → ours [Nm] | F after E [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        table, ref = thesis(r["scenario"], r["controller"], r["strategy"], r["case"])
        run = (f"{r['scenario']} {r['controller']} "
               + (f"case {r['case']}" if r["case"] else r["strategy"]))
        for j, (xm, xr, tm, tr) in zip(r["joints"], ref):
            f = j["region_f_start_s"]
            lag = "-" if f is None else f"{f - j['region_e_start_s']:.1f}"
            print(f"| {table} | {run}{' (fault)' if r['fault'] else ''} | {j['name']} | "
                  f"{xm} → {j['xi_max_deg']:.2f} | {xr} → {j['xi_rmse_deg']:.2f} | "
                  f"{tm} → {_num(j['tp_max_nm'])} | {tr} → {_num(j['tp_rmse_nm'])} | {lag} |")


if __name__ == "__main__":
    raise SystemExit(main())
