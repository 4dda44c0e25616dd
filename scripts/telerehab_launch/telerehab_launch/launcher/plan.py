"""A run's plan, before any process starts: its options, the scenario's parameters (the
options and ``--set`` lines applied, validated), the size check, the output folder with
params.yaml, and the domain and discovery settings. Every refusal here is a RunInputError
(exit 2): nothing has run.
"""
from __future__ import annotations

import os
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from telerehab_common.identity import PUBLISHERS, topics_of
from telerehab_common.spec import ParamError, check_value
from telerehab_eval.regions import reference_timing
from telerehab_eval.relay_core import relay_topic

from ..outdir import OutputError, claim_folder
from ..registry import NODES, specs_of, validate
from ..scenario import GLOBAL, Scenario, ScenarioError, load, parse_set
from ..site import SITE_NODES
from .errors import RunError, RunInputError
from .estimate import check_size
from .layout import LAUNCHER_NODE, RECORDER, RELAY, RELAYS, default_layout

__all__ = ["RunOptions", "Plan", "prepare", "claim_output", "RUN_OUTPUT", "run_id",
           "free_domain_id"]

_PLANT_TOPICS = ("/master/joint_states", "/master/human_torque", "/slave/joint_states",
                 "/slave/human_torque")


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
    observers: list[str] = field(default_factory=list)   # readers time waits for (--view)
    # never all digits: a ROS parameter file would read "155047994e70" as a float
    run_id: str = field(default_factory=lambda: f"run-{uuid.uuid4().hex[:12]}")

    @property
    def launcher_node(self) -> str:
        return self.site.launcher_node if self.site is not None else LAUNCHER_NODE


class Plan:
    """One run's plan, in named steps: the validated scenario and its values, the layout and
    the nodes this host starts, the size check, the output folder (params.yaml written) and
    the environment of the domain (this process's and its children's)."""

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
        check_size(self)
        self.out = self._output_folder()
        self.domain, self.env = self._environment()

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
            domain = opts.domain_id if opts.domain_id is not None else free_domain_id()
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
        return domain, dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
                            RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] {message}")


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
    if run_id(opts):
        sc.set(GLOBAL, "run_id", run_id(opts))
    others = [n for n in sc.nodes if n != "master_plant"] + [opts.launcher_node]
    sc.set("master_plant", "expected_nodes", others)
    if RECORDER in sc.nodes:     # time starts once the recorder listens to the plants
        recorded = [t for t in _PLANT_TOPICS if t in sc.get(RECORDER, "topics")]
        slave_site = opts.site is not None and opts.site.role == "slave"
        for plant in ("master_plant",) if slave_site else ("master_plant", "slave_plant"):
            # (a slave site does not know whether the master site records: its plant
            # starts on the master's epoch, which the master plant sends once the recorder
            # listens to every plant topic of the graph)
            mine = _plant_share(plant, recorded)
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
    _observers(sc, opts)
    return sc, validate(sc)


def _plant_share(plant: str, topics: list[str]) -> list[str]:
    """The plant topics a plant waits for its readers on: the master plant all of them (it
    sees the whole graph and gives the epoch), the slave plant its own."""
    return [t for t in topics if plant == "master_plant" or t.startswith("/slave/")]


def _observers(sc: Scenario, opts: RunOptions) -> None:
    """The readers started before the run (its ``--view``, or the ``observer_nodes`` given
    to a plant with --set, which then count for both plants): each plant starts time once
    they are subscribed to its samples (the master plant: both plants' topics; the slave
    plant: its own), as it waits for the recorder, so they miss none of the first samples
    to discovery."""
    ours = set(topics_of(sc.nodes, PUBLISHERS, sc.get))
    plants = [p for p in ("master_plant", "slave_plant") if p in sc.nodes]
    names: list[str] = []
    for given in [sc.get(p, "observer_nodes") or [] for p in plants] + [opts.observers]:
        names += [x for x in given if x and x not in names]
    for plant in plants:
        topics = _plant_share(plant, [t for t in _PLANT_TOPICS if t in ours])
        if names and topics:
            sc.set(plant, "observer_nodes", names)
            sc.set(plant, "observed_topics", topics)


def _recorded_topics(sc: Scenario) -> list[str]:
    """The recorder's topics: those of the graph's topic map that the scenario's nodes
    publish (so a single-system bag holds no empty slave topics, and no feedback torque
    when the channel does not send it)."""
    from telerehab_eval.recorder_topics import DEFAULT_TOPICS
    ours = set(topics_of(sc.nodes, PUBLISHERS, sc.get))
    return [t for t in DEFAULT_TOPICS if t not in PUBLISHERS or t in ours]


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


def run_id(opts: RunOptions) -> str:
    """The run id the nodes check /telerehab/start against. A slave site cannot know the
    master site's id before the master plant announces it: its nodes take the first run
    and refuse any other (telerehab_common.identity.StartCheck)."""
    slave = opts.site is not None and opts.site.role == "slave"
    return "" if slave else opts.run_id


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
    spec = next(s for s in specs_of(node) if s.name == name)
    return check_value(spec, sc.get(node, name, spec.default), node)


def free_domain_id() -> int:
    # 1..100 by process id: parallel runs of one machine rarely collide; --domain-id wins
    return 1 + os.getpid() % 100
