#!/usr/bin/env python3
"""Issue #22, item 2: what sets the tracking error of region A (the oscillation), at the
baseline frequency (pi/4 rad/s) and at case 3's (pi/2), for one single-system scenario and
controller, with any parameter changed (``--set node.name:=value``, YAML values).

Region A is unilateral (the therapist acts from region E on), so the single-system loop
runs the same laws as the bilateral one there. For each joint and frequency it prints,
from the recorded signals of a 48 s in-process run: xi~ max over region A and the time it
occurs, max and RMS over the last two cycles of A (the steady oscillation), and a least
squares fit of xi~ over those cycles against q_d,imp' and q_d,imp'' (which of the two the
error follows, and how well: R^2).

Example: scripts/case3_analysis.py exo-single arii --set master_controller.arii.gamma:=[1e6,1e6,1e6]
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from telerehab_launch.scenario import ScenarioError, load, parse_set
from telerehab_launch.simulate import simulate_single

FREQUENCIES = (math.pi / 4, math.pi / 2)   # baseline, case 3 (Tables 7.1/7.3)
REGION_A = 48.0                           # s: the oscillation (Table 5.1)


def region_a(scenario: str, controller: str, omega: float, sets: list[tuple]) -> list[dict]:
    """One joint's figures per entry, from a 48 s run at ``omega``."""
    sc = load(scenario)
    n = len(sc.values_for("master_plant").get("joint_names", [])) or (
        2 if "exo" in scenario else 1)
    sc.set("master_controller", "controller", controller)
    sc.set("reference", "frequency", [omega] * n)
    sc.set("master_plant", "duration", REGION_A)
    for node, name, value in sets:
        sc.set(node, name, value)
    tr = simulate_single(sc, record=True)["trace"]
    t, q, q_imp = tr[:, 0], tr[:, 1:1 + n], tr[:, 1 + n:1 + 2 * n]
    dt = t[1] - t[0]
    steady = t >= REGION_A - 2 * 2 * math.pi / omega      # the last two cycles of A
    rows = []
    for j in range(n):
        e = np.degrees(q_imp[:, j] - q[:, j])
        v = np.gradient(q_imp[:, j], dt)
        a = np.gradient(v, dt)
        x = np.column_stack([v, a, np.ones_like(v)])[steady]
        coef, *_ = np.linalg.lstsq(x, e[steady], rcond=None)
        resid = e[steady] - x @ coef
        r2 = 1.0 - float(np.sum(resid ** 2) / np.sum((e[steady] - e[steady].mean()) ** 2))
        k = int(np.argmax(np.abs(e)))
        rows.append(dict(joint=j, max=float(np.abs(e).max()), t_max=float(t[k]),
                         steady_max=float(np.abs(e[steady]).max()),
                         steady_rms=float(np.sqrt(np.mean(e[steady] ** 2))),
                         per_velocity=float(coef[0]), per_acceleration=float(coef[1]), r2=r2))
    return rows


def _set(text: str) -> tuple:
    try:
        return parse_set(text)        # as `telerehab run --set`
    except ScenarioError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="a single-system scenario (exo-single, qube-single)")
    ap.add_argument("controller", choices=("arii", "rbfnn"))
    ap.add_argument("--set", dest="sets", type=_set, action="append", default=[],
                    metavar="NODE.NAME:=VALUE")
    args = ap.parse_args(argv)
    print(f"{args.scenario} {args.controller} {' '.join(f'{n}.{k}:={v}' for n, k, v in args.sets)}")
    print("omega [rad/s]  joint  xi~max [deg] (t [s])  last 2 cycles max / RMS [deg]  "
          "fit xi~ = b_v q_imp' + b_a q_imp'' [deg per rad/s, rad/s^2]  R^2")
    for omega in FREQUENCIES:
        for r in region_a(args.scenario, args.controller, omega, args.sets):
            print(f"{omega:13.4f}  {r['joint']:5d}  {r['max']:12.3f} ({r['t_max']:6.2f})  "
                  f"{r['steady_max']:14.3f} / {r['steady_rms']:.3f}  "
                  f"{r['per_velocity']:8.3f} {r['per_acceleration']:8.3f}  {r['r2']:.3f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
