"""The main() of every telerehab node: init, spin, clean shutdown, exit code."""
from __future__ import annotations

import signal
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException

from .executor import DEFAULT_EXECUTOR, make_executor
from .graph_guard import HAND_OVER_SIGNAL, hand_over_start, install_graph_guard, is_graph_fault
from .node_exit import NodeExit

from ..process import (CPU_LATENCY_DEVICE, freeze_garbage_collector, hold_cpu_latency,
                       set_fifo_priority, set_normal_scheduler)
from ..spec import ParamError

__all__ = ["run_node", "run_nodes", "NodeExit", "apply_thread_priority", "apply_cpu_latency",
           "apply_gc_freeze",
           "executor_of", "executor_for"]


def _leaving(nodes, graph_fault: bool) -> None:
    """Before a process leaves on a graph fault (a node's, or the launcher's
    HAND_OVER_SIGNAL): the run's start goes to the other graph first
    (graph_guard.hand_over_start), so that it stops too."""
    if graph_fault:
        set_normal_scheduler()      # a wait, never under RLIMIT_RTTIME
        hand_over_start(nodes)


def spin_until_exit(executor, logger, nodes=()) -> int:
    """Spin until a callback raises NodeExit (its reason goes to ``logger``); returns its
    code (0 on Ctrl-C). ``nodes``: the process's nodes, for what it does before it leaves;
    the launcher's HAND_OVER_SIGNAL (a graph fault it found) ends the spin with code 1."""
    told: list[int] = []
    previous = signal.signal(HAND_OVER_SIGNAL, lambda signum, _frame: told.append(signum))
    try:
        loop = getattr(executor, "sample_loop", None)
        while rclpy.ok(context=executor.context) and not told:
            if loop is not None and loop.active:     # realtime: the loop owns the clock
                loop.run_once()
            else:
                executor.spin_once(timeout_sec=0.2)
        if told:
            _leaving(nodes, True)
            return 1
    except NodeExit as done:
        if done.reason:
            (logger.error if done.code else logger.info)(done.reason)
        _leaving(nodes, is_graph_fault(done))
        return done.code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception as exc:
        # SIGINT/SIGTERM shut the context down while a callback ran: what it did next (a
        # publish: "publisher's context is invalid") fails; that is the end of the run
        # (rcl can refuse the publish before rclpy.ok() turns false)
        if not rclpy.ok(context=executor.context) or "context is invalid" in str(exc):
            return 0
        raise
    finally:
        signal.signal(HAND_OVER_SIGNAL, previous)
    return 0


def _realtime_setting(node, name: str):
    """The value of ``node``'s parameter ``name`` when the node runs in realtime, else None
    (lockstep, or a node without it)."""
    if not (node.has_parameter("mode") and node.has_parameter(name)):
        return None
    if node.get_parameter("mode").value != "realtime":
        return None
    return node.get_parameter(name).value


def apply_thread_priority(node) -> None:
    """SCHED_FIFO for a realtime node whose ``thread_priority`` asks for it."""
    prio = _realtime_setting(node, "thread_priority")
    if not prio:
        return
    reason = set_fifo_priority(prio)
    if reason:
        node.get_logger().warning(reason)
    else:
        node.get_logger().info(f"SCHED_FIFO priority {prio}")


def apply_cpu_latency(node) -> None:
    """The PM QoS CPU latency request of a realtime node's process (``cpu_latency_us``,
    process.hold_cpu_latency), held until the process exits; -1 or lockstep: none."""
    us = _realtime_setting(node, "cpu_latency_us")
    if us is None or us < 0:
        return
    reason = hold_cpu_latency(us)
    if reason:
        node.get_logger().warning(reason)
    else:
        node.get_logger().info(f"CPU wake-up latency held at {us} us ({CPU_LATENCY_DEVICE})")


def apply_gc_freeze(node) -> None:
    """Freeze the collector (process.freeze_garbage_collector) unless the node's
    ``gc_freeze`` is off; called when every node of the process exists, before it spins."""
    if node.has_parameter("gc_freeze") and not node.get_parameter("gc_freeze").value:
        return
    node.get_logger().debug(f"gc: {freeze_garbage_collector()} objects frozen")


def executor_of(node) -> str:
    """The ``executor`` parameter of a node (the default if it has none)."""
    return (node.get_parameter("executor").value if node.has_parameter("executor")
            else DEFAULT_EXECUTOR)


def executor_for(node, intra_process: bool = False, context=None):
    """The executor of ``node``'s process (its ``executor`` parameter), with the local path
    if ``intra_process`` (the process was set up for it: intra.setup_process)."""
    return make_executor(executor_of(node), context=context, intra_process=intra_process)


def run_node(make: Callable[[], object], args=None) -> int:
    """Create the node from ``make``, spin it and return the process exit code.

    A bad parameter is one line on stderr and exit code 2, never a traceback.
    """
    rclpy.init(args=args)
    node = executor = None
    code = 0
    try:
        try:
            node = make()
        except ParamError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            return 2
        apply_thread_priority(node)
        apply_cpu_latency(node)
        install_graph_guard(node)
        executor = executor_for(node)
        executor.add_node(node)
        apply_gc_freeze(node)
        code = spin_until_exit(executor, node.get_logger(), [node])
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        set_normal_scheduler()        # shutting down is no loop: never under RLIMIT_RTTIME
        if node is not None:
            node.destroy_node()
        if executor is not None:
            # while the context is up: an executor left to its __del__ after the context
            # was shut down raised from rclpy's Executor.__del__ into the node's log
            # (InvalidHandle on its SIGINT guard condition; once in a CI run)
            executor.shutdown()
        rclpy.try_shutdown()
    return code


def run_nodes(makers: Sequence[tuple[str, Callable[[], object]]], args=None,
              intra_process: bool = False, signals: list | None = None) -> int:
    """Several nodes in this process on one executor (a site container; the recorder alone);
    returns the process exit code. ``intra_process``: the nodes hand each other their
    messages directly (telerehab_common.ros.intra; the waitset executor only).

    Unlike :func:`run_node`, SIGINT/SIGTERM only set a flag: the nodes stop between two
    callbacks (never half-way through a bag write), the plants are destroyed first, the
    other nodes stay alive but stop running while a node with ``settle(executor)`` (the
    recorder) takes what is still in flight, then everything is destroyed. A node that ends
    (NodeExit) ends the process with its code and its line; a bad parameter is one line
    and exit code 2.
    """
    from rclpy.logging import get_logger
    from rclpy.signals import SignalHandlerOptions

    from .intra import setup_process

    stop: list[int] = signals if signals is not None else []   # the signals that came
    intra, why_not = setup_process(intra_process)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda signum, _frame: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM, HAND_OVER_SIGNAL)}
    nodes: dict = {}
    code = 0
    executor = None
    try:
        for name, make in makers:
            try:
                nodes[name] = make()
            except ParamError as exc:
                where = f"node {name}: " if len(makers) > 1 else ""
                print(f"error: {where}{exc}", file=sys.stderr, flush=True)
                return 2
            except NodeExit as done:
                print(f"error: {done.reason}", file=sys.stderr, flush=True)
                return done.code
        first = next(iter(nodes.values()))
        log = first.get_logger() if len(nodes) == 1 else get_logger("container")
        apply_thread_priority(first)          # the process's one thread runs every node
        apply_cpu_latency(first)
        for node in nodes.values():
            install_graph_guard(node)
        if why_not:
            log.warning(why_not)
        executor = executor_for(first, intra)
        for node in nodes.values():
            executor.add_node(node)
        apply_gc_freeze(first)
        graph_fault = False
        loop = getattr(executor, "sample_loop", None)
        try:
            while not stop and rclpy.ok():
                if loop is not None and loop.active:     # realtime: the loop owns the clock
                    loop.run_once()
                else:
                    executor.spin_once(timeout_sec=0.1)
        except NodeExit as done:
            if done.reason:
                (log.error if done.code else log.info)(done.reason)
            code = done.code
            graph_fault = is_graph_fault(done)
        if HAND_OVER_SIGNAL in stop:       # the launcher found a graph fault
            code, graph_fault = code or 1, True
        _leaving(nodes.values(), graph_fault)
        set_normal_scheduler()     # shutting down is no loop: never under RLIMIT_RTTIME
        for name in [n for n in nodes if n.endswith("_plant")]:
            executor.remove_node(nodes[name])
            nodes.pop(name).destroy_node()
        settling = [n for n in nodes.values() if hasattr(n, "settle")]
        for node in nodes.values():
            if node not in settling:
                executor.remove_node(node)
        for node in settling:
            if stop and getattr(node, "failed", None) is None and rclpy.ok():
                try:
                    node.settle(executor)
                except NodeExit as done:
                    log.error(done.reason)
                    code = code or done.code
    finally:
        set_normal_scheduler()
        for name in sorted(nodes, key=lambda n: hasattr(nodes[n], "settle")):
            nodes[name].destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code
