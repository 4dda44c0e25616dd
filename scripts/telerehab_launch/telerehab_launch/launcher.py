"""Starts a scenario's node set, follows the run and collects its results.

The layout (``compose``): ``none``, each node a separate OS process; ``site``, one process
per site (telerehab_launch.container: the site's nodes on one executor, still one ROS node
each); ``one``, every node in one such container; ``all``, every node in this process on
its executor; ``auto`` (default_layout) picks one of them for the time mode. The nodes run on the run's own ROS_DOMAIN_ID with discovery kept on this host. The
launcher is itself a small ROS node (``telerehab_launcher``): the plant waits until it
and every other node of the scenario are in the graph before time starts. The launcher
prints each node's output with a ``[node]`` prefix, fails fast naming a node that exits,
and stops every process on Ctrl-C or at the end.
"""
from __future__ import annotations

import json
from collections import deque
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from telerehab_common.host_guard import HostGuard, guard_priority, read_proc_stat
from telerehab_common.identity import PUBLISHERS, topics_of
from telerehab_common.process import die_with_parent, set_fifo_priority, set_normal_scheduler
from telerehab_common.spec import ParamError
from telerehab_eval.regions import reference_timing

from telerehab_eval.relay_core import relay_topic

from .container import container_argv
from .outdir import OutputError, claim_folder
from .registry import NODES, node_class, ros_args, validate
from .scenario import GLOBAL, Scenario, ScenarioError, load, parse_set

__all__ = ["RunOptions", "RunError", "RunInputError", "claim_output", "prepare", "run_scenario", "LAUNCHER_NODE"]

LAUNCHER_NODE = "telerehab_launcher"
RECORDER = "recorder"
RELAY = "record_relay"     # the slave site's relay of its recorded topics (issue #20)
MASTER_RELAY = "master_record_relay"   # the master site's, to the recorder's own process
RELAYS = {"master": MASTER_RELAY, "slave": RELAY}
_PLANT_TOPICS = ("/master/joint_states", "/master/human_torque", "/slave/joint_states",
                 "/slave/human_torque")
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
    from .site import SITE_NODES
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


class RunError(RuntimeError):
    """A run that could not start or did not finish (message is one line)."""


class RunInputError(RunError):
    """A run refused before any process started: its scenario, parameters or output folder
    (message is one line; exit code 2, as argparse's)."""


@dataclass
class RunOptions:
    scenario: str
    controller: str | None = None
    mode: str | None = None
    strategy: str | None = None
    case: int | None = None
    seed: int | None = None
    duration: float | None = None
    out: str | None = None
    sets: list[str] = field(default_factory=list)
    compose: str = "auto"             # auto | none | site | all (LAYOUTS, default_layout)
    domain_id: int | None = None
    quiet: bool = False
    progress: bool = True
    rt_priority: int | None = None
    record: bool = True
    plot: bool = True
    force: bool = False               # replace an --out folder that holds an earlier run
    stall_timeout: float = 60.0
    site: object | None = None        # site.SiteOptions: start only that site's nodes (issue #5)
    # never all digits: a ROS parameter file would read "155047994e70" as a float
    run_id: str = field(default_factory=lambda: f"run-{uuid.uuid4().hex[:12]}")

    @property
    def launcher_node(self) -> str:
        return self.site.launcher_node if self.site is not None else LAUNCHER_NODE


def prepare(opts: RunOptions) -> tuple[Scenario, dict]:
    """Load the scenario, apply the options and ``--set`` overrides, validate everything."""
    sc = load(opts.scenario)
    unknown = [n for n in sc.nodes if n not in NODES]
    if unknown:      # (before the recorder is added; validate() says it again)
        raise ScenarioError(f"scenario '{sc.name}': unknown node '{unknown[0]}' "
                            f"(known: {', '.join(NODES)})")
    bilateral = "synthesis" in sc.nodes
    if opts.record and RECORDER not in sc.nodes:
        sc.nodes.append(RECORDER)          # its output folder is set by run_scenario
        sc.params.setdefault(RECORDER, {})
    sets = list(opts.sets)
    if opts.case is not None:
        cases = sc.launcher.get("cases") or {}
        if str(opts.case) not in cases:
            raise ScenarioError(f"--case {opts.case}: scenario '{sc.name}' has "
                                f"{'cases ' + ', '.join(cases) if cases else 'no case studies'}")
        sets = list(cases[str(opts.case)]["set"]) + sets
    if opts.controller is not None:
        for node in ("master_controller", "slave_controller"):
            if node in sc.nodes:
                sc.set(node, "controller", opts.controller)
    if opts.strategy is not None:
        if not bilateral:
            raise ScenarioError(f"--strategy: scenario '{sc.name}' is not bilateral "
                                "(no synthesis node)")
        sc.set("synthesis", "strategy", opts.strategy)
    if opts.mode is not None:
        sc.set(GLOBAL, "mode", opts.mode)
    if opts.duration is not None:
        sc.set(GLOBAL, "duration", float(opts.duration))
    if opts.seed is not None:
        # one seed for the run; the other random sources are derived from it
        sc.set("master_plant", "seed", int(opts.seed))
        for node, offset in (("slave_plant", 1), ("channel", 2)):
            if node in sc.nodes:
                sc.set(node, "seed", int(opts.seed) + offset)
    if opts.rt_priority is not None:
        sc.set(GLOBAL, "thread_priority", int(opts.rt_priority))
    for text in sets:
        node, param, value = parse_set(text)
        sc.set(node, param, value)
    if RECORDER in sc.nodes and sc.get(RECORDER, "topics") is None:
        sc.set(RECORDER, "topics", _recorded_topics(sc))
    relays = _relayed_topics(sc, opts)          # site -> the topics its relay forwards
    for site, topics in relays.items():
        sc.nodes.append(RELAYS[site])
        sc.params.setdefault(RELAYS[site], {})
        sc.set(RELAYS[site], "topics", list(topics))   # (own lists: the YAML has no aliases)
        sc.set(RELAYS[site], "relay_topic", relay_topic(site))
    relayed = [t for topics in relays.values() for t in topics]
    if relays:
        sc.set(RECORDER, "relay_topics", [relay_topic(site) for site in relays])
        sc.set(RECORDER, "relayed_topics", relayed)
    if "master" in relays:     # the recorder alone: its writes are no part of the loop, so
        sc.set(RECORDER, "thread_priority", 0)   # its bursts never hold a site off a core
    # what the evaluator writes into the score
    if "evaluator" in sc.nodes:
        sc.set("evaluator", "scenario", sc.name + (f"-case{opts.case}" if opts.case else ""))
        sc.set("evaluator", "controller", sc.get("master_controller", "controller", "arii"))
        sc.set("evaluator", "strategy", sc.get("synthesis", "strategy", "none") if bilateral
               else "none")
        sc.set("evaluator", "seed", _checked(sc, "master_plant", "seed"))
        # the regions A-D of the reference's motion (telerehab_eval.regions)
        for name, value in reference_timing(sc.values_for("reference")).items():
            # (a copy: a list shared by two sections would be a YAML alias, which rcl refuses)
            sc.set("evaluator", name, list(value) if isinstance(value, list) else value)
    if _run_id(opts):
        sc.set(GLOBAL, "run_id", _run_id(opts))
    others = [n for n in sc.nodes if n != "master_plant"] + [opts.launcher_node]
    sc.set("master_plant", "expected_nodes", others)
    if RECORDER in sc.nodes:     # time starts once the recorder listens to the plants
        recorded = [t for t in _PLANT_TOPICS if t in sc.get(RECORDER, "topics")]
        slave_site = opts.site is not None and opts.site.role == "slave"
        for plant in ("master_plant",) if slave_site else ("master_plant", "slave_plant"):
            # (a slave site does not know whether the master site records: its plant
            # starts on the master's epoch, which the master plant sends once the recorder
            # listens to every plant topic of the graph)
            mine = [t for t in recorded if plant == "master_plant" or t.startswith("/slave/")]
            recorder = RECORDER
            if relays and plant == "master_plant":   # the relays' batches reach the recorder
                # (the master site's relay is a node of the master plant's own process,
                # subscribed from its constructor on, before any callback runs)
                mine = ([t for t in mine if t not in relayed]
                        + [relay_topic(site) for site in relays])
            elif "slave" in relays:                    # the relay takes the slave's topics
                recorder = RELAY
            if plant in sc.nodes and mine:
                sc.set(plant, "recorder_node", recorder)
                sc.set(plant, "recorded_topics", mine)
    return sc, validate(sc)


def _recorded_topics(sc: Scenario) -> list[str]:
    """The recorder's topics: those of the graph's topic map that the scenario's nodes
    publish (so a single-system bag holds no empty slave topics, and no feedback torque
    when the channel does not send it)."""
    from telerehab_eval.recorder_topics import DEFAULT_TOPICS
    ours = set(topics_of(sc.nodes, PUBLISHERS, sc.get))
    return [t for t in DEFAULT_TOPICS if t not in PUBLISHERS or t in ours]


def _regions(score) -> dict:
    """The per-region scores of a Score message, as `telerehab score` gives them (per joint
    name, per region; None for NaN; TP only in region F)."""
    out: dict = {}
    for r in score.regions:
        entry = {k: _jsonable(getattr(r, k)) for k in (
            "start_s", "end_s", "xi_max_deg", "xi_rmse_deg")}
        entry["samples"] = int(r.samples)
        if r.region == "F":
            entry.update(tp_max_nm=_jsonable(r.tp_max_nm), tp_rmse_nm=_jsonable(r.tp_rmse_nm))
        out.setdefault(r.joint, {})[r.region] = entry
    return out


def _relayed_topics(sc: Scenario, opts: RunOptions) -> dict[str, list[str]]:
    """Per site (master, slave), the recorded topics its record relay forwards to the
    recorder in batches (issue #20), when the sites are processes of their own (layout
    ``site``). The master site's relay (this host runs the master site): the per-sample
    topics of the master site's nodes, and the recorder is then a process of its own
    (process_groups); the run's announcements (/telerehab/start, the final score) reach it
    over DDS as they do every reader elsewhere. The slave site's relay: the topics of the
    slave site's nodes, only with both sites on this host (``telerehab run``): a site of
    ``telerehab site`` does not know whether the other site records. None in one process
    (the local path hands the recorder every message anyway) or with one process per node
    (a relay would add a hop). ``--set recorder.relayed_topics:="['']"`` (any value given)
    records every topic directly, for comparison."""
    from telerehab_common.ros.intra import ANNOUNCEMENTS
    from .site import SITE_NODES
    if RECORDER not in sc.nodes or sc.get(RECORDER, "relayed_topics") is not None:
        return {}
    if default_layout(opts.compose, sc.get(GLOBAL, "mode", "lockstep")) != "site":
        return {}
    here = ("master", "slave") if opts.site is None else (
        ("master",) if opts.site.role == "master" else ())
    channel = opts.site.channel if opts.site is not None else "master"
    out = {}
    for site in here:
        if f"{site}_plant" not in sc.nodes:
            continue
        nodes = set(SITE_NODES[site]) | ({"channel"} if channel == site else set())
        topics = [t for t in sc.get(RECORDER, "topics")
                  if PUBLISHERS.get(t) in nodes and t not in ANNOUNCEMENTS]
        if topics:
            out[site] = topics
    return out


def _run_id(opts: RunOptions) -> str:
    """The run id the nodes check /telerehab/start against. A slave site cannot know the
    master site's id before the master plant announces it: its nodes take the first run
    and refuse any other (telerehab_common.identity.StartCheck)."""
    slave = opts.site is not None and opts.site.role == "slave"
    return "" if slave else opts.run_id


# lockstep steps/s of the one-process graph (docs/results.md "Speed", quiet 2-core machine;
# one process per node about 0.4 of it) and recorded bytes per sample (bags of 1-3 s runs)
_STEPS_PER_S = {(False, "qube"): 1907.0, (False, "exo"): 1419.0, (True, "qube"): 591.0,
                (True, "exo"): 446.0}
_BAG_BYTES_PER_SAMPLE = {(False, "qube"): 790, (False, "exo"): 990, (True, "qube"): 1890,
                         (True, "exo"): 2430}
MAX_WALL_S = 24 * 3600.0


def estimate(bilateral: bool, testbed: str, mode: str, layout: str, duration: float,
             period: float, record: bool) -> tuple[float, int]:
    """(wall time [s], bag size [bytes]) of a run, from the rates measured here: realtime
    runs at the wall clock, lockstep at _STEPS_PER_S (0.4 of it one process per node)."""
    key, samples = (bilateral, testbed), duration / period
    rate = _STEPS_PER_S[key] * (0.4 if layout == "none" else 1.0)
    wall_s = samples / rate if mode == "lockstep" else duration
    return wall_s, int(samples * _BAG_BYTES_PER_SAMPLE[key]) if record else 0


def _human(seconds: float) -> str:
    if seconds >= 86400:
        return f"{seconds / 86400:.1f} days"
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def size_refusal(wall_s: float, bag_bytes: int, free_bytes: int) -> str | None:
    """Why a run of this estimated wall time and bag size will not fit, or None."""
    parts = []
    if wall_s > MAX_WALL_S:
        parts.append(f"about {_human(wall_s)} of wall time (more than {_human(MAX_WALL_S)})")
    if bag_bytes > free_bytes:
        parts.append(f"a bag of about {bag_bytes / 1e9:.1f} GB with {free_bytes / 1e9:.1f} GB "
                     "free")
    if not parts:
        return None
    return "this run would take " + " and ".join(parts)


# what a run writes into its folder (DIR/metrics.json, ...): --force replaces only that
RUN_OUTPUT = frozenset({"params.yaml", "metrics.json", "site.json", "logs", "bag", "plots"})


def claim_output(out: Path | None, default: Path, force: bool = False) -> Path:
    """The run's output folder, created empty: a folder is never written twice. ``out``
    (--out) follows the one rule of every command (outdir.claim_folder: what a run writes
    is RUN_OUTPUT); None takes ``default``, made unique with a ``-2``, ``-3``... suffix.
    RunInputError (one line) otherwise."""
    if out is None:
        for n in range(1, 1000):
            path = default if n == 1 else default.with_name(f"{default.name}-{n}")
            try:
                path.mkdir(parents=True)
            except FileExistsError:
                continue
            except OSError as exc:
                raise RunInputError(f"cannot create output folder {path}: {exc.strerror}") from None
            (path / "logs").mkdir()
            return path
        raise RunInputError(f"cannot find a free output folder name like {default}")
    try:
        claim_folder(out, RUN_OUTPUT, "run", force)
        (out / "logs").mkdir(exist_ok=True)
    except OutputError as exc:
        raise RunInputError(str(exc)) from None
    except OSError as exc:
        raise RunInputError(f"cannot create output folder {out}: {exc.strerror}") from None
    return out


def _checked(sc, node: str, name: str):
    """``node.name`` of the scenario checked against its spec (validate's line, naming the
    parameter given, not the node it is copied to)."""
    from telerehab_common.spec import check_value
    from .registry import specs_of
    spec = next(s for s in specs_of(node) if s.name == name)
    return check_value(spec, sc.get(node, name, spec.default), node)


def _free_domain_id() -> int:
    # 1..100 by process id: parallel runs of one machine rarely collide; --domain-id wins
    return 1 + os.getpid() % 100


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


_ERROR_LINES = ("[ERROR]", "[FATAL]", "error:")


class _Child:
    """One node process with a prefixed, logged output stream."""

    def __init__(self, name: str, argv: list[str], env: dict, log_path: Path, echo: bool,
                 members: tuple = ()):
        self.name = name
        self.members = tuple(members) or (name,)    # the nodes of this process
        self.log = open(log_path, "w", buffering=1)
        self.tail: deque[str] = deque(maxlen=10)
        self.last_error = ""       # (a traceback after it can push it out of the tail)
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, text=True, bufsize=1,
                                     start_new_session=True, preexec_fn=die_with_parent())
        self.thread = threading.Thread(target=self._pump, args=(echo,), daemon=True)
        self.thread.start()

    def _pump(self, echo: bool) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.log.write(line + "\n")
            self.tail.append(line)
            if line.startswith(_ERROR_LINES):
                self.last_error = line
            if echo:
                print(f"[{self.name}] {line}", file=sys.stderr, flush=True)

    def exit_reason(self, rc: int) -> str:
        """One line of how the node ended: the signal that killed it, or its exit code and
        its last error line (its last line when it logged no error)."""
        if rc < 0:
            try:
                sig = signal.Signals(-rc).name
            except ValueError:
                sig = f"signal {-rc}"
            return f"node {self.name} was killed by {sig}" + (
                " (RLIMIT_RTTIME: it ran SCHED_FIFO without blocking)" if sig == "SIGXCPU" else "")
        lines = [l for l in self.tail if l.strip()]
        last = self.last_error or (lines or [""])[-1]
        return f"node {self.name} exited with code {rc}" + (f": {last}" if last else "")

    @property
    def has_plant(self) -> bool:
        return any(n.endswith("_plant") for n in self.members)

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        self.thread.join(timeout=2.0)
        self.log.close()


def _stop_children(children: list[_Child], grace: float = 5.0, fault: bool = False,
                   started: bool = True) -> None:
    """Stop every node. At the end of a run the recorder first: while the publishers are
    still alive nothing they sent is lost in flight, and the recorder drains its reader
    cache before it closes the bag (stopping it last lost the final sample under load).
    After a fault the plants first (zero torque now), the recorder last (it then keeps
    what the others sent until they stopped). Before the run's time started (``started``
    False) SIGTERM, which a node still importing ends on silently (SIGINT there is a
    KeyboardInterrupt traceback per node) and a spinning one takes as SIGINT (rclpy's
    shutdown, the containers' flag); once time runs SIGINT, which stops a node between
    two callbacks."""
    sig = signal.SIGINT if started else signal.SIGTERM
    if fault:      # (a site process with a plant and the recorder: with the plants)
        plants = [c for c in children if c.has_plant]
        recorder = [c for c in children if RECORDER in c.members and c not in plants]
        groups = [plants, [c for c in children if c not in plants + recorder], recorder]
    else:
        recorder = [c for c in children if RECORDER in c.members]
        groups = [recorder, [c for c in children if c not in recorder]]
    for group in groups:
        for c in group:
            c.signal(sig)
        deadline = time.monotonic() + grace
        for c in group:
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.signal(signal.SIGKILL)
                c.proc.wait()
    for c in children:
        c.close()


def _cpu_seconds(children: list[_Child]) -> dict:
    """CPU seconds (user + system, all threads) so far of every child process, and of this
    one under ``launcher`` (with ``--compose all`` it runs the nodes)."""
    out = {"launcher": sum(os.times()[:2])}
    for c in children:
        st = read_proc_stat(c.proc.pid)
        if st is not None:
            out[c.name] = st.cpu_seconds
    return out


def _cpu_per_sample(before, after, plant_stats) -> dict:
    """CPU microseconds per sample of each process over the run (start to the last sample)."""
    steps = (plant_stats or {}).get("samples")
    if not before or not after or not steps:
        return {}
    return {k: round((after[k] - before[k]) / steps * 1e6, 1) for k in after if k in before}


def _executable(kind) -> str:
    prefix = os.environ.get("AMENT_PREFIX_PATH", "")
    candidates = []
    try:
        from ament_index_python.packages import get_package_prefix
        candidates.append(Path(get_package_prefix(kind.package)) / "lib" / kind.package / kind.executable)
    except Exception:
        pass
    candidates.append(Path(sys.prefix) / "lib" / kind.package / kind.executable)
    for c in candidates:
        if c.exists():
            return str(c)
    raise RunError(f"executable {kind.package}/{kind.executable} not found "
                   f"(AMENT_PREFIX_PATH={prefix or 'unset'}); run scripts/bootstrap.sh")


class _Monitor:
    """The launcher's own node: start signal, progress, final score, loop statistics."""

    def __init__(self, context, mode: str, name: str = LAUNCHER_NODE,
                 plant: str = "master_plant", run_id: str = "", period: float = 0.001):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header

        from telerehab_common.ros.qos import LATCHED_QOS, STATUS_QOS
        from telerehab_msgs.msg import ChannelStats, Score

        self.node = Node(name, context=context)
        self.plant = plant
        self.started_wall = None
        self.sim_time = 0.0
        self.last_progress = time.monotonic()
        self.score = None
        self.plant_stats = None
        self.rtf = None           # realtime: the plant's own real-time factor, newest
        self.mode = mode
        self.epoch_ns = None
        self.run_id = run_id
        # the own run's /clock (realtime: diagnostics); 20000 steps/s is 15x what a
        # lockstep qube-single gives on this machine (docs/results.md "Speed")
        self.clock = ClockFollower(max_rtf=20000.0 * period)
        n = self.node
        n.create_subscription(Header, "/telerehab/start", self._on_start, LATCHED_QOS)
        n.create_subscription(Clock, "/clock", self._on_clock,
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        n.create_subscription(Score, "/eval/score", self._on_score, LATCHED_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS_QOS)
        self.channel: dict[str, dict] = {}   # stream -> its newest statistics
        n.create_subscription(ChannelStats, "/channel/stats", self._on_channel, STATUS_QOS)

    def _on_start(self, msg) -> None:
        # only the own run's start (another graph's is the nodes' fault to name)
        if self.started_wall is None and (not self.run_id or msg.frame_id == self.run_id):
            self.started_wall = time.monotonic()
            self.epoch_ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
            self.last_progress = self.started_wall
            self.clock.start(0.0, self.started_wall)    # (lockstep: /clock from 0)

    def _on_clock(self, msg) -> None:
        if self.clock.update(msg.clock.sec + msg.clock.nanosec * 1e-9, time.monotonic()):
            self.sim_time = self.clock.t
            self.last_progress = time.monotonic()

    def _on_score(self, msg) -> None:
        if msg.final:
            self.score = msg
            self.last_progress = time.monotonic()

    def _on_channel(self, msg) -> None:
        # the statistics are cumulative: the newest of each stream (its final one at the
        # end) says what the run's channel did
        if self.started_wall is not None and msg.received >= self.channel.get(
                msg.stream, {}).get("received", 0):
            self.channel[msg.stream] = {"received": int(msg.received),
                                        "delivered": int(msg.delivered),
                                        "clipped": int(msg.clipped)}

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name != self.plant:
                continue
            values = {kv.key: kv.value for kv in st.values}
            try:
                sim = float(values.get("sim_time_s", self.sim_time))
            except ValueError:
                sim = self.sim_time
            if self.started_wall is None:
                continue          # another run's plant (the own one has not started)
            # lockstep: the own /clock is the progress (another run's plant has this
            # name too); realtime: no faster than the wall clock since the own start
            plausible = self.mode != "lockstep" and (
                sim <= time.monotonic() - self.started_wall + 2.0)
            if (sim > self.sim_time and plausible) or values.get("final") == "True":
                self.sim_time = max(sim, self.sim_time)
                self.last_progress = time.monotonic()
                # the plant's figure (its simulated time over its wall time since its own
                # epoch): the launcher's sim / wall counted from the start message, with a
                # sim time a diagnostics period old, read 0.65 or 1.8 where the plant had 1.00
                rtf = _parse(values.get("real_time_factor", ""))
                self.rtf = float(rtf) if isinstance(rtf, (int, float)) else self.rtf
            if values.get("final") == "True":
                self.plant_stats = {k: _parse(v) for k, v in values.items() if k != "final"}


class ClockFollower:
    """The simulated time of the own run's progress: from the run's start it moves forward
    no faster than ``max_rtf`` times the wall clock (plus ``slack_s``), so another run's
    /clock on the domain, ahead or behind, is not taken for the own run's (no impossible
    real-time factor in the progress)."""

    def __init__(self, max_rtf: float = 100.0, slack_s: float = 0.5):
        self.max_rtf = max_rtf
        self.slack_s = slack_s
        self.t: float | None = None
        self.wall = 0.0

    def start(self, t: float, wall: float) -> None:
        self.t, self.wall = t, wall

    def update(self, t: float, wall: float) -> bool:
        """Take ``t`` (at monotonic time ``wall``) if it continues the own clock."""
        if self.t is None or not 0.0 < t - self.t <= self.slack_s + self.max_rtf * (wall - self.wall):
            return False
        self.t, self.wall = t, wall
        return True


def _parse(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


class _Progress:
    """tqdm bar on a terminal, a line every 10 % otherwise."""

    def __init__(self, total: float, enabled: bool):
        self.total = total
        self.enabled = enabled
        self.bar = None
        self.next_line = 0.1
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=round(total, 3), unit="s sim", file=sys.stderr,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}{postfix}]")

    def update(self, sim: float, wall: float, rtf: float | None = None) -> None:
        """Progress to ``sim`` simulated seconds, ``wall`` s after the start; ``rtf``: the
        plant's own real-time factor (realtime), else sim / wall (lockstep)."""
        if rtf is None:
            rtf = sim / wall if wall > 0 else 0.0
        if self.bar is not None:
            self.bar.n = round(min(sim, self.total), 3)
            self.bar.set_postfix_str(f"RTF {rtf:.2f}", refresh=True)
        elif self.enabled and self.total > 0 and sim >= self.next_line * self.total:
            print(f"progress: {sim:.1f}/{self.total:.1f} s simulated, RTF {rtf:.2f}",
                  file=sys.stderr, flush=True)
            while sim >= self.next_line * self.total:
                self.next_line += 0.1

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_scenario(opts: RunOptions) -> dict:
    """Run one scenario to the end; returns the metrics dict (also written to metrics.json)."""
    run = _Run(opts)
    run.open()
    try:
        run.start_supervisor()
        run.start_nodes()
        run.raise_priorities()
        run.announce()
        run.supervise()
        run.finish()
    finally:             # (a KeyboardInterrupt, SIGINT or SIGTERM, goes to the caller
        run.close()      # once every node is stopped and the bag closed)
    return run.report()


class _Run:
    """One run of :func:`run_scenario`, in named steps: the validated scenario and its
    output folder, the environment of the domain, the supervisor node (with the site link),
    the node processes (or nodes composed in this process), the priorities and the host
    guard, supervision to the end, shutdown, and the report."""

    def __init__(self, opts: RunOptions):
        try:
            self.sc, self.values = sc, values = prepare(opts)
        except (ScenarioError, ParamError) as exc:
            raise RunInputError(str(exc)) from None
        self.opts = opts
        self.mode = values["master_plant"]["mode"]
        self.duration = values["master_plant"]["duration"]
        self.controller = values.get("master_controller", {}).get("controller", "")
        self.seed = values["master_plant"]["seed"]
        self.site = site = opts.site
        self.layout = default_layout(opts.compose, self.mode)
        if site is not None and "slave_plant" not in sc.nodes:
            raise RunError(f"site: scenario '{sc.name}' is not bilateral (no slave_plant)")
        self.started = site.nodes(sc.nodes) if site is not None else list(sc.nodes)
        self.slave = site is not None and site.role == "slave"
        self._check_size()
        self.out = self._output_folder()
        self.domain, self.env = self._environment()
        self.children: list[_Child] = []
        self.composed: list = []
        self.monitor = self.link = self.guard = None
        self.finished = False
        self.cpu0 = self.cpu = None
        self.subscribers: dict = {}

    # -- before any process ---------------------------------------------------
    def _check_size(self) -> None:
        """Refuse (without --force) a run whose estimated wall time or bag will not fit:
        longer than MAX_WALL_S, or a bag larger than the free disk."""
        sc, where = self.sc, Path(self.opts.out or "runs").absolute()
        while not where.exists():
            where = where.parent
        import shutil
        plant = self.values["master_plant"]
        wall_s, bag_bytes = estimate("slave_plant" in sc.nodes, plant["testbed"], self.mode,
                                     self.layout, self.duration, plant["period"],
                                     RECORDER in self.started)
        free = shutil.disk_usage(where).free
        why = size_refusal(wall_s, bag_bytes, free)
        if why and not self.opts.force:
            raise RunInputError(f"{why}; --force to start it anyway")
        if why:
            _say(f"warning: {why} (--force)")

    def _output_folder(self) -> Path:
        """DIR (created, never written twice: claim_output), DIR/params.yaml written, the
        recorder's DIR/bag set."""
        sc, site = self.sc, self.site
        tag = f"-{site.role}" if site is not None else ""
        default = Path("runs") / f"{sc.name}-{self.controller}-{self.mode}{tag}-" \
            f"{time.strftime('%Y%m%d-%H%M%S')}"
        out = claim_output(Path(self.opts.out) if self.opts.out else None, default,
                           self.opts.force)
        if RECORDER in self.started:
            sc.set(RECORDER, "output", str(out / "bag"))
        self.params_file = out / "params.yaml"
        self.params_file.write_text(sc.to_yaml())
        return out

    def _environment(self) -> tuple[int, dict]:
        """The domain and discovery settings (this process's and its children's)."""
        opts, site = self.opts, self.site
        if site is not None:       # both sites must meet on one domain: no pid-based default
            domain = opts.domain_id if opts.domain_id is not None else 0
            for key, value in site.env().items():
                if value:
                    os.environ[key] = value
                else:
                    os.environ.pop(key, None)
        else:
            domain = opts.domain_id if opts.domain_id is not None else _free_domain_id()
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
        return domain, dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
                            RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] {message}")

    # -- start ------------------------------------------------------------------
    def open(self) -> None:
        import rclpy

        from telerehab_common.ros.executor import make_executor
        from telerehab_common.ros.intra import setup_process
        first = self.values[self.started[0]]
        # the nodes run in this process (layout 'all'): they hand each other their messages
        intra, why_not = setup_process(self.layout == "all" and first.get("intra_process", True))
        if why_not:
            print(f"telerehab: {why_not}", file=sys.stderr, flush=True)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain)
        self.executor = make_executor(first.get("executor", "waitset"), context=self.context,
                                      intra_process=intra)
        self.progress = _Progress(self.duration, self.opts.progress and not self.opts.quiet)
        self.wall0 = time.monotonic()

    def start_supervisor(self) -> None:
        """The launcher's node: run progress, the graph guard, the site link (handshake)."""
        from telerehab_common.ros.graph_guard import GraphGuard
        sc, site = self.sc, self.site
        self.monitor = _Monitor(self.context, self.mode, self.opts.launcher_node,
                                "slave_plant" if self.slave else "master_plant",
                                _run_id(self.opts), self.values["master_plant"]["period"])
        if self.values[self.started[0]].get("graph_check", True):
            # the run's supervisor checks every topic of the map whose node is in the
            # scenario, also those no node reads (a stray there spoils the bag)
            GraphGuard(self.monitor.node, _run_id(self.opts), topics=topics_of(sc.nodes))
        self.executor.add_node(self.monitor.node)
        if site is not None:
            from .site import SiteLink, identity, site_banner
            self.link = SiteLink(self.monitor.node, site, identity(sc.name, self.values), _say)
            _say(f"{site.role} site of {sc.name} ({self.mode}) on ROS_DOMAIN_ID={self.domain}, "
                 f"{site_banner(site)}; waiting for the {site.peer_role} site "
                 f"(up to {site.peer_timeout:g} s)")
            _handshake(self.executor, self.link, site, sc.name)
            _say(f"peer ok: the {site.peer_role} site agrees on {sc.name} "
                 f"(parameters {self.link.ident['params_hash']}); starting "
                 f"{', '.join(self.started)}")

    def start_nodes(self) -> None:
        """Layout 'all': every node in this process; otherwise one child process per
        process group (a node alone, or a site container)."""
        from telerehab_common.ros.graph_guard import install_graph_guard
        if self.layout == "all":
            for name in self.started:
                try:
                    node = node_class(name)(name, context=self.context,
                                            cli_args=ros_args(name, self.params_file, self.mode))
                except ParamError as exc:
                    raise RunError(f"node {name}: {exc}") from None
                self.composed.append(node)
                install_graph_guard(node)
                self.executor.add_node(node)
        channel_site = self.site.channel if self.site is not None else "master"
        for proc_name, names in process_groups(self.started, self.layout, channel_site):
            if len(names) == 1 and proc_name == names[0]:
                argv = ([_executable(NODES[proc_name])]
                        + ros_args(proc_name, self.params_file, self.mode))
                child_env = self.env
            else:
                argv = container_argv(names, self.params_file, self.mode,
                                      self.values[names[0]].get("intra_process", True))
                child_env = dict(self.env,
                                 RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] [{name}] {message}")
            self.children.append(_Child(proc_name, argv, child_env,
                                        self.out / "logs" / f"{proc_name}.log",
                                        echo=not self.opts.quiet, members=names))

    def raise_priorities(self) -> None:
        """Realtime: the host guard above the nodes, and this process's own priority where
        it runs a heartbeat (site) or the loop itself (layout 'all')."""
        prio = max((self.values[n]["thread_priority"] for n in self.started), default=0)
        if self.mode != "realtime" or not prio:
            return
        # before the nodes reach SCHED_FIFO: a process above them that demotes them and
        # ends the run when they hold the cores (telerehab_common.host_guard)
        children = self.children
        pids = ((lambda: [os.getpid()]) if self.layout == "all"
                else (lambda: [c.proc.pid for c in children]))
        self.guard = HostGuard(pids, priority=guard_priority(prio)).start()
        if self.guard.warning:
            _say(f"warning: {self.guard.warning}")
        if (self.site is not None and self.layout != "all") or self.composed:
            # the site's heartbeat must not starve behind its own SCHED_FIFO nodes (set after
            # the children were forked, so that they do not inherit it); one process: the
            # launcher's own threads run the loop
            reason = set_fifo_priority(prio)
            if reason:
                print(f"telerehab: warning: {reason}", file=sys.stderr, flush=True)

    def announce(self) -> None:
        if not self.opts.quiet:
            where = ("one process" if self.layout == "all"
                     else f"{len(self.children)} processes")
            print(f"telerehab: {self.sc.name} ({self.controller}, {self.mode}, seed {self.seed}, "
                  f"{self.duration:g} s) on ROS_DOMAIN_ID={self.domain}, {where}"
                  f"; output in {self.out}", file=sys.stderr, flush=True)

    # -- to the end -------------------------------------------------------------
    def supervise(self) -> None:
        """Spin until the run is over; a dead process, a node's fault, a tripped host
        guard or a stall ends it with one line."""
        from telerehab_common.ros.graph_guard import is_graph_fault
        from telerehab_common.ros.node_main import NodeExit
        monitor, opts, guard = self.monitor, self.opts, self.guard
        while True:
            if guard is not None and guard.tripped:
                for c in self.children:     # the plants first: zero torque before anything else
                    if c.has_plant:
                        c.signal(signal.SIGINT)
                at = ("" if monitor.started_wall is None else
                      f" ({guard.tripped_at - monitor.started_wall:.1f} s after the start)")
                raise RunError(guard.reason + at)
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except NodeExit as done:
                if done.code:
                    if is_graph_fault(done):
                        self._hand_over()
                    raise RunError(f"node failed: {done.reason}") from None
            for c in self.children:
                rc = c.proc.poll()
                if rc is not None:
                    c.thread.join(timeout=1.0)  # let the output thread drain the last lines
                    raise RunError(c.exit_reason(rc))
            if monitor.started_wall is not None:
                if self.cpu0 is None:
                    self.cpu0 = _cpu_seconds(self.children)
                self.progress.update(monitor.sim_time, time.monotonic() - monitor.started_wall,
                                     monitor.rtf)
            if self._over():
                return
            if monitor.started_wall is None:
                if time.monotonic() - self.wall0 > opts.stall_timeout + 60.0:
                    raise RunError("the run did not start "
                                   "(plant never published /telerehab/start)")
            elif time.monotonic() - monitor.last_progress > opts.stall_timeout:
                raise RunError(f"no progress for {opts.stall_timeout:g} s at t = "
                               f"{monitor.sim_time:.2f} s simulated")

    def _hand_over(self) -> None:
        """This supervisor found a graph fault: the nodes hand the run's start to the other
        graph before they stop (graph_guard.hand_over_start), so that it stops too. Once
        time runs only: a node still starting has published no start (and would not take
        the signal yet)."""
        from telerehab_common.ros.graph_guard import HAND_OVER_SIGNAL, hand_over_start
        if self.monitor.started_wall is None:
            return
        for c in self.children:
            c.signal(HAND_OVER_SIGNAL)
        if self.composed:
            hand_over_start(self.composed)

    def _over(self) -> bool:
        """The slave site: its plant finished; otherwise the final score is in (and the
        plant finished, or has been silent for 5 s)."""
        monitor = self.monitor
        if self.slave:
            return monitor.plant_stats is not None
        if monitor.score is not None and (
                monitor.plant_stats is not None or time.monotonic() - monitor.last_progress > 5.0):
            return True
        if (monitor.score is None and monitor.plant_stats is not None
                and time.monotonic() - monitor.last_progress > 15.0):
            raise RunError("the plant finished but the evaluator published no final score "
                           "(it did not receive every sample)")
        return False

    def finish(self) -> None:
        self.progress.update(self.duration, time.monotonic() - self.monitor.started_wall,
                             self.monitor.rtf)
        if self.link is not None:
            _finish_barrier(self.executor, self.link, self.site)
        self.cpu = _cpu_seconds(self.children)
        self.subscribers = {t: self.monitor.node.count_subscribers(t)   # (scripts/benchmark.py)
                            for t in topics_of(self.sc.nodes, PUBLISHERS)}
        self.finished = True

    def close(self) -> None:
        import rclpy
        set_normal_scheduler()         # (site/compose realtime raised this process itself)
        self.progress.close()
        # (a tripped guard keeps them demoted)
        _stop_children(self.children, fault=not self.finished,
                       started=self.monitor is not None and self.monitor.started_wall is not None)
        if self.guard is not None:
            self.guard.stop()
        for node in self.composed:
            self.executor.remove_node(node)
            node.destroy_node()
        if self.monitor is not None:
            self.monitor.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)

    # -- the result -------------------------------------------------------------
    def report(self) -> dict:
        if self.slave:
            return self._slave_report()
        return self._metrics()

    def _slave_report(self) -> dict:
        plant = self.monitor.plant_stats or {}
        report = {"scenario": self.sc.name, "mode": self.mode, "site": self.link.report(),
                  "run": {"domain_id": self.domain, "plant": plant}}
        (self.out / "site.json").write_text(json.dumps(dict(report["site"], plant=plant),
                                                       indent=2) + "\n")
        report["out"] = str(self.out)
        return report

    def _metrics(self) -> dict:
        """metrics.json from the evaluator's final Score, checked against the samples the
        run had to have; the bag and its figures."""
        sc, out, score = self.sc, self.out, self.monitor.score
        joints = [{k: _jsonable(v) for k, v in (
            ("name", j.name), ("xi_max_deg", j.xi_max_deg), ("xi_rmse_deg", j.xi_rmse_deg),
            ("q_imp_max_deg", j.q_imp_max_deg), ("q_imp_min_deg", j.q_imp_min_deg),
            ("tp_max_nm", j.tp_max_nm), ("tp_rmse_nm", j.tp_rmse_nm),
            ("region_e_start_s", j.region_e_start_s), ("region_f_start_s", j.region_f_start_s),
            ("samples", int(j.samples)))} for j in score.joints]
        expected = int(round(self.duration / self.values["master_plant"]["period"]))
        metrics = {"scenario": sc.name, "case": self.opts.case, "controller": score.controller,
                   "strategy": score.strategy,
                   "mode": score.mode, "seed": int(score.seed), "duration_s": score.duration_s,
                   "joints": joints,
                   "regions": _regions(score),
                   "rejected_samples": int(score.rejected_samples),
                   "unscored_samples": int(score.unscored_samples),
                   "missing_samples": missing_samples(expected, joints,
                                                      int(score.unscored_samples)),
                   "run": {"compose": self.layout, "domain_id": self.domain,
                           "run_id": self.opts.run_id, "samples_expected": expected,
                           "plant": self.monitor.plant_stats or {},
                           "cpu_us_per_sample": _cpu_per_sample(self.cpu0, self.cpu,
                                                                self.monitor.plant_stats),
                           "subscribers": self.subscribers},
                   "channel": self.monitor.channel,
                   "thesis": sc.launcher.get("thesis", "")}
        if (self.mode == "lockstep" and joints
                and joints[0]["samples"] + metrics["unscored_samples"] != expected):
            raise RunError(f"evaluator scored {joints[0]['samples']} samples"
                           f" (+{metrics['unscored_samples']} unusable), expected {expected}")
        if self.link is not None:
            metrics["site"] = self.link.report()
            (out / "site.json").write_text(json.dumps(metrics["site"], indent=2) + "\n")
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        metrics["out"] = str(out)
        if RECORDER in sc.nodes:
            metrics["bag"] = str(out / "bag")
            if self.opts.plot:
                _plot(out)
        return metrics


def _plot(out: Path) -> None:
    """The run's figures into DIR/plots; a figure that cannot be drawn is a warning (the
    run and its bag stand)."""
    from telerehab_eval.bag import BagError
    from telerehab_eval.plots import plot_bag
    try:
        plot_bag(out / "bag", out / "plots")
    except BagError as exc:
        _say(f"warning: no plots: {exc}")


def _say(text: str) -> None:
    print(f"telerehab: {text}", file=sys.stderr, flush=True)


def _handshake(executor, link, site, scenario: str) -> None:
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


def _finish_barrier(executor, link, site) -> None:
    """Keep this site's nodes up until the peer site has finished too (the master's channel
    still feeds the slave's last samples), at most ``finish_timeout``."""
    link.state = "done"
    link.send()
    end = time.monotonic() + site.finish_timeout
    while time.monotonic() < end and not link.peer_done() and not link.watch.lost:
        executor.spin_once(timeout_sec=0.05)
    if not link.peer_done():
        _say(f"the {site.peer_role} site did not report its end "
             f"({'lost' if link.watch.lost else 'timeout'}); stopping")


def clip_warnings(channel: dict) -> list[str]:
    """One line per channel stream whose delays were clipped to its maximum (the run did
    not have the delay its parameters asked for)."""
    return [f"channel {stream}: {st['clipped']} of {st['received']} delays clipped to its "
            f"maximum ({'every sample' if st['clipped'] >= st['received'] else 'some samples'}"
            "): the run did not have the delay it was given"
            for stream, st in sorted(channel.items()) if st.get("clipped")]


def missing_samples(expected: int, joints: list[dict], unscored: int) -> int:
    """Samples of the run the evaluator neither scored nor counted as unusable (a realtime
    run's evaluator may not get every sample: 4797 of 5000 scored, unscored_samples 0)."""
    scored = min((j["samples"] for j in joints), default=0)
    return max(0, expected - scored - unscored)


def format_table(m: dict) -> str:
    lines = [f"{m['scenario']}  controller={m['controller']}  strategy={m['strategy']}  "
             f"mode={m['mode']}  seed={m['seed']}  {m['duration_s']:g} s",
             f"{'joint':<10}{'xi_max [deg]':>14}{'xi_rmse [deg]':>15}{'q_imp max [deg]':>17}"
             f"{'q_imp min [deg]':>17}"]
    bilateral = any(j.get("tp_max_nm") is not None for j in m["joints"])
    if bilateral:
        lines[-1] += f"{'TP_max [Nm]':>13}{'TP_RMSE [Nm]':>14}{'E start [s]':>13}{'F start [s]':>13}"

    def num(x, spec):
        return "-" if x is None else format(x, spec)
    for j in m["joints"]:
        line = (f"{j['name']:<10}{j['xi_max_deg']:>14.3f}{j['xi_rmse_deg']:>15.3f}"
                f"{j['q_imp_max_deg']:>17.2f}{j['q_imp_min_deg']:>17.2f}")
        if bilateral:
            line += (f"{num(j['tp_max_nm'], '.3f'):>13}{num(j['tp_rmse_nm'], '.3f'):>14}"
                     f"{num(j['region_e_start_s'], '.1f'):>13}{num(j['region_f_start_s'], '.3f'):>13}")
        lines.append(line)
    if m.get("missing_samples"):
        lines.append(f"warning: {m['missing_samples']} of {m['run']['samples_expected']} "
                     "samples were never scored nor counted unusable (they did not reach "
                     "the evaluator complete); the scores cover the others")
    if m.get("rejected_samples") or m.get("unscored_samples"):
        lines.append(f"warning: {m.get('rejected_samples', 0)} samples rejected by the controller "
                     f"(zero command, scored with q_d,imp held), {m.get('unscored_samples', 0)} "
                     "unusable (not scored)")
    for line in clip_warnings(m.get("channel") or {}):
        lines.append(f"warning: {line}")
    plant = m.get("run", {}).get("plant", {})
    if plant:
        line = (f"wall {plant.get('wall_time_s', float('nan')):.1f} s, "
                f"{plant.get('steps_per_s', 0):.0f} steps/s, "
                f"real-time factor {plant.get('real_time_factor', 0):.2f}")
        if "jitter_p99_ms" in plant:
            line += (f"; loop period {plant['period_mean_ms']:.3f} ms mean, "
                     f"jitter p99 {plant['jitter_p99_ms']:.3f} ms, max {plant['jitter_max_ms']:.3f} ms, "
                     f"late ticks {plant.get('late_ticks', 0)}")
        lines.append(line)
    if m.get("thesis"):
        lines.append(f"thesis: {m['thesis']}")
    return "\n".join(lines)
