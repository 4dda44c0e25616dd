"""In-process bilateral run: the laws of the bilateral graph in one loop, no middleware.

It reads the same scenario sections as the nodes (master_plant, master_controller,
reference, synthesis, channel, slave_plant, slave_controller, therapist, evaluator) and
follows the graph's data flow sample by sample, so a lockstep graph run gives the same
metrics (tests/integration/test_bilateral_graph.py); it is also the fast path of the
range sweep. Per sample k (period dt):

  master:   tau_p(k) measured; tau_refl(k) = slave's measured tau_t of sample k - d2 (zero
            before anything arrived, and before the joint's bilateral start); tau_net from
            the synthesis law; the master controller tracks q_d with tau_net.
  channel:  constant delays of d1 = T1/dt and d2 = T2/dt samples (at least one), as the
            channel node in lockstep.
  slave:    tracks the master motion of sample k - d1 (q_sd, q_sd'; before the first
            arrival it holds its first position) with tau_net = 0 and the measured tau_t
            as feedforward; the therapist (4.19) acts on q_desL = q_d of sample k - d1
            from the start of region E, and the slave plant integrates with it.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from telerehab_common.spec import joint_vector, resolve
from telerehab_common.timing import SampleGrid
from telerehab_control.config import (CONTROLLER_PARAMS, REFERENCE_PARAMS, SYNTHESIS_PARAMS,
                                      build_controller, build_synthesis, build_trajectory)
from telerehab_control.reference import Sample
from telerehab_eval.metrics import TelepresenceScore, TrackingScore
from telerehab_plant.config import PLANT_PARAMS, build_master_plant, build_slave_plant
from telerehab_plant.humans import GatedIntegralTherapist
from telerehab_plant.input_device import clip_torque

__all__ = ["BILATERAL_NODES", "simulate_bilateral", "resolve_bilateral"]

BILATERAL_NODES = ("master_plant", "master_controller", "reference", "synthesis", "channel",
                   "slave_plant", "slave_controller", "therapist", "evaluator")


def _section(scenario, node: str, table) -> dict:
    """Checked values of one node's section; node-only parameters outside ``table`` are
    left to the node."""
    known = {s.name for s in table}
    return resolve(table, {k: v for k, v in scenario.values_for(node).items() if k in known},
                   node)


def resolve_bilateral(scenario) -> dict:
    from telerehab_channel.config import CHANNEL_PARAMS
    from telerehab_eval.config import EVAL_PARAMS
    from telerehab_plant.therapist_node import THERAPIST_PARAMS
    tables = {"master_plant": PLANT_PARAMS, "slave_plant": PLANT_PARAMS,
              "master_controller": CONTROLLER_PARAMS, "slave_controller": CONTROLLER_PARAMS,
              "reference": REFERENCE_PARAMS, "synthesis": SYNTHESIS_PARAMS,
              "channel": CHANNEL_PARAMS, "therapist": THERAPIST_PARAMS, "evaluator": EVAL_PARAMS}
    return {node: _section(scenario, node, table) for node, table in tables.items()}


def _samples(values: dict, stream: str, dt: float) -> int:
    if values[f"{stream}.kind"] != "constant":
        raise ValueError(f"in-process bilateral runs take constant delays only "
                         f"(channel.{stream}.kind is '{values[f'{stream}.kind']}')")
    if values[f"{stream}.loss"] != "none":
        raise ValueError(f"in-process bilateral runs take no losses (channel.{stream}.loss)")
    return max(1, int(round(values[f"{stream}.mean"] / dt)))


def simulate_bilateral(scenario, record: bool = False) -> dict:
    """Run a loaded bilateral scenario in process; returns the metrics (and traces)."""
    v = resolve_bilateral(scenario)
    pm, cm, ref_v = v["master_plant"], v["master_controller"], v["reference"]
    n = len(pm["joint_names"])
    master, law_m, traj = build_master_plant(pm), build_controller(cm), build_trajectory(ref_v)
    slave, law_s = build_slave_plant(v["slave_plant"], v["slave_plant"]["seed"]), build_controller(v["slave_controller"])
    synth = build_synthesis(v["synthesis"])
    grid = SampleGrid.of(0, pm["period"])
    dt = grid.period
    d1, d2 = _samples(v["channel"], "m2s", dt), _samples(v["channel"], "s2m", dt)
    th = v["therapist"]
    therapist = GatedIntegralTherapist.of(joint_vector(th, "gain", n),
                                          joint_vector(th, "bilateral_start", n))
    th_max = joint_vector(th, "torque_max", n)
    refl_start = joint_vector(v["synthesis"], "bilateral_start", n)
    ev = v["evaluator"]
    score = TrackingScore(pm["joint_names"])
    telepresence = TelepresenceScore(pm["joint_names"], joint_vector(ev, "bilateral_start", n),
                                     ev["region_f_threshold"])
    m2s: deque = deque()          # (q_m, q_m', q_d) of master samples in flight
    s2m: deque = deque()          # measured tau_t of slave samples in flight
    zero = np.zeros(n)
    hold = None
    motion = None                 # latest master motion delivered to the slave
    refl = zero                   # latest tau_t delivered to the master
    trace = []
    streak = np.zeros(2, dtype=int)           # consecutive saturated commands, master/slave
    longest = np.zeros(2, dtype=int)
    for k in range(grid.steps(pm["duration"])):
        t = grid.time(k)
        # --- master site
        mm = master.measure()
        ref = traj.sample(t)
        if len(s2m) >= d2:
            refl = s2m.popleft()
        tau_refl = np.where(t >= refl_start, refl, 0.0)
        tau_net = synth.update(mm.human_torque, tau_refl, dt)
        st_m = law_m.update(mm.position, mm.velocity, ref, mm.human_torque, tau_net, dt,
                            adapt=t < cm["adaptation_end"])
        score.update(mm.position, st_m.position_impedance)
        telepresence.update(t, st_m.position_impedance, mm.human_torque, refl)
        m2s.append((mm.position, mm.velocity, ref.position))
        # --- slave site: what was sent d1 samples ago arrives now
        if len(m2s) > d1:
            motion = m2s.popleft()
        ms = slave.measure()
        if hold is None:
            hold = ms.position.copy()
        q_sd, qd_sd, q_desl = motion if motion is not None else (hold, zero, ms.position)
        tau_t = therapist.update(t, q_desl, ms.position, dt)                    # (4.19)
        tau_t = clip_torque(tau_t, th_max)             # as the therapist node publishes it
        st_s = law_s.update(ms.position, ms.velocity, Sample(q_sd, qd_sd, zero), ms.human_torque,
                            zero, dt, adapt=t < v["slave_controller"]["adaptation_end"])
        s2m.append(ms.human_torque)
        sat = np.array([st_m.saturated, st_s.saturated])
        streak = np.where(sat, streak + 1, 0)
        longest = np.maximum(longest, streak)
        if record:
            trace.append(np.concatenate([[t], mm.position, st_m.position_impedance, ref.position,
                                         mm.human_torque, refl, tau_net, ms.position, tau_t]))
        master.step(st_m.command, dt)
        slave.set_therapist_torque(tau_t)
        slave.step(st_s.command, dt)
    joints = [{**m.as_dict(), **{k: val for k, val in tp.items() if k != "name"}}
              for m, tp in zip(score.result(), telepresence.result())]
    out = {"joints": joints, "fault_master": law_m.fault, "fault_slave": law_s.fault,
           "saturated_s": (longest * dt).tolist()}
    if record:
        out["trace"] = np.array(trace)
    return out
