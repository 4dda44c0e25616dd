"""The start and finish handshakes of one site of ``telerehab site`` with its peer (the
site link itself: telerehab_launch.site.SiteLink).
"""
from __future__ import annotations

import time

from .errors import RunError, RunInputError, say

__all__ = ["handshake", "finish_barrier"]


def handshake(executor, link, site, scenario: str) -> None:
    """Spin until the peer site agrees and has heard us; refuse a mismatch (after telling
    the peer for a second) or a silent peer after ``peer_timeout``."""
    t0 = time.monotonic()
    while not link.ready:
        executor.spin_once(timeout_sec=0.05)
        if link.refusal is not None:
            end = time.monotonic() + 1.0
            while time.monotonic() < end:       # let the peer see our 'refused'
                executor.spin_once(timeout_sec=0.05)
            # (before any node started: a refusal, exit 2 on both sites, README)
            raise RunInputError(f"refused: {link.refusal}")
        if time.monotonic() - t0 > site.peer_timeout:
            raise RunError(f"no {site.peer_role} site answered within {site.peer_timeout:g} s: "
                           f"start 'telerehab site {site.peer_role} {scenario}' with the same "
                           "--domain-id and reachable --peer/--discovery settings")
    link.state = "running"


def finish_barrier(executor, link, site) -> None:
    """Keep this site's nodes up until the peer site has finished too (the master's channel
    still feeds the slave's last samples), at most ``finish_timeout``."""
    link.state = "done"
    link.send()
    end = time.monotonic() + site.finish_timeout
    while time.monotonic() < end and not link.peer_done() and not link.watch.lost:
        executor.spin_once(timeout_sec=0.05)
    if not link.peer_done():
        say(f"the {site.peer_role} site did not report its end "
            f"({'lost' if link.watch.lost else 'timeout'}); stopping")
