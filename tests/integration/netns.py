"""Two "hosts" on one machine for the two-site tests: Linux network namespaces joined by
a veth pair (root only). Names and the /24 are unique per use; ``close`` removes both
namespaces (which also removes the veth pair) and is safe to call twice."""
from __future__ import annotations

import itertools
import os
import shutil
import subprocess

__all__ = ["TwoHosts", "unavailable"]

_count = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


def unavailable() -> str | None:
    """Why namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    name = f"trprobe{os.getpid() % 100000}"
    res = _ip("netns", "add", name, check=False)
    if res.returncode != 0:
        return f"cannot create a network namespace: {res.stderr.strip() or res.returncode}"
    _ip("netns", "del", name, check=False)
    return None


class TwoHosts:
    """Namespaces ``a`` (address ``addr_a``) and ``b`` (``addr_b``) on one veth link."""

    def __init__(self):
        n = next(_count)
        tag = f"{os.getpid() % 100000}{n}"
        self.a, self.b = f"tra{tag}", f"trb{tag}"
        self.veth_a, self.veth_b = f"vtra{tag}"[:15], f"vtrb{tag}"[:15]
        net = (os.getpid() + 7 * n) % 250 + 1
        self.addr_a, self.addr_b = f"10.213.{net}.1", f"10.213.{net}.2"
        self.made: list[str] = []

    def __enter__(self) -> "TwoHosts":
        try:
            for ns in (self.a, self.b):
                _ip("netns", "add", ns)
                self.made.append(ns)
            _ip("link", "add", self.veth_a, "type", "veth", "peer", "name", self.veth_b)
            for ns, dev, addr in ((self.a, self.veth_a, self.addr_a),
                                  (self.b, self.veth_b, self.addr_b)):
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for ns in self.made:
            _ip("netns", "del", ns, check=False)
        self.made = []
        _ip("link", "del", self.veth_a, check=False)      # only if it never moved

    def prefix(self, ns: str) -> list[str]:
        """argv prefix that runs a command inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns]

    def set_link(self, up: bool) -> None:
        """Cut (or restore) the link: both ends down (up)."""
        for ns, dev in ((self.a, self.veth_a), (self.b, self.veth_b)):
            _ip("-n", ns, "link", "set", dev, "up" if up else "down")

    def rx_packets(self, ns: str) -> int:
        dev = self.veth_a if ns == self.a else self.veth_b
        text = _ip("-n", ns, "-s", "link", "show", dev).stdout.splitlines()
        for i, line in enumerate(text):
            if line.strip().startswith("RX:"):
                return int(text[i + 1].split()[1])
        return 0
