"""The ``telerehab`` command."""
from __future__ import annotations

import argparse
import os
import sys

from .launcher import RunError, RunOptions, format_table, run_scenario
from .scenario import ScenarioError, available, load

__all__ = ["main"]


def _cmd_scenarios(args) -> int:
    table = available()
    width = max((len(n) for n in table), default=0)
    for name in table:
        try:
            desc = load(name).description
        except ScenarioError as exc:
            desc = f"(unreadable: {exc})"
        print(f"{name:<{width}}  {desc}")
    return 0


def _cmd_run(args) -> int:
    opts = RunOptions(scenario=args.scenario, controller=args.controller, mode=args.mode,
                      strategy=args.strategy, case=args.case,
                      seed=args.seed, duration=args.duration, out=args.out, sets=args.set or [],
                      compose=args.compose, domain_id=args.domain_id, quiet=args.quiet,
                      progress=not args.no_progress, rt_priority=args.rt_priority,
                      record=not args.no_record)
    try:
        metrics = run_scenario(opts)
    except RunError as exc:
        print(f"telerehab: error: {exc}", file=sys.stderr)
        return 1
    print(format_table(metrics))
    print(f"metrics: {metrics['out']}/metrics.json" +
          (f"; bag: {metrics['bag']}" if "bag" in metrics else ""))
    return 0


def _cmd_score(args) -> int:
    import json
    import math

    from telerehab_common.spec import ParamError
    from telerehab_eval.bag import BagError
    from telerehab_eval.offline import load_params, score_bag
    try:
        params = load_params(args.params) if args.params else None
        result = score_bag(args.bag, params)
    except (BagError, ParamError) as exc:
        print(f"telerehab: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    shown = dict(result, scenario=result.get("scenario") or "(bag)",
                 joints=[{k: (math.nan if v is None and k.startswith(("xi_", "q_imp")) else v)
                          for k, v in j.items()} for j in result["joints"]])
    for k in ("controller", "strategy", "mode"):
        shown[k] = shown.get(k) or "?"
    shown["seed"] = shown.get("seed") if shown.get("seed") is not None else "?"
    shown["duration_s"] = shown.get("duration_s") or 0.0
    print(format_table(shown))
    return 0


def _cmd_sweep(args) -> int:
    from .sweep import format_sweep, run_sweep
    sets = list(args.set or [])
    if args.strategy:
        sets.append(f"synthesis.strategy:={args.strategy}")
    if args.controller:
        sets += [f"master_controller.controller:={args.controller}",
                 f"slave_controller.controller:={args.controller}"]
    if args.duration is not None:
        sets.append(f"/**.duration:={args.duration!r}")
    try:
        rows = run_sweep(args.scenario, args.param, args.values, sets, jobs=args.jobs,
                         xi_bound_deg=args.xi_bound, lockup_s=args.lockup,
                         progress=not args.no_progress)
    except (ScenarioError, ValueError) as exc:
        print(f"telerehab: error: {exc}", file=sys.stderr)
        return 1
    print(format_sweep(args.param, rows))
    return 0


def _cmd_repair(args) -> int:
    from telerehab_eval.bag import BagError, repair
    try:
        res = repair(args.bag, args.out)
    except BagError as exc:
        print(f"telerehab: error: {exc}", file=sys.stderr)
        return 2
    cut = f"; the recording was cut ({res.reason})" if res.truncated else ""
    print(f"{res.path}: {res.message_count} messages on {len(res.counts)} topics{cut}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="telerehab", description=(
        "Bilateral telerehabilitation node graph (ROS 2 Jazzy): run scenarios, list them."))
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("scenarios", help="list the scenarios, one line each")
    p.set_defaults(func=_cmd_scenarios)
    p = sub.add_parser("run", help="run a scenario as a ROS 2 graph and print its metrics")
    p.add_argument("scenario", help="scenario name (see 'telerehab scenarios') or a YAML path")
    p.add_argument("--controller", choices=("arii", "rbfnn"), help="adaptive impedance method")
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"),
                   help="bilateral scenarios: torque synthesis (5.52 alpha = 1, 5.53 alpha, 5.54 HTR)")
    p.add_argument("--case", type=int, choices=range(1, 6), metavar="1-5",
                   help="bilateral scenarios: case study of Tables 7.1/7.3")
    p.add_argument("--mode", choices=("lockstep", "realtime"),
                   help="lockstep: simulated /clock, deterministic; realtime: wall clock")
    p.add_argument("--seed", type=int, help="seed of the sensor noise")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    p.add_argument("--out", help="output folder (default runs/<scenario>-<controller>-<mode>-<time>)")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE",
                   help="override a parameter (YAML value); NODE may be /** for all nodes")
    p.add_argument("--compose", action="store_true", help="run all nodes in this one process")
    p.add_argument("--domain-id", type=int, choices=range(0, 233), metavar="0-232",
                   help="ROS_DOMAIN_ID of the run (default: from the pid)")
    p.add_argument("--rt-priority", type=int, choices=range(0, 100), metavar="0-99",
                   help="realtime mode: SCHED_FIFO priority of the nodes (their "
                        "thread_priority parameter, default 50; 0: normal scheduler)")
    p.add_argument("--quiet", action="store_true", help="do not echo node output")
    p.add_argument("--no-progress", action="store_true", help="no progress bar/lines")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run (default: a rosbag2 MCAP bag in DIR/bag)")
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("score", help="recompute a run's metrics from its recorded bag")
    p.add_argument("bag", help="rosbag2 folder (MCAP or sqlite3) or .mcap file")
    p.add_argument("--params", help="parameter file of the run (default: params.yaml next to the bag)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_score)
    p = sub.add_parser("repair", help="close a bag whose recording was killed (rebuilds "
                       "metadata.yaml from the readable MCAP content)")
    p.add_argument("bag", help="rosbag2 MCAP folder or .mcap file")
    p.add_argument("--out", help="write the repaired bag here (default: replace BAG)")
    p.set_defaults(func=_cmd_repair)
    from .sweep import SWEEPS
    p = sub.add_parser("sweep", help="range exploration (section 7.3): one run per value of a "
                       "parameter, a table of stability, tracking and telepresence",
                       epilog="PARAM: " + "; ".join(f"{k}: {v}" for k, v in SWEEPS.items())
                       + "; or any NODE.PARAM")
    p.add_argument("scenario", help="bilateral scenario (qube-tele, exo-tele) or a YAML path")
    p.add_argument("param", help="delay | psi | frequency | NODE.PARAM")
    p.add_argument("values", type=float, nargs="+", help="values to run")
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"))
    p.add_argument("--controller", choices=("arii", "rbfnn"))
    p.add_argument("--duration", type=float, help="simulated seconds per run")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel runs")
    p.add_argument("--xi-bound", type=float, default=10.0,
                   help="unstable when xi~_max reaches this [deg] (default 10)")
    p.add_argument("--lockup", type=float, default=1.0,
                   help="unstable when a command stays saturated this long [s] (default 1)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_sweep)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
