"""How a run fails, and the launcher's one-line messages."""
from __future__ import annotations

import sys

__all__ = ["RunError", "RunInputError", "say"]


class RunError(RuntimeError):
    """A run that could not start or did not finish (message is one line)."""


class RunInputError(RunError):
    """A run refused before any process started: its scenario, parameters or output folder
    (message is one line; exit code 2, as argparse's)."""


def say(text: str) -> None:
    print(f"telerehab: {text}", file=sys.stderr, flush=True)
