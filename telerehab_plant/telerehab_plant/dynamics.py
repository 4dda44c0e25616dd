"""Rigid-body models of the testbeds (thesis ch. 3-4). No ROS imports.

* :class:`PlanarTwoLink` - horizontal 2-DOF elbow-wrist arm, eq. (3.6)-(3.11). Used for
  the exoskeleton and, with the patient column of Table 4.1, for the patient's forearm
  and hand.
* :class:`QubeModel` - identified 1-DOF Quanser QUBE voltage model, eq. (4.20)-(4.22).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TwoLinkParams", "PlanarTwoLink", "QubeParams", "QubeModel",
           "EXO_TABLE_4_1", "PATIENT_TABLE_4_1"]


@dataclass(frozen=True)
class TwoLinkParams:
    """Link lengths l, centre-of-mass distances lc, masses m and COM inertias I (SI)."""

    l1: float
    l2: float
    lc1: float
    lc2: float
    m1: float
    m2: float
    i1: float
    i2: float

    def base_parameters(self) -> np.ndarray:
        """Minimal inertial parameters p_a = [a1, a2, a3] of section 5.3.1."""
        a1 = self.i1 + self.i2 + self.m1 * self.lc1**2 + self.m2 * self.l1**2 + self.m2 * self.lc2**2
        a2 = self.m2 * self.l1 * self.lc2
        a3 = self.i2 + self.m2 * self.lc2**2
        return np.array([a1, a2, a3])


# Table 4.1, exoskeleton column.
EXO_TABLE_4_1 = TwoLinkParams(l1=0.270, l2=0.144, lc1=0.206, lc2=0.064,
                              m1=1.883, m2=0.690, i1=0.011, i2=0.001)
# Table 4.1, patient column. The table prints "I_2 0.001" for both bodies; we read the
# second one as the patient's hand inertia I_p2 (docs/assumptions.md).
PATIENT_TABLE_4_1 = TwoLinkParams(l1=0.270, l2=0.150, lc1=0.092, lc2=0.075,
                                  m1=0.903, m2=0.367, i1=0.005, i2=0.001)


class PlanarTwoLink:
    """M(q) q'' + C(q, q') q' of a horizontal two-link arm (no gravity)."""

    def __init__(self, params: TwoLinkParams):
        self.params = params
        p = params
        # Constant parts of (3.7)-(3.10).
        self._m11_const = p.m1 * p.lc1**2 + p.i1 + p.m2 * (p.l1**2 + p.lc2**2) + p.i2
        self._m22 = p.m2 * p.lc2**2 + p.i2
        self._coupling = p.m2 * p.l1 * p.lc2

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), eq. (3.7)-(3.9)."""
        c2 = np.cos(q[1])
        m11 = self._m11_const + 2.0 * self._coupling * c2          # (3.7)
        m12 = self._coupling * c2 + self._m22                      # (3.9)
        return np.array([[m11, m12], [m12, self._m22]])            # (3.8) on the diagonal

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q'), eq. (3.6) with h of (3.10)."""
        h = self._coupling * np.sin(q[1])                          # (3.10)
        return np.array([[-h * qd[1], -h * (qd[0] + qd[1])],
                         [h * qd[0], 0.0]])

    def mass_matrix_rate(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dM/dt along a motion; used to check skew-symmetry of M' - 2C (Property 2)."""
        s = -self._coupling * np.sin(q[1]) * qd[1]
        return np.array([[2.0 * s, s], [s, 0.0]])

    def acceleration(self, q: np.ndarray, qd: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Forward dynamics q'' = M^-1 (torque - C q')."""
        return np.linalg.solve(self.mass_matrix(q), torque - self.coriolis_matrix(q, qd) @ qd)


@dataclass(frozen=True)
class QubeParams:
    """Identified QUBE model u = (c2/c1) q'' + (1/c1) q' + c3 sgn(q'), eq. (4.22).

    The thesis gives no numbers for c1, c2, c3; ours are chosen and explained in
    docs/assumptions.md. ``coulomb_velocity`` smooths sgn() near zero velocity
    (tanh(q'/v)) so a fixed-step integrator does not chatter at rest.
    """

    c1: float = 10.0
    c2: float = 0.5
    c3_ccw: float = 0.02     # used while q' > 0
    c3_cw: float = 0.025     # used while q' < 0
    coulomb_velocity: float = 0.01


class QubeModel:
    """1-DOF QUBE with asymmetric Coulomb friction, eq. (4.20)-(4.22)."""

    def __init__(self, params: QubeParams):
        self.params = params
        self.inertia = params.c2 / params.c1
        self.damping = 1.0 / params.c1

    def friction(self, qd: float) -> float:
        """Direction-dependent Coulomb term c3 sgn(q') of (4.22), smoothed near rest."""
        p = self.params
        c3 = p.c3_ccw if qd >= 0.0 else p.c3_cw
        return c3 * float(np.tanh(qd / p.coulomb_velocity))

    def acceleration(self, qd: float, torque: float) -> float:
        """q'' from (4.22) solved for the acceleration."""
        return (torque - self.damping * qd - self.friction(qd)) / self.inertia
