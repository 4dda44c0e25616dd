"""Adaptive robust integral impedance control law shared by ARII and RBFNN-I. No ROS.

Both controllers compute (5.16)/(6.7)

    u = M^ (v' + q~''_tau) + C^ (v + q~'_tau) - K_p r - K_i int(r) - tau_r + tau_p,meas

with the virtual reference (5.17)-(5.18), the sliding error (5.19) and the smoothed robust
term tau_r = K_r r / (|r| + eps) (5.34 and the smoothing of section 5.3.1). They differ
only in the estimator of M^ a + C^ b (see estimators.py). Saturation and the software
safety limits of section 4.4.2 are part of the law.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel, layout

from .estimators import (QubeRegressor, RbfEstimator, SlotineLiEstimator, TwoLinkRegressor,
                         arii_adapt, arii_feedforward, rbf_adapt, rbf_feedforward)
from .impedance import (IL, IMPEDANCE_SIZE, ImpedanceConst, ImpedanceModel,
                        impedance_acceleration, impedance_advance)
from .reference import Sample

__all__ = ["Gains", "SafetyLimits", "ControlStep", "AdaptiveImpedanceController",
           "make_estimator", "tau_net_of", "control_step", "CONTROLLERS", "TAU_NET_SOURCES"]

CONTROLLERS = ("arii", "rbfnn")
TAU_NET_SOURCES = ("patient", "topic", "zero")


def tau_net_of(source: str, tau_p, from_topic=None):
    """The torque the impedance model is driven by, by ``tau_net_source``: the measured
    patient torque of the same sample (single system), the synthesis output tau_net
    (5.52-5.54) from its topic (bilateral master; None when it is missing or refused), or
    zero (the slave tracks the delayed master motion stiffly)."""
    if source == "topic":
        return from_topic
    return tau_p if source == "patient" else np.zeros(len(tau_p))


@dataclass(frozen=True)
class Gains:
    """Lambda, K_p, K_i, K_r, eps of Tables 5.2/5.7/6.1/6.5 (per joint)."""

    lam: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kr: np.ndarray
    eps: np.ndarray


@dataclass(frozen=True)
class SafetyLimits:
    """Software limits (section 4.4.2): motor torque, joint range and velocity.

    Leaving [position_min - tolerance, position_max + tolerance] or exceeding
    velocity_max latches a fault: the command becomes zero (the patient's own stiffness
    then returns the arm to rest) and stays zero until :meth:`reset`.
    """

    torque_max: np.ndarray
    position_min: np.ndarray
    position_max: np.ndarray
    position_tolerance: float
    velocity_max: np.ndarray


@dataclass
class ControlStep:
    """Everything one control step produces (published as ControllerState)."""

    command: np.ndarray
    command_unsaturated: np.ndarray
    position_impedance: np.ndarray
    velocity_impedance: np.ndarray
    impedance_error: np.ndarray
    impedance_error_rate: np.ndarray
    sliding_error: np.ndarray
    saturated: bool
    adapting: bool
    estimates: np.ndarray
    fault: str = ""


def _per_joint(values, n: int) -> list[float]:
    """A scalar or per-joint parameter as n plain floats."""
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).tolist()


class ControlConst(NamedTuple):
    """The fields of a control step's constant vector (per-joint blocks of two joints)."""

    max_step: float       # the longest step of the adaptation and of int r dt
    lam: float
    kp: float
    ki: float
    kr: float
    eps: float
    torque_max: float
    low: float            # position_min - tolerance
    high: float           # position_max + tolerance
    velocity_max: float
    windup: float         # torque_max / K_i: the integral term's own limit
    impedance: ImpedanceConst


_JOINT_BLOCKS = ("lam", "kp", "ki", "kr", "eps", "torque_max", "low", "high", "velocity_max",
                 "windup")
CL, CONTROL_SIZE = layout(ControlConst, impedance=IMPEDANCE_SIZE,
                          **{name: 2 for name in _JOINT_BLOCKS})


# a control step's faults: code, then the joint; the controller words them
FAULT_NONE, FAULT_RANGE, FAULT_VELOCITY, FAULT_REFERENCE, FAULT_NONFINITE = range(5)
# blocks of n of a control step's ``out``, then saturated, fault, fault joint, adapted
U, U_RAW, Q_IMP, QD_IMP, XI, XI_DOT, R = range(7)


@kernel
def control_errors(c, imp, q, qd, rp, rv, ra, tau, work, out) -> None:
    """The errors of one control step: xi, xi', r, q_d,imp, q_d,imp' into ``out`` and the
    estimator's inputs a = v' + q~''_tau_net, b = v + q~'_tau_net (and r) into the rows of
    ``work`` (a, b, ff, r)."""
    n = len(q)
    a, b, r = work[0], work[1], work[3]
    for i in range(n):
        p_i, v_i = imp[i], imp[n + i]
        qt_dd = impedance_acceleration(c[CL.impedance + IL.j + i], c[CL.impedance + IL.b + i],
                                       c[CL.impedance + IL.k + i],
                                       p_i, v_i, tau[i])                       # (5.5)
        xi = q[i] - rp[i] - p_i                                                # (5.13)
        xi_dot = qd[i] - rv[i] - v_i                                           # (5.14)
        v = rv[i] - c[CL.lam + i] * xi                                              # (5.17)
        v_dot = ra[i] - c[CL.lam + i] * xi_dot                                      # (5.18)
        r[i] = xi_dot + c[CL.lam + i] * xi                                          # (5.19)
        a[i] = v_dot + qt_dd
        b[i] = v + v_i
        out[XI * n + i], out[XI_DOT * n + i], out[R * n + i] = xi, xi_dot, r[i]
        out[Q_IMP * n + i] = rp[i] + p_i                                       # (5.10)
        out[QD_IMP * n + i] = rv[i] + v_i                                      # (5.11)


@kernel
def control_command(c, integral, q, qd, tau_p, adapt: bool, latched: bool,
                    work, out) -> tuple[bool, bool]:
    """u of (5.16)/(6.7) from the estimator's feedforward (work[2]), the robust term and
    the integral, the safety checks of section 4.4.2 and the saturation; returns whether
    the estimator adapts this sample and whether a fault stopped the command. A fault (``latched``, or a new one: the joint range,
    the velocity, the impedance reference out of range, a non-finite command) makes the
    command zero and stops the adaptation and the integral."""
    n = len(q)
    ff, r = work[2], work[3]
    finite = True
    saturated = False
    for i in range(n):
        tau_r = c[CL.kr + i] * r[i] / (abs(r[i]) + c[CL.eps + i])                        # (5.34), smoothed
        u_raw = ff[i] - c[CL.kp + i] * r[i] - c[CL.ki + i] * integral[i] - tau_r + tau_p[i]   # (5.16)
        out[U_RAW * n + i] = u_raw
        finite = finite and math.isfinite(u_raw)
        saturated = saturated or abs(u_raw) > c[CL.torque_max + i]
    fault, joint = FAULT_NONE, 0
    if not latched:     # joint range, velocity, then the impedance reference
        for i in range(n):
            if fault == FAULT_NONE and not (c[CL.low + i] <= q[i] <= c[CL.high + i]):
                fault, joint = FAULT_RANGE, i
        for i in range(n):
            if fault == FAULT_NONE and abs(qd[i]) > c[CL.velocity_max + i]:
                fault, joint = FAULT_VELOCITY, i
        for i in range(n):
            q_imp = out[Q_IMP * n + i]
            if fault == FAULT_NONE and not (c[CL.low + i] <= q_imp <= c[CL.high + i]):
                fault, joint = FAULT_REFERENCE, i
        if fault == FAULT_NONE and not finite:
            fault = FAULT_NONFINITE
    stopped = latched or fault != FAULT_NONE
    for i in range(n):
        m = c[CL.torque_max + i]
        out[U * n + i] = 0.0 if stopped else min(max(out[U_RAW * n + i], -m), m)
    adapt = adapt and not stopped
    flags = 7 * n
    out[flags] = 1.0 if saturated else 0.0
    out[flags + 1] = fault
    out[flags + 2] = joint
    out[flags + 3] = 1.0 if adapt else 0.0
    return adapt, stopped


@kernel
def control_advance(c, imp, integral, tau, dt: float, stopped: bool, work) -> None:
    """The end of a control step: int r dt (unless a fault stopped the command) and the
    impedance model (5.5) advance by dt."""
    r = work[3]
    h = min(dt, c[CL.max_step])
    if not stopped:
        # Anti-windup: the integral term alone never asks for more than the motor limit.
        for i in range(len(integral)):
            integral[i] = min(max(integral[i] + r[i] * h, -c[CL.windup + i]), c[CL.windup + i])
    impedance_advance(c, CL.impedance, imp, tau, dt)


@kernel
def control_step(rbf: bool, c, ec, es, scratch, imp, integral, q, qd, rp, rv, ra, tau_p, tau,
                 dt: float, adapt: bool, latched: bool, work, estimates, out) -> None:
    """One control step: ARII (5.16) with the Slotine-Li estimate (5.28), (5.44), or with
    ``rbf`` RBFNN-I (6.7) with the RBF networks (6.1)-(6.2), (6.35)-(6.36). The estimator
    is chosen here, inside compiled code (handed over from Python a kernel costs ~30 us of
    typing per call)."""
    control_errors(c, imp, q, qd, rp, rv, ra, tau, work, out)
    if rbf:
        rbf_feedforward(ec, es, scratch, q, qd, work[0], work[1], work[2], estimates)
    else:
        arii_feedforward(ec, es, scratch, q, qd, work[0], work[1], work[2], estimates)
    adapting, stopped = control_command(c, integral, q, qd, tau_p, adapt, latched, work, out)
    h = min(dt, c[CL.max_step])
    if adapting and rbf:
        rbf_adapt(ec, es, scratch, q, qd, work[0], work[1], work[3], h)
    elif adapting:
        arii_adapt(ec, es, scratch, q, qd, work[0], work[1], work[3], h)
    control_advance(c, imp, integral, tau, dt, stopped, work)


class AdaptiveImpedanceController:
    """One controller instance; call :meth:`update` once per control period (one call of
    the :func:`control_step` kernel)."""

    def __init__(self, name: str, estimator, impedance: ImpedanceModel, gains: Gains,
                 limits: SafetyLimits, max_step: float = 0.01):
        self.name = name
        # the adaptation (5.44)/(6.35-6.36) and int r dt are Euler steps of this sample's
        # error: over a gap longer than max_step (a stalled process in realtime) they take
        # max_step, not the gap (a 0.3 s step of the estimates drove the QUBE unstable)
        self.max_step = float(max_step)
        self.estimator = estimator
        self.impedance = impedance
        self.gains = gains
        self.limits = limits
        self.n = n = impedance.j.shape[0]
        self.fault = ""
        tol = limits.position_tolerance
        self.const = compiled.pack(
            CL, CONTROL_SIZE, max_step=self.max_step, impedance=list(impedance.const),
            **{name: _per_joint(x, n) for name, x in zip(_JOINT_BLOCKS[:6], (
                gains.lam, gains.kp, gains.ki, gains.kr, gains.eps, limits.torque_max))},
            low=_per_joint(np.asarray(limits.position_min, dtype=float) - tol, n),
            high=_per_joint(np.asarray(limits.position_max, dtype=float) + tol, n),
            velocity_max=_per_joint(limits.velocity_max, n),
            windup=_per_joint(np.asarray(limits.torque_max, dtype=float)
                              / np.maximum(np.asarray(gains.ki, dtype=float), 1e-12), n))
        self._integral = compiled.vector(n)          # int r dt
        self._work = compiled.matrix(4, n)           # a, b, ff, r
        self._out = compiled.vector(7 * n + 4)
        self._rbf = isinstance(estimator, RbfEstimator)
        self._prepare()

    def _prepare(self) -> None:
        """Compile (or load) the step before the first sample, on scratch copies."""
        e, n = self.estimator, self.n
        z = compiled.vector(n)
        compiled.prepare(f"the {self.name.upper()} controller", [(control_step, (
            self._rbf, self.const, e.const, e.state.copy(), e.scratch.copy(),
            compiled.vector(2 * n), compiled.vector(n), z, z, z, z, z, z, z, 1e-3, True, False,
            compiled.matrix(4, n), e.estimates.copy(), compiled.vector(7 * n + 4)))])

    def reset(self) -> None:
        for i in range(self.n):
            self._integral[i] = 0.0
        self.impedance.reset()
        self.fault = ""

    def _fault_text(self, code: int, i: int, q, qd) -> str:
        """The one line of a fault of the control step."""
        if code == FAULT_NONFINITE:
            return "control law produced a non-finite command"
        if code == FAULT_VELOCITY:
            vmax = self.const[CL.velocity_max + i]
            return f"joint {i + 1} velocity {qd[i]:.2f} rad/s exceeds {vmax:.2f} rad/s"
        what, value = ("", q[i]) if code == FAULT_RANGE else (
            "impedance reference q_d,imp of ", self._out[Q_IMP * self.n + i])
        low, high = self.const[CL.low + i], self.const[CL.high + i]
        return (f"{what}joint {i + 1} at {np.degrees(value):.1f} deg left the software "
                f"range [{np.degrees(low):.1f}, {np.degrees(high):.1f}] deg")

    def update(self, q, qd, ref: Sample, tau_p_meas, tau_net, dt: float,
               adapt: bool = True) -> ControlStep:
        """Compute u for the measured (q, q'), reference and human torques; advance by dt."""
        e, arg, out, n = self.estimator, compiled.arg, self._out, self.n
        q, qd = arg(q), arg(qd)
        control_step(self._rbf, self.const, e.const, e.state, e.scratch, self.impedance.state,
                     self._integral, q, qd, arg(ref.position), arg(ref.velocity),
                     arg(ref.acceleration), arg(tau_p_meas), arg(tau_net), float(dt),
                     bool(adapt), bool(self.fault), self._work, e.estimates, out)
        flags = 7 * n
        if out[flags + 1] != FAULT_NONE:
            self.fault = self._fault_text(int(out[flags + 1]), int(out[flags + 2]), q, qd)
        v = np.array(out, dtype=float)
        estimates = np.array(e.estimates, dtype=float)
        return ControlStep(v[0:n], v[n:2 * n], v[2 * n:3 * n], v[3 * n:4 * n], v[4 * n:5 * n],
                           v[5 * n:6 * n], v[6 * n:7 * n], bool(out[flags]),
                           bool(out[flags + 3]), estimates, self.fault)

    @property
    def integral(self) -> np.ndarray:
        """int r dt (clipped for anti-windup)."""
        return np.array(self._integral, dtype=float)


def make_estimator(kind: str, n_joints: int, *, gamma=None, initial=None, m_centers=None,
                   c_centers=None, width=20.0, gamma_m=None, gamma_c=None):
    """Build the ARII (``arii``) or RBFNN-I (``rbfnn``) estimator for 1 or 2 joints."""
    if kind == "arii":
        regressor = QubeRegressor() if n_joints == 1 else TwoLinkRegressor()
        if n_joints not in (1, 2):
            raise ValueError("ARII regressors exist for 1 and 2 joints")
        n_params = len(regressor.names)
        gamma = np.ones(n_params) if gamma is None else np.asarray(gamma, dtype=float)
        initial = np.zeros(n_params) if initial is None else np.asarray(initial, dtype=float)
        return SlotineLiEstimator(regressor, gamma, initial)
    if kind == "rbfnn":
        return RbfEstimator(n_joints, m_centers, c_centers, width, gamma_m, gamma_c)
    raise ValueError(f"unknown controller '{kind}' (choose from {', '.join(CONTROLLERS)})")
