"""The process layout of a run (``--compose``) and the nodes the launcher adds to a
scenario: which child process runs which nodes.

``none``, each node a separate OS process; ``site``, one process per site
(telerehab_launch.container: the site's nodes on one executor, still one ROS node each);
``one``, every node in one such container; ``all``, every node in the launcher's process on
its executor; ``auto`` (default_layout) picks one of them for the time mode.
"""
from __future__ import annotations

from ..site import SITE_NODES

__all__ = ["LAYOUTS", "LAUNCHER_NODE", "RECORDER", "RELAY", "MASTER_RELAY", "RELAYS",
           "default_layout", "process_groups"]

LAUNCHER_NODE = "telerehab_launcher"
RECORDER = "recorder"
RELAY = "record_relay"     # the slave site's relay of its recorded topics (issue #20)
MASTER_RELAY = "master_record_relay"   # the master site's, to the recorder's own process
RELAYS = {"master": MASTER_RELAY, "slave": RELAY}
LAYOUTS = ("auto", "none", "site", "one", "all")


def default_layout(compose: str, mode: str) -> str:
    """The layout ``auto`` stands for (docs/design.md "Executors, layouts and the realtime
    loop"): lockstep is one chain of samples, fastest in one process (``one``); realtime
    runs one process per site (``site``): the plant and its controller in one process
    answer within the sample (command lag 0, which the exoskeleton's gains need), where one
    process per node costs a sample of lag and twice the CPU (docs/results.md)."""
    if compose != "auto":
        return compose
    return "one" if mode == "lockstep" else "site"


def process_groups(started: list[str], compose: str, channel_site: str = "master"):
    """(process name, its nodes) of every child process of a layout (``all``: none)."""
    if compose == "all":
        return []
    if compose == "none":
        return [(n, [n]) for n in started]
    if compose == "one":
        return [("graph", list(started))]
    groups = []
    # with the master site's relay, the recorder is a process of its own (its writes off
    # the master site's core: docs/design.md "The record relay")
    alone = {RECORDER} if MASTER_RELAY in started else set()
    for role in ("master", "slave"):
        mine = (set(SITE_NODES[role]) | ({"channel"} if channel_site == role else set())) - alone
        names = [n for n in started if n in mine]
        if names:
            groups.append((f"{role}_site", names))
    placed = {n for _, g in groups for n in g}
    return groups + [(n, [n]) for n in started if n not in placed]
