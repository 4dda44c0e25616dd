"""Human models (thesis sections 4.3.2-4.3.4). No ROS imports."""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel

__all__ = ["KelvinVoigtPatient", "PhmiCoupling", "IntegralTherapist", "GatedIntegralTherapist",
           "kelvin_voigt", "cuff_force", "cuff_joint_torques", "integral_therapist"]


@kernel
def kelvin_voigt(k: float, d: float, rest: float, q: float, qd: float) -> float:
    """Visco-elastic patient joint torque K_p (q - q_o) + D_p q', eq. (4.3)."""
    return k * (q - rest) + d * qd


@kernel
def cuff_force(kl: float, dl: float, qe: float, qp: float, qde: float, qdp: float) -> float:
    """Cuff force F_i = k_i ds_i + d_i ds_i', ds_i = l_si (q_ei - q_pi), eq. (4.4)-(4.7),
    with kl = k_i l_si and dl = d_i l_si."""
    return kl * (qe - qp) + dl * (qde - qdp)


@kernel
def cuff_joint_torques(ls1: float, ls2: float, l1: float, q2: float, f1: float, f2: float
                       ) -> tuple[float, float]:
    """Joint torques J1^T F1 + J2^T F2 of (4.16)-(4.18) for a body whose second joint is
    at q2. The cuff forces act perpendicular to their links (4.10)-(4.11); projecting the
    Jacobians (4.16)-(4.17) on those directions leaves these lever arms. The sign follows
    tau_p of (4.1): positive when the exoskeleton is ahead of the arm, i.e. a torque that
    resists the exoskeleton's positive motion."""
    return ls1 * f1 + (l1 * math.cos(q2) + ls2) * f2, ls2 * f2


@dataclass(frozen=True)
class KelvinVoigtPatient:
    """Patient joint stiffness K_p, damping D_p and rest position q_o, eq. (4.3)."""

    stiffness: np.ndarray
    damping: np.ndarray
    rest: np.ndarray

    @cached_property
    def _per_joint(self) -> tuple[list[float], list[float], list[float]]:
        """K_p, D_p, q_o per joint (the plant's constants; the torque is kelvin_voigt)."""
        return (np.asarray(self.stiffness, dtype=float).tolist(),
                np.asarray(self.damping, dtype=float).tolist(),
                np.asarray(self.rest, dtype=float).tolist())


@dataclass(frozen=True)
class PhmiCoupling:
    """Spring-damper cuffs between exoskeleton and patient arm, eq. (4.4)-(4.18).

    ``stiffness``/``damping`` are k_i, d_i of (4.4)-(4.5) (the thesis' K_pHMI, D_pHMI,
    applied to the sensor displacement l_si (q_ei - q_pi)); ``sensor_position`` are the
    l_si of (4.6), which the thesis does not give (docs/assumptions.md).
    """

    stiffness: np.ndarray
    damping: np.ndarray
    sensor_position: np.ndarray

    @cached_property
    def _gains(self) -> tuple[list[float], list[float]]:
        """k_i l_si and d_i l_si."""
        ls = self.sensor_position
        return (np.asarray(self.stiffness * ls, dtype=float).tolist(),
                np.asarray(self.damping * ls, dtype=float).tolist())

    @cached_property
    def _lever(self) -> list[float]:
        return np.asarray(self.sensor_position, dtype=float).tolist()


@kernel
def integral_therapist(gain, start, integral, t: float, q_desired, q_slave, dt: float,
                       out) -> None:
    """tau_t = -K_t int_{t_E}^t (q_desL - q_s) dt, (4.19) signed like tau_p, into out: each
    joint integrates from its start of region E (before it the integrand is zero)."""
    for i in range(len(integral)):
        target = q_desired[i] if t >= start[i] else q_slave[i]
        integral[i] = integral[i] + (target - q_slave[i]) * dt                      # (4.19)
        out[i] = -(gain[i] * integral[i])


@dataclass
class IntegralTherapist:
    """Therapist as an integral controller, tau_t = K_t int(q_desL - q_s), eq. (4.19)."""

    gain: np.ndarray
    integral: np.ndarray

    def update(self, q_desired: np.ndarray, q_slave: np.ndarray, dt: float) -> np.ndarray:
        """Advance the integral by one sample and return tau_t (4.19)."""
        n = len(self.gain)
        return -_integral_step(self, np.full(n, -np.inf), -np.inf, q_desired, q_slave, dt)


def _integral_step(law: IntegralTherapist, start, t: float, q_desired, q_slave, dt: float):
    """One :func:`integral_therapist` step of ``law`` (its integral kept as a float64 array)."""
    law.integral = np.asarray(law.integral, dtype=float)
    out = np.empty(len(law.integral))
    integral_therapist(np.asarray(law.gain, dtype=float), start, law.integral, float(t),
                       compiled.arg(q_desired), compiled.arg(q_slave), float(dt), out)
    return out


@dataclass
class GatedIntegralTherapist:
    """(4.19) signed like tau_p and integrating from each joint's start of region E.

    tau_t = -K_t int_{t_E}^t (q_desL - q_s) dt (docs/design.md, "Therapist torque sign"):
    before ``start`` the integrand is zero. ``law`` is the plain (4.19) integrator.
    """

    law: IntegralTherapist
    start: np.ndarray

    def __post_init__(self):
        self.start = np.asarray(self.start, dtype=float)
        z = np.zeros(len(self.law.gain))
        compiled.prepare("the integral therapist", [(integral_therapist, (
            z, z, z.copy(), 0.0, compiled.arg(z), compiled.arg(z), 1e-3, z.copy()))])

    @classmethod
    def of(cls, gain, start) -> "GatedIntegralTherapist":
        gain = np.asarray(gain, dtype=float)
        return cls(IntegralTherapist(gain, np.zeros(gain.shape[0])), np.asarray(start, dtype=float))

    def update(self, t: float, q_desired: np.ndarray, q_slave: np.ndarray, dt: float) -> np.ndarray:
        """tau_t of the sample at time ``t`` [s since the epoch], one step of ``dt``."""
        return _integral_step(self.law, self.start, t, q_desired, q_slave, dt)
