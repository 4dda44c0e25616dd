"""The ``telerehab`` subcommands of many runs: ``sweep`` (section 7.3's range exploration),
``map`` (its stability map from a sweep's file) and ``reproduce`` (the thesis' tables)."""
from __future__ import annotations

import argparse
import os
import sys

from .cli_common import error, positive_int, seconds

__all__ = ["add_reproduce_parser", "add_sweep_parser", "add_map_parser"]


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
        return error("--map draws a two-parameter sweep: add --by PARAM VALUE ...", 2)
    if args.resume and not args.out:
        return error("--resume finishes the interrupted sweep of an --out folder: add --out DIR", 2)
    if args.resume and args.force:
        return error("--resume keeps the earlier rows, --force removes them: give one", 2)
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
            return error(exc, 1)
        except (ScenarioError, SweepFileError, ValueError) as exc:
            return error(exc, 2)                # refused before any run (OutputError too)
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
            return error(f"{args.file}: a map needs a two-parameter sweep (this one sweeps "
                          f"{', '.join(axes)})", 2)
        out = check_png(args.out or os.path.splitext(
            os.path.join(args.file, "sweep") if os.path.isdir(args.file) else args.file)[0]
            + ".png")
        path = draw_map(axes[0], axes[1], rows, out, args.metric, title=args.title or "",
                        cmap=args.cmap, vmin=args.vmin, vmax=args.vmax)
    except (SweepFileError, OutputError, ValueError) as exc:
        return error(exc, 2)
    if any(r.record.get(PARTIAL) for r in rows):
        print(f"telerehab: map: warning: {args.file} is an interrupted sweep's ({len(rows)} "
              "rows, marked partial); cells without a row are empty", file=sys.stderr)
    print(f"map: {path}")
    return 0


def _cmd_reproduce(args) -> int:
    from .pools import PoolError
    from .reproduce import reproduce
    from .scenario import ScenarioError
    if args.resume and args.force:
        return error("--resume keeps the earlier rows, --force removes them: give one", 2)
    try:
        doc = reproduce(args.out, quick=args.quick, engine="graph" if args.graph else "inprocess",
                        jobs=args.jobs, progress=not args.no_progress, pool=args.pool,
                        scheduler=args.scheduler, force=args.force, resume=args.resume)
    except PoolError as exc:
        return error(exc, 1)
    except (ScenarioError, ValueError) as exc:       # refused before any run (OutputError too)
        return error(exc, 2)
    except OSError as exc:
        return error(f"{args.out}: {exc.strerror}", 1)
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


def _add_pool_options(p) -> None:
    """--pool and --scheduler of ``sweep`` and ``reproduce`` (telerehab_launch.pools), and
    their --no-progress."""
    from .pools import POOLS
    p.add_argument("--pool", choices=POOLS, default="local",
                   help="where the runs execute: local (default) a process pool of --jobs "
                        "processes; dask: the workers of --scheduler, or without it a Dask "
                        "LocalCluster of --jobs worker processes")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (e.g. tcp://host:8786; implies "
                        "--pool dask); its workers need this telerehab install")
    p.add_argument("--no-progress", action="store_true")


def add_reproduce_parser(sub) -> None:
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
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help="parallel runs (>= 1)")
    _add_pool_options(p)
    p.set_defaults(func=_cmd_reproduce)


def add_sweep_parser(sub) -> None:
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
    p.add_argument("--duration", type=seconds, help="simulated seconds per run")
    p.add_argument("--set", action="append", metavar="NODE.PARAM:=VALUE")
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help="parallel runs (>= 1)")
    p.add_argument("--xi-bound", type=float, default=10.0,
                   help="unstable when xi~_max reaches this [deg] (default 10)")
    p.add_argument("--lockup", type=float, default=1.0,
                   help="unstable when a command stays saturated this long [s] (default 1)")
    _add_pool_options(p)
    p.set_defaults(func=_cmd_sweep)


def add_map_parser(sub) -> None:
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
