"""Node kinds the launcher can start: package, executable, class and parameter table.

The parameter tables live in ROS-free modules (``params``: "module:ATTRIBUTE"), so that
:func:`specs_of`, :func:`check_names` and :func:`validate` run where rclpy is not
importable (the in-process engine and a sweep's workers); only :func:`node_class` imports a
node module."""
from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

from telerehab_common.spec import ParamError, resolve

__all__ = ["NodeKind", "NODES", "specs_of", "node_class", "check_buildable", "check_names",
           "validate",
           "ros_args"]


@dataclass(frozen=True)
class NodeKind:
    package: str
    executable: str
    module: str
    cls: str
    params: str          # "module:ATTRIBUTE" of the ParamSpec tuple, in a ROS-free module
    sim_time: bool = True  # takes /clock in lockstep (the plant publishes it)
    builder: str = ""      # "module:function" that builds the node's law from its values


def _kind(package: str, executable: str, params: str, builder: str = "",
          sim_time: bool = True) -> NodeKind:
    """The kind of executable ``executable`` of ``package``: its class ``<Executable>Node``
    in module ``<package>.<executable>_node``; ``params`` "module:ATTRIBUTE" below
    ``package`` (default module ``config``); ``builder`` "[module:]function" likewise."""
    cls = "".join(word.title() for word in executable.split("_")) + "Node"

    def below(name: str) -> str:        # "[module:]NAME" -> "<package>.<module>:NAME"
        module, _, attr = name.rpartition(":")
        return f"{package}.{module or 'config'}:{attr}"
    return NodeKind(package, executable, f"{package}.{executable}_node", cls, below(params),
                    sim_time=sim_time, builder=builder and below(builder))


_PLANT = dict(params="PLANT_NODE_PARAMS", builder="build_master_plant", sim_time=False)
_CONTROLLER = _kind("telerehab_control", "controller", "CONTROLLER_PARAMS", "build_controller")
_RELAY = dict(params="relay_core:RELAY_PARAMS", sim_time=False)

NODES = {
    "master_plant": _kind("telerehab_plant", "master_plant", **_PLANT),
    "master_controller": _CONTROLLER,
    "reference": _kind("telerehab_control", "reference", "REFERENCE_PARAMS", "build_trajectory"),
    "evaluator": _kind("telerehab_eval", "evaluator", "EVAL_PARAMS"),
    # bilateral graph (issue #3)
    "synthesis": _kind("telerehab_control", "synthesis", "SYNTHESIS_PARAMS", "build_synthesis"),
    "channel": _kind("telerehab_channel", "channel", "CHANNEL_PARAMS", "build_streams"),
    "slave_plant": _kind("telerehab_plant", "slave_plant", **_PLANT),
    "slave_controller": _CONTROLLER,
    # recording (issue #4): added by the launcher to every run unless --no-record
    "recorder": _kind("telerehab_eval", "recorder", "recorder_core:RECORDER_PARAMS",
                      sim_time=False),
    # the sites' relays of their recorded topics (issue #20): added by the launcher
    "record_relay": _kind("telerehab_eval", "record_relay", **_RELAY),
    "master_record_relay": _kind("telerehab_eval", "record_relay", **_RELAY),
    "therapist": _kind("telerehab_plant", "therapist", "therapist_config:THERAPIST_PARAMS",
                       "therapist_config:therapist_config"),
}


def specs_of(name: str):
    """The ParamSpec table of node ``name``, from its ROS-free module."""
    module, attr = NODES[name].params.split(":")
    return getattr(import_module(module), attr)


def check_buildable(name: str, values: dict) -> None:
    """Build the node's plant/law/trajectory once, so that joint-count mismatches and
    other cross-parameter errors are reported before any process starts."""
    kind = NODES[name]
    if kind.builder:
        module, func = kind.builder.split(":")
        getattr(import_module(module), func)(values)


def check_names(sc) -> None:
    """The names half of :func:`validate`: every node known and every parameter a node is
    given in its ParamSpec table, refused with validate's own line (values unchecked)."""
    from .scenario import ScenarioError
    unknown = [n for n in sc.nodes if n not in NODES]
    if unknown:
        raise ScenarioError(f"scenario '{sc.name}': unknown node '{unknown[0]}' "
                            f"(known: {', '.join(NODES)})")
    for node in sc.nodes:
        table = specs_of(node)
        known = {s.name for s in table}
        stray = {k: v for k, v in sc.params.get(node, {}).items() if k not in known}
        if stray:
            resolve(table, stray, owner=node, strict=True)   # raises the strict line


def validate(sc) -> dict[str, dict]:
    """The one parameter check of every command that starts nodes or engines (run, site,
    sweep, reproduce): each node of the loaded scenario ``sc`` known, its parameters against
    its ParamSpec table (an unknown NODE.PARAM is refused, naming the known ones) and its
    law built once. Returns the resolved values per node; raises ScenarioError or
    ParamError (one line). The scenario's values are retyped as checked (Scenario.retype)."""
    check_names(sc)
    values = sc.validate({n: specs_of(n) for n in sc.nodes})
    sc.retype(values)        # the nodes load each value in the type they declare
    for name in sc.nodes:
        try:
            check_buildable(name, values[name])
        except ParamError as exc:
            raise ParamError(f"{name}.{exc}") from None
        except ValueError as exc:
            raise ParamError(f"{name}: {exc}") from None
    return values


def node_class(name: str):
    kind = NODES[name]
    return getattr(import_module(kind.module), kind.cls)


def ros_args(name: str, params_file, mode: str) -> list[str]:
    """The ROS arguments of node ``name`` in a run: its name, the run's parameter file and,
    for a sim-time node in lockstep, use_sim_time."""
    args = ["--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file)]
    if NODES[name].sim_time and mode == "lockstep":
        args += ["-p", "use_sim_time:=true"]
    return args
