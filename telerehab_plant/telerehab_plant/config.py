"""Parameter table of the master plant and the factory that builds it. No ROS.

The node (master_plant_node) and in-process runs (telerehab_eval.simulate) build the same
plant from the same flat parameter dictionary, so a scenario file means one thing.
Angles are radians, lengths metres, torques Nm; every value the thesis leaves open is
marked "assumption" and discussed in docs/assumptions.md.
"""
from __future__ import annotations

import numpy as np

from telerehab_common.run_params import COMMON_PARAMS, n_joints_of
from telerehab_common.spec import ParamError, ParamSpec, joint_vector as _vec

from .dynamics import EXO_TABLE_4_1, PATIENT_TABLE_4_1, QubeParams, TwoLinkParams
from .humans import KelvinVoigtPatient, PhmiCoupling
from .plants import ExoMasterPlant, JointLimits, QubeMasterPlant, SlavePlant
from .sensor import SensorNoise

__all__ = ["PLANT_PARAMS", "PLANT_NODE_PARAMS", "build_master_plant", "build_slave_plant"]

_E, _P = EXO_TABLE_4_1, PATIENT_TABLE_4_1
_BIG = 1e6

PLANT_PARAMS = COMMON_PARAMS + (
    ParamSpec("seed", 0, "Seed of the force-sensor noise generator", low=0, high=2**31 - 1),
    ParamSpec("substeps", 1, "RK4 sub-steps per control period (pHMI stiffness may need more)",
              low=1, high=100),
    # QUBE model (4.22); the thesis gives no numbers (assumption).
    ParamSpec("qube.c1", 10.0, "QUBE model gain c1 of (4.22) [1/(Nm s/rad)]", low=1e-3, high=_BIG),
    ParamSpec("qube.c2", 0.5, "QUBE model time constant c2 of (4.22) [s]", low=1e-4, high=_BIG),
    ParamSpec("qube.c3_ccw", 0.13, "QUBE Coulomb friction while q' > 0 [Nm] (assumption)",
              low=0.0, high=_BIG),
    ParamSpec("qube.c3_cw", 0.15, "QUBE Coulomb friction while q' < 0 [Nm] (assumption)",
              low=0.0, high=_BIG),
    ParamSpec("qube.coulomb_velocity", 0.01, "Velocity scale of the tanh() smoothing of sgn(q') "
              "[rad/s]", low=1e-6, high=10.0),
    # Exoskeleton and patient arm, Table 4.1.
    ParamSpec("exo.length", [_E.l1, _E.l2], "Exoskeleton link lengths l1, l2 [m]", 1e-3, 10.0, length=2),
    ParamSpec("exo.com", [_E.lc1, _E.lc2], "Exoskeleton COM distances lc1, lc2 [m]", 0.0, 10.0, length=2),
    ParamSpec("exo.mass", [_E.m1, _E.m2], "Exoskeleton link masses [kg]", 1e-4, 1e3, length=2),
    ParamSpec("exo.inertia", [_E.i1, _E.i2], "Exoskeleton link COM inertias [kg m^2]", 0.0, 1e3, length=2),
    ParamSpec("exo.viscous_friction", [0.0, 0.0], "Joint viscous friction of the exoskeleton, "
              "part of the disturbance tau_d of (4.1) [Nm s/rad] (assumption)", 0.0, 100.0, length=2),
    ParamSpec("arm.length", [_P.l1, _P.l2], "Patient forearm/hand lengths [m]", 1e-3, 10.0, length=2),
    ParamSpec("arm.com", [_P.lc1, _P.lc2], "Patient COM distances [m]", 0.0, 10.0, length=2),
    ParamSpec("arm.mass", [_P.m1, _P.m2], "Patient forearm/hand masses [kg]", 1e-4, 1e3, length=2),
    ParamSpec("arm.inertia", [_P.i1, _P.i2], "Patient COM inertias [kg m^2] (Table 4.1 prints "
              "I_2 twice; assumption)", 0.0, 1e3, length=2),
    ParamSpec("phmi.stiffness", [800.0, 266.667], "pHMI cuff stiffness K_pHMI [N/m on l_s dq]",
              0.0, 1e6, length=2),
    ParamSpec("phmi.damping", [10.0, 2.5], "pHMI cuff damping D_pHMI [N s/m]", 0.0, 1e5, length=2),
    ParamSpec("phmi.sensor_position", [0.2, 0.1], "Force sensor positions l_s1, l_s2 along the "
              "links [m] (assumption)", 1e-3, 10.0, length=2),
    # Patient (4.3), one value per joint.
    ParamSpec("patient.stiffness", [0.848, 0.424], "Patient joint stiffness K_p [Nm/rad]", 0.0, 1e4),
    ParamSpec("patient.damping", [0.2, 0.05], "Patient joint damping D_p [Nm s/rad]", 0.0, 1e4),
    ParamSpec("patient.rest", [0.0, -0.7853981633974483], "Patient rest position q_o [rad]",
              -6.3, 6.3),
    # Actuator and mechanical limits (section 4.4.2).
    ParamSpec("limits.torque_max", [10.0, 5.0], "Motor torque saturation [Nm] (assumption)",
              1e-3, 1e4),
    ParamSpec("limits.position_min", [-0.349, -1.222], "Mechanical hard stop, low [rad]", -6.3, 6.3),
    ParamSpec("limits.position_max", [2.793, 1.222], "Mechanical hard stop, high [rad]", -6.3, 6.3),
    ParamSpec("limits.position_tolerance", 0.2, "A joint past a hard stop by more than this is a "
              "plant fault: the run stops with zero torque [rad]", 1e-3, 6.3),
    ParamSpec("limits.human_torque_max", [10.0, 5.0], "Slave plant: limit of the therapist torque "
              "tau_t it applies (the coupling's rating; assumption: the motor limit) [Nm]",
              1e-3, 1e4),
    # Force sensor (section 4.4.1).
    ParamSpec("noise.enabled", True, "Add the OptoForce noise and quantization to tau_p,meas"),
    ParamSpec("noise.mean", 0.0129, "Sensor noise mean [N]", -10.0, 10.0),
    ParamSpec("noise.std", 0.0076, "Sensor noise standard deviation [N]", 0.0, 10.0),
    ParamSpec("noise.quantization", 0.012, "Sensor quantization step [N/count] (0: none)", 0.0, 10.0),
    ParamSpec("noise.variance_scale", 1.0, "Noise variance multiplier (case study 5: 2)", 0.0, 100.0),
)


def _two_link(values: dict, prefix: str) -> TwoLinkParams:
    l, c, m, i = (values[f"{prefix}.{k}"] for k in ("length", "com", "mass", "inertia"))
    return TwoLinkParams(l1=l[0], l2=l[1], lc1=c[0], lc2=c[1], m1=m[0], m2=m[1], i1=i[0], i2=i[1])


def _joints(values: dict) -> int:
    n = n_joints_of(values["testbed"])
    if len(values["joint_names"]) != n:
        raise ParamError(f"joint_names: testbed '{values['testbed']}' has {n} joint(s), "
                         f"got {len(values['joint_names'])} names")
    return n


def _limits(values: dict, n: int, human: bool = False) -> JointLimits:
    low, high = _vec(values, "limits.position_min", n), _vec(values, "limits.position_max", n)
    if np.any(low >= high):
        raise ParamError("limits.position_min must be below limits.position_max")
    return JointLimits(_vec(values, "limits.torque_max", n), low, high,
                       position_tolerance=values["limits.position_tolerance"],
                       human_torque_max=_vec(values, "limits.human_torque_max", n) if human else None)


def _noise(values: dict) -> SensorNoise:
    return SensorNoise(values["noise.mean"], values["noise.std"], values["noise.quantization"],
                       values["noise.variance_scale"], values["noise.enabled"])


def _qube(values: dict) -> QubeParams:
    return QubeParams(values["qube.c1"], values["qube.c2"], values["qube.c3_ccw"],
                      values["qube.c3_cw"], values["qube.coulomb_velocity"])


def build_master_plant(values: dict):
    """Master plant (QUBE or exoskeleton + patient) from resolved PLANT_PARAMS values."""
    n = _joints(values)
    limits, noise = _limits(values, n), _noise(values)
    patient = KelvinVoigtPatient(_vec(values, "patient.stiffness", n),
                                 _vec(values, "patient.damping", n),
                                 _vec(values, "patient.rest", n))
    if values["testbed"] == "qube":
        return QubeMasterPlant(_qube(values), patient, limits, noise, values["seed"],
                               values["substeps"])
    phmi = PhmiCoupling(_vec(values, "phmi.stiffness", 2), _vec(values, "phmi.damping", 2),
                        _vec(values, "phmi.sensor_position", 2))
    return ExoMasterPlant(_two_link(values, "exo"), _two_link(values, "arm"), patient, phmi,
                          limits, noise, values["seed"], values["substeps"],
                          _vec(values, "exo.viscous_friction", 2))


def build_slave_plant(values: dict, seed: int) -> SlavePlant:
    """Therapist-side plant (4.2) of the same testbed, limits and sensor, starting at the
    patient's rest position; ``seed`` is its own sensor-noise seed."""
    n = _joints(values)
    common = dict(limits=_limits(values, n, human=True), noise=_noise(values), seed=seed,
                  substeps=values["substeps"], rest=_vec(values, "patient.rest", n))
    if values["testbed"] == "qube":
        return SlavePlant(qube=_qube(values), **common)
    return SlavePlant(exo=_two_link(values, "exo"),
                      viscous_friction=_vec(values, "exo.viscous_friction", 2), **common)


# the plant node's start-up, loop and watchdog (master_plant_node.py, plant_core.py)
PLANT_NODE_PARAMS = PLANT_PARAMS + (
    ParamSpec("command_timeout", 0.05, "Realtime watchdog: zero torque when no command arrived "
              "for this long [s]", 1e-3, 60.0),
    ParamSpec("lockstep_timeout", 10.0, "Lockstep: give up when the command of a sample has "
              "not arrived after this many wall seconds [s]", 0.1, 3600.0),
    ParamSpec("start_timeout", 60.0, "Give up when the peers are not up after this many wall "
              "seconds [s]", 0.1, 3600.0),
    ParamSpec("start_lead", 0.5, "Realtime: the epoch is this far after the start signal, so "
              "the reference is in place [s]", 0.0, 10.0),
    ParamSpec("clock_period", 0.01, "Lockstep: /clock is published every this many simulated "
              "seconds [s]", 1e-4, 1.0),
    ParamSpec("expected_nodes", [""], "Node names that must be in the graph before time starts "
              "(empty: only the controller connection is awaited)"),
    ParamSpec("recorder_node", "", "Node that records the run: time starts only once it is "
              "subscribed to every topic of recorded_topics, so the bag misses no sample to "
              "discovery (empty: do not wait for a recorder)"),
    ParamSpec("recorded_topics", [""], "Topics recorder_node must be subscribed to before "
              "time starts (the master plant: both plants' samples; the graph is global, so "
              "a recorder on the other host counts)"),
    ParamSpec("observer_nodes", [""], "Nodes that, like the recorder, must be subscribed to "
              "every topic of observed_topics before time starts, so that a reader started "
              "before the run (the live view of `telerehab run --view`, a lab's own logger) "
              "misses no sample to discovery; the launcher fills observed_topics (empty: none)"),
    ParamSpec("observed_topics", [""], "Topics observer_nodes must be subscribed to before "
              "time starts (set by the launcher: the master plant both plants' samples, the "
              "slave plant its own)"),
    ParamSpec("min_rtf", 0.7, "Realtime: the run stops (zero torque, one line) when the "
              "real-time factor over the last rtf_window stays below this: the machine cannot "
              "run the loop at this period (0: never)", 0.0, 1.0),
    ParamSpec("rtf_window", 2.0, "Realtime: window of the min_rtf check [s]; it starts 1 s "
              "after the epoch (start-up grace)", 0.1, 600.0),
    ParamSpec("max_catch_up", 0.0, "Realtime: a late loop runs the samples that came due "
              "back to back (each on the latest command, so with up to this much more loop "
              "delay), up to this long a stretch of them; beyond it the schedule slips (those "
              "samples are never run, the real-time factor falls below 1) [s] (0: never catch "
              "up; keep it within the loop delay the plant tolerates)", 0.0, 1.0),
    ParamSpec("diagnostics_period", 1.0, "Period of the loop statistics on /diagnostics [s]",
              0.01, 60.0),
    ParamSpec("therapist_topic", "/slave/therapist_torque", "Slave plant: topic of the "
              "therapist torque tau_t (empty: no therapist, tau_t = 0)"),
)
