"""Range exploration (section 7.3): run a bilateral scenario once per value of one
parameter and tabulate stability, tracking and telepresence.

Each value is one in-process run (telerehab_launch.bilateral_sim: the laws of the graph
and the channel node's own streams, identical metrics to a lockstep graph run, so any
channel law parameter can be swept: delay, jitter, loss), the values in parallel
processes. A run is **stable** when all of these hold
(docs/design.md, "Stability in the sweep"):

* no controller fault on either site (software joint range, velocity limit, non-finite
  command) - the safety layer trips long before a state diverges - and no plant fault
  (a joint past its hard stops ends the run, as the plant node ends it);
* every joint's impedance error xi~_max stays below ``xi_bound`` (default 10 deg, the
  controllers' position tolerance);
* no saturation lock-up: neither command stays saturated for ``lockup_s`` (1 s) or longer.
"""
from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

from .scenario import load, parse_set

__all__ = ["SWEEPS", "SweepRow", "sweep_sets", "run_sweep", "format_sweep"]

# shortcuts for the parameters of section 7.3; anything else is NODE.PARAM
SWEEPS = {
    "delay": "delay each way T1 = T2 [s] (channel.m2s.mean, channel.s2m.mean)",
    "psi": "HTR gain psi, every joint (synthesis.psi)",
    "frequency": "harmonic motion frequency w [rad/s], every joint (reference.frequency)",
    "jitter": "delay jitter each way [s]: uniform delay mean +- jitter (channel.m2s.kind, "
              "channel.m2s.jitter and the same for s2m)",
    "loss": "Bernoulli loss rate each way (channel.m2s.loss, channel.m2s.loss_rate and the "
            "same for s2m)",
}


@dataclass
class SweepRow:
    value: float
    stable: bool
    reason: str
    xi_max_deg: list
    tp_max_nm: list
    tp_rmse_nm: list
    region_f_start_s: list


def sweep_sets(param: str, value: float, n_joints: int) -> list[str]:
    """--set lines that put ``value`` into the scenario for a sweep ``param``."""
    if param == "delay":
        return [f"channel.m2s.mean:={value!r}", f"channel.s2m.mean:={value!r}"]
    if param == "psi":
        return [f"synthesis.psi:={[value] * n_joints!r}"]
    if param == "frequency":
        return [f"reference.frequency:={[value] * n_joints!r}"]
    if param == "jitter":
        return [line for d in ("m2s", "s2m")
                for line in (f"channel.{d}.kind:=uniform", f"channel.{d}.jitter:={value!r}")]
    if param == "loss":
        return [line for d in ("m2s", "s2m")
                for line in (f"channel.{d}.loss:=bernoulli", f"channel.{d}.loss_rate:={value!r}")]
    if "." not in param:
        raise ValueError(f"unknown sweep parameter '{param}' (use {', '.join(SWEEPS)} or NODE.PARAM)")
    return [f"{param}:={value!r}"]


def _classify(result: dict, xi_bound_deg: float, lockup_s: float) -> tuple[bool, str]:
    for site in ("master", "slave"):
        if result[f"fault_{site}"]:
            return False, f"{site} fault: {result[f'fault_{site}']}"
    if result.get("fault_plant"):
        return False, result["fault_plant"]
    for j in result["joints"]:
        if not math.isfinite(j["xi_max_deg"]) or j["xi_max_deg"] >= xi_bound_deg:
            return False, f"{j['name']} xi_max {j['xi_max_deg']:.1f} deg >= {xi_bound_deg:g}"
    for site, held in zip(("master", "slave"), result["saturated_s"]):
        if held >= lockup_s:
            return False, f"{site} command saturated for {held:.1f} s"
    return True, ""


def _one(job) -> SweepRow:
    from .bilateral_sim import simulate_bilateral
    scenario, sets, value, xi_bound, lockup = job
    sc = load(scenario)
    for text in sets:
        sc.set(*parse_set(text))
    r = simulate_bilateral(sc)
    stable, reason = _classify(r, xi_bound, lockup)
    j = r["joints"]
    return SweepRow(value, stable, reason, [x["xi_max_deg"] for x in j],
                    [x["tp_max_nm"] for x in j], [x["tp_rmse_nm"] for x in j],
                    [x["region_f_start_s"] for x in j])


def run_sweep(scenario: str, param: str, values: list[float], base_sets: list[str],
              jobs: int = 2, xi_bound_deg: float = 10.0, lockup_s: float = 1.0,
              progress: bool = True) -> list[SweepRow]:
    sc = load(scenario)
    for text in base_sets:
        sc.set(*parse_set(text))
    n = len(sc.get("master_plant", "joint_names", []) or [None])
    work = [(scenario, list(base_sets) + sweep_sets(param, v, n), v, xi_bound_deg, lockup_s)
            for v in values]
    rows: list[SweepRow] = []
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        it = pool.map(_one, work)
        if progress:
            from tqdm import tqdm
            it = tqdm(it, total=len(work), unit="run", desc=f"sweep {param}")
        rows.extend(it)
    return rows


def _fmt(xs, spec: str) -> str:
    return "/".join("-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)
                    for x in xs)


def format_sweep(param: str, rows: list[SweepRow]) -> str:
    lines = [f"{param:>10}  {'stable':<7}{'xi_max [deg]':>14}{'TP_max [Nm]':>14}"
             f"{'TP_RMSE [Nm]':>14}{'F start [s]':>14}  reason"]
    for r in rows:
        lines.append(f"{r.value:>10g}  {'yes' if r.stable else 'NO':<7}{_fmt(r.xi_max_deg, '.2f'):>14}"
                     f"{_fmt(r.tp_max_nm, '.3f'):>14}{_fmt(r.tp_rmse_nm, '.3f'):>14}"
                     f"{_fmt(r.region_f_start_s, '.1f'):>14}  {r.reason}")
    stable = [r.value for r in rows if r.stable]
    unstable = [r.value for r in rows if not r.stable]
    if stable and unstable:
        lines.append(f"stable for {param} in [{min(stable):g}, {max(stable):g}]; unstable at "
                     f"{', '.join(f'{v:g}' for v in unstable)}")
    elif stable:
        lines.append(f"stable at every value tried ({min(stable):g} to {max(stable):g})")
    else:
        lines.append("unstable at every value tried")
    return "\n".join(lines)
