"""In-process bilateral run: the laws of the bilateral graph in one loop, no middleware.

It reads the same scenario sections as the nodes (master_plant, master_controller,
reference, synthesis, channel, slave_plant, slave_controller, therapist, evaluator) and
follows the graph's data flow sample by sample, so a lockstep graph run gives the same
metrics (tests/integration/test_bilateral_graph.py); it is also the fast path of the
range sweep. Per sample k (period dt):

  master:   tau_p(k) measured; tau_refl(k) = the s2m stream's output for sample k (the
            slave's measured tau_t that arrived by t_k; zero before anything arrived, and
            before the joint's bilateral start); tau_net from the synthesis law (or the
            controller's other ``tau_net_source``); the master controller tracks q_d.
  channel:  the channel node's own streams (telerehab_channel: delay law with its clip,
            loss model, reorder policy, floored at one period as in lockstep), so every
            channel parameter the graph honours is honoured here.
  slave:    tracks the master motion of the m2s output for sample k (q_sd, q_sd'; before
            the first arrival it holds its first position) with its tau_net_source and the
            measured tau_t as feedforward; the therapist (4.19) acts on q_desL = q_d of the
            arrived sample from the start of region E, and the slave plant integrates with it.
A therapist source other than ``integral`` (a human on a device) and a slave
``tau_net_source: topic`` (nobody publishes /slave/tau_net) are refused with one line.
"""
from __future__ import annotations

import numpy as np

from telerehab_common.spec import joint_vector, resolve
from telerehab_common.timing import SampleGrid
from telerehab_control.controller import tau_net_of
from telerehab_control.config import (CONTROLLER_PARAMS, REFERENCE_PARAMS, SYNTHESIS_PARAMS,
                                      build_controller, build_synthesis, build_trajectory)
from telerehab_control.reference import Sample
from telerehab_eval.metrics import TelepresenceScore, TrackingScore
from telerehab_plant.config import PLANT_PARAMS, build_master_plant, build_slave_plant
from telerehab_channel.config import CHANNEL_PARAMS, build_streams
from telerehab_channel.laws import ChannelStream, LockstepStream
from telerehab_eval.config import EVAL_PARAMS
from telerehab_plant.input_device import THERAPIST_PARAMS, clip_torque, therapist_config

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
    tables = {"master_plant": PLANT_PARAMS, "slave_plant": PLANT_PARAMS,
              "master_controller": CONTROLLER_PARAMS, "slave_controller": CONTROLLER_PARAMS,
              "reference": REFERENCE_PARAMS, "synthesis": SYNTHESIS_PARAMS,
              "channel": CHANNEL_PARAMS, "therapist": THERAPIST_PARAMS, "evaluator": EVAL_PARAMS}
    return {node: _section(scenario, node, table) for node, table in tables.items()}


def _lockstep_streams(values: dict, grid: SampleGrid, n_steps: int) -> dict:
    """The channel node's two streams with lockstep timing (delays floored at one period)."""
    return {prefix: LockstepStream(ChannelStream(m.name, m.law, m.loss, m.policy, grid,
                                                 grid.period_ns), n_steps)
            for prefix, m in build_streams(values).items()}


def _check_sources(v: dict) -> None:
    """Refuse what the in-process loop cannot play, with one line."""
    if v["therapist"]["source"] != "integral":
        raise ValueError(f"therapist.source '{v['therapist']['source']}': in-process runs "
                         "take the integral therapist model only (a device needs the graph)")
    if v["slave_controller"]["tau_net_source"] == "topic":
        raise ValueError("slave_controller.tau_net_source 'topic': no node of the bilateral "
                         "graph publishes /slave/tau_net")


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
    n_steps = grid.steps(pm["duration"])
    channel = _lockstep_streams(v["channel"], grid, n_steps)
    m2s_out = {o.stamp_ns: o for o in channel["m2s"].start()}   # receiver sample -> Output
    s2m_out = {o.stamp_ns: o for o in channel["s2m"].start()}
    _check_sources(v)
    cfg = therapist_config(v["therapist"])
    therapist = cfg.integral()
    refl_start = joint_vector(v["synthesis"], "bilateral_start", n)
    src_m, src_s = cm["tau_net_source"], v["slave_controller"]["tau_net_source"]
    ev = v["evaluator"]
    score = TrackingScore(pm["joint_names"])
    telepresence = TelepresenceScore(pm["joint_names"], joint_vector(ev, "bilateral_start", n),
                                     ev["region_f_threshold"])
    zero = np.zeros(n)
    hold = None
    trace = []
    streak = np.zeros(2, dtype=int)           # consecutive saturated commands, master/slave
    longest = np.zeros(2, dtype=int)
    for k in range(n_steps):
        t, stamp = grid.time(k), grid.stamp(k)
        # --- master site
        mm = master.measure()
        ref = traj.sample(t)
        out = s2m_out.pop(stamp)
        refl = zero if out.item is None else np.asarray(out.item, dtype=float)
        tau_refl = np.where(t >= refl_start, refl, 0.0)
        tau_net = tau_net_of(src_m, mm.human_torque, synth.update(mm.human_torque, tau_refl, dt))
        st_m = law_m.update(mm.position, mm.velocity, ref, mm.human_torque, tau_net, dt,
                            adapt=t < cm["adaptation_end"])
        score.update(mm.position, st_m.position_impedance)
        telepresence.update(t, st_m.position_impedance, mm.human_torque, refl)
        sent = channel["m2s"].receive(stamp, (mm.position, mm.velocity, ref.position))
        m2s_out.update((o.stamp_ns, o) for o in sent.outputs)
        # --- slave site: the newest master sample that arrived by t_k
        motion = m2s_out.pop(stamp).item
        ms = slave.measure()
        if hold is None:
            hold = ms.position.copy()
        q_sd, qd_sd, q_desl = motion if motion is not None else (hold, zero, ms.position)
        tau_t = therapist.update(t, q_desl, ms.position, dt)                    # (4.19)
        tau_t = clip_torque(tau_t, cfg.torque_max)     # as the therapist node publishes it
        st_s = law_s.update(ms.position, ms.velocity, Sample(q_sd, qd_sd, zero), ms.human_torque,
                            tau_net_of(src_s, ms.human_torque), dt,
                            adapt=t < v["slave_controller"]["adaptation_end"])
        back = channel["s2m"].receive(stamp, ms.human_torque)
        s2m_out.update((o.stamp_ns, o) for o in back.outputs)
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
           "saturated_s": (longest * dt).tolist(),
           "channel": {prefix: s.stream.stats.as_dict() for prefix, s in channel.items()}}
    if record:
        out["trace"] = np.array(trace)
    return out
