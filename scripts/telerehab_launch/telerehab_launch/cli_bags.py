"""The ``telerehab`` subcommands on a recorded bag and the live graph: ``score``, ``repair``,
``plot``, ``replay`` and ``view``."""
from __future__ import annotations

import functools
import os
import signal
import sys

from .cli_common import add_view_option, error, int_in, with_view

__all__ = ["bag_errors", "add_score_parser", "add_repair_parser", "add_plot_parser",
           "add_replay_parser", "add_view_parser"]


def _cmd_score(args) -> int:
    import json
    import math

    from telerehab_common.spec import ParamError
    from telerehab_eval.bag import BagError
    from telerehab_eval.offline import load_params, score_bag
    from telerehab_eval.regions import format_regions

    from .launcher.report import format_table
    try:
        params = load_params(args.params) if args.params else None
        result = score_bag(args.bag, params)
    except (BagError, ParamError) as exc:
        return error(exc, 2)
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


def bag_errors(command):
    """A bag subcommand whose BagError is its one-line error and exit code 2."""
    @functools.wraps(command)
    def run(args) -> int:
        from telerehab_eval.bag import BagError
        try:
            return command(args)
        except BagError as exc:
            return error(exc, 2)
    return run


@bag_errors
def _cmd_repair(args) -> int:
    from telerehab_eval.bag import repair
    res = repair(args.bag, args.out)
    cut = f"; the recording was cut ({res.reason})" if res.truncated else ""
    files = f" in {len(res.files)} files" if len(res.files) > 1 else ""
    print(f"{res.path}: {res.message_count} messages on {len(res.counts)} topics{files}{cut}")
    return 0


@bag_errors
def _cmd_plot(args) -> int:
    from telerehab_eval.plots import plot_bag
    for path in plot_bag(args.bag, args.out):
        print(path)
    return 0


def _cmd_replay(args) -> int:
    domain = args.domain_id if args.domain_id is not None else int(
        os.environ.get("ROS_DOMAIN_ID") or 0)
    return with_view(args, domain, lambda: _replay(args))


@bag_errors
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
        return error(exc.reason, exc.code)
    if code == 0 and signal.SIGTERM in stopped:    # Ctrl-C is its way to stop: 0
        return error("interrupted (SIGTERM)", 128 + signal.SIGTERM)
    return code


def add_score_parser(sub) -> None:
    """``telerehab score``: a run's metrics from its bag."""
    p = sub.add_parser("score", help="recompute a run's metrics from its recorded bag")
    p.add_argument("bag", help="rosbag2 folder (MCAP or sqlite3) or .mcap file")
    p.add_argument("--params", help="parameter file of the run (default: params.yaml next to the bag)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_score)


def add_repair_parser(sub) -> None:
    """``telerehab repair``: close a bag whose recording was killed."""
    p = sub.add_parser("repair", help="close a bag whose recording was killed (rebuilds "
                       "metadata.yaml from the readable MCAP content)")
    p.add_argument("bag", help="rosbag2 MCAP folder or .mcap file")
    p.add_argument("--out", help="write the repaired bag here (default: replace BAG)")
    p.set_defaults(func=_cmd_repair)


def add_plot_parser(sub) -> None:
    """``telerehab plot``: the figures of a recorded run."""
    p = sub.add_parser("plot", help="thesis-style figures (PNG) of a recorded run")
    p.add_argument("bag", help="rosbag2 folder or .mcap file of a run")
    p.add_argument("--out", help="folder for the PNGs (default: plots/ next to the bag)")
    p.set_defaults(func=_cmd_plot)


def add_replay_parser(sub) -> None:
    """``telerehab replay``: republish a bag on DDS."""
    p = sub.add_parser("replay", help="republish a bag's topics on DDS with their recorded "
                       "QoS, and /clock, so sim-time nodes follow it")
    p.add_argument("bag", help="rosbag2 folder or .mcap file")
    p.add_argument("--rate", type=float, default=1.0,
                   help="times the recorded speed; 0: as fast as possible (default 1)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    p.add_argument("--domain-id", type=int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID to publish on (default: the environment's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_view_option(p, "the replay")
    p.set_defaults(func=_cmd_replay)


def add_view_parser(sub) -> None:
    """``telerehab view``: the graph's topics live in the Foxglove app."""
    p = sub.add_parser("view", help="serve the topics of the graph on this ROS_DOMAIN_ID to "
                       "the Foxglove app (Foxglove WebSocket) until Ctrl-C; docs/live_view.md")
    p.add_argument("--port", type=int_in(0, 65535), default=8765, metavar="0-65535",
                   help="TCP port of the WebSocket server (default 8765; 0: any free port)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1; 0.0.0.0: every interface)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--domain-id", type=int_in(0, 232), metavar="0-232",
                   help="ROS_DOMAIN_ID of the graph (default: the environment's)")
    p.set_defaults(func=_cmd_view)
