#!/usr/bin/env python3
"""The laws compiled against interpreted (issue #30), side by side in one run: the in-process
engine's CPU per sample with TELEREHAB_LAWS=compiled and =interpreted in alternating child
processes, and the laws' own CPU per sample per core (plant step and measurement, controller,
synthesis, therapist). ``--baseline DIR`` adds a third form: the engine of another work tree
(e.g. a `git worktree` of the commit before the laws were compiled), run on the same venv.

    scripts/laws_benchmark.py [--scenarios S,...] [--duration S] [--pairs N] [--baseline DIR]
                              [--site]

``--site`` (with ``--baseline``): also the lockstep graph in layout ``site`` (`telerehab run
--compose site`), this tree and the baseline's in alternating runs, with the CPU per sample
of each site process from the run's metrics.json. scripts/benchmark.py --laws runs the
engine measurement beside its others.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

SCENARIOS = ("qube-single", "exo-single", "qube-tele", "exo-tele")
PACKAGES = ("telerehab_common", "telerehab_plant", "telerehab_control", "telerehab_eval",
            "telerehab_channel", "scripts/telerehab_launch")

# The child: one warm-up run, then the engine timed with process_time; with --cores the law
# objects' per-sample calls are timed too, by core (in the order the engine builds them),
# less what the timing wrapper costs per call (measured on an empty call first).
CHILD = r"""
import json, sys, time
from collections import defaultdict
scenario, duration, cores = sys.argv[1], float(sys.argv[2]), sys.argv[3] == "1"
from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load
from telerehab_launch.simulate import simulate_single
spent, names, calls, overhead = defaultdict(float), {}, defaultdict(int), 0.0
if cores:
    from telerehab_control.controller import AdaptiveImpedanceController
    from telerehab_control.synthesis import TorqueSynthesis
    from telerehab_plant import plants
    from telerehab_plant.humans import GatedIntegralTherapist
    def wrap(inner, core):
        def wrapper(self, *a, **k):
            t = time.process_time()
            try:
                return inner(self, *a, **k)
            finally:
                label = names.get(id(self)) or names.setdefault(id(self), core(self))
                spent[label] += time.process_time() - t
                calls[label] += 1
        return wrapper
    def timed(cls, method, core):
        setattr(cls, method, wrap(getattr(cls, method), core))
    # what the wrapper itself costs per call (two clock reads), taken off each call below
    class Probe:
        pass
    probe = wrap(lambda self: None, lambda self: "probe")
    p = Probe()
    for _ in range(20000):
        probe(p)
    overhead = spent.pop("probe") / 20000
    def plant_core(self):
        return "slave plant" if isinstance(self, plants.SlavePlant) else "master plant"
    def controller_core(self):
        return "slave controller" if "master controller" in names.values() else "master controller"
    for cls in (plants.QubeMasterPlant, plants.ExoMasterPlant, plants.SlavePlant):
        timed(cls, "measure", plant_core)
    timed(plants._Plant, "step", plant_core)
    timed(AdaptiveImpedanceController, "update", controller_core)
    timed(TorqueSynthesis, "update", lambda self: "synthesis")
    timed(GatedIntegralTherapist, "update", lambda self: "therapist")

def run(seconds):
    sc = load(scenario)
    sc.set("/**", "duration", seconds)
    (simulate_bilateral if "synthesis" in sc.nodes else simulate_single)(sc)
    return seconds / float(sc.shared.get("period", 0.001))

run(0.2)
spent.clear(); names.clear(); calls.clear()
t0 = time.process_time()
steps = run(duration)
engine = time.process_time() - t0
print(json.dumps({"engine_us": 1e6 * engine / steps,
                  "cores_us": {k: 1e6 * (v - calls[k] * overhead) / steps
                               for k, v in sorted(spent.items())}}))
"""


def _env(form: str, baseline: Path | None) -> dict:
    env = dict(os.environ)
    if form == "baseline":
        env["PYTHONPATH"] = os.pathsep.join(str(baseline / p) for p in PACKAGES)
        env.pop("TELEREHAB_LAWS", None)
        env["TELEREHAB_CORES"] = "python"   # its modules as they were (a core unchanged
        #                                      since would otherwise load compiled)
    else:
        env["TELEREHAB_LAWS"] = form
    return env


def _child(scenario: str, duration: float, form: str, cores: bool,
           baseline: Path | None = None) -> dict:
    env = _env(form, baseline)
    res = subprocess.run([sys.executable, "-c", CHILD, scenario, str(duration),
                          "1" if cores else "0"], env=env, capture_output=True, text=True,
                         timeout=3600)
    if res.returncode != 0:
        raise RuntimeError(f"{scenario} ({form}): {res.stderr.strip().splitlines()[-1:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def measure(scenarios=SCENARIOS, duration: float = 5.0, pairs: int = 2,
            baseline: Path | None = None) -> list[dict]:
    """Per scenario: the engine's CPU per sample in each form (mean of ``pairs`` alternating
    runs, each run listed) and the laws' own CPU per sample per core (one run of each form)."""
    forms = ("compiled", "interpreted") + (("baseline",) if baseline else ())
    rows = []
    for scenario in scenarios:
        runs = {f: [] for f in forms}
        for _ in range(pairs):
            for form in forms:
                runs[form].append(_child(scenario, duration, form, False, baseline)["engine_us"])
        row = {"scenario": scenario, "engine_us": {f: sum(v) / len(v) for f, v in runs.items()},
               "engine_runs_us": runs,
               "cores_us": {f: _child(scenario, duration, f, True, baseline)["cores_us"]
                            for f in forms}}
        for f in forms[1:]:
            row[f"compiled_over_{f}"] = row["engine_us"]["compiled"] / row["engine_us"][f]
        rows.append(row)
    return rows


def site_graph(scenario: str, duration: float, form: str, baseline: Path | None,
               domain: int) -> dict:
    """One lockstep `telerehab run --compose site` of ``form`` (compiled or baseline), by
    benchmark.graph: its CPU per sample per process and the first joint's xi_max."""
    import benchmark        # (benchmark imports this module only inside its main)
    r = benchmark.graph(scenario, duration, domain, "site", env=_env(form, baseline))
    if "stopped" in r:
        raise RuntimeError(f"{scenario} site ({form}): {r['stopped']}")
    return {"cpu_us": r["cpu_us_per_sample"], "xi_max_deg": r["joints"][0]["xi_max_deg"]}


def measure_sites(scenarios, duration: float, pairs: int, baseline: Path) -> list[dict]:
    """Per scenario: the site processes' CPU per sample in the lockstep graph, this tree
    (compiled) against the baseline, mean of ``pairs`` alternating runs (each run listed)."""
    domain = 200 + os.getpid() % 30
    rows = []
    for scenario in scenarios:
        runs = {"compiled": [], "baseline": []}
        for _ in range(pairs):
            for form in runs:
                runs[form].append(site_graph(scenario, duration, form, baseline, domain))
        mean = {form: {p: sum(r["cpu_us"][p] for r in rs) / len(rs) for p in rs[0]["cpu_us"]}
                for form, rs in runs.items()}
        rows.append({"scenario": scenario, "cpu_us": mean, "runs": runs})
    return rows


def print_sites(rows: list[dict]) -> None:
    print("\nLockstep graph, layout site: CPU per sample per process [us], compiled / "
          "baseline (mean of alternating runs)\n")
    print("| scenario | process | compiled | baseline | saved |\n|---|---|---|---|---|")
    for r in rows:
        c, b = r["cpu_us"]["compiled"], r["cpu_us"]["baseline"]
        for proc in c:
            print(f"| {r['scenario']} | {proc} | {c[proc]:.0f} | {b.get(proc, 0):.0f} | "
                  f"{b.get(proc, 0) - c[proc]:.0f} |")


def print_tables(rows: list[dict]) -> None:
    forms = list(rows[0]["engine_us"])
    print("\nIn-process engine, CPU per sample [us] (mean of alternating runs)\n")
    print("| scenario | " + " | ".join(forms) + " | " +
          " | ".join(f"compiled / {f}" for f in forms[1:]) + " |")
    print("|---" * (1 + 2 * len(forms) - 1) + "|")
    for r in rows:
        print(f"| {r['scenario']} | " + " | ".join(f"{r['engine_us'][f]:.0f}" for f in forms)
              + " | " + " | ".join(f"{r[f'compiled_over_{f}']:.2f}" for f in forms[1:]) + " |")
    print("\nThe laws' own CPU per sample per core [us], " + " / ".join(forms) + "\n")
    print("| scenario | core | " + " | ".join(forms) + " |\n|---|---" + "|---" * len(forms) + "|")
    for r in rows:
        cores = r["cores_us"]
        for core in sorted(set().union(*cores.values())):
            print(f"| {r['scenario']} | {core} | "
                  + " | ".join(f"{cores[f].get(core, 0):.1f}" for f in forms) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--pairs", type=int, default=2, help="alternating runs of each form")
    ap.add_argument("--baseline", type=Path, help="another work tree's engine beside ours")
    ap.add_argument("--site", action="store_true",
                    help="also the lockstep graph in layout site against --baseline")
    ap.add_argument("--site-duration", type=float, default=10.0,
                    help="simulated seconds per graph run of --site")
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    args = ap.parse_args(argv)
    if args.site and not args.baseline:
        ap.error("--site needs --baseline DIR")
    scenarios = [s for s in args.scenarios.split(",") if s]
    baseline = args.baseline.resolve() if args.baseline else None
    out = {"engine": measure(scenarios, args.duration, args.pairs, baseline)}
    print_tables(out["engine"])
    if args.site:
        out["site"] = measure_sites([s for s in scenarios if s.endswith("-tele")],
                                    args.site_duration, args.pairs, baseline)
        print_sites(out["site"])
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
