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
from dataclasses import dataclass, field

import numpy as np

from .estimators import QubeRegressor, RbfEstimator, SlotineLiEstimator, TwoLinkRegressor
from .impedance import ImpedanceModel
from .reference import Sample

__all__ = ["Gains", "SafetyLimits", "ControlStep", "AdaptiveImpedanceController",
           "make_estimator", "tau_net_of", "CONTROLLERS", "TAU_NET_SOURCES"]

CONTROLLERS = ("arii", "rbfnn")
TAU_NET_SOURCES = ("patient", "topic", "zero")


def tau_net_of(source: str, tau_p, from_topic=None):
    """The torque the impedance model is driven by, by ``tau_net_source``: the measured
    patient torque of the same sample (single system), the synthesis output tau_net
    (5.52-5.54) from its topic (bilateral master; None when it is missing or refused), or
    zero (the slave tracks the delayed master motion stiffly)."""
    if source == "topic":
        return from_topic
    return tau_p if source == "patient" else np.zeros_like(tau_p)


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
    extra: dict = field(default_factory=dict)


def _per_joint(values, n: int) -> list[float]:
    """A scalar or per-joint parameter as n plain floats."""
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).tolist()


class AdaptiveImpedanceController:
    """One controller instance; call :meth:`update` once per control period."""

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
        self.n = impedance.j.shape[0]
        self._integral = [0.0] * self.n          # int r dt
        self.fault = ""
        # per-joint floats of the gains and limits, for the per-sample arithmetic
        self._gains = tuple(_per_joint(x, self.n) for x in (
            gains.lam, gains.kp, gains.ki, gains.kr, gains.eps, limits.torque_max))
        tol = limits.position_tolerance
        self._range = (_per_joint(np.asarray(limits.position_min, dtype=float) - tol, self.n),
                       _per_joint(np.asarray(limits.position_max, dtype=float) + tol, self.n))
        self._windup = _per_joint(np.asarray(limits.torque_max, dtype=float)
                                  / np.maximum(np.asarray(gains.ki, dtype=float), 1e-12), self.n)

    def reset(self) -> None:
        self._integral = [0.0] * self.n
        self.impedance.reset()
        self.fault = ""

    def _outside_range(self, x, what: str = "") -> str:
        """One line when x leaves [position_min - tolerance, position_max + tolerance]."""
        for i, (value, low, high) in enumerate(zip(x, *self._range)):
            if not (low <= value <= high):
                return (f"{what}joint {i + 1} at {np.degrees(value):.1f} deg left the software "
                        f"range [{np.degrees(low):.1f}, {np.degrees(high):.1f}] deg")
        return ""

    def _check_limits(self, q: np.ndarray, qd: np.ndarray, q_imp: np.ndarray) -> str:
        """Joint range and velocity (section 4.4.2), and the impedance reference q_d,imp:
        outside the range the controller would drive the joint out too, whatever the
        cause (e.g. an impedance state integrated over a long gap)."""
        fault = self._outside_range(q)
        for i in range(self.n):
            if not fault and abs(qd[i]) > self.limits.velocity_max[i]:
                fault = (f"joint {i + 1} velocity {qd[i]:.2f} rad/s exceeds "
                         f"{self.limits.velocity_max[i]:.2f} rad/s")
        return fault or self._outside_range(q_imp, "impedance reference q_d,imp of ")

    def update(self, q, qd, ref: Sample, tau_p_meas, tau_net, dt: float,
               adapt: bool = True) -> ControlStep:
        """Compute u for the measured (q, q'), reference and human torques; advance by dt.

        The arithmetic is per joint on plain floats: on 1-2 joints numpy's call overhead
        was most of the law's cost (issue #20)."""
        q, qd, tau_p, tau = (np.asarray(x, dtype=float).tolist()
                             for x in (q, qd, tau_p_meas, tau_net))
        rp, rv, ra = (np.asarray(x, dtype=float).tolist()
                      for x in (ref.position, ref.velocity, ref.acceleration))
        lam, kp, ki, kr, eps, tmax = self._gains
        imp = self.impedance
        ip, iv = imp.position.tolist(), imp.velocity.tolist()
        qt_dd = imp.accelerations(ip, iv, tau)                                   # (5.5)
        xi = [x - y - z for x, y, z in zip(q, rp, ip)]                            # (5.13)
        xi_dot = [x - y - z for x, y, z in zip(qd, rv, iv)]                       # (5.14)
        v = [y - g * e for y, g, e in zip(rv, lam, xi)]                           # (5.17)
        v_dot = [y - g * e for y, g, e in zip(ra, lam, xi_dot)]                   # (5.18)
        r = [ed + g * e for ed, g, e in zip(xi_dot, lam, xi)]                     # (5.19)
        a = [x + y for x, y in zip(v_dot, qt_dd)]
        b = [x + y for x, y in zip(v, iv)]
        tau_r = [k * x / (abs(x) + e) for k, x, e in zip(kr, r, eps)]            # (5.34), smoothed
        ff = self.estimator.feedforward(q, qd, a, b)                             # (5.16)/(6.7)
        u_raw = [f - p * x - i * s - t + h
                 for f, p, x, i, s, t, h in zip(ff, kp, r, ki, self._integral, tau_r, tau_p)]
        q_imp = [x + y for x, y in zip(rp, ip)]                                   # (5.10)
        qd_imp = [x + y for x, y in zip(rv, iv)]                                  # (5.11)
        if not self.fault:
            self.fault = self._check_limits(q, qd, q_imp)
        if not self.fault and not all(map(math.isfinite, u_raw)):
            self.fault = "control law produced a non-finite command"
        if self.fault:
            u = [0.0] * self.n
            adapt = False
        else:
            u = [min(max(x, -m), m) for x, m in zip(u_raw, tmax)]
        saturated = any(abs(x) > m for x, m in zip(u_raw, tmax))
        estimates = self.estimator.values()
        h = min(dt, self.max_step)
        if adapt:
            self.estimator.adapt(q, qd, a, b, r, h)                             # (5.44)/(6.35-6.36)
        if not self.fault:
            # Anti-windup: the integral term alone never asks for more than the motor limit.
            self._integral = [min(max(s + x * h, -w), w)
                              for s, x, w in zip(self._integral, r, self._windup)]
        imp.step(tau, dt)
        return ControlStep(np.array(u), np.array(u_raw), np.array(q_imp), np.array(qd_imp),
                           np.array(xi), np.array(xi_dot), np.array(r), saturated, adapt,
                           estimates, self.fault)

    @property
    def integral(self) -> np.ndarray:
        """int r dt (clipped for anti-windup)."""
        return np.array(self._integral)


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
