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
import signal
import sys

__all__ = ["main", "container_argv"]


def container_argv(names, params_file: str, mode: str) -> list[str]:
    """The command line of a container running ``names``."""
    argv = [sys.executable, "-m", "telerehab_launch.container", "--params-file",
            str(params_file), "--mode", mode]
    for n in names:
        argv += ["--node", n]
    return argv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="telerehab_launch.container",
                                 description="several telerehab nodes in one process")
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), required=True)
    ap.add_argument("--node", action="append", required=True, metavar="NAME")
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.logging import get_logger
    from rclpy.signals import SignalHandlerOptions

    from telerehab_common.executor import make_executor
    from telerehab_common.graph_guard import install_graph_guard
    from telerehab_common.node_main import NodeExit, apply_thread_priority, executor_of
    from telerehab_common.process import set_normal_scheduler
    from telerehab_common.spec import ParamError

    from .registry import NODES, node_class, ros_args

    unknown = [n for n in args.node if n not in NODES]
    if unknown:
        print(f"error: unknown node(s) {', '.join(unknown)}", file=sys.stderr, flush=True)
        return 2
    stop: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda signum, _frame: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    log = get_logger("container")
    nodes: dict = {}
    code = 0
    executor = None
    try:
        for name in args.node:
            try:
                nodes[name] = node_class(name)(
                    name, cli_args=ros_args(name, args.params_file, args.mode))
            except ParamError as exc:
                print(f"error: node {name}: {exc}", file=sys.stderr, flush=True)
                return 2
            except NodeExit as done:
                print(f"error: {done.reason}", file=sys.stderr, flush=True)
                return done.code
        first = next(iter(nodes.values()))
        apply_thread_priority(first)          # the process's one thread runs every node
        for node in nodes.values():
            install_graph_guard(node)
        executor = make_executor(executor_of(first))
        for node in nodes.values():
            executor.add_node(node)
        try:
            while not stop and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        except NodeExit as done:
            if done.reason:
                (log.error if done.code else log.info)(done.reason)
            code = done.code
        set_normal_scheduler()     # shutting down is no loop: never under RLIMIT_RTTIME
        # the plants end first (their last command stands no longer); the other nodes stay
        # alive but no longer run while a recorder takes what they sent
        for name in [n for n in nodes if n.endswith("_plant")]:
            executor.remove_node(nodes[name])
            nodes.pop(name).destroy_node()
        recorder = nodes.get("recorder")
        for name in [n for n in nodes if n != "recorder"]:
            executor.remove_node(nodes[name])
        if stop and recorder is not None and getattr(recorder, "failed", None) is None:
            try:
                recorder.settle(executor)
            except NodeExit as done:
                log.error(done.reason)
                code = code or done.code
    finally:
        set_normal_scheduler()
        for name in sorted(nodes, key=lambda n: (not n.endswith("_plant"), n == "recorder")):
            nodes[name].destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
