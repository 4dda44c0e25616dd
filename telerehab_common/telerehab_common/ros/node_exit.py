"""How a node ends from inside a callback: :class:`NodeExit`, below both the node's main
(node_main, which catches it) and the graph guard (graph_guard, which raises it)."""
from __future__ import annotations

__all__ = ["NodeExit"]


class NodeExit(Exception):
    """Raised inside a callback to end the node with ``code`` and a one-line ``reason``."""

    def __init__(self, code: int, reason: str = ""):
        super().__init__(reason)
        self.code = code
        self.reason = reason
