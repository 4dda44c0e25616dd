"""The ``telerehab`` command."""
from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import sys

__all__ = ["main", "EXIT_CODES"]

# the exit codes of every subcommand (README "Exit codes")
EXIT_CODES = {0: "done", 1: "the work started and failed (a run, a node, a pool)",
              2: "refused before anything ran: arguments, parameters, scenario, bag, output "
                 "folder", 130: "interrupted by SIGINT (Ctrl-C)", 143: "stopped by SIGTERM"}


def _error(text, code: int) -> int:
    """Print the one-line error of a subcommand and return its exit code."""
    print(f"telerehab: error: {text}", file=sys.stderr)
    return code


class _Parser(argparse.ArgumentParser):
    """argparse with the command's one-line errors, with the prefix of every other error:
    ``telerehab: error: run: ...`` and exit code 2, without the usage block before it
    (``-h`` shows the usage)."""

    def error(self, message):
        command = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        self.exit(2, f"telerehab: error: {command}{message}\n")


def _int_in(low: int, high: int):
    """argparse type: an integer in [low, high]; out of range is one short line (argparse's
    ``choices=range(...)`` lists every allowed value)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: '{text}'") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value} is out of range {low}-{high}")
        return value
    return parse


def _positive_int(text: str) -> int:
    """argparse type of a count that must be at least 1 (--jobs)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _seconds(text: str) -> float:
    """argparse type of --duration: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds, got {text}")
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {value:g}")
    return value


class _AxisAction(argparse.Action):
    """``--by PARAM VALUE ...``: the second axis of a sweep, as ``(PARAM, [values])``."""

    def __call__(self, parser, namespace, tokens, option_string=None):
        if len(tokens) < 2:
            raise argparse.ArgumentError(self, "expected PARAM and at least one VALUE")
        values = []
        for text in tokens[1:]:
            try:
                values.append(float(text))
            except ValueError:
                raise argparse.ArgumentError(self, f"invalid float value: '{text}'") from None
        setattr(namespace, self.dest, (tokens[0], values))


def _run_options(args, **extra):
    """RunOptions from the arguments ``run`` and ``site`` share, plus ``extra``."""
    from .launcher import RunOptions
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


def _with_view(args, domain_id: int, command):
    """``command()`` with the live view served for ``domain_id`` when ``--view`` is given
    (telerehab_launch.live_view): its address printed once, ended with the command; a view
    that cannot serve refuses the command with one line (exit 2) before it starts."""
    if args.view is None:
        return command()
    from .live_view import LiveView, ViewStartError
    try:
        with LiveView(domain_id, args.view) as view:
            print(f"view: {view.url} (ROS_DOMAIN_ID {domain_id}; Foxglove app: Open "
                  "connection, Foxglove WebSocket)", flush=True)
            return command()
    except ViewStartError as exc:          # (a taken port) refused before the start
        return _error(exc, 2)


def _cmd_run(args) -> int:
    if args.view is not None and args.domain_id is None:
        from .launcher import _free_domain_id
        args.domain_id = _free_domain_id()       # the run's default, known to the view
    return _with_view(args, args.domain_id, lambda: _run(args))


def _run(args) -> int:
    from .launcher import RunError, RunInputError, format_table, run_scenario
    opts = _run_options(args, compose=args.compose, plot=not args.no_plot)
    try:
        metrics = run_scenario(opts)
    except RunInputError as exc:
        return _error(exc, 2)
    except RunError as exc:
        return _error(exc, 1)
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
    from telerehab_eval.regions import format_regions

    from .launcher import format_table
    try:
        params = load_params(args.params) if args.params else None
        result = score_bag(args.bag, params)
    except (BagError, ParamError) as exc:
        return _error(exc, 2)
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
    print("\nper region (Tables 5.1/5.6/5.11):")
    print(format_regions(result["regions"]))
    for text in result.get("warnings", []):
        print(f"telerehab score: warning: {text}", file=sys.stderr)
    return 0


def _sweep_sets(args) -> list[str]:
    """The --set lines of a sweep's options (--strategy, --controller, --duration); the
    slave's controller and the synthesis only where the scenario has them."""
    from .scenario import ScenarioError, load
    from .sweep_runs import is_bilateral
    bilateral = is_bilateral(load(args.scenario))
    if args.strategy and not bilateral:
        raise ScenarioError(f"--strategy: '{args.scenario}' is a single system (no torque "
                            "synthesis)")
    sets = list(args.set or [])
    if args.strategy:
        sets.append(f"synthesis.strategy:={args.strategy}")
    if args.controller:
        sets.append(f"master_controller.controller:={args.controller}")
        if bilateral:
            sets.append(f"slave_controller.controller:={args.controller}")
    if args.duration is not None:
        sets.append(f"/**.duration:={args.duration!r}")
    return sets


def _cmd_sweep(args) -> int:
    import tempfile

    from .outdir import check_png, claim_folder
    from .pools import PoolError
    from .scenario import ScenarioError
    from .sweep import format_grid, format_sweep, run_sweep
    from .sweep_data import SWEEP_OUTPUT, SweepFileError, read_partial, sweep_log, write_sweep
    if args.map and not args.by:
        return _error("--map draws a two-parameter sweep: add --by PARAM VALUE ...", 2)
    if args.resume and not args.out:
        return _error("--resume finishes the interrupted sweep of an --out folder: add --out DIR", 2)
    if args.resume and args.force:
        return _error("--resume keeps the earlier rows, --force removes them: give one", 2)
    engine = "graph" if args.graph else "inprocess"
    log: dict = {}            # the rows' log and the point count, once every point is checked

    def start(points: int) -> None:
        """Every point checked: claim --out (the one output rule) and open its log."""
        if args.out:
            claim_folder(args.out, SWEEP_OUTPUT, "sweep", force=args.force, keep=args.resume)
            log.update(rows=sweep_log(args.out, keep=args.resume), points=points)

    with tempfile.TemporaryDirectory(prefix="telerehab-sweep-") as tmp:
        runs = (os.path.join(args.out, "runs") if args.out else tmp) if args.graph else None
        try:
            if args.map:
                check_png(args.map)
            done = read_partial(args.out) if args.resume else []
            rows = run_sweep(args.scenario, args.param, args.values, _sweep_sets(args),
                             jobs=args.jobs, xi_bound_deg=args.xi_bound, lockup_s=args.lockup,
                             progress=not args.no_progress, by=args.by, pool=args.pool,
                             scheduler=args.scheduler, engine=engine, runs_dir=runs,
                             base_domain=1 + os.getpid() % 100, done=done, on_start=start,
                             on_row=lambda row: log["rows"].add(row.record) if log else None)
        except PoolError as exc:
            return _error(exc, 1)
        except (ScenarioError, SweepFileError, ValueError) as exc:
            return _error(exc, 2)                # refused before any run (OutputError too)
        except KeyboardInterrupt:
            if log:
                kept = len(done) + log["rows"].rows
                print(f"telerehab: sweep: {kept} of {log['points']} rows kept in "
                      f"{os.path.join(args.out, 'sweep.jsonl')}, marked partial; the same "
                      "command with --resume runs the rest", file=sys.stderr, flush=True)
            raise
    table = (format_grid(args.param, args.by[0], rows, args.metric) if args.by
             else format_sweep(args.param, rows))
    print(table)
    if args.out:
        paths = write_sweep(args.out, rows, table)
        print(f"sweep: {paths['jsonl']}, {paths['csv']}, {paths['table']}")
    if args.map:
        from .sweep_map import draw_map
        print(f"map: {draw_map(args.param, args.by[0], rows, args.map, args.metric)}")
    return 0


def _cmd_map(args) -> int:
    from .outdir import OutputError, check_png
    from .sweep_data import PARTIAL, SweepFileError, read_sweep
    from .sweep_map import draw_map
    try:
        axes, rows = read_sweep(args.file)
        if len(axes) != 2:
            return _error(f"{args.file}: a map needs a two-parameter sweep (this one sweeps "
                          f"{', '.join(axes)})", 2)
        out = check_png(args.out or os.path.splitext(
            os.path.join(args.file, "sweep") if os.path.isdir(args.file) else args.file)[0]
            + ".png")
        path = draw_map(axes[0], axes[1], rows, out, args.metric, title=args.title or "",
                        cmap=args.cmap, vmin=args.vmin, vmax=args.vmax)
    except (SweepFileError, OutputError, ValueError) as exc:
        return _error(exc, 2)
    if any(r.record.get(PARTIAL) for r in rows):
        print(f"telerehab: map: warning: {args.file} is an interrupted sweep's ({len(rows)} "
              "rows, marked partial); cells without a row are empty", file=sys.stderr)
    print(f"map: {path}")
    return 0


def _bag_errors(command):
    """A bag subcommand whose BagError is its one-line error and exit code 2."""
    @functools.wraps(command)
    def run(args) -> int:
        from telerehab_eval.bag import BagError
        try:
            return command(args)
        except BagError as exc:
            return _error(exc, 2)
    return run


@_bag_errors
def _cmd_repair(args) -> int:
    from telerehab_eval.bag import repair
    res = repair(args.bag, args.out)
    cut = f"; the recording was cut ({res.reason})" if res.truncated else ""
    print(f"{res.path}: {res.message_count} messages on {len(res.counts)} topics{cut}")
    return 0


@_bag_errors
def _cmd_plot(args) -> int:
    from telerehab_eval.plots import plot_bag
    for path in plot_bag(args.bag, args.out):
        print(path)
    return 0


def _cmd_replay(args) -> int:
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get("ROS_DOMAIN_ID") or 0)
    return _with_view(args, domain, lambda: _replay(args))


@_bag_errors
def _replay(args) -> int:
    from telerehab_eval.replay import replay_bag
    stats = replay_bag(args.bag, rate=args.rate, topics=args.topics, clock=not args.no_clock,
                       domain_id=args.domain_id, progress=not args.no_progress)
    print(stats.summary())
    short = stats.short_of(args.rate)
    if short:
        print(f"telerehab: warning: {short}", file=sys.stderr)
    return 0


def _cmd_view(args) -> int:
    from telerehab_eval.view_node import ViewStartError, serve
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # as `telerehab run`
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    ros = ["-p", f"port:={args.port}", "-p", f"host:={args.host}"]
    if args.topics:
        ros += ["-p", f"topics:=[{','.join(args.topics)}]"]
    stopped: list[int] = []
    try:
        code = serve(["telerehab view", "--ros-args", *ros], signals=stopped)
    except ViewStartError as exc:
        return _error(exc.reason, exc.code)
    if code == 0 and signal.SIGTERM in stopped:    # Ctrl-C is its way to stop: 0
        return _error("interrupted (SIGTERM)", 128 + signal.SIGTERM)
    return code


def _cmd_reproduce(args) -> int:
    from .pools import PoolError
    from .reproduce import reproduce
    from .scenario import ScenarioError
    if args.resume and args.force:
        return _error("--resume keeps the earlier rows, --force removes them: give one", 2)
    try:
        doc = reproduce(args.out, quick=args.quick, engine="graph" if args.graph else "inprocess",
                        jobs=args.jobs, progress=not args.no_progress, pool=args.pool,
                        scheduler=args.scheduler, force=args.force, resume=args.resume)
    except PoolError as exc:
        return _error(exc, 1)
    except (ScenarioError, ValueError) as exc:       # refused before any run (OutputError too)
        return _error(exc, 2)
    except OSError as exc:
        return _error(f"{args.out}: {exc.strerror}", 1)
    except KeyboardInterrupt:
        rows = os.path.join(args.out, "reproduce.jsonl")
        if os.path.exists(rows):
            with open(rows, encoding="utf-8") as f:
                kept = sum(1 for line in f if line.strip())
            print(f"telerehab: reproduce: {kept} finished rows kept in {rows}, marked "
                  "partial; the same command with --resume runs the rest", file=sys.stderr,
                  flush=True)
        raise
    meta = doc["meta"]
    print(f"{meta['runs']} runs in {meta['wall_s'] / 60:.1f} min; checks hold in "
          f"{meta['rows_passed']} of {meta['runs']} rows; {args.out}/reproduce.md, "
          f"{args.out}/reproduce.json")
    return 0


def _cmd_site(args) -> int:
    from .launcher import RunError, RunInputError, format_table, run_scenario
    from .site import SiteError, SiteOptions
    site = SiteOptions(role=args.role, channel=args.channel, peers=args.peer or [],
                       discovery=args.discovery, transport=args.transport,
                       peer_timeout=args.peer_timeout, loss_timeout=args.loss_timeout)
    try:
        site.check()
    except SiteError as exc:
        return _error(exc, 2)
    opts = _run_options(args, site=site, compose=args.compose)
    try:
        result = run_scenario(opts)
    except RunInputError as exc:
        return _error(exc, 2)
    except RunError as exc:
        return _error(exc, 1)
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


def _add_view_option(p, what: str) -> None:
    """``--view [PORT]`` of ``run`` and ``replay`` (telerehab_launch.live_view)."""
    p.add_argument("--view", nargs="?", const=8765, type=_int_in(0, 65535), metavar="PORT",
                   help=f"serve the Foxglove live view of {what}'s ROS_DOMAIN_ID on "
                        "ws://127.0.0.1:PORT (default 8765; 0: any free port) while it runs; "
                        "a taken port refuses the command before it starts")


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
    from .launcher import LAYOUTS
    p = sub.add_parser("run", help="run a scenario as a ROS 2 graph and print its metrics")
    p.add_argument("scenario", help="scenario name (see 'telerehab scenarios') or a YAML path")
    p.add_argument("--controller", choices=("arii", "rbfnn"), help="adaptive impedance method")
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"),
                   help="bilateral scenarios: torque synthesis (5.52 alpha = 1, 5.53 alpha, 5.54 HTR)")
    p.add_argument("--case", type=_int_in(1, 5), metavar="1-5",
                   help="bilateral scenarios: case study of Tables 7.1/7.3")
    p.add_argument("--mode", choices=("lockstep", "realtime"),
                   help="lockstep: simulated /clock, deterministic; realtime: wall clock")
    p.add_argument("--seed", type=int, help="seed of the sensor noise")
    p.add_argument("--duration", type=_seconds, help="simulated seconds (default: the scenario's)")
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
    p.add_argument("--domain-id", type=_int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID of the run (default: from the pid)")
    p.add_argument("--rt-priority", type=_int_in(0, 99), metavar="0-99",
                   help="realtime mode: SCHED_FIFO priority of the nodes (their "
                        "thread_priority parameter, default 50; 0: normal scheduler)")
    p.add_argument("--quiet", action="store_true", help="do not echo node output")
    p.add_argument("--no-progress", action="store_true", help="no progress bar/lines")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run (default: a rosbag2 MCAP bag in DIR/bag)")
    p.add_argument("--no-plot", action="store_true",
                   help="do not draw the run's figures (default: PNGs in DIR/plots)")
    _add_view_option(p, "the run")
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
    p.add_argument("--peer-timeout", type=_seconds, default=60.0,
                   help="wait this long for the other site at start-up [s] (default 60)")
    p.add_argument("--loss-timeout", type=_seconds, default=1.0,
                   help="the other site is lost after this long without a heartbeat [s]")
    p.add_argument("--controller", choices=("arii", "rbfnn"))
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"))
    p.add_argument("--case", type=_int_in(1, 5), metavar="1-5")
    p.add_argument("--mode", choices=("lockstep", "realtime"))
    p.add_argument("--seed", type=int)
    p.add_argument("--duration", type=_seconds)
    p.add_argument("--out", help="output folder, new or empty (default runs/<scenario>-"
                   "<controller>-<mode>-<role>-<time>)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that "
                   "holds an earlier run's output, whole")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE")
    p.add_argument("--domain-id", type=_int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID, the same on both sites (default 0)")
    p.add_argument("--rt-priority", type=_int_in(0, 99), metavar="0-99")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-record", action="store_true", help="master: do not record")
    p.add_argument("--compose", nargs="?", const="site", default="site", choices=("none", "site"),
                   help="site (default, the bare flag): this site's nodes in one process on "
                        "one executor; none: one process per node")
    p.set_defaults(func=_cmd_site)


def _add_score_parser(sub) -> None:
    """``telerehab score``: a run's metrics from its bag."""
    p = sub.add_parser("score", help="recompute a run's metrics from its recorded bag")
    p.add_argument("bag", help="rosbag2 folder (MCAP or sqlite3) or .mcap file")
    p.add_argument("--params", help="parameter file of the run (default: params.yaml next to the bag)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_score)


def _add_repair_parser(sub) -> None:
    """``telerehab repair``: close a bag whose recording was killed."""
    p = sub.add_parser("repair", help="close a bag whose recording was killed (rebuilds "
                       "metadata.yaml from the readable MCAP content)")
    p.add_argument("bag", help="rosbag2 MCAP folder or .mcap file")
    p.add_argument("--out", help="write the repaired bag here (default: replace BAG)")
    p.set_defaults(func=_cmd_repair)


def _add_plot_parser(sub) -> None:
    """``telerehab plot``: the figures of a recorded run."""
    p = sub.add_parser("plot", help="thesis-style figures (PNG) of a recorded run")
    p.add_argument("bag", help="rosbag2 folder or .mcap file of a run")
    p.add_argument("--out", help="folder for the PNGs (default: plots/ next to the bag)")
    p.set_defaults(func=_cmd_plot)


def _add_replay_parser(sub) -> None:
    """``telerehab replay``: republish a bag on DDS."""
    p = sub.add_parser("replay", help="republish a bag's topics on DDS with their recorded "
                       "QoS, and /clock, so sim-time nodes follow it")
    p.add_argument("bag", help="rosbag2 folder or .mcap file")
    p.add_argument("--rate", type=float, default=1.0,
                   help="times the recorded speed; 0: as fast as possible (default 1)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    p.add_argument("--domain-id", type=_int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID to publish on (default: the environment's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_view_option(p, "the replay")
    p.set_defaults(func=_cmd_replay)


def _add_view_parser(sub) -> None:
    """``telerehab view``: the graph's topics live in the Foxglove app."""
    p = sub.add_parser("view", help="serve the topics of the graph on this ROS_DOMAIN_ID to "
                       "the Foxglove app (Foxglove WebSocket) until Ctrl-C; docs/live_view.md")
    p.add_argument("--port", type=_int_in(0, 65535), default=8765, metavar="0-65535",
                   help="TCP port of the WebSocket server (default 8765; 0: any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; 0.0.0.0: every interface)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--domain-id", type=_int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID of the graph (default: the environment's)")
    p.set_defaults(func=_cmd_view)


def _add_pool_options(p) -> None:
    """--pool and --scheduler of ``sweep`` and ``reproduce`` (telerehab_launch.pools)."""
    from .pools import POOLS
    p.add_argument("--pool", choices=POOLS, default="local",
                   help="where the runs execute: local (default) a process pool of --jobs "
                        "processes; dask: the workers of --scheduler, or without it a Dask "
                        "LocalCluster of --jobs worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (e.g. tcp://host:8786; implies "
                        "--pool dask); its workers need this telerehab install")


def _add_reproduce_parser(sub) -> None:
    """``telerehab reproduce``: the thesis' simulation runs."""
    p = sub.add_parser("reproduce", help="every simulation run of the thesis, scored against "
                       "its tables (reproduce.md, reproduce.json)")
    p.add_argument("--quick", action="store_true",
                   help="a short subset on compressed timelines (CI)")
    p.add_argument("--graph", action="store_true", help="run each row as a node graph on its "
                   "own ROS_DOMAIN_ID (same numbers as in-process, ~10x slower)")
    p.add_argument("--out", default="reproduce", help="output folder, new or empty (default "
                   "reproduce/); each row in DIR/reproduce.jsonl as it finishes, marked partial, "
                   "until DIR/reproduce.json and DIR/reproduce.md are written")
    p.add_argument("--force", action="store_true", help="replace an --out folder that "
                   "holds an earlier reproduce's output, whole")
    p.add_argument("--resume", action="store_true", help="finish the interrupted reproduce "
                   "in --out: run only the rows missing in its reproduce.jsonl")
    p.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="parallel runs (>= 1)")
    _add_pool_options(p)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_reproduce)


def _add_sweep_parser(sub) -> None:
    """``telerehab sweep``: the range exploration of section 7.3."""
    from .sweep import METRICS, SWEEPS
    p = sub.add_parser("sweep", help="range exploration (section 7.3): one run per value of a "
                       "parameter (or per point of two: --by), a table of stability, "
                       "tracking and telepresence, and a stability map (--map)",
                       epilog="PARAM: " + "; ".join(f"{k}: {v}" for k, v in SWEEPS.items())
                       + "; or any NODE.PARAM")
    p.add_argument("scenario", help="scenario name (single system or bilateral) or a YAML path")
    p.add_argument("param", help=" | ".join(SWEEPS) + " | NODE.PARAM")
    p.add_argument("values", type=float, nargs="+", help="values to run")
    p.add_argument("--by", nargs="+", action=_AxisAction, metavar="PARAM VALUE",
                   help="a second parameter and its values: one run per pair, printed as a "
                        "Markdown table (rows: the first parameter)")
    p.add_argument("--map", metavar="FILE.png", help="with --by: draw the stability map")
    p.add_argument("--metric", choices=tuple(METRICS), default="xi_max",
                   help="with --by: what a stable cell shows (default xi_max)")
    p.add_argument("--graph", action="store_true", help="run each point as a node graph on "
                   "its own ROS_DOMAIN_ID (same rows as in-process, slower); with --out its "
                   "runs are kept in DIR/runs")
    p.add_argument("--out", metavar="DIR", help="new or empty folder: every run's metrics, "
                   "grid values and verdict in DIR/sweep.jsonl (each row as it finishes, "
                   "marked partial until the sweep is done), with DIR/sweep.csv and the "
                   "table in DIR/sweep.txt ('telerehab map DIR/sweep.jsonl' redraws the map)")
    p.add_argument("--force", action="store_true", help="replace an --out folder that "
                   "holds an earlier sweep's output, whole")
    p.add_argument("--resume", action="store_true", help="finish the interrupted sweep in "
                   "--out (its rows marked partial): run only the points it has no row of; "
                   "the same scenario, parameters, values and options")
    p.add_argument("--strategy", choices=("direct", "scaled", "htr"))
    p.add_argument("--controller", choices=("arii", "rbfnn"))
    p.add_argument("--duration", type=_seconds, help="simulated seconds per run")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE")
    p.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help="parallel runs (>= 1)")
    p.add_argument("--xi-bound", type=float, default=10.0,
                   help="unstable when xi~_max reaches this [deg] (default 10)")
    p.add_argument("--lockup", type=float, default=1.0,
                   help="unstable when a command stays saturated this long [s] (default 1)")
    _add_pool_options(p)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_sweep)


def _add_map_parser(sub) -> None:
    """``telerehab map``: a stability map from a sweep's file."""
    from .sweep import METRICS
    p = sub.add_parser("map", help="draw the stability map of a two-parameter sweep from its "
                       "sweep.jsonl (telerehab sweep --out DIR), without running anything")
    p.add_argument("file", help="a sweep's sweep.jsonl, or the folder holding it")
    p.add_argument("--out", metavar="FILE.png", help="the PNG, a file name ending in .png "
                   "(default: FILE with .png)")
    p.add_argument("--metric", choices=tuple(METRICS), default="xi_max",
                   help="what a stable cell shows (default xi_max)")
    p.add_argument("--cmap", default="viridis",
                   help="colour scale: a matplotlib colormap name (default viridis)")
    p.add_argument("--vmin", type=float, help="bottom of the colour scale (default: the "
                   "stable runs' smallest value)")
    p.add_argument("--vmax", type=float, help="top of the colour scale (default: the "
                   "stable runs' largest value)")
    p.add_argument("--title", help="title (default: the parameters and the stable count)")
    p.set_defaults(func=_cmd_map)


def build_parser() -> argparse.ArgumentParser:
    """The parser of the ``telerehab`` command: one subparser per subcommand."""
    parser = _Parser(prog="telerehab", description=(
        "Bilateral telerehabilitation node graph (ROS 2 Jazzy): run scenarios, list them."))
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_scenarios_parser, _add_run_parser, _add_site_parser, _add_score_parser,
                _add_repair_parser, _add_plot_parser, _add_replay_parser, _add_reproduce_parser,
                _add_sweep_parser, _add_map_parser, _add_view_parser, _add_laws_parser):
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
    except KeyboardInterrupt:
        signum = signals.first or signal.SIGINT
        for s in previous:                  # the line and the exit are not interrupted
            signal.signal(s, signal.SIG_IGN)
        return _error(f"interrupted ({signal.Signals(signum).name})", 128 + signum)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


if __name__ == "__main__":
    sys.exit(main())
