"""What the subcommands of the ``telerehab`` command share: the one-line error, the argparse
types of their options, and the live view of ``--view``."""
from __future__ import annotations

import argparse
import math
import sys

__all__ = ["error", "int_in", "positive_int", "seconds", "with_view", "add_view_option"]


def error(text, code: int) -> int:
    """Print the one-line error of a subcommand and return its exit code."""
    print(f"telerehab: error: {text}", file=sys.stderr)
    return code


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: '{text}'") from None


def int_in(low: int, high: int):
    """argparse type: an integer in [low, high]; out of range is one short line (argparse's
    ``choices=range(...)`` lists every allowed value)."""
    def parse(text: str) -> int:
        value = _integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value} is out of range {low}-{high}")
        return value
    return parse


def positive_int(text: str) -> int:
    """argparse type of a count that must be at least 1 (--jobs)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def seconds(text: str) -> float:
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


def with_view(args, domain_id: int, command):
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
        return error(exc, 2)


def add_view_option(p, what: str) -> None:
    """``--view [PORT]`` of ``run`` and ``replay`` (telerehab_launch.live_view)."""
    p.add_argument("--view", nargs="?", const=8765, type=int_in(0, 65535), metavar="PORT",
                   help=f"serve the Foxglove live view of {what}'s ROS_DOMAIN_ID on "
                        "ws://127.0.0.1:PORT (default 8765; 0: any free port) while it runs; "
                        "a taken port refuses the command before it starts")
