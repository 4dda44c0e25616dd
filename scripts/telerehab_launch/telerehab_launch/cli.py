"""The ``telerehab`` command."""
from __future__ import annotations

import argparse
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
                      seed=args.seed, duration=args.duration, out=args.out, sets=args.set or [],
                      compose=args.compose, domain_id=args.domain_id, quiet=args.quiet,
                      progress=not args.no_progress, rt_priority=args.rt_priority)
    try:
        metrics = run_scenario(opts)
    except RunError as exc:
        print(f"telerehab: error: {exc}", file=sys.stderr)
        return 1
    print(format_table(metrics))
    print(f"metrics: {metrics['out']}/metrics.json")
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
    p.add_argument("--rt-priority", type=int, choices=range(1, 100), metavar="1-99",
                   help="run the plant and controller processes SCHED_FIFO at this priority")
    p.add_argument("--quiet", action="store_true", help="do not echo node output")
    p.add_argument("--no-progress", action="store_true", help="no progress bar/lines")
    p.set_defaults(func=_cmd_run)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
