"""In-process run of a single-system scenario: the same laws, no middleware. No ROS.

Used to cross-check the DDS graph (a lockstep run must give bit-identical metrics, since
both build the plant, the controller and the reference from the same parameters and
feed the law the same numbers in the same order) and for quick parameter studies.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from telerehab_common.timing import SampleGrid
from telerehab_common.core import Host
from telerehab_common.process import collector_frozen
from telerehab_control.controller_core import ControllerCore, complete_sample
from telerehab_control.config import CONTROLLER_PARAMS, REFERENCE_PARAMS, build_controller, build_trajectory
from telerehab_control.reference_core import ReferenceCore
from telerehab_eval.config import EVAL_PARAMS
from telerehab_eval.evaluator_core import EvaluatorCore
from telerehab_eval.regions import reference_timing
from telerehab_eval.metrics import longest_run_s
from telerehab_plant.config import PLANT_NODE_PARAMS, build_master_plant
from telerehab_plant.plant_core import PlantCore, PlantFault
from telerehab_common.spec import resolve

__all__ = ["simulate_single", "resolve_single", "section", "ReferenceFeed"]


def section(scenario, node: str, table) -> dict:
    """Checked values of one node's section of a scenario (its own and the global ones);
    parameters outside ``table`` (another node kind's) are left out."""
    known = {s.name for s in table}
    given = {k: v for k, v in scenario.values_for(node).items() if k in known}
    if node == "evaluator":     # the regions of the reference's motion (as the launcher)
        given.update(reference_timing(scenario.values_for("reference")))
    return resolve(table, given, node)


def resolve_single(scenario) -> tuple[dict, dict, dict]:
    """Checked values of the plant, controller and reference sections of a scenario."""
    return (section(scenario, "master_plant", PLANT_NODE_PARAMS),
            section(scenario, "master_controller", CONTROLLER_PARAMS),
            section(scenario, "reference", REFERENCE_PARAMS))


class ReferenceFeed:
    """The reference node's chunks (ReferenceCore), handed to a controller core as the
    graph's controller gets them: ahead of the samples that use them."""

    def __init__(self, values: dict, trajectory):
        self.core = ReferenceCore(values, trajectory)
        self.core.start(0)
        self.ahead: dict[int, object] = {}

    def feed(self, stamp: int, controller: ControllerCore):
        """(the reference of sample ``stamp``, the controller's outputs so far)."""
        outputs = []
        for chunk in self.core.ahead(stamp):
            outputs += controller.reference(chunk)
            self.ahead.update(chunk)
        return self.ahead.pop(stamp), outputs


@collector_frozen()
def simulate_single(scenario, record: bool = False, command_delay: int = 0) -> dict:
    """Run a loaded scenario's plant/controller/reference loop; returns metrics (and traces).

    ``command_delay`` holds each command back by that many samples (0 = the lockstep
    graph's loop), to study how much loop delay a scenario tolerates.
    """
    pv, cv, rv = resolve_single(scenario)
    ev = section(scenario, "evaluator", EVAL_PARAMS)
    if cv["tau_net_source"] == "topic":
        raise ValueError("master_controller.tau_net_source 'topic': no node of the "
                         "single-system graph publishes /master/tau_net")
    plant, law = build_master_plant(pv), build_controller(cv)
    reference = ReferenceFeed(rv, build_trajectory(rv))
    grid = SampleGrid.of(0, pv["period"])
    clock = {"now": 0}
    host = Host.collecting(lambda: clock["now"])
    core = ControllerCore({**cv, "mode": "lockstep"}, law, host)
    evaluator = EvaluatorCore({**ev, "telepresence": False}, host)
    plant_core = PlantCore({**pv, "mode": "lockstep"}, plant, host, "/master/command")
    core.start(0)
    evaluator.start(0)
    plant_core.begin(0)
    fault_plant = ""
    trace = []
    saturated = []                       # each sample's saturated flag (the sweep's lock-up)
    pending = deque(np.zeros(len(pv["joint_names"])) for _ in range(command_delay))
    for k in range(grid.steps(pv["duration"])):
        t = grid.time(k)
        m = plant.measure()
        clock["now"] = stamp = grid.stamp(k)
        ref, fed = reference.feed(stamp, core)
        step = complete_sample(fed + core.sample(stamp, m.position, m.velocity,
                                                 m.human_torque)).step
        evaluator.sample(stamp, {"q": m.position, "q_imp": (step.position_impedance, False)})
        if record:
            trace.append(np.concatenate([[t], m.position, step.position_impedance, ref.position,
                                         m.human_torque, step.command]))
        saturated.append(step.saturated)
        pending.append(step.command)
        try:
            plant_core.command(stamp, pending.popleft())
        except PlantFault as fault:          # a joint past its hard stops ends the run
            fault_plant = str(fault)
            break
    out = {"joints": evaluator.joints(), "regions": evaluator.regions(), "fault": law.fault, "fault_plant": fault_plant,
           "saturated_s": [longest_run_s(saturated, grid.period)]}
    if record:
        out["trace"] = np.array(trace)
    return out
