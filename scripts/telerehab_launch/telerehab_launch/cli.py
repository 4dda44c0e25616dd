"""The ``telerehab`` command: its parser, its exit codes, the signals, and the subcommands
that start a scenario's graph (``scenarios``, ``run``, ``site``, ``laws``); the others in
cli_bags (score, repair, plot, replay, view) and cli_sweeps (sweep, map, reproduce)."""
from __future__ import annotations

import argparse
import signal
import sys

from .cli_bags import (add_plot_parser, add_repair_parser, add_replay_parser, add_score_parser,
                       add_view_parser)
from .cli_common import add_view_option, error, int_in, seconds, with_view
from .cli_sweeps import add_map_parser, add_reproduce_parser, add_sweep_parser

__all__ = ["main", "EXIT_CODES", "build_parser"]

# the exit codes of every subcommand (README "Exit codes")
EXIT_CODES = {0: "done", 1: "the work started and failed (a run, a node, a pool)",
              2: "refused before anything ran: arguments, parameters, scenario, bag, output "
                 "folder", 130: "interrupted by SIGINT (Ctrl-C)", 143: "stopped by SIGTERM"}


class _Parser(argparse.ArgumentParser):
    """argparse with the command's one-line errors, with the prefix of every other error:
    ``telerehab: error: run: ...`` and exit code 2, without the usage block before it
    (``-h`` shows the usage)."""

    def error(self, message):
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        self.exit(2, f"telerehab: error: {command}{message}\n")


def _run_options(args, **extra):
    """RunOptions from the arguments ``run`` and ``site`` share, plus ``extra``."""
    from .launcher.plan import RunOptions
    return RunOptions(scenario=args.scenario, controller=args.controller, mode=args.mode,
                      strategy=args.strategy, case=args.case, seed=args.seed,
                      duration=args.duration, out=args.out, sets=args.set or [],
                      domain_id=args.domain_id, quiet=args.quiet, progress=not args.no_progress,
                      rt_priority=args.rt_priority, record=not args.no_record,
                      force=args.force, **extra)


def _cmd_scenarios(args) -> int:
    from .scenario import ScenarioError, available, load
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
    if args.view is not None and args.domain_id is None:
        from .launcher.plan import free_domain_id
        args.domain_id = free_domain_id()       # the run's default, known to the view
    return with_view(args, args.domain_id, lambda: _run(args))


def _started(opts) -> tuple[dict | None, int]:
    """(the result of run_scenario(opts), 0), or (None, the exit code of its one-line
    error: 2 refused before the start, 1 failed)."""
    from .launcher.errors import RunError, RunInputError
    from .launcher.run import run_scenario
    try:
        return run_scenario(opts), 0
    except RunInputError as exc:
        return None, error(exc, 2)
    except RunError as exc:
        return None, error(exc, 1)


def _run(args) -> int:
    from .launcher.report import format_table
    # the view started before the run (--view) gets every sample: time waits until it listens
    observers = ["view"] if args.view is not None else []
    metrics, code = _started(_run_options(args, compose=args.compose, plot=not args.no_plot,
                                          observers=observers))
    if code:
        return code
    print(format_table(metrics))
    print(f"metrics: {metrics['out']}/metrics.json" +
          (f"; bag: {metrics['bag']}" if "bag" in metrics else ""))
    return 0


def _cmd_site(args) -> int:
    from .launcher.report import format_table
    from .site import SiteError, SiteOptions
    site = SiteOptions(role=args.role, channel=args.channel, peers=args.peer or [],
                       discovery=args.discovery, transport=args.transport,
                       peer_timeout=args.peer_timeout, loss_timeout=args.loss_timeout)
    try:
        site.check()
    except SiteError as exc:
        return error(exc, 2)
    result, code = _started(_run_options(args, site=site, compose=args.compose))
    if code:
        return code
    if args.role == "master":
        print(format_table(result))
    clock = result["site"]["clock"]
    if clock.get("probes"):
        print(f"peer: {clock['probes']} clock probes, round trip p50 {clock['rtt_p50_ms']:.3f} ms, "
              f"{result['site']['peer']} clock offset {clock['peer_clock_offset_ms']:+.3f} ms")
    delay = result["site"].get("peer_sample_delay", {})
    if delay.get("samples"):
        print(f"{delay['topic']} from the peer: age on arrival (arrival - stamp) "
              f"p50 {delay['p50_ms']:.3f} ms, p99 {delay['p99_ms']:.3f} ms")
    print(f"{args.role} site: {result['out']}")
    return 0


def _cmd_laws(args) -> int:
    from .laws import main as laws_main
    return laws_main()


def _add_laws_parser(sub) -> None:
    """``telerehab laws``: compile (or load) the laws, say which form they run in."""
    p = sub.add_parser("laws", help="compile the control laws and plants with numba (or load "
                       "them from its cache) and say whether they run compiled or interpreted")
    p.set_defaults(func=_cmd_laws)


# the commands that run laws: one line when they run interpreted (telerehab_common.compiled)
_LAW_COMMANDS = ("run", "site", "sweep", "reproduce")


def _add_scenarios_parser(sub) -> None:
    """``telerehab scenarios``: list the scenarios."""
    p = sub.add_parser("scenarios", help="list the scenarios, one line each")
    p.set_defaults(func=_cmd_scenarios)


def _add_run_parser(sub) -> None:
    """``telerehab run``: a scenario as a ROS 2 graph on this host."""
    from .launcher.layout import LAYOUTS
    p = sub.add_parser("run", help="run a scenario as a ROS 2 graph and print its metrics")
    p.add_argument("scenario", help="scenario name (see 'telerehab scenarios') or a YAML path")
    p.add_argument("--controller", choices=("arii", "rbfnn"), help="adaptive impedance method")
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"),
                   help="bilateral scenarios: torque synthesis (5.52 alpha = 1, 5.53 alpha, 5.54 HTR)")
    p.add_argument("--case", type=int_in(1, 5), metavar="1-5",
                   help="bilateral scenarios: case study of Tables 7.1/7.3")
    p.add_argument("--mode", choices=("lockstep", "realtime"),
                   help="lockstep: simulated /clock, deterministic; realtime: wall clock")
    p.add_argument("--seed", type=int, help="seed of the sensor noise")
    p.add_argument("--duration", type=seconds, help="simulated seconds (default: the scenario's)")
    p.add_argument("--out", help="output folder, new or empty (default runs/<scenario>-"
                   "<controller>-<mode>-<time>)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that "
                   "holds an earlier run's output, whole")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE",
                   help="override a parameter (YAML value); NODE may be /** for all nodes")
    p.add_argument("--compose", nargs="?", const="all", default="auto", choices=LAYOUTS,
                   help="process layout: none (one process per node), site (one process "
                        "per site, its nodes on one executor, and the recorder alone), one "
                        "(every node in one such "
                        "process), all (every node in this process; the bare flag); auto "
                        "(default): one in lockstep, site in realtime")
    p.add_argument("--domain-id", type=int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID of the run (default: from the pid)")
    p.add_argument("--rt-priority", type=int_in(0, 99), metavar="0-99",
                   help="realtime mode: SCHED_FIFO priority of the nodes (their "
                        "thread_priority parameter, default 50; 0: normal scheduler)")
    p.add_argument("--quiet", action="store_true", help="do not echo node output")
    p.add_argument("--no-progress", action="store_true", help="no progress bar/lines")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run (default: a rosbag2 MCAP bag in DIR/bag)")
    p.add_argument("--no-plot", action="store_true",
                   help="do not draw the run's figures (default: PNGs in DIR/plots)")
    add_view_option(p, "the run")
    p.set_defaults(func=_cmd_run)


def _add_site_parser(sub) -> None:
    """``telerehab site``: one site (master or slave) of a bilateral scenario."""
    p = sub.add_parser("site", help="run one site (master or slave) of a bilateral scenario; "
                       "the other site runs the same command with the other role")
    p.add_argument("role", choices=("master", "slave"), help="master: patient site (plant, "
                   "controller, reference, synthesis, evaluator, recorder); slave: therapist site")
    p.add_argument("scenario", help="bilateral scenario (qube-tele, exo-tele) or a YAML path")
    p.add_argument("--peer", action="append", metavar="ADDRESS",
                   help="the other site's host or IP (unicast discovery; repeatable)")
    p.add_argument("--discovery", choices=("localhost", "subnet"), default="localhost",
                   help="localhost (default): this host only; subnet: multicast on the LAN")
    p.add_argument("--transport", choices=("auto", "udp", "shm", "default"), default="auto",
                   help="Fast DDS transport; auto: UDPv4 when --peer/--discovery subnet is given")
    p.add_argument("--channel", choices=("master", "slave"), default="master",
                   help="site that runs the delay channel node (default master)")
    p.add_argument("--peer-timeout", type=seconds, default=60.0,
                   help="wait this long for the other site at start-up [s] (default 60)")
    p.add_argument("--loss-timeout", type=seconds, default=1.0,
                   help="the other site is lost after this long without a heartbeat [s]")
    p.add_argument("--controller", choices=("arii", "rbfnn"))
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"))
    p.add_argument("--case", type=int_in(1, 5), metavar="1-5")
    p.add_argument("--mode", choices=("lockstep", "realtime"))
    p.add_argument("--seed", type=int)
    p.add_argument("--duration", type=seconds)
    p.add_argument("--out", help="output folder, new or empty (default runs/<scenario>-"
                   "<controller>-<mode>-<role>-<time>)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that "
                   "holds an earlier run's output, whole")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE")
    p.add_argument("--domain-id", type=int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID, the same on both sites (default 0)")
    p.add_argument("--rt-priority", type=int_in(0, 99), metavar="0-99")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-record", action="store_true", help="master: do not record")
    p.add_argument("--compose", nargs="?", const="site", default="site", choices=("none", "site"),
                   help="site (default, the bare flag): this site's nodes in one process on "
                        "one executor; none: one process per node")
    p.set_defaults(func=_cmd_site)


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``telerehab`` command: one subparser per subcommand."""
    parser = _Parser(prog="telerehab", description=(
        "Bilateral telerehabilitation node graph (ROS 2 Jazzy): run scenarios, list them."))
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_scenarios_parser, _add_run_parser, _add_site_parser, add_score_parser,
                add_repair_parser, add_plot_parser, add_replay_parser, add_reproduce_parser,
                add_sweep_parser, add_map_parser, add_view_parser, _add_laws_parser):
        add(sub)
    return parser


class _Signals:
    """SIGINT and SIGTERM alike: the first one raises KeyboardInterrupt where the command
    is (a run then stops its nodes, its recorder closes the bag); one during that stop is
    noted, not raised, so the stop is not cut short."""

    def __init__(self):
        self.first: int | None = None

    def __call__(self, signum, _frame) -> None:
        if self.first is None:
            self.first = signum
            raise KeyboardInterrupt


def main(argv=None) -> int:
    """The ``telerehab`` command: one line ``telerehab: error: ...`` on failure and the
    exit codes of EXIT_CODES, a signal at any moment included (no traceback)."""
    signals = _Signals()
    previous = {s: signal.signal(s, signals) for s in (signal.SIGINT, signal.SIGTERM)
                if signal.getsignal(s) is not signal.SIG_IGN}     # (nohup, a background job)
    try:
        args = build_parser().parse_args(argv)
        if args.command in _LAW_COMMANDS:
            from .laws import notice
            line = notice()
            if line:
                print(line, file=sys.stderr, flush=True)
        return args.func(args)
    except (KeyboardInterrupt, RuntimeError) as exc:
        # a signal's KeyboardInterrupt raised while pybind11 converted a call's arguments
        # (rclpy's take) comes out as RuntimeError "Unable to convert call argument"
        if isinstance(exc, RuntimeError) and signals.first is None:
            raise
        signum = signals.first or signal.SIGINT
        for s in previous:                  # the line and the exit are not interrupted
            signal.signal(s, signal.SIG_IGN)
        return error(f"interrupted ({signal.Signals(signum).name})", 128 + signum)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)



if __name__ == "__main__":
    sys.exit(main())
