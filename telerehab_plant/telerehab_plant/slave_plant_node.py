"""Slave plant node: the therapist's exoskeleton or QUBE (eq. 4.2) on the slave site.

The plant node of master_plant_node.py on /slave/...: it takes the epoch from the master's
/telerehab/start (it owns neither the epoch nor /clock) and, besides its command, the
therapist torque tau_t (/slave/therapist_torque, ``therapist_topic``), which the plant
core (plant_core.PlantCore) joins by sample in lockstep and holds while fresh in realtime.
"""
from __future__ import annotations

from telerehab_common.ros.node_main import run_node

from .master_plant_node import NODE_PARAMS, MasterPlantNode

__all__ = ["SlavePlantNode", "NODE_PARAMS", "main"]


class SlavePlantNode(MasterPlantNode):
    SITE = "slave"

    def __init__(self, name: str = "slave_plant", **kwargs):
        super().__init__(name, **kwargs)


def main(args=None) -> int:
    return run_node(SlavePlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
