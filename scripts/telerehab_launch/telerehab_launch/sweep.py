"""Range exploration (section 7.3): run a scenario (single system or bilateral) once per
value of one parameter, or once per point of a grid of two (a stability map), and
tabulate stability, tracking and telepresence.

Each point is one in-process run by default (telerehab_launch.simulate or
telerehab_launch.bilateral_sim: the laws of the graph and the channel node's own streams,
identical metrics to a lockstep graph run, so any parameter can be swept: a gain, delay,
jitter, loss), or a node graph (``engine="graph"``, telerehab_launch.sweep_runs), the
points in parallel on a pool (telerehab_launch.pools: local processes or Dask workers).
A run is **stable** when all of these hold
(docs/design.md, "Stability in the sweep"):

* no controller fault on any site (software joint range, velocity limit, non-finite
  command) - the safety layer trips long before a state diverges - and no plant fault
  (a joint past its hard stops ends the run, as the plant node ends it);
* every joint's impedance error xi~_max stays below ``xi_bound`` (default 10 deg, the
  controllers' position tolerance);
* no saturation lock-up: neither command stays saturated for ``lockup_s`` (1 s) or longer.
"""
from __future__ import annotations

import itertools
import json
import math
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

from .pools import open_pool
from .scenario import load, parse_set

__all__ = ["SWEEPS", "GE_P_BAD_TO_GOOD", "SweepRow", "Axis", "sweep_sets", "grid_points",
           "point_sets", "row_of", "point_run", "run_sweep", "format_sweep", "format_grid", "ge_p_good_to_bad",
           "METRICS"]

# ge_loss: the pure Gilbert model (no loss in the good state, every sample lost in the bad
# one) with the channel's default bad -> good probability, i.e. bursts of 1 / 0.25 = 4
# samples on average; the swept value is the stationary loss rate
GE_P_BAD_TO_GOOD = 0.25

# shortcuts for the parameters of section 7.3; anything else is NODE.PARAM
SWEEPS = {
    "delay": "delay each way T1 = T2 [s] (channel.m2s.mean, channel.s2m.mean)",
    "psi": "HTR gain psi, every joint (synthesis.psi)",
    "frequency": "harmonic motion frequency w [rad/s], every joint (reference.frequency)",
    "jitter": "delay jitter each way [s]: uniform delay mean +- jitter (channel.m2s.kind, "
              "channel.m2s.jitter and the same for s2m)",
    "loss": "Bernoulli loss rate each way (channel.m2s.loss, channel.m2s.loss_rate and the "
            "same for s2m)",
    "ge_loss": "Gilbert-Elliott stationary loss rate r each way, 0 <= r <= 0.8: loss_good 0, "
               f"loss_bad 1, p_bad_to_good {GE_P_BAD_TO_GOOD:g} (bursts of "
               f"{1 / GE_P_BAD_TO_GOOD:g} samples on average), p_good_to_bad "
               f"r * {GE_P_BAD_TO_GOOD:g} / (1 - r) (channel.m2s.* and channel.s2m.*)",
}


@dataclass
class SweepRow:
    """One run: its value (of the first axis; ``by`` of the second, in a map), stability
    and the metrics per joint."""

    value: float
    stable: bool
    reason: str
    xi_max_deg: list
    tp_max_nm: list
    tp_rmse_nm: list
    region_f_start_s: list
    by: Optional[float] = None
    record: Optional[dict] = None     # the run's metrics, grid and verdict (sweep_runs)


@dataclass(frozen=True)
class Axis:
    """A swept parameter (a SWEEPS shortcut or NODE.PARAM) and its values."""

    param: str
    values: tuple

    def __post_init__(self):
        object.__setattr__(self, "values", tuple(
            v if isinstance(v, int) and not isinstance(v, bool) else float(v)
            for v in self.values))
        if not self.values:
            raise ValueError(f"sweep parameter '{self.param}' has no values")

    def typed(self) -> "Axis":
        """The axis with its values in the type of its parameter (a NODE.PARAM's spec):
        an integer parameter (a seed) takes integers (4.0 -> 4), and refuses 1.5 before
        any run; every other parameter floats."""
        kind = _param_kind(self.param)
        if kind not in ("int", "int[]"):
            return Axis(self.param, tuple(float(v) for v in self.values))
        bad = [v for v in self.values if not float(v).is_integer()]
        if bad:
            raise ValueError(f"{self.param} is an integer parameter: {bad[0]:g} is not an "
                             "integer")
        return Axis(self.param, tuple(int(v) for v in self.values))


def _param_kind(param: str) -> str | None:
    """The ParamSpec kind of a swept NODE.PARAM (/**.NAME: of the first node table that
    has it), None for a shortcut or an unknown name (refused later, with run's line)."""
    from .registry import NODES, specs_of
    node, _, name = param.partition(".")
    nodes = list(NODES) if node == "/**" else [node] if node in NODES else []
    if node == "/**":
        name = param[len("/**."):]
    for n in nodes:
        for spec in specs_of(n):
            if spec.name == name:
                return spec.kind
    return None


def ge_p_good_to_bad(rate: float) -> float:
    """Gilbert-Elliott p_good_to_bad that gives the stationary loss rate ``rate`` with
    loss_good 0, loss_bad 1 and p_bad_to_good GE_P_BAD_TO_GOOD: pi_bad = p_gb / (p_gb +
    p_bg) = rate."""
    if not 0.0 <= rate < 1.0:
        raise ValueError(f"ge_loss {rate:g}: a loss rate must be in [0, 1)")
    p = rate * GE_P_BAD_TO_GOOD / (1.0 - rate)
    if p > 1.0 + 1e-12:               # 0.8 * 0.25 / 0.2 is 1 + 2e-16
        limit = 1.0 / (1.0 + GE_P_BAD_TO_GOOD)
        raise ValueError(f"ge_loss {rate:g}: above {limit:g} the bursts of "
                         f"p_bad_to_good {GE_P_BAD_TO_GOOD:g} cannot give it "
                         f"(p_good_to_bad would be {p:.3g} > 1)")
    return min(p, 1.0)


def sweep_sets(param: str, value: float, n_joints: int, width: int = 0) -> list[str]:
    """--set lines that put ``value`` into the scenario for a sweep ``param``; a NODE.PARAM
    that holds a list (a gain per joint) of ``width`` > 0 entries gets ``value`` in each."""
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
    if param == "ge_loss":
        p_gb = ge_p_good_to_bad(value)
        return [line for d in ("m2s", "s2m")
                for line in (f"channel.{d}.loss:=gilbert_elliott", f"channel.{d}.loss_good:=0.0",
                             f"channel.{d}.loss_bad:=1.0",
                             f"channel.{d}.p_bad_to_good:={GE_P_BAD_TO_GOOD!r}",
                             f"channel.{d}.p_good_to_bad:={p_gb!r}")]
    if "." not in param:
        raise ValueError(f"unknown sweep parameter '{param}' (use {', '.join(SWEEPS)} or NODE.PARAM)")
    return [f"{param}:={([value] * width) if width else value!r}"]


def grid_points(axes: list[Axis]) -> list[tuple]:
    """Every point of the axes, the first axis outermost (the rows of the map's table)."""
    return list(itertools.product(*(a.values for a in axes)))


def point_sets(axes: list[Axis], point: tuple, n_joints: int,
               widths: Optional[dict] = None) -> list[str]:
    """--set lines of one grid point (``widths``: the list length of each NODE.PARAM that
    holds a list); axes that set the same parameter are an error."""
    lines, owner = [], {}
    for i, (axis, value) in enumerate(zip(axes, point)):
        for line in sweep_sets(axis.param, value, n_joints, (widths or {}).get(axis.param, 0)):
            key = line.split(":=", 1)[0]
            if owner.setdefault(key, i) != i:
                raise ValueError(f"sweep parameters '{axes[owner[key]].param}' and "
                                 f"'{axis.param}' both set {key}")
            lines.append(line)
    return lines


def _classify(result: dict, xi_bound_deg: float, lockup_s: float) -> tuple[bool, str]:
    for site in ("master", "slave"):
        if result[f"fault_{site}"]:
            return False, f"{site} fault: {result[f'fault_{site}']}"
    if result.get("fault_plant"):
        return False, result["fault_plant"]
    for j in result["joints"]:
        if j["xi_max_deg"] is None or not math.isfinite(j["xi_max_deg"]) or j["xi_max_deg"] >= xi_bound_deg:
            return False, f"{j['name']} xi_max {j['xi_max_deg']:.1f} deg >= {xi_bound_deg:g}"
    for site, held in zip(("master", "slave"), result["saturated_s"]):
        if held >= lockup_s:
            return False, f"{site} command saturated for {held:.1f} s"
    return True, ""


def _loaded(scenario: str, sets: list[str]):
    sc = load(scenario)
    for text in sets:
        sc.set(*parse_set(text))
    return sc


def _check_axes(sc, axes: list[Axis], n_joints: int) -> None:
    """Refuse a swept parameter that sets a node the scenario does not have (a channel
    shortcut on a single system), naming the sweep parameter, not a --set."""
    from .scenario import GLOBAL, ScenarioError
    for axis in axes:
        for line in sweep_sets(axis.param, axis.values[0], n_joints):
            node = line.split(":=", 1)[0].split(".", 1)[0]
            if not line.startswith(GLOBAL) and node not in sc.nodes:
                raise ScenarioError(f"sweep parameter '{axis.param}' sets {line.split(':=')[0]}: "
                                    f"node '{node}' is not part of scenario '{sc.name}' "
                                    f"(nodes: {', '.join(sc.nodes)})")


def _check_point(scenario: str, sets: list[str], axes: list[Axis], point: tuple,
                 base_sets: list[str] | None = None) -> None:
    """Refuse a point whose parameters the runs would refuse before any run starts, with
    the graph's own check (registry.validate): an unknown NODE.PARAM with the line ``run``
    gives; a value the nodes or the channel's streams refuse (out of range, a jitter wider
    than the delay) naming the point, unless the --set lines alone (``base_sets``, without
    the swept values) are refused the same way: then the line does not blame the point."""
    from telerehab_channel.config import build_streams

    from .bilateral_sim import resolve_bilateral
    from .registry import check_names, validate
    from .simulate import resolve_single
    from .sweep_runs import is_bilateral
    where = ", ".join(f"{a.param} {v:g}" for a, v in zip(axes, point))
    sc = _loaded(scenario, sets)
    check_names(sc)
    try:
        validate(sc)
        if is_bilateral(sc):
            channel = resolve_bilateral(sc)["channel"]
            build_streams(channel)
            beyond = beyond_maximum(channel)
            if beyond:
                raise ValueError(beyond)
        else:
            resolve_single(sc)
    except ValueError as exc:
        if where and base_sets is not None:
            try:
                _check_point(scenario, base_sets, [], ())
            except ValueError as alone:
                if str(alone) == str(exc):
                    raise alone from None
        raise (ValueError(f"{where}: {exc}") if where else exc) from None


def beyond_maximum(channel: dict) -> str | None:
    """Why the channel cannot honour its delay law (resolved channel values), or None: a
    constant, uniform or normal delay whose mean is past the stream's ``maximum``, where
    the channel clips every sample (or most) to the maximum and a sweep row would show
    another delay than its label. (A jitter reaching past it clips only its tail.)"""
    for d in ("m2s", "s2m"):
        mean, maximum = channel[f"{d}.mean"], channel[f"{d}.maximum"]
        if channel[f"{d}.kind"] != "trace" and mean > maximum:
            return (f"channel.{d}: a delay mean {mean:g} s is beyond the channel's maximum "
                    f"{maximum:g} s (channel.{d}.maximum), which clips it")
    return None


def row_of(record: dict, axes: list[str]) -> SweepRow:
    """The SweepRow of a record (a run's metrics, ``grid`` values and verdict), the first
    of ``axes`` as its value and the second, if any, as ``by``."""
    j = record["joints"]
    nan = math.nan
    return SweepRow(record["grid"][axes[0]], record["stable"], record["reason"],
                    [nan if x.get("xi_max_deg") is None else x["xi_max_deg"] for x in j],
                    [x.get("tp_max_nm") for x in j], [x.get("tp_rmse_nm") for x in j],
                    [x.get("region_f_start_s") for x in j],
                    by=record["grid"][axes[1]] if len(axes) > 1 else None, record=record)


def point_run(job) -> dict:
    """What a row's result depends on (its record's ``run``; and its ``engine``): the
    scenario, every --set line of the point and the verdict's bounds. A resumed sweep takes
    an earlier row only when these are equal."""
    scenario, sets, _point, xi_bound, lockup, *_ = job
    return {"scenario": scenario, "sets": list(sets), "xi_bound_deg": xi_bound,
            "lockup_s": lockup}


def _one(job) -> SweepRow:
    """One grid point (a picklable pool task): ``(scenario, sets, point, xi_bound, lockup,
    parameter names, engine, run folder, domain id)``."""
    from .sweep_runs import point_result, record_fields
    scenario, sets, point, xi_bound, lockup, names, engine, out, domain = job
    sc = _loaded(scenario, sets)
    r = point_result(sc, scenario, sets, engine, out, domain)
    stable, reason = _classify(r, xi_bound, lockup)
    record = {"grid": dict(zip(names, point)), **record_fields(sc, r, engine),
              "engine": engine, "stable": stable, "reason": reason, "run": point_run(job)}
    return row_of(record, names)


def run_sweep(scenario: str, param: str, values: list[float], base_sets: list[str],
              jobs: int = 2, xi_bound_deg: float = 10.0, lockup_s: float = 1.0,
              progress: bool = True, by: Optional[tuple[str, list[float]]] = None,
              pool: str = "local", scheduler: Optional[str] = None,
              engine: str = "inprocess", runs_dir=None, base_domain: int = 1,
              on_row: Optional[Callable[[SweepRow], None]] = None,
              done: Sequence[SweepRow] = (), on_start: Optional[Callable[[int], None]] = None
              ) -> list[SweepRow]:
    """One run per value of ``param``, or per point of ``param`` x ``by`` (``(PARAM,
    values)``, a map: rows in the order of grid_points), on the pool ``pool`` (``jobs``
    local processes, or the Dask scheduler at ``scheduler``). ``engine`` ``graph`` runs
    each point as a node graph in ``runs_dir``/NNN on ROS_DOMAIN_ID ``base_domain`` + NNN
    (wrapping after 232).

    Every point is checked before any runs (``on_start(points)`` is told then); each row
    goes to ``on_row`` as it finishes, in the order they finish. ``done``: the rows of an
    earlier, interrupted sweep; a point whose ``run`` (point_run) equals one of them is not
    run again, and an earlier row of no point of this sweep is a ValueError."""
    from pathlib import Path

    from .sweep_runs import ENGINES
    if engine not in ENGINES:
        raise ValueError(f"unknown sweep engine '{engine}' (use {' or '.join(ENGINES)})")
    if engine == "graph" and runs_dir is None:
        raise ValueError("a graph sweep needs a folder for its runs")
    axes = [Axis(param, values).typed()] + ([Axis(by[0], by[1]).typed()] if by else [])
    sc = _loaded(scenario, base_sets)
    n = len(sc.get("master_plant", "joint_names", []) or [None])
    names = [a.param for a in axes]
    _check_axes(sc, axes, n)
    from .sweep_runs import list_widths
    widths = list_widths(sc, [a.param for a in axes if a.param not in SWEEPS])
    work = [(scenario, list(base_sets) + point_sets(axes, p, n, widths), p, xi_bound_deg, lockup_s,
             names, engine, None if runs_dir is None else str(Path(runs_dir) / f"{i:03d}"),
             1 + (base_domain - 1 + i) % 232 if engine == "graph" else 1)
            for i, p in enumerate(grid_points(axes))]
    for sets, point in ((w[1], w[2]) for w in work):
        _check_point(scenario, sets, axes, point, list(base_sets))
    rows: dict[int, SweepRow] = _resumed(work, done)
    if on_start is not None:
        on_start(len(work))
    todo = [i for i in range(len(work)) if i not in rows]
    with open_pool(pool, jobs, scheduler) as workers:
        futures = {workers.executor.submit(_one, work[i]): i for i in todo}
        it = as_completed(futures)
        if progress:
            from tqdm import tqdm
            it = tqdm(it, total=len(work), initial=len(rows), unit="run",
                      desc=f"sweep {' x '.join(a.param for a in axes)}")
        for future in it:
            row = rows[futures[future]] = future.result()
            if on_row is not None:
                on_row(row)
    return [rows[i] for i in range(len(work))]


def _resumed(work: list, done: Sequence[SweepRow]) -> dict[int, SweepRow]:
    """Index -> the earlier row of each point of ``work`` that ``done`` has."""
    index = {json.dumps([point_run(w), w[6]], sort_keys=True): i for i, w in enumerate(work)}
    rows = {}
    for row in done:
        record = row.record or {}
        key = json.dumps([record.get("run"), record.get("engine")], sort_keys=True)
        if key not in index:
            grid = ", ".join(f"{k} {v:g}" for k, v in record.get("grid", {}).items())
            raise ValueError(f"--resume: the earlier row {grid or '?'} is not a point of this "
                             "sweep (another scenario, --set, value, bound or engine): run the "
                             "sweep that was interrupted, or choose another --out")
        rows[index[key]] = row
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


# what a map shows of a stable run: SweepRow field, label, format
METRICS = {"xi_max": ("xi_max_deg", "xi~_max [deg]", ".2f"),
           "tp_rmse": ("tp_rmse_nm", "TP_RMSE [Nm]", ".3f")}


def format_grid(param: str, by: str, rows: list[SweepRow], metric: str = "xi_max") -> str:
    """The map as a Markdown table: a row per value of ``param``, a column per value of
    ``by``; a stable cell gives ``metric`` (METRICS) per joint, an unstable one a numbered
    reason."""
    field, label, spec = METRICS[metric]
    values = list(dict.fromkeys(r.value for r in rows))
    columns = list(dict.fromkeys(r.by for r in rows))
    cell = {(r.value, r.by): r for r in rows}
    reasons: dict[str, int] = {}
    lines = [f"| {param} ↓ {by} → | " + " | ".join(f"{c:g}" for c in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for v in values:
        texts = []
        for c in columns:
            r = cell.get((v, c))
            if r is None:
                texts.append("")
            elif r.stable:
                texts.append(f"yes {_fmt(getattr(r, field), spec)}")
            else:
                texts.append(f"NO [{reasons.setdefault(r.reason, len(reasons) + 1)}]")
        lines.append(f"| {v:g} | " + " | ".join(texts) + " |")
    stable = sum(r.stable for r in rows)
    lines += ["", f"yes: stable, {label} per joint; NO [n]: unstable for reason n. "
                  f"Stable in {stable} of {len(rows)} runs.", ""]
    lines += [f"- [{n}] {text}" for text, n in reasons.items()]
    return "\n".join(lines).rstrip()
