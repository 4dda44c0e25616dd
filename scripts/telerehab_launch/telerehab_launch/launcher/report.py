"""The run's report: metrics.json from the evaluator's final Score (checked against the
samples the run had to have), site.json of a site, the figures, and the printed table.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from .errors import RunError, say
from .layout import RECORDER

__all__ = ["metrics", "site_report", "cpu_per_sample", "clip_warnings", "missing_samples",
           "format_table"]


def metrics(plan, monitor, link, cpu0, cpu, subscribers: dict, wakes=(None, None),
            span: int | None = None) -> dict:
    """metrics.json from the evaluator's final Score, checked against the samples the
    run had to have; the bag and its figures. ``plan``: the run's plan.Plan; ``monitor``:
    its monitor.Monitor at the end; ``link``: the site link or None; ``cpu0``, ``cpu``: the
    processes' CPU seconds at the start and the end (children.cpu_seconds); ``wakes``: their
    main threads' wake-ups then (children.wakeups); ``span``: the plant's samples between
    those two moments (None: all of the run's)."""
    sc, out, score = plan.sc, plan.out, monitor.score
    steps = monitor.plant_stats if not span or span <= 0 else {"samples": span}
    joints = [{k: _jsonable(v) for k, v in (
        ("name", j.name), ("xi_max_deg", j.xi_max_deg), ("xi_rmse_deg", j.xi_rmse_deg),
        ("q_imp_max_deg", j.q_imp_max_deg), ("q_imp_min_deg", j.q_imp_min_deg),
        ("tp_max_nm", j.tp_max_nm), ("tp_rmse_nm", j.tp_rmse_nm),
        ("region_e_start_s", j.region_e_start_s), ("region_f_start_s", j.region_f_start_s),
        ("samples", int(j.samples)))} for j in score.joints]
    expected = int(round(plan.duration / plan.values["master_plant"]["period"]))
    report = {"scenario": sc.name, "case": plan.opts.case, "controller": score.controller,
              "strategy": score.strategy,
              "mode": score.mode, "seed": int(score.seed), "duration_s": score.duration_s,
              "joints": joints,
              "regions": _regions(score),
              "rejected_samples": int(score.rejected_samples),
              "unscored_samples": int(score.unscored_samples),
              "missing_samples": missing_samples(expected, joints,
                                                 int(score.unscored_samples)),
              "run": {"compose": plan.layout, "domain_id": plan.domain,
                      "run_id": plan.opts.run_id, "samples_expected": expected,
                      "plant": monitor.plant_stats or {},
                      "cpu_us_per_sample": cpu_per_sample(cpu0, cpu, steps),
                      "wakeups_per_sample": per_sample(*wakes, steps, 1.0, 3),
                      "subscribers": subscribers},
              "channel": monitor.channel,
              "thesis": sc.launcher.get("thesis", "")}
    if (plan.mode == "lockstep" and joints
            and joints[0]["samples"] + report["unscored_samples"] != expected):
        raise RunError(f"evaluator scored {joints[0]['samples']} samples"
                       f" (+{report['unscored_samples']} unusable), expected {expected}")
    if link is not None:
        report["site"] = link.report()
        (out / "site.json").write_text(json.dumps(report["site"], indent=2) + "\n")
    (out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n")
    report["out"] = str(out)
    if RECORDER in sc.nodes:
        report["bag"] = str(out / "bag")
        if plan.opts.plot:
            _plot(out)
    return report


def site_report(plan, monitor, link) -> dict:
    """The slave site's report (it has no score): its link and plant, also in site.json."""
    plant = monitor.plant_stats or {}
    report = {"scenario": plan.sc.name, "mode": plan.mode, "site": link.report(),
              "run": {"domain_id": plan.domain, "plant": plant}}
    (plan.out / "site.json").write_text(json.dumps(dict(report["site"], plant=plant),
                                                   indent=2) + "\n")
    report["out"] = str(plan.out)
    return report


def _regions(score) -> dict:
    """The per-region scores of a Score message, as `telerehab score` gives them (per joint
    name, per region; None for NaN; TP only in region F)."""
    out: dict = {}
    for r in score.regions:
        entry = {k: _jsonable(getattr(r, k)) for k in (
            "start_s", "end_s", "xi_max_deg", "xi_rmse_deg")}
        entry["samples"] = int(r.samples)
        if r.region == "F":
            entry.update(tp_max_nm=_jsonable(r.tp_max_nm), tp_rmse_nm=_jsonable(r.tp_rmse_nm))
        out.setdefault(r.joint, {})[r.region] = entry
    return out


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def cpu_per_sample(before, after, plant_stats) -> dict:
    """CPU microseconds per sample of each process over the run (start to the last sample)."""
    return per_sample(before, after, plant_stats, 1e6, 1)


def per_sample(before, after, plant_stats, scale: float, digits: int) -> dict:
    """(after - before) per plant sample of each process, times ``scale``."""
    steps = (plant_stats or {}).get("samples")
    if not before or not after or not steps:
        return {}
    return {k: round((after[k] - before[k]) / steps * scale, digits) for k in after
            if k in before}


def _plot(out: Path) -> None:
    """The run's figures into DIR/plots; a figure that cannot be drawn is a warning (the
    run and its bag stand)."""
    from telerehab_eval.bag import BagError
    from telerehab_eval.plots import plot_bag
    try:
        plot_bag(out / "bag", out / "plots")
    except BagError as exc:
        say(f"warning: no plots: {exc}")


def clip_warnings(channel: dict) -> list[str]:
    """One line per channel stream whose delays were clipped to its maximum (the run did
    not have the delay its parameters asked for)."""
    return [f"channel {stream}: {st['clipped']} of {st['received']} delays clipped to its "
            f"maximum ({'every sample' if st['clipped'] >= st['received'] else 'some samples'}"
            "): the run did not have the delay it was given"
            for stream, st in sorted(channel.items()) if st.get("clipped")]


def missing_samples(expected: int, joints: list[dict], unscored: int) -> int:
    """Samples of the run the evaluator neither scored nor counted as unusable (a realtime
    run's evaluator may not get every sample: 4797 of 5000 scored, unscored_samples 0)."""
    scored = min((j["samples"] for j in joints), default=0)
    return max(0, expected - scored - unscored)


def format_table(m: dict) -> str:
    lines = [f"{m['scenario']}  controller={m['controller']}  strategy={m['strategy']}  "
             f"mode={m['mode']}  seed={m['seed']}  {m['duration_s']:g} s",
             f"{'joint':<10}{'xi_max [deg]':>14}{'xi_rmse [deg]':>15}{'q_imp max [deg]':>17}"
             f"{'q_imp min [deg]':>17}"]
    bilateral = any(j.get("tp_max_nm") is not None for j in m["joints"])
    if bilateral:
        lines[-1] += f"{'TP_max [Nm]':>13}{'TP_RMSE [Nm]':>14}{'E start [s]':>13}{'F start [s]':>13}"

    def num(x, spec):
        return "-" if x is None else format(x, spec)
    for j in m["joints"]:
        line = (f"{j['name']:<10}{j['xi_max_deg']:>14.3f}{j['xi_rmse_deg']:>15.3f}"
                f"{j['q_imp_max_deg']:>17.2f}{j['q_imp_min_deg']:>17.2f}")
        if bilateral:
            line += (f"{num(j['tp_max_nm'], '.3f'):>13}{num(j['tp_rmse_nm'], '.3f'):>14}"
                     f"{num(j['region_e_start_s'], '.1f'):>13}{num(j['region_f_start_s'], '.3f'):>13}")
        lines.append(line)
    if m.get("missing_samples"):
        lines.append(f"warning: {m['missing_samples']} of {m['run']['samples_expected']} "
                     "samples were never scored nor counted unusable (they did not reach "
                     "the evaluator complete); the scores cover the others")
    if m.get("rejected_samples") or m.get("unscored_samples"):
        lines.append(f"warning: {m.get('rejected_samples', 0)} samples rejected by the controller "
                     f"(zero command, scored with q_d,imp held), {m.get('unscored_samples', 0)} "
                     "unusable (not scored)")
    for line in clip_warnings(m.get("channel") or {}):
        lines.append(f"warning: {line}")
    plant = m.get("run", {}).get("plant", {})
    if plant:
        line = (f"wall {plant.get('wall_time_s', float('nan')):.1f} s, "
                f"{plant.get('steps_per_s', 0):.0f} steps/s, "
                f"real-time factor {plant.get('real_time_factor', 0):.2f}")
        if "jitter_p99_ms" in plant:
            line += (f"; loop period {plant['period_mean_ms']:.3f} ms mean, "
                     f"jitter p99 {plant['jitter_p99_ms']:.3f} ms, max {plant['jitter_max_ms']:.3f} ms, "
                     f"late ticks {plant.get('late_ticks', 0)}")
        lines.append(line)
    if m.get("thesis"):
        lines.append(f"thesis: {m['thesis']}")
    return "\n".join(lines)
