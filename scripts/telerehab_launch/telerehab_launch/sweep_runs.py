"""One point of a sweep, on either engine, single system or bilateral.

* ``inprocess`` (default): the scenario's per-sample cores in one loop
  (telerehab_launch.simulate for a single system, telerehab_launch.bilateral_sim for the
  bilateral graph); the lockstep graph's metrics to the last bit.
* ``graph``: ``telerehab run`` of the point, a node graph on its own ROS_DOMAIN_ID (no
  plots); the metrics from its metrics.json, faults from the last recorded controller
  states (a fault latches), the saturation lock-up from the recorded states as
  ``telerehab score`` counts it.

Both give a *record*: the fields of metrics.json (scenario, case, controller, strategy,
mode, seed, duration_s, joints), the grid values (``grid``: parameter -> value), the engine
and the stability verdict with its reason (telerehab_launch.sweep._classify). A record is
one line of the sweep's JSON Lines file (telerehab_launch.sweep_data).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

__all__ = ["ENGINES", "is_bilateral", "point_result", "record_fields", "list_widths"]

ENGINES = ("inprocess", "graph")
# a joint's fields in metrics.json (telerehab_launch.launcher.report), in its order
JOINT_FIELDS = ("name", "xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "q_imp_min_deg",
                "tp_max_nm", "tp_rmse_nm", "region_e_start_s", "region_f_start_s", "samples")


def is_bilateral(scenario) -> bool:
    """A loaded scenario is bilateral when it runs a slave site (the channel between)."""
    return "slave_plant" in scenario.nodes


def _resolved(scenario) -> dict[str, dict]:
    """Every node's checked values (its defaults filled in), by node name."""
    if is_bilateral(scenario):
        from .bilateral_sim import resolve_bilateral
        return resolve_bilateral(scenario)
    from telerehab_eval.config import EVAL_PARAMS

    from .simulate import resolve_single, section
    plant, controller, reference = resolve_single(scenario)
    return {"master_plant": plant, "master_controller": controller, "reference": reference,
            "evaluator": section(scenario, "evaluator", EVAL_PARAMS)}


def list_widths(scenario, params: list[str]) -> dict[str, int]:
    """For each NODE.PARAM of ``params`` whose value is a list (a gain per joint), its
    length: a swept scalar goes into every entry (``master_controller.arii.kp 8`` is
    ``[8.0, 8.0]`` on the exoskeleton)."""
    values = _resolved(scenario)
    widths = {}
    for param in params:
        node, _, name = param.partition(".")
        if node == "/**":
            node, _, name = name.partition(".")
            found = [v[name] for v in values.values() if isinstance(v.get(name), list)]
            current = found[0] if found else None
        else:
            current = values.get(node, {}).get(name)
        if isinstance(current, (list, tuple)):
            widths[param] = len(current)
    return widths


def _inprocess(scenario) -> dict:
    """The point's result on the in-process engine, in the bilateral result's keys."""
    if is_bilateral(scenario):
        from .bilateral_sim import simulate_bilateral
        r = simulate_bilateral(scenario)
        return {"joints": r["joints"], "fault_master": r["fault_master"],
                "fault_slave": r["fault_slave"], "fault_plant": r["fault_plant"],
                "saturated_s": r["saturated_s"]}
    from .simulate import simulate_single
    r = simulate_single(scenario)
    return {"joints": r["joints"], "fault_master": r["fault"], "fault_slave": "",
            "fault_plant": r["fault_plant"], "saturated_s": r["saturated_s"]}


def _graph(scenario_name: str, sets: list[str], out: Path, domain_id: int) -> dict:
    """The point's result as a node graph: ``telerehab run`` of it, read back."""
    from telerehab_eval.bag import Bag
    from telerehab_eval.offline import score_bag

    from .reproduce import _final_states
    args = [sys.executable, "-m", "telerehab_launch.cli", "run", scenario_name, "--out",
            str(out), "--domain-id", str(domain_id), "--quiet", "--no-progress", "--no-plot",
            "--force"]     # (a point's folder left by an interrupted sweep, on --resume)
    args += [a for text in sets for a in ("--set", text)]
    res = subprocess.run(args, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"joints": [], "fault_master": "", "fault_slave": "",
                "fault_plant": f"run failed: {tail}", "saturated_s": []}
    metrics = json.loads((out / "metrics.json").read_text())
    faults = {"master": "", "slave": ""}
    topics = {"/master/controller_state": "master", "/slave/controller_state": "slave"}
    with Bag(out / "bag") as bag:
        for topic, msg in zip([t for t in topics if t in bag.topics],
                              _final_states(bag, list(topics))):
            if msg.fault:
                faults[topics[topic]] = msg.fault_reason or "fault"
    held = score_bag(out / "bag")["saturated_s"]
    return {"metrics": metrics, "joints": metrics["joints"],
            "fault_master": faults["master"], "fault_slave": faults["slave"],
            "fault_plant": "", "saturated_s": [held[s] for s in ("master", "slave") if s in held]}


def _nan_to_none(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def record_fields(scenario, result: dict, engine: str) -> dict:
    """The metrics.json fields of a point's result (the graph's own file, or the same
    fields from the scenario's values for an in-process run)."""
    if "metrics" in result:
        m = result["metrics"]
        return {k: m.get(k) for k in ("scenario", "case", "controller", "strategy", "mode",
                                      "seed", "duration_s", "joints")}
    v = _resolved(scenario)
    joints = [{k: _nan_to_none(j.get(k)) for k in JOINT_FIELDS} for j in result["joints"]]
    return {"scenario": scenario.name, "case": None,
            "controller": v["master_controller"]["controller"],
            "strategy": v["synthesis"]["strategy"] if "synthesis" in v else "none",
            "mode": "lockstep", "seed": v["master_plant"]["seed"],
            "duration_s": v["master_plant"]["duration"], "joints": joints}


def point_result(scenario, scenario_name: str, sets: list[str], engine: str,
                 out: Path | None = None, domain_id: int = 1) -> dict:
    """Run one point (``scenario``: loaded with ``sets`` applied) on ``engine``."""
    if engine == "graph":
        if out is None:
            raise ValueError("the graph engine needs a folder for the point's run")
        return _graph(scenario_name, sets, Path(out), domain_id)
    if engine != "inprocess":
        raise ValueError(f"unknown sweep engine '{engine}' (use {' or '.join(ENGINES)})")
    return _inprocess(scenario)
