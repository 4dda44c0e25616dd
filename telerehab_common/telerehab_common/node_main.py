"""The main() of every telerehab node: init, spin, clean shutdown, exit code."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException

from .executor import DEFAULT_EXECUTOR, make_executor

from .process import set_fifo_priority, set_normal_scheduler
from .spec import ParamError

__all__ = ["run_node", "NodeExit", "apply_thread_priority", "executor_of"]


class NodeExit(Exception):
    """Raised inside a callback to end the node with ``code`` and a one-line ``reason``."""

    def __init__(self, code: int, reason: str = ""):
        super().__init__(reason)
        self.code = code
        self.reason = reason


def spin_until_exit(executor, logger) -> int:
    """Spin until a callback raises NodeExit (its reason goes to ``logger``); returns its
    code (0 on Ctrl-C)."""
    try:
        while rclpy.ok(context=executor.context):
            executor.spin_once(timeout_sec=0.2)
    except NodeExit as done:
        if done.reason:
            (logger.error if done.code else logger.info)(done.reason)
        return done.code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    return 0


def apply_thread_priority(node) -> None:
    """SCHED_FIFO for a realtime node whose ``thread_priority`` asks for it."""
    if not (node.has_parameter("mode") and node.has_parameter("thread_priority")):
        return
    prio = node.get_parameter("thread_priority").value
    if node.get_parameter("mode").value != "realtime" or not prio:
        return
    reason = set_fifo_priority(prio)
    if reason:
        node.get_logger().warning(reason)
    else:
        node.get_logger().info(f"SCHED_FIFO priority {prio}")


def executor_of(node) -> str:
    """The ``executor`` parameter of a node (the default if it has none)."""
    return (node.get_parameter("executor").value if node.has_parameter("executor")
            else DEFAULT_EXECUTOR)


def run_node(make: Callable[[], object], args=None) -> int:
    """Create the node from ``make``, spin it and return the process exit code.

    A bad parameter is one line on stderr and exit code 2, never a traceback.
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        try:
            node = make()
        except ParamError as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            return 2
        apply_thread_priority(node)
        from .graph_guard import install_graph_guard   # (imports NodeExit from here)
        install_graph_guard(node)
        executor = make_executor(executor_of(node))
        executor.add_node(node)
        code = spin_until_exit(executor, node.get_logger())
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        set_normal_scheduler()        # shutting down is no loop: never under RLIMIT_RTTIME
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
