"""Two sites on two hosts (issue #5): ``telerehab site master`` and ``telerehab site slave``
in two network namespaces joined by a veth pair, Fast DDS forced to UDPv4, discovery by
static peers. Lockstep: the split graph gives the metrics of the one-host graph to the
last bit. Realtime: cutting the link mid-run is survived, both sides fall back and
recover. Start-up refusals (mismatch, silent peer) run on this host."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness import ChildProcess
from netns import TwoHosts, unavailable
from telerehab_eval.bag import Bag
from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load, parse_set

TELEREHAB = str(Path(sys.prefix) / "bin" / "telerehab")
KEYS = ("xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "tp_max_nm", "tp_rmse_nm",
        "region_f_start_s", "samples")
LOCKSTEP = ["/**.duration:=3.0", "/**.bilateral_start:=[1.0]", "therapist.gain:=[3.0]"]
# realtime at 200 Hz: ten node processes at 1 kHz overload a loaded 2-core machine; the
# plants' real-time-factor stop is off: this test is about the link cut, and across the veth
# with the cut the loop keeps 0.7-0.9 of real time here (the host guard stays on)
REALTIME = ["/**.duration:=10.0", "/**.bilateral_start:=[1.0]", "/**.period:=0.005",
            "master_plant.min_rtf:=0.0", "slave_plant.min_rtf:=0.0"]

needs_netns = pytest.mark.skipif(bool(unavailable()), reason=str(unavailable()))


class Site(ChildProcess):
    """One ``telerehab site`` process (optionally inside a namespace), output collected."""

    def __init__(self, role: str, args: list[str], prefix: list[str] | None = None):
        self.role = role
        super().__init__((prefix or []) + [TELEREHAB, "site", role, *args])

    def has(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            if self.proc.poll() is not None:
                time.sleep(0.2)
                if predicate():
                    return
                raise AssertionError(f"{self.role} site exited ({self.proc.returncode}) before "
                                     f"{what}:\n{self.output[-3000:]}")
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout} s waiting for {what} "
                             f"({self.role}):\n{self.output[-3000:]}")

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self._t.join(timeout=2)

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait()


@pytest.fixture
def hosts():
    with TwoHosts() as h:
        yield h


@pytest.fixture
def sites():
    """Started sites are stopped even when the test fails."""
    started: list[Site] = []
    yield started
    for s in started:
        s.kill()


def _args(domain_id: int, out: Path, sets: list[str], *extra: str) -> list[str]:
    args = ["qube-tele", "--domain-id", str(domain_id), "--out", str(out), *extra]
    for s in sets:
        args += ["--set", s]
    return args


def _start_pair(hosts, sites, domain_id, tmp_path, sets, *extra):
    m = Site("master", _args(domain_id, tmp_path / "master", sets, "--peer", hosts.addr_b, *extra),
             hosts.prefix(hosts.a))
    sites.append(m)
    s = Site("slave", _args(domain_id, tmp_path / "slave", sets, "--peer", hosts.addr_a, *extra),
             hosts.prefix(hosts.b))
    sites.append(s)
    return m, s


def _series(bag_dir: Path, topic: str, field: str) -> tuple[np.ndarray, np.ndarray]:
    t, v = [], []
    with Bag(bag_dir) as bag:
        for _, _, msg in bag.messages([topic]):
            t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            v.append(list(getattr(msg, field)) or [np.nan])
    order = np.argsort(t, kind="stable")
    return np.asarray(t)[order], np.asarray(v, dtype=float)[order]


@needs_netns
def test_lockstep_across_a_veth_link_equals_one_host(hosts, sites, domain_id, tmp_path):
    rx0 = hosts.rx_packets(hosts.a)
    m, s = _start_pair(hosts, sites, domain_id, tmp_path, LOCKSTEP, "--no-progress")
    assert m.wait(240) == 0, m.output[-3000:]
    assert s.wait(60) == 0, s.output[-3000:]
    assert m.has("transport: UDPv4") and m.has(f"static peers {hosts.addr_b}")
    assert m.has("peer ok: the slave site agrees") and s.has("peer ok: the master site agrees")
    # the data went through the veth (UDP), not through shared memory: the master site
    # received at least one packet per slave sample of each recorded slave topic
    assert hosts.rx_packets(hosts.a) - rx0 > 3 * 3000
    metrics = json.loads((tmp_path / "master" / "metrics.json").read_text())
    sc = load("qube-tele")
    for text in LOCKSTEP:
        sc.set(*parse_set(text))
    ref = simulate_bilateral(sc)["joints"][0]       # == the one-host graph (test_bilateral_graph)
    got = metrics["joints"][0]
    assert got["samples"] == 3000
    assert {k: got[k] for k in KEYS} == {k: ref[k] for k in KEYS}
    bag = tmp_path / "master" / "bag"
    # the slave followed the master: q_s(t) tracks q_m(t - 0.1 s) after the first arrival
    tm, qm = _series(bag, "/master/joint_states", "position")
    ts, qs = _series(bag, "/slave/joint_states", "position")
    assert len(ts) == 3000
    lag = qm[:-100, 0]
    err = np.abs(qs[100:, 0] - lag)[100:]
    assert np.degrees(err).max() < 3.0, np.degrees(err).max()
    # the therapist torque reached the master: tau_refl(k) is tau_t,meas(k - 100) exactly
    tr, refl = _series(bag, "/master/tau_refl", "torque")
    tt, tau_t = _series(bag, "/slave/human_torque", "torque")
    assert np.array_equal(refl[100:, 0], tau_t[:-100, 0])
    assert np.abs(refl[tr > 1.2, 0]).max() > 0.05
    site = json.loads((tmp_path / "slave" / "site.json").read_text())
    clock = site["clock"]
    assert clock["probes"] > 10 and abs(clock["peer_clock_offset_ms"]) < 5.0   # one kernel clock


@needs_netns
def test_realtime_link_cut_falls_back_and_recovers(hosts, sites, domain_id, tmp_path):
    m, s = _start_pair(hosts, sites, domain_id, tmp_path, REALTIME, "--mode", "realtime")
    m.wait_for(lambda: m.has("progress: 3."), 120, "3 s of the realtime run")
    hosts.set_link(False)
    try:
        m.wait_for(lambda: m.has("peer lost: no heartbeat from the slave site"), 15, "peer lost")
        m.wait_for(lambda: m.has("tau_net falls back to tau_p"), 15, "unilateral fallback")
        s.wait_for(lambda: s.has("peer lost: no /slave/reference"), 15, "slave hold")
        s.wait_for(lambda: s.has("peer lost: no heartbeat from the master site"), 15, "peer lost")
    finally:
        hosts.set_link(True)
    m.wait_for(lambda: m.has("peer back: the slave site answers again"), 30, "peer back")
    s.wait_for(lambda: s.has("peer back: the master site answers again"), 30, "peer back")
    assert m.wait(120) == 0, m.output[-3000:]
    assert s.wait(60) == 0, s.output[-3000:]
    for site in (m, s):
        assert "Traceback" not in site.output
    assert m.has("/master/tau_refl is back") and s.has("peer back: /slave/reference is back")
    assert s.has("tau_t held (no integration)")
    for role in ("master", "slave"):
        report = json.loads((tmp_path / role / "site.json").read_text())
        events = [e["event"] for e in report["events"]]
        assert "lost" in events and events[-1] == "back", events
    # no node crashed on either site and the master scored its run to the end; tracking
    # quality is not asserted: realtime on this shared 2-core machine is dominated by load
    for role in ("master", "slave"):
        for log in (tmp_path / role / "logs").glob("*.log"):
            assert "Traceback" not in log.read_text(), log
    metrics = json.loads((tmp_path / "master" / "metrics.json").read_text())
    assert metrics["joints"][0]["samples"] > 0 and metrics["duration_s"] > 9.0


@pytest.mark.parametrize("extra, message", [
    (["--set", "therapist.gain:=[1.0]"], "parameter mismatch"),
    (["--mode", "realtime"], "time mode mismatch"),
])
def test_mismatch_is_refused_on_both_sides(sites, domain_id, tmp_path, extra, message):
    """Refused before any node starts: exit 2 on both sites (README exit codes; issue #33
    item 10: it was 1)."""
    m = Site("master", _args(domain_id, tmp_path / "m", [], "--no-progress"))
    sites.append(m)
    s = Site("slave", _args(domain_id, tmp_path / "s", [], "--no-progress", *extra))
    sites.append(s)
    assert m.wait(90) == 2 and s.wait(90) == 2
    for site in (m, s):
        last = site.lines[-1]
        assert last.startswith("telerehab: error: refused:") and message in last, site.output
    assert not (tmp_path / "m" / "logs" / "master_plant.log").exists()   # nothing started


def test_other_scenario_is_refused(sites, domain_id, tmp_path):
    m = Site("master", _args(domain_id, tmp_path / "m", [], "--no-progress"))
    sites.append(m)
    s = Site("slave", ["exo-tele", "--domain-id", str(domain_id), "--out", str(tmp_path / "s")])
    sites.append(s)
    assert m.wait(90) == 2 and s.wait(90) == 2
    assert "scenario mismatch" in m.lines[-1] and "'exo-tele'" in m.lines[-1]
    assert "scenario mismatch" in s.lines[-1]


def test_silent_peer_times_out_with_a_clear_message(domain_id, tmp_path, sites):
    m = Site("master", _args(domain_id, tmp_path / "m", [], "--peer-timeout", "2"))
    sites.append(m)
    assert m.wait(60) == 1
    assert m.lines[-1].startswith("telerehab: error: no slave site answered within 2 s")
