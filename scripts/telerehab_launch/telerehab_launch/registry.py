"""Node kinds the launcher can start: package, executable, class and parameter table."""
from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module

__all__ = ["NodeKind", "NODES", "specs_of", "node_class"]


@dataclass(frozen=True)
class NodeKind:
    package: str
    executable: str
    module: str
    cls: str
    params: str          # attribute of ``module`` holding the ParamSpec tuple
    sim_time: bool = True  # takes /clock in lockstep (the plant publishes it)


NODES = {
    "master_plant": NodeKind("telerehab_plant", "master_plant", "telerehab_plant.master_plant_node",
                             "MasterPlantNode", "NODE_PARAMS", sim_time=False),
    "master_controller": NodeKind("telerehab_control", "controller",
                                  "telerehab_control.controller_node", "ControllerNode",
                                  "CONTROLLER_PARAMS"),
    "reference": NodeKind("telerehab_control", "reference", "telerehab_control.reference_node",
                          "ReferenceNode", "REFERENCE_PARAMS"),
    "evaluator": NodeKind("telerehab_eval", "evaluator", "telerehab_eval.evaluator_node",
                          "EvaluatorNode", "EVAL_PARAMS"),
}


def specs_of(name: str):
    kind = NODES[name]
    return getattr(import_module(kind.module), kind.params)


def node_class(name: str):
    kind = NODES[name]
    return getattr(import_module(kind.module), kind.cls)
