"""One process, several telerehab nodes on one executor (``telerehab run --compose site``).

    python -m telerehab_launch.container --params-file FILE --mode MODE --node NAME [--node NAME ...]

Every node is still its own ROS node on DDS, with its own name, parameters and endpoints
(the graph tools and ``telerehab site`` see the same graph as with one process per node);
only the process, and so the executor and the wait, is shared. This is ROS 2's component
container idea for rclpy nodes: the launcher starts one container per site, so the loop of
a site pays one wait per wake-up and the middleware's intra-host hops stay, while the two
sites run on two cores (docs/design.md "Executors and layouts").

SIGINT/SIGTERM set a flag: the container stops between two callbacks, lets a recorder
among its nodes take what is still in flight, then destroys the nodes, plants first.
A node that ends (NodeExit) ends the container with its code and its line.
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["main", "container_argv"]


def container_argv(names, params_file: str, mode: str, intra_process: bool = True) -> list[str]:
    """The command line of a container running ``names`` (``intra_process``: the nodes'
    parameter of that name)."""
    argv = [sys.executable, "-m", "telerehab_launch.container", "--params-file",
            str(params_file), "--mode", mode, "--intra-process", "on" if intra_process else "off"]
    for n in names:
        argv += ["--node", n]
    return argv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="telerehab_launch.container",
                                 description="several telerehab nodes in one process")
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), required=True)
    ap.add_argument("--node", action="append", required=True, metavar="NAME")
    ap.add_argument("--intra-process", choices=("on", "off"), default="on",
                    help="the nodes hand each other their messages directly, DDS only for "
                         "readers elsewhere (telerehab_common.ros.intra)")
    args = ap.parse_args(argv)

    from functools import partial

    from telerehab_common.ros.node_main import run_nodes

    from .registry import NODES, node_class, ros_args

    unknown = [n for n in args.node if n not in NODES]
    if unknown:
        print(f"error: unknown node(s) {', '.join(unknown)}", file=sys.stderr, flush=True)
        return 2
    return run_nodes([(name, partial(node_class(name), name,
                                     cli_args=ros_args(name, args.params_file, args.mode)))
                      for name in args.node], intra_process=args.intra_process == "on")


if __name__ == "__main__":
    raise SystemExit(main())
