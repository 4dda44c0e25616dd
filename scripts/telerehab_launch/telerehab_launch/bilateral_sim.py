"""In-process bilateral run: the bilateral graph's cores in one loop, no middleware.

The nodes' own per-sample cores - ControllerCore (master and slave), SynthesisCore,
ChannelCore (the channel node's streams: delay law with its clip, loss model, reorder
policy, floored at one period as in lockstep), TherapistCore and EvaluatorCore - are wired
in the graph's data flow and fed each sample whole, with the scenario sections the nodes
read; only the plants are stepped here, as the plant node steps them in lockstep. So a
lockstep graph run gives the same metrics to the last bit
(tests/integration/test_bilateral_graph.py), and the loop honours every parameter the
cores honour. Per sample k (period dt):

  master:   the reference node's chunks reach the master controller ahead of time
            (ReferenceFeed); tau_p(k) measured; tau_refl(k) = the s2m stream's output for sample k (zero
            before anything arrived); the synthesis gives tau_net (5.52-5.54, region E
            only); the master controller tracks q_d with it (its ``tau_net_source``).
  slave:    the m2s output for sample k carries the newest master sample that arrived by
            t_k (before the first arrival the slave holds its first position); the
            therapist (4.19) acts on its q_desL; the slave controller tracks it with the
            measured tau_t as feedforward; the slave plant integrates with tau_t.
A therapist source other than ``integral`` (a human on a device) and a slave
``tau_net_source: topic`` (nobody publishes /slave/tau_net) are refused with one line.
It is also the fast path of the range sweep.
"""
from __future__ import annotations

import numpy as np

from telerehab_channel.channel_core import ChannelCore
from telerehab_channel.config import CHANNEL_PARAMS, build_streams
from telerehab_common.core import Host
from telerehab_common.process import collector_frozen
from telerehab_common.timing import SampleGrid
from telerehab_control.config import (CONTROLLER_PARAMS, REFERENCE_PARAMS, SYNTHESIS_PARAMS,
                                      build_controller, build_synthesis, build_trajectory)
from telerehab_control.controller_core import ControllerCore, complete_sample
from telerehab_control.reference import Sample
from telerehab_control.synthesis_core import SynthesisCore
from telerehab_eval.config import EVAL_PARAMS
from telerehab_eval.evaluator_core import EvaluatorCore
from telerehab_eval.metrics import longest_run_s
from telerehab_plant.config import PLANT_NODE_PARAMS, build_master_plant, build_slave_plant
from telerehab_plant.plant_core import PlantCore, PlantFault
from telerehab_plant.therapist_config import THERAPIST_PARAMS, therapist_config
from telerehab_plant.therapist_core import SAME_AS_STATE, TherapistCore

from .simulate import ReferenceFeed, section

__all__ = ["BILATERAL_NODES", "simulate_bilateral", "resolve_bilateral"]

BILATERAL_NODES = ("master_plant", "master_controller", "reference", "synthesis", "channel",
                   "slave_plant", "slave_controller", "therapist", "evaluator")


def resolve_bilateral(scenario) -> dict:
    tables = {"master_plant": PLANT_NODE_PARAMS, "slave_plant": PLANT_NODE_PARAMS,
              "master_controller": CONTROLLER_PARAMS, "slave_controller": CONTROLLER_PARAMS,
              "reference": REFERENCE_PARAMS, "synthesis": SYNTHESIS_PARAMS,
              "channel": CHANNEL_PARAMS, "therapist": THERAPIST_PARAMS, "evaluator": EVAL_PARAMS}
    return {node: section(scenario, node, table) for node, table in tables.items()}


def _outputs(emits, into: dict) -> None:
    """Keep each stream's outputs by receiver sample, into[prefix][stamp] (statistics are
    the node's)."""
    for e in emits:
        if e.kind == "output":
            into[e.prefix][e.stamp_ns] = e.output


def _check_sources(v: dict) -> None:
    """Refuse what the in-process loop cannot play, with one line."""
    if v["therapist"]["source"] != "integral":
        raise ValueError(f"therapist.source '{v['therapist']['source']}': in-process runs "
                         "take the integral therapist model only (a device needs the graph)")
    if v["slave_controller"]["tau_net_source"] == "topic":
        raise ValueError("slave_controller.tau_net_source 'topic': no node of the bilateral "
                         "graph publishes /slave/tau_net")


@collector_frozen()
def simulate_bilateral(scenario, record: bool = False) -> dict:
    """Run a loaded bilateral scenario in process; returns the metrics (and traces)."""
    v = resolve_bilateral(scenario)
    pm, cm, ref_v = v["master_plant"], v["master_controller"], v["reference"]
    n = len(pm["joint_names"])
    master, law_m = build_master_plant(pm), build_controller(cm)
    reference = ReferenceFeed(ref_v, build_trajectory(ref_v))
    slave, law_s = build_slave_plant(v["slave_plant"], v["slave_plant"]["seed"]), build_controller(v["slave_controller"])
    synth = build_synthesis(v["synthesis"])
    grid = SampleGrid.of(0, pm["period"])
    dt = grid.period
    n_steps = grid.steps(pm["duration"])
    m2s_out: dict = {}                 # receiver sample -> the stream's Output
    s2m_out: dict = {}
    _check_sources(v)
    cfg = therapist_config(v["therapist"])
    clock = {"now": 0}
    host = Host.collecting(lambda: clock["now"])
    core_m = ControllerCore({**cm, "mode": "lockstep"}, law_m, host)
    core_s = ControllerCore({**v["slave_controller"], "mode": "lockstep"}, law_s, host)
    core_syn = SynthesisCore({**v["synthesis"], "mode": "lockstep"}, synth, host)
    core_th = TherapistCore({**v["therapist"], "mode": "lockstep"}, cfg, cfg.integral(), host)
    channel = ChannelCore({**v["channel"], "mode": "lockstep"}, build_streams(v["channel"]), host)
    for core in (core_m, core_s, core_syn, core_th):
        core.start(0)
    started = channel.start(0)
    outputs = {"m2s": m2s_out, "s2m": s2m_out}
    _outputs(started, outputs)
    topic_m = cm["tau_net_source"] == "topic"
    evaluator = EvaluatorCore(v["evaluator"], host)
    evaluator.start(0)
    plant_m = PlantCore({**pm, "mode": "lockstep"}, master, host, "/master/command")
    plant_s = PlantCore({**v["slave_plant"], "mode": "lockstep"}, slave, host, "/slave/command",
                        "/slave/therapist_torque")
    plant_m.begin(0)
    plant_s.begin(0)
    fault_plant = ""
    zero = np.zeros(n)
    trace = []
    saturated: tuple[list, list] = ([], [])   # each sample's saturated flag, master/slave
    for k in range(n_steps):
        t, stamp = grid.time(k), grid.stamp(k)
        # --- master site
        mm = master.measure()
        clock["now"] = stamp
        # the master's velocity is the port variable of the s2m output (passivity: tdpa)
        _outputs(channel.master_port(stamp, mm.velocity), outputs)
        out = s2m_out.pop(stamp)
        refl = zero if out.item is None else np.asarray(out.item, dtype=float)
        ((_, net),) = core_syn.sample(stamp, mm.human_torque, refl)
        ref, fed = reference.feed(stamp, core_m)
        given = {"tau_net": net} if topic_m else {}
        o_m = complete_sample(fed + core_m.sample(stamp, mm.position, mm.velocity,
                                                  mm.human_torque, **given))
        st_m = o_m.step
        parts = {"q": mm.position, "q_imp": (st_m.position_impedance, False)}
        if evaluator.bilateral:
            parts["tau_p"], parts["tau_refl"] = mm.human_torque, refl
        evaluator.sample(stamp, parts)
        # tau_p joins m2s only with feedback
        _outputs(channel.master_sample(stamp, (mm.position, mm.velocity), ref.position,
                                       mm.human_torque), outputs)
        # --- slave site: the newest master sample that arrived by t_k
        ms = slave.measure()
        # the slave's measured tau_t: the s2m input and the port variable of the m2s output
        _outputs(channel.slave_torque(stamp, ms.human_torque), outputs)
        motion = m2s_out.pop(stamp).item
        ((_, tau_t),) = core_th.sample(stamp, SAME_AS_STATE if motion is None else motion[2],
                                       ms.position)                            # (4.19)
        motion_s = None if motion is None else Sample(motion[0], motion[1], zero)
        st_s = complete_sample(core_s.sample(stamp, ms.position, ms.velocity, ms.human_torque,
                                             motion_s)).step
        saturated[0].append(st_m.saturated)
        saturated[1].append(st_s.saturated)
        if record:
            trace.append(np.concatenate([[t], mm.position, st_m.position_impedance, ref.position,
                                         mm.human_torque, refl, o_m.tau_net, ms.position, tau_t]))
        try:
            plant_m.command(stamp, st_m.command)
            plant_s.therapist_torque(stamp, tau_t, 0.0)
            plant_s.command(stamp, st_s.command)
        except PlantFault as fault:          # a joint past its hard stops ends the run
            fault_plant = str(fault)
            break
    out = {"joints": evaluator.joints(), "regions": evaluator.regions(), "fault_master": law_m.fault, "fault_slave": law_s.fault,
           "fault_plant": fault_plant,
           "saturated_s": [longest_run_s(flags, dt) for flags in saturated],
           "channel": {prefix: s.stats.as_dict() for prefix, s in channel.streams.items()}}
    if channel.passivity is not None:
        out["passivity"] = {prefix: channel.passivity.stats(prefix) for prefix in ("m2s", "s2m")}
    if record:
        out["trace"] = np.array(trace)
    return out
