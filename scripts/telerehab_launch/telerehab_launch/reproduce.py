"""``telerehab reproduce``: every simulation run of the thesis, scored against its tables.

Runs the single-system tables (5.3, 5.8, 6.2, 6.6), the bilateral strategy tables (5.10,
5.12, 6.7, 6.9) and the HTR case studies (7.2, 7.4, 7.5) for both testbeds and both
controllers, in parallel, and writes ``reproduce.json`` and ``reproduce.md``: per table row
the thesis' value, ours, and which checks hold (``CHECKS``).

Two engines give the same numbers: ``inprocess`` (default) runs the laws of the lockstep
graph in one process per run; ``graph`` starts each run as a real node graph (``telerehab
run``) on its own ROS_DOMAIN_ID. The lockstep graph equals the in-process loop bit for bit
(tests/integration/test_bilateral_graph.py, test_cli_runs.py), so the second is proof, not
a different result; it takes ~10x longer. ``quick`` is the CI subset on compressed
timelines. Either engine's runs go to a pool (telerehab_launch.pools: local processes, the
default, or the workers of a Dask scheduler). No ROS imports here (the graph engine runs
the CLI).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

from telerehab_common.process import die_with_parent

from .outdir import PARTIAL, OutputError, RowLog, claim_folder, read_rows
from .pools import open_pool
from .scenario import load, parse_set

__all__ = ["Job", "jobs_for", "compress", "run_job", "evaluate", "format_md", "reproduce",
           "CHECKS"]

# --- what the thesis prints (degrees, N m) -------------------------------------------------
# single system: (xi_max, xi_rmse, q_d,imp peak) per joint
_SINGLE = {
    ("qube-single", "arii"): ("5.3", [(2.4, 0.7, 68.2)]),
    ("qube-single", "rbfnn"): ("6.2", [(2.1, 0.7, 68.2)]),
    ("exo-single", "arii"): ("5.8", [(0.5, 0.1, 68.5), (0.1, 0.0, 33.1)]),
    ("exo-single", "rbfnn"): ("6.6", [(0.3, 0.1, 68.5), (0.1, 0.0, 33.1)]),
}
# bilateral: TP_max / TP_RMSE of alpha = 1 and alpha = 3 per joint (HTR and the cases: 0.0)
_TP = {"direct": {"qube-tele": [(1.0, 0.2)], "exo-tele": [(1.0, 0.4), (0.6, 0.3)]},
       "scaled": {"qube-tele": [(1.0, 0.9)], "exo-tele": [(1.0, 0.9), (0.6, 0.5)]}}
# bilateral tracking (xi_max, xi_rmse) per joint, by strategy or case number
_XI = {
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
_BI_TABLES = {("qube-tele", "arii"): ("5.10", "7.2"), ("qube-tele", "rbfnn"): ("6.7", "7.2"),
              ("exo-tele", "arii"): ("5.12", "7.4/7.5"), ("exo-tele", "rbfnn"): ("6.9", "7.4/7.5")}

# --- the checks, one sentence each (written into reproduce.md) ------------------------------
CHECKS = {
    "no fault": "no controller fault on either site",
    "tracking": "single system: |ξ̃_max − thesis| ≤ 50 % of the thesis + 0.1°; bilateral: "
                "ξ̃_max ≤ 1.5 × the thesis + 0.1° (no worse than the paper)",
    "q_imp peak": "single system: q_d,imp peak within 3° of the thesis",
    "TP ≈ thesis": "α = 1 / α = 3: TP_max within ±30 % of the thesis (≈ 1 N m, joint 2 ≈ 0.6)",
    "HTR TP ≤ 0.05": "HTR and the case studies: TP_max and TP_RMSE ≤ 0.05 N m",
    "F after E": "HTR: region F starts after region E",
    "RMSE order": "per joint: TP_RMSE(α = 3) > TP_RMSE(α = 1) > TP_RMSE(HTR)",
    "case 3 rise": "case 3 (ω doubled): per joint, the rise of ξ̃_max over the HTR baseline "
                   "row of the same testbed and controller within 50 % of the thesis' rise "
                   "+ 0.1° (two-sided: a row insensitive to ω misses)",
}
CASE3_REL, CASE3_ABS = 0.5, 0.1
"""Tolerance of the case-3 rise check (:func:`case3_rise_ok`): 50 % of the thesis' rise
plus 0.1° (the printed resolution), as the single-system tracking check."""


@dataclass(frozen=True)
class Job:
    """One run: a scenario with a controller, a strategy (bilateral) and a case study."""

    scenario: str
    controller: str
    strategy: str | None = None
    case: int | None = None

    @property
    def bilateral(self) -> bool:
        return self.strategy is not None

    @property
    def name(self) -> str:
        tail = f"-case{self.case}" if self.case else (f"-{self.strategy}" if self.strategy else "")
        return f"{self.scenario}-{self.controller}{tail}"

    def table(self) -> str:
        if not self.bilateral:
            return _SINGLE[(self.scenario, self.controller)][0]
        return _BI_TABLES[(self.scenario, self.controller)][1 if self.case else 0]

    def thesis(self) -> list[dict]:
        """The thesis' numbers of this row, per joint."""
        if not self.bilateral:
            return [{"xi_max_deg": a, "xi_rmse_deg": b, "q_imp_max_deg": c}
                    for a, b, c in _SINGLE[(self.scenario, self.controller)][1]]
        xi = _XI[(self.scenario, self.controller)][self.case or self.strategy]
        tp = _TP.get(self.strategy, {}).get(self.scenario) if not self.case else None
        tp = tp or [(0.0, 0.0)] * len(xi)
        return [{"xi_max_deg": a, "xi_rmse_deg": b, "tp_max_nm": c, "tp_rmse_nm": d}
                for (a, b), (c, d) in zip(xi, tp)]


def jobs_for(quick: bool = False) -> list[Job]:
    """Every simulation row of the thesis, or the CI subset (``quick``)."""
    if quick:
        return [Job("qube-single", "arii")] + [Job("qube-tele", "arii", s)
                                               for s in ("direct", "scaled", "htr")] + [
            Job("exo-tele", "rbfnn", "direct"), Job("exo-tele", "rbfnn", "htr")]
    jobs = [Job(s, c) for s in ("qube-single", "exo-single") for c in ("arii", "rbfnn")]
    for s in ("qube-tele", "exo-tele"):
        for c in ("arii", "rbfnn"):
            jobs += [Job(s, c, st) for st in ("direct", "scaled", "htr")]
            jobs += [Job(s, c, "htr", k) for k in range(1, 6)]
    return jobs


def compress(exo: bool, bilateral: bool) -> list[tuple[str, str, object]]:
    """Overrides that compress the 150 s protocol: adaptation 8 s, steps from 10 s, region E
    from 20 s (exo wrist 36 s); 45 s (exo 60 s) in all. The quick runs and the unit tests of
    the bilateral loop use it."""
    sets = [("/**", "duration", 60.0 if exo else 45.0),
            ("reference", "oscillation_end", 8.0),
            ("reference", "step_start", [10.0, 30.0] if exo else [10.0]),
            ("reference", "step_interval", [2.0, 2.0] if exo else [2.0]),
            ("reference", "step_ramp", [1.5, 1.5] if exo else [1.5]),
            ("master_controller", "adaptation_end", 8.0)]
    if bilateral:
        sets += [("/**", "bilateral_start", [20.0, 36.0] if exo else [20.0]),
                 ("slave_controller", "adaptation_end", 8.0)]
    return sets


def _overrides(job: Job, sc, quick: bool, extra=()) -> list[tuple[str, str, object]]:
    """The (node, param, value) settings of a job on its loaded scenario ``sc``."""
    sets = [parse_set(t) for t in sc.launcher["cases"][str(job.case)]["set"]] if job.case else []
    if quick:
        sets += compress(job.scenario.startswith("exo"), job.bilateral)
    sets.append(("master_controller", "controller", job.controller))
    if job.bilateral:
        sets += [("slave_controller", "controller", job.controller),
                 ("synthesis", "strategy", job.strategy)]
    return sets + list(extra)


def job_scenario(job: Job, quick: bool, extra=()):
    """A job's scenario, loaded, with its overrides set."""
    sc = load(job.scenario)
    for node, param, value in _overrides(job, sc, quick, extra):
        sc.set(node, param, value)
    return sc


def check_job(job: Job, quick: bool, extra=()) -> None:
    """The parameter check of ``telerehab run`` (registry.validate) on a job's scenario
    with its overrides: ScenarioError or ParamError (one line) naming what is refused."""
    from .registry import validate
    validate(job_scenario(job, quick, extra))


def _inprocess(job: Job, quick: bool, extra=()) -> dict:
    from .bilateral_sim import simulate_bilateral
    from .simulate import simulate_single
    sc = job_scenario(job, quick, extra)
    if job.bilateral:
        r = simulate_bilateral(sc)
        return {"joints": r["joints"], "regions": r["regions"],
                "fault": r["fault_master"] or r["fault_slave"] or r["fault_plant"] or ""}
    r = simulate_single(sc)
    return {"joints": r["joints"], "regions": r["regions"],
            "fault": r["fault"] or r["fault_plant"] or ""}


def _graph(job: Job, quick: bool, out: Path, domain_id: int, extra=()) -> dict:
    """One run as a node graph: ``telerehab run`` on its own domain, faults read from the
    recorded controller states."""
    from telerehab_eval.bag import Bag
    # (no plots: the rows are the report, as with the in-process engine)
    args = [sys.executable, "-m", "telerehab_launch.cli", "run", job.scenario, "--out",
            str(out), "--domain-id", str(domain_id), "--quiet", "--no-progress", "--no-plot",
            "--force"]       # (the row's folder of an earlier reproduce into the same --out)
    sets = _overrides(job, load(job.scenario), quick, extra)
    args += [a for node, param, value in sets
             for a in ("--set", f"{node}.{param}:={json.dumps(value)}")]
    # (the run ends with its worker: a stopped reproduce leaves no graph behind)
    res = subprocess.run(args, capture_output=True, text=True, preexec_fn=die_with_parent())
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"joints": [], "fault": f"run failed: {tail}"}
    metrics = json.loads((out / "metrics.json").read_text())
    fault = ""
    with Bag(out / "bag") as bag:
        for msg in _final_states(bag, ("/master/controller_state", "/slave/controller_state")):
            if msg.fault:
                fault = msg.fault_reason or "fault"
                break
    return {"joints": metrics["joints"], "regions": metrics.get("regions", {}), "fault": fault}


_FINAL_WINDOW_NS = 2_000_000_000


def _final_states(bag, topics) -> list:
    """The last recorded message of each of ``topics`` in the bag. A controller's fault
    latches (its law keeps it, every later state carries it), so the last state says
    whether the run faulted: read from the bag's last seconds (its index skips the rest),
    the whole topic only if that window holds none of it."""
    topics = [t for t in topics if t in bag.topics]
    last = {topic: msg for topic, _t, msg
            in bag.messages(topics, start_ns=bag.end_ns - _FINAL_WINDOW_NS)}
    for topic in [t for t in topics if t not in last]:
        last.update((t, msg) for t, _t, msg in bag.messages([topic]))
    return [last[t] for t in topics if t in last]


def _longest_first(job: Job) -> tuple:
    """Sort key: bilateral before single-system runs (two systems per sample), the
    exoskeleton (two joints) before the QUBE."""
    return (not job.bilateral, not job.scenario.startswith("exo"))


def run_job(task: tuple) -> dict:
    """Run one job (``(job, quick, engine, out_dir, domain_id[, extra overrides])``); a
    picklable pool task."""
    job, quick, engine, out, domain_id, *rest = task
    extra = rest[0] if rest else ()
    t0 = time.monotonic()
    if engine == "graph":
        r = _graph(job, quick, Path(out) / "runs" / job.name, domain_id, extra)
    else:
        r = _inprocess(job, quick, extra)
    return {"job": job.__dict__, "name": job.name, "table": job.table(),
            "wall_s": time.monotonic() - t0, **r}


# --- checks -------------------------------------------------------------------------------
def _row_checks(job: Job, run: dict) -> dict[str, bool]:
    checks = {"no fault": not run["fault"]}
    if not run["joints"]:
        return checks
    tracking, peak, tp_ok, htr_ok, f_ok = [], [], [], [], []
    for ours, ref in zip(run["joints"], job.thesis()):
        x, xr = ours["xi_max_deg"], ref["xi_max_deg"]
        if not job.bilateral:
            tracking.append(abs(x - xr) <= 0.5 * xr + 0.1)
            peak.append(abs(ours["q_imp_max_deg"] - ref["q_imp_max_deg"]) <= 3.0)
            continue
        tracking.append(x <= 1.5 * xr + 0.1)
        tm, tr = ours.get("tp_max_nm"), ours.get("tp_rmse_nm")
        if job.strategy in ("direct", "scaled") and not job.case:
            tp_ok.append(tm is not None and abs(tm - ref["tp_max_nm"]) <= 0.3 * ref["tp_max_nm"])
        else:
            htr_ok.append(tm is not None and tr is not None and tm <= 0.05 and tr <= 0.05)
            f = ours.get("region_f_start_s")
            f_ok.append(f is not None and f > ours["region_e_start_s"])
    checks["tracking"] = all(tracking)
    for key, vals in (("q_imp peak", peak), ("TP ≈ thesis", tp_ok), ("HTR TP ≤ 0.05", htr_ok),
                      ("F after E", f_ok)):
        if vals:
            checks[key] = all(vals)
    return checks


def case3_rise_ok(ours_case: float | None, ours_base: float | None, thesis_case: float,
                  thesis_base: float) -> bool:
    """Case study 3 (Tables 7.1-7.5, ω = π/2 rad/s): the rise of ξ̃_max over the baseline,
    ours vs the thesis', two-sided: |Δ_ours − Δ_thesis| ≤ 50 % |Δ_thesis| + 0.1°, with
    Δ = ξ̃_max(case 3) − ξ̃_max(HTR baseline). Exo ARII elbow: the thesis rises by 1.3°
    (0.5 → 1.8), so a rise below 0.55° or above 2.05° misses; a missing number misses."""
    if ours_case is None or ours_base is None:
        return False
    rise, want = ours_case - ours_base, thesis_case - thesis_base
    return abs(rise - want) <= CASE3_REL * abs(want) + CASE3_ABS


def _case3_check(job: Job, run: dict, baseline: dict | None) -> bool:
    """:func:`case3_rise_ok` on every joint of a case-3 row (False without its baseline)."""
    if baseline is None or not baseline["joints"] or not run["joints"]:
        return False
    base_ref = Job(job.scenario, job.controller, "htr").thesis()
    return all(case3_rise_ok(o.get("xi_max_deg"), b.get("xi_max_deg"), r["xi_max_deg"],
                             rb["xi_max_deg"])
               for o, b, r, rb in zip(run["joints"], baseline["joints"], job.thesis(), base_ref))


def evaluate(results: list[dict]) -> list[dict]:
    """Add each row's checks, and the RMSE ordering of each strategy triple."""
    by_name = {r["name"]: r for r in results}
    for r in results:
        job = Job(**r["job"])
        r["checks"] = _row_checks(job, r)
        if job.case == 3:
            r["checks"]["case 3 rise"] = _case3_check(
                job, r, by_name.get(f"{job.scenario}-{job.controller}-htr"))
        if job.strategy == "htr" and not job.case:
            trio = [by_name.get(f"{job.scenario}-{job.controller}-{s}")
                    for s in ("scaled", "direct", "htr")]
            if all(t and t["joints"] for t in trio):
                r["checks"]["RMSE order"] = all(
                    a["tp_rmse_nm"] is not None and b["tp_rmse_nm"] is not None
                    and c["tp_rmse_nm"] is not None
                    and a["tp_rmse_nm"] > b["tp_rmse_nm"] > c["tp_rmse_nm"]
                    for a, b, c in zip(*(t["joints"] for t in trio)))
    return results


# --- report -------------------------------------------------------------------------------
def _n(x, digits=2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _a_vs_c(run: dict, joint: str) -> str:
    """ξ̃_max of region A (oscillation) and C (increments) of one joint (regions.py)."""
    per = (run.get("regions") or {}).get(joint) or {}
    return " / ".join(_n((per.get(x) or {}).get("xi_max_deg")) for x in ("A", "C"))


def format_md(results: list[dict], meta: dict) -> str:
    """reproduce.md: the rows, thesis → ours, and the checks."""
    lines = [f"# telerehab reproduce{' --quick' if meta['quick'] else ''}", "",
             f"{meta['runs']} runs, engine `{meta['engine']}`, {meta.get('pool', 'local')} pool, "
             f"{meta['jobs']} in parallel, "
             f"wall time {meta['wall_s'] / 60:.1f} min on {meta['cpus']} CPUs"
             f"{'; compressed timelines (45 s / 60 s), so the thesis columns are context' if meta['quick'] else ''}.",
             f"Checks hold in {meta['rows_passed']} of {meta['runs']} rows.", "",
             "| table | run | joint | ξ̃_max [°] | ξ̃_RMSE [°] | q_d,imp peak [°] | TP_max [N m] "
             "| TP_RMSE [N m] | F − E [s] | ξ̃_max A / C [°] | checks |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        job = Job(**r["job"])
        marks = ", ".join(f"{k} {'✓' if v else '✗'}" for k, v in r["checks"].items())
        if not r["joints"]:
            lines.append(f"| {r['table']} | {r['name']} | – | | | | | | | | {marks}: {r['fault']} |")
            continue
        for i, (ours, ref) in enumerate(zip(r["joints"], job.thesis())):
            f, e = ours.get("region_f_start_s"), ours.get("region_e_start_s")
            lag = _n(f - e, 1) if f is not None and e is not None else "–"
            peak = (f"{ref['q_imp_max_deg']} → {_n(ours['q_imp_max_deg'])}"
                    if "q_imp_max_deg" in ref else "")
            tp = (f"{ref['tp_max_nm']} → {_n(ours.get('tp_max_nm'), 3)}",
                  f"{ref['tp_rmse_nm']} → {_n(ours.get('tp_rmse_nm'), 3)}") if job.bilateral \
                else ("", "")
            lines.append(
                f"| {r['table'] if i == 0 else ''} | {r['name'] if i == 0 else ''} | "
                f"{ours['name']} | {ref['xi_max_deg']} → {_n(ours['xi_max_deg'])} | "
                f"{ref['xi_rmse_deg']} → {_n(ours['xi_rmse_deg'])} | {peak} | {tp[0]} | {tp[1]} | "
                f"{lag if job.bilateral else ''} | {_a_vs_c(r, ours['name'])} | "
                f"{(marks + (': ' + r['fault'] if r['fault'] else '')) if i == 0 else ''} |")
    lines += ["", "Checks:", ""] + [f"- **{k}**: {v}" for k, v in CHECKS.items()]
    lines += ["", "Thesis values are as printed (Tables 5.3-7.5); the QUBE bilateral rows of "
              "the thesis are hardware experiments with a person on the wheel, ours are "
              "simulations. Differences are discussed in docs/results.md.", ""]
    return "\n".join(lines)


# what reproduce writes into its --out folder (outdir.claim_folder)
REPRODUCE_OUTPUT = frozenset({"reproduce.json", "reproduce.md", "reproduce.jsonl", "runs"})
ROWS = "reproduce.jsonl"     # the rows of a running reproduce, each as it finishes


def _row_key(row: dict) -> str:
    """What a row's result depends on: the job, quick and the engine (resume)."""
    return json.dumps([row["job"], row.get("quick"), row.get("engine")], sort_keys=True)


def reproduce(out: str | Path, quick: bool = False, engine: str = "inprocess",
              jobs: int | None = None, progress: bool = True, base_domain: int = 1,
              pool: str = "local", scheduler: str | None = None, force: bool = False,
              resume: bool = False) -> dict:
    """Run the rows on the pool ``pool`` (``jobs`` local processes, or the Dask scheduler at
    ``scheduler``), write ``reproduce.json`` and ``reproduce.md`` into ``out``; returns the
    JSON document. Every row is checked and ``out`` claimed (outdir.claim_folder: an
    earlier reproduce's folder only with ``force``) before any run; each row goes to
    ``out``/reproduce.jsonl as it finishes, marked partial (an interrupted reproduce leaves
    them; ``resume`` runs only the rows missing there), replaced by the two files at the end."""
    from tqdm import tqdm
    out = Path(out)
    todo = jobs_for(quick)
    for job in todo:          # the graph's parameter check, before any run (as run, sweep)
        check_job(job, quick)
    earlier = read_rows(out / ROWS, "reproduce") if resume else []
    claim_folder(out, REPRODUCE_OUTPUT, "reproduce", force=force, keep=resume)
    log = RowLog(out / ROWS, keep=resume)
    keys = {_row_key({"job": j.__dict__, "quick": quick, "engine": engine}): i
            for i, j in enumerate(todo)}
    done: dict[int, dict] = {}
    for row in earlier:
        if _row_key(row) not in keys:
            raise OutputError(f"--resume: the earlier row {row.get('name', '?')} is not a row "
                              "of this reproduce (another --quick or engine): choose another --out")
        done[keys[_row_key(row)]] = {k: v for k, v in row.items() if k != PARTIAL}
    workers = max(1, jobs or os.cpu_count() or 1)
    # the longest runs first, so that the last ones left to a pool of few workers are short
    # (the rows keep their order)
    order = sorted((i for i in range(len(todo)) if i not in done),
                   key=lambda i: _longest_first(todo[i]))
    t0 = time.monotonic()
    with open_pool(pool, workers, scheduler) as runners:
        futures = {runners.executor.submit(run_job, (todo[i], quick, engine, str(out),
                                                     base_domain + i % 200)): i for i in order}
        for future in tqdm(as_completed(futures), total=len(todo), initial=len(done),
                           unit="run", disable=not progress, desc="reproduce"):
            row = done[futures[future]] = {**future.result(), "quick": quick, "engine": engine}
            log.add(row)
        workers, pool = runners.workers, runners.kind
    results = [done[i] for i in range(len(todo))]
    evaluate(results)
    meta = {"quick": quick, "engine": engine, "pool": pool, "jobs": workers, "runs": len(results),
            "cpus": os.cpu_count(), "wall_s": time.monotonic() - t0,
            "rows_passed": sum(all(r["checks"].values()) for r in results)}
    doc = {"meta": meta, "checks": CHECKS, "rows": results}
    (out / "reproduce.json").write_text(json.dumps(doc, indent=1, ensure_ascii=False))
    (out / "reproduce.md").write_text(format_md(results, meta))
    (out / ROWS).unlink()                # every row is in reproduce.json now
    return doc
