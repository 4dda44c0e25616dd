"""Parameter tables of the controller and reference nodes, and their factories. No ROS.

Gains are kept per method (``arii.*``, ``rbfnn.*``) so that one scenario file carries the
tables of both chapters (Tables 5.2/6.1, 5.7/6.5) and ``controller`` picks one.
"""
from __future__ import annotations

import math

import numpy as np

from telerehab_common.run_params import COMMON_PARAMS, REFERENCE_TIMING_PARAMS, n_joints_of
from telerehab_common.spec import ParamError, ParamSpec, joint_vector as _vec

from .controller import (CONTROLLERS, TAU_NET_SOURCES, AdaptiveImpedanceController, Gains,
                         SafetyLimits, make_estimator)
from .impedance import ImpedanceModel
from .reference import JointProfile, Trajectory
from .synthesis import STRATEGIES, SynthesisConfig, TorqueSynthesis

__all__ = ["CONTROLLER_PARAMS", "REFERENCE_PARAMS", "SYNTHESIS_PARAMS", "build_controller",
           "build_trajectory", "build_synthesis"]

_BIG = 1e6


def _gain_specs(method: str, lam, kp, ki, kr, eps):
    return (
        ParamSpec(f"{method}.lam", lam, "Sliding-surface slope Lambda of (5.19) [1/s]", 0.0, _BIG),
        ParamSpec(f"{method}.kp", kp, "Proportional gain K_p (K_d in Table 5.2) on r [Nm s/rad]",
                  0.0, _BIG),
        ParamSpec(f"{method}.ki", ki, "Integral gain K_i on int(r) [Nm/rad]", 0.0, _BIG),
        ParamSpec(f"{method}.kr", kr, "Robust gain K_r of (5.34) [Nm]", 0.0, _BIG),
        ParamSpec(f"{method}.eps", eps, "Smoothing epsilon of the robust term [rad/s]", 1e-9, _BIG),
    )


CONTROLLER_PARAMS = COMMON_PARAMS + (
    ParamSpec("controller", "arii", "Adaptive impedance method: 'arii' (ch. 5) or 'rbfnn' (ch. 6)",
              choices=CONTROLLERS),
    ParamSpec("adaptation_end", 48.0, "Estimates are held after this time (end of region A) [s]",
              0.0, 1e9),
    ParamSpec("max_integration_step", 0.01, "Longest step of the adaptation law and of the "
              "integral of r per update [s]: a longer gap since the previous sample (realtime, a "
              "stalled process) is not integrated as one Euler step of this sample's error", 1e-4,
              1.0),
    ParamSpec("site", "master", "Which exoskeleton this controller drives: 'master' (tracks "
              "/master/reference) or 'slave' (tracks the delayed master motion, /slave/reference)",
              choices=("master", "slave")),
    ParamSpec("tau_net_source", "patient", "tau_net of the impedance model: 'patient' (measured "
              "tau_p of the same sample, single system), 'topic' (/master/tau_net of the same "
              "sample, bilateral master) or 'zero' (no impedance, the slave)",
              choices=TAU_NET_SOURCES),
    ParamSpec("input_timeout", 0.5, "Realtime: a state older than this is stale [s]", 1e-3, 60.0),
    ParamSpec("reference_timeout", 0.25, "Realtime slave: a /slave/reference older than this "
              "means the master site is lost; the slave then holds the last master position "
              "(zero velocity) until it is back [s]", 1e-3, 60.0),
    ParamSpec("impedance.inertia", [0.013, 0.013], "Impedance inertia J [kg m^2]", 1e-6, _BIG),
    ParamSpec("impedance.damping", [0.667, 0.667], "Impedance damping B [Nm s/rad]", 0.0, _BIG),
    ParamSpec("impedance.stiffness", [2.667, 2.667], "Impedance stiffness K [Nm/rad]", 0.0, _BIG),
    ParamSpec("arii.gamma", [0.02, 1.0, 1.0], "ARII adaptation gains diag(Gamma) of (5.44)", 1e-9, _BIG),
    ParamSpec("arii.initial", [0.0, 0.0, 0.0], "ARII initial estimates p^(0)", -_BIG, _BIG),
    *_gain_specs("arii", [1.0, 4.0], [8.0, 2.0], [0.1, 0.1], [0.01, 0.01], [0.08, 0.08]),
    ParamSpec("rbfnn.gamma_m", [1.0] * 5, "RBFNN-I Gamma_M, one per node (6.35)", 0.0, _BIG),
    ParamSpec("rbfnn.gamma_c", [0.4] * 5, "RBFNN-I Gamma_C, one per node (6.36)", 0.0, _BIG),
    ParamSpec("rbfnn.m_centers", [-1.0, -0.5, 0.0, 0.5, 1.0] * 2, "Centres of the M network, "
              "one row of nodes per input q_i, row-major", -_BIG, _BIG),
    ParamSpec("rbfnn.c_centers", [-1.0, -0.5, 0.0, 0.5, 1.0] * 4, "Centres of the C network, "
              "one row per input of [q, q'], row-major", -_BIG, _BIG),
    ParamSpec("rbfnn.width", 20.0, "Gaussian width sigma of (6.1)", 1e-6, _BIG),
    *_gain_specs("rbfnn", [1.0, 5.0], [12.0, 1.0], [0.1, 0.1], [0.01, 0.01], [0.08, 0.08]),
    ParamSpec("safety.torque_max", [10.0, 5.0], "Command saturation [Nm]", 1e-3, 1e4),
    ParamSpec("safety.position_min", [0.0, -0.7853981633974483], "Software range, low [rad]",
              -6.3, 6.3),
    ParamSpec("safety.position_max", [1.5707963267948966, 0.7853981633974483],
              "Software range, high [rad]", -6.3, 6.3),
    ParamSpec("safety.position_tolerance", 0.1745, "Allowed excursion beyond the software range "
              "before the controller faults [rad]", 0.0, 6.3),
    ParamSpec("safety.velocity_max", [10.0, 10.0], "Velocity above which the controller faults "
              "[rad/s]", 1e-3, 1e4),
)

_TIMING = {spec.name: spec for spec in REFERENCE_TIMING_PARAMS}   # shared with the evaluator
REFERENCE_PARAMS = COMMON_PARAMS + (
    ParamSpec("amplitude", [math.pi / 4] * 2, "Oscillation amplitude A of (5.49) [rad]", 0.0, 6.3),
    ParamSpec("frequency", [math.pi / 4] * 2, "Oscillation frequency omega [rad/s]", 1e-3, 100.0),
    ParamSpec("offset", [math.pi / 4, 0.0], "Oscillation centre [rad]", -6.3, 6.3),
    _TIMING["oscillation_end"], _TIMING["step_start"], _TIMING["step_count"],
    ParamSpec("step_size", [math.radians(22.5), math.pi / 2], "Size of each increment [rad]",
              -6.3, 6.3),
    _TIMING["step_interval"], _TIMING["step_ramp"],
    ParamSpec("chunk_length", 0.02, "Reference samples are sent in chunks of this length [s] "
              "(in realtime one chunk is built and read inside one sample: 20 ms of 1 kHz "
              "samples cost ~0.1 ms, 100 ms ~0.5 ms and a late sample)", 1e-3, 10.0),
    ParamSpec("horizon", 1.0, "How far ahead of the clock the reference is published [s]",
              1e-3, 60.0),
)


def build_controller(values: dict) -> AdaptiveImpedanceController:
    """ARII or RBFNN-I controller from resolved CONTROLLER_PARAMS values."""
    n = n_joints_of(values["testbed"])
    method = values["controller"]
    impedance = ImpedanceModel(_vec(values, "impedance.inertia", n),
                               _vec(values, "impedance.damping", n),
                               _vec(values, "impedance.stiffness", n))
    gains = Gains(*(_vec(values, f"{method}.{k}", n) for k in ("lam", "kp", "ki", "kr", "eps")))
    low, high = _vec(values, "safety.position_min", n), _vec(values, "safety.position_max", n)
    if np.any(low >= high):
        raise ParamError("safety.position_min must be below safety.position_max")
    limits = SafetyLimits(_vec(values, "safety.torque_max", n), low, high,
                          values["safety.position_tolerance"], _vec(values, "safety.velocity_max", n))
    if method == "arii":
        n_params = 2 if n == 1 else 3
        gamma = _vec(values, "arii.gamma", n_params)
        initial = _vec(values, "arii.initial", n_params)
        estimator = make_estimator("arii", n, gamma=gamma, initial=initial)
    else:
        gamma_m = np.asarray(values["rbfnn.gamma_m"], dtype=float)
        nodes = gamma_m.size
        m_centers = np.asarray(values["rbfnn.m_centers"], dtype=float)
        c_centers = np.asarray(values["rbfnn.c_centers"], dtype=float)
        if len(values["rbfnn.gamma_c"]) != nodes:
            raise ParamError(f"rbfnn.gamma_c: expected {nodes} values (one per node)")
        if m_centers.size != n * nodes:
            raise ParamError(f"rbfnn.m_centers: expected {n}x{nodes} values, got {m_centers.size}")
        if c_centers.size != 2 * n * nodes:
            raise ParamError(f"rbfnn.c_centers: expected {2 * n}x{nodes} values, got {c_centers.size}")
        estimator = make_estimator("rbfnn", n, m_centers=m_centers, c_centers=c_centers,
                                   width=values["rbfnn.width"], gamma_m=gamma_m,
                                   gamma_c=values["rbfnn.gamma_c"])
    return AdaptiveImpedanceController(method, estimator, impedance, gains, limits,
                                       # never shorter than one sample: lockstep unchanged
                                       max_step=max(values["max_integration_step"],
                                                    values["period"]))


def build_trajectory(values: dict) -> Trajectory:
    """Reference trajectory (5.49-5.51, Tables 5.1/5.6) from resolved REFERENCE_PARAMS."""
    n = n_joints_of(values["testbed"])
    cols = {k: _vec(values, k, n) for k in ("amplitude", "frequency", "offset", "step_start",
                                            "step_count", "step_size", "step_interval",
                                            "step_ramp")}
    if np.any(cols["step_count"] != np.round(cols["step_count"])):
        raise ParamError("step_count: expected whole numbers")
    profiles = [JointProfile(amplitude=cols["amplitude"][i], frequency=cols["frequency"][i],
                             offset=cols["offset"][i], oscillation_end=values["oscillation_end"],
                             step_start=cols["step_start"][i], step_count=int(cols["step_count"][i]),
                             step_size=cols["step_size"][i], step_interval=cols["step_interval"][i],
                             step_ramp=cols["step_ramp"][i])
                for i in range(n)]
    return Trajectory(profiles)


SYNTHESIS_PARAMS = COMMON_PARAMS + (
    ParamSpec("strategy", "htr", "Human torque synthesis: 'direct' (5.52), 'scaled' (5.53) or "
              "'htr' (Human Torque Regulator, 5.54)", choices=STRATEGIES),
    ParamSpec("alpha", 3.0, "Scaling factor alpha of the 'scaled' strategy (5.53)", 0.0, 100.0),
    ParamSpec("psi", [0.01, 0.01], "HTR gain psi of (5.54), per joint, per sample of "
              "psi_period", 0.0, 1.0),
    ParamSpec("psi_period", 0.001, "Sample period psi refers to (the thesis' 1 ms loop) [s]",
              1e-5, 1.0),
    ParamSpec("hysteresis", 0.2, "HTR: the linear region is left only when |tau_refl| < "
              "|tau_p| - hysteresis [Nm] (0: the literal switch of 5.54; docs/design.md)",
              0.0, 10.0),
    ParamSpec("passthrough_hz", 0.0, "HTR: in the linear region the part of tau_p above this "
              "frequency is added to tau_net [Hz] (0: the literal law; beyond the thesis, "
              "docs/design.md)", 0.0, 1000.0),
    ParamSpec("refl_max", [3.0, 3.0], "Limit of the reflected therapist torque [Nm]", 0.0, 100.0),
    ParamSpec("net_max", [3.0, 3.0], "Limit of tau_net [Nm]", 0.0, 100.0),
    ParamSpec("refl_timeout", 0.25, "Realtime: a reflected torque older than this is taken as "
              "zero, so tau_net falls back to tau_p when the channel stops [s]", 1e-3, 60.0),
)


def build_synthesis(values: dict) -> TorqueSynthesis:
    """Torque-synthesis law (5.52-5.54) from resolved SYNTHESIS_PARAMS."""
    n = n_joints_of(values["testbed"])
    _vec(values, "bilateral_start", n)
    cfg = SynthesisConfig(strategy=values["strategy"], alpha=values["alpha"],
                          psi=_vec(values, "psi", n), psi_period=values["psi_period"],
                          hysteresis=values["hysteresis"], passthrough_hz=values["passthrough_hz"],
                          refl_max=_vec(values, "refl_max", n),
                          net_max=_vec(values, "net_max", n))
    return TorqueSynthesis(cfg, n)
