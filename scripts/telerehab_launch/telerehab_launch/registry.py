"""Node kinds the launcher can start: package, executable, class and parameter table."""
from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

__all__ = ["NodeKind", "NODES", "specs_of", "node_class", "check_buildable", "ros_args"]


@dataclass(frozen=True)
class NodeKind:
    package: str
    executable: str
    module: str
    cls: str
    params: str          # attribute of ``module`` holding the ParamSpec tuple
    sim_time: bool = True  # takes /clock in lockstep (the plant publishes it)
    builder: str = ""      # "module:function" that builds the node's law from its values


NODES = {
    "master_plant": NodeKind("telerehab_plant", "master_plant", "telerehab_plant.master_plant_node",
                             "MasterPlantNode", "NODE_PARAMS", sim_time=False,
                             builder="telerehab_plant.config:build_master_plant"),
    "master_controller": NodeKind("telerehab_control", "controller",
                                  "telerehab_control.controller_node", "ControllerNode",
                                  "CONTROLLER_PARAMS",
                                  builder="telerehab_control.config:build_controller"),
    "reference": NodeKind("telerehab_control", "reference", "telerehab_control.reference_node",
                          "ReferenceNode", "REFERENCE_PARAMS",
                          builder="telerehab_control.config:build_trajectory"),
    "evaluator": NodeKind("telerehab_eval", "evaluator", "telerehab_eval.evaluator_node",
                          "EvaluatorNode", "EVAL_PARAMS"),
    # bilateral graph (issue #3)
    "synthesis": NodeKind("telerehab_control", "synthesis", "telerehab_control.synthesis_node",
                          "SynthesisNode", "SYNTHESIS_PARAMS",
                          builder="telerehab_control.config:build_synthesis"),
    "channel": NodeKind("telerehab_channel", "channel", "telerehab_channel.channel_node",
                        "ChannelNode", "CHANNEL_PARAMS",
                        builder="telerehab_channel.config:build_streams"),
    "slave_plant": NodeKind("telerehab_plant", "slave_plant", "telerehab_plant.slave_plant_node",
                            "SlavePlantNode", "NODE_PARAMS", sim_time=False,
                            builder="telerehab_plant.config:build_master_plant"),
    "slave_controller": NodeKind("telerehab_control", "controller",
                                 "telerehab_control.controller_node", "ControllerNode",
                                 "CONTROLLER_PARAMS",
                                 builder="telerehab_control.config:build_controller"),
    # recording (issue #4): added by the launcher to every run unless --no-record
    "recorder": NodeKind("telerehab_eval", "recorder", "telerehab_eval.recorder_node",
                         "RecorderNode", "RECORDER_PARAMS", sim_time=False),
    "therapist": NodeKind("telerehab_plant", "therapist", "telerehab_plant.therapist_node",
                          "TherapistNode", "THERAPIST_PARAMS"),
}


def specs_of(name: str):
    kind = NODES[name]
    return getattr(import_module(kind.module), kind.params)


def check_buildable(name: str, values: dict) -> None:
    """Build the node's plant/law/trajectory once, so that joint-count mismatches and
    other cross-parameter errors are reported before any process starts."""
    kind = NODES[name]
    if kind.builder:
        module, func = kind.builder.split(":")
        getattr(import_module(module), func)(values)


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
