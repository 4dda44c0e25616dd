"""In-process bilateral run (master + channel + slave + therapist + synthesis). No ROS.

Groundwork for issue #3: the same laws the bilateral nodes will wrap, in one loop, to
settle the model choices (signs, therapist gain, HTR) before the graph is built.

Per sample k (period dt):
  master:  tau_p measured; tau_refl = slave's measured tau_t delayed by T2; tau_net from
           the synthesis law (zero tau_refl before the bilateral start of each joint);
           the master controller tracks q_d with tau_net in its impedance model.
  slave:   tracks the master motion delayed by T1 (q_sd, q_sd'), with its own controller
           (same method and gains, tau_net = 0: stiff tracking) that feeds forward the
           measured therapist torque, as the master's law does with tau_p.
  therapist: integral model (4.19) on the delayed desired position q_desL, from the start
           of region E; tau_t is signed like tau_p (pushing a joint up is negative).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from telerehab_common.timing import SampleGrid
from telerehab_control.config import build_controller, build_trajectory
from telerehab_control.reference import Sample
from telerehab_control.synthesis import SynthesisConfig, TorqueSynthesis
from telerehab_eval.metrics import TelepresenceScore, TrackingScore
from telerehab_plant.config import build_master_plant, build_slave_plant
from telerehab_plant.humans import IntegralTherapist

from .simulate import resolve_single

__all__ = ["BilateralConfig", "simulate_bilateral"]


@dataclass
class BilateralConfig:
    strategy: str = "htr"
    alpha: float = 3.0
    psi: float = 0.01
    hysteresis: float = 0.05
    therapist_gain: list = field(default_factory=lambda: [0.5, 0.5])
    bilateral_start: list = field(default_factory=lambda: [100.0, 126.0])
    delay_m2s: float = 0.1
    delay_s2m: float = 0.1
    f_threshold_deg: float = 0.5
    refl_max: float = 3.0
    net_max: float = 3.0


def simulate_bilateral(scenario, cfg: BilateralConfig, record: bool = False) -> dict:
    pv, cv, rv = resolve_single(scenario)
    n = len(pv["joint_names"])
    master, law_m, traj = build_master_plant(pv), build_controller(cv), build_trajectory(rv)
    law_s = build_controller(cv)
    slave = build_slave_plant(pv, seed=pv["seed"] + 1)
    rest = np.asarray(pv["patient.rest"])
    grid = SampleGrid.of(0, pv["period"])
    dt = grid.period
    d1 = int(round(cfg.delay_m2s / dt))
    d2 = int(round(cfg.delay_s2m / dt))
    gain = np.asarray(cfg.therapist_gain[:n], dtype=float)
    start = np.asarray(cfg.bilateral_start[:n], dtype=float)
    therapist = IntegralTherapist(gain, np.zeros(n))
    synth = TorqueSynthesis(SynthesisConfig(strategy=cfg.strategy, alpha=cfg.alpha, psi=cfg.psi,
                                            hysteresis=cfg.hysteresis, refl_max=cfg.refl_max,
                                            net_max=cfg.net_max), n)
    m2s = deque()            # (q_m, q_m', q_d) sent to the slave side, arriving d1 later
    s2m = deque()            # measured tau_t, arriving d2 later
    score = TrackingScore(pv["joint_names"])
    telepresence = TelepresenceScore(pv["joint_names"], start, math.radians(cfg.f_threshold_deg))
    trace = []
    zero = np.zeros(n)
    for k in range(grid.steps(pv["duration"])):
        t = grid.time(k)
        # --- master side
        mm = master.measure()
        ref = traj.sample(t)
        tau_refl = s2m[0] if len(s2m) > d2 else zero
        if len(s2m) > d2:
            s2m.popleft()
        tau_refl = np.where(t >= start, tau_refl, 0.0)
        tau_net = synth.update(mm.human_torque, tau_refl, dt)
        st_m = law_m.update(mm.position, mm.velocity, ref, mm.human_torque, tau_net, dt,
                            adapt=t < cv["adaptation_end"])
        score.update(mm.position, st_m.position_impedance)
        telepresence.update(t, st_m.position_impedance, mm.human_torque, tau_refl)
        m2s.append((mm.position, mm.velocity, ref.position))
        # --- slave side (what arrives now was sent d1 samples ago)
        if len(m2s) > d1:
            q_sd, qd_sd, q_desl = m2s.popleft()
        else:
            q_sd, qd_sd, q_desl = rest, zero, rest
        ms = slave.measure()
        active = t >= start                                   # region E onward, per joint
        # (4.19), integrating only while bilateral operation is possible
        tau_t = -therapist.update(np.where(active, q_desl, ms.position), ms.position, dt)
        slave.set_therapist_torque(tau_t)
        st_s = law_s.update(ms.position, ms.velocity, Sample(q_sd, qd_sd, zero), ms.human_torque,
                            zero, dt, adapt=t < cv["adaptation_end"])
        s2m.append(ms.human_torque)
        if record:
            trace.append(np.concatenate([[t], mm.position, st_m.position_impedance, ref.position,
                                         mm.human_torque, tau_refl, tau_net, ms.position, tau_t]))
        master.step(st_m.command, dt)
        slave.step(st_s.command, dt)
    joints = [{**m.as_dict(), **{k: v for k, v in tp.items() if k != "name"}}
              for m, tp in zip(score.result(), telepresence.result())]
    out = {"joints": joints, "fault_master": law_m.fault, "fault_slave": law_s.fault}
    if record:
        out["trace"] = np.array(trace)
    return out
