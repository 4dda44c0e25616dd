"""Rigid-body models of the testbeds (thesis ch. 3-4). No ROS imports.

* :class:`PlanarTwoLink` - horizontal 2-DOF elbow-wrist arm, eq. (3.6)-(3.11). Used for
  the exoskeleton and, with the patient column of Table 4.1, for the patient's forearm
  and hand.
* :class:`QubeModel` - identified 1-DOF Quanser QUBE voltage model, eq. (4.20)-(4.22).
"""
from __future__ import annotations

import math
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

    def _inertia(self, c2: float) -> tuple[float, float]:
        """m11 and m12 of M(q) for cos(q2) = c2, eq. (3.7) and (3.9); m22 (3.8) is constant."""
        return (self._m11_const + 2.0 * self._coupling * c2,                # (3.7)
                self._coupling * c2 + self._m22)                            # (3.9)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), eq. (3.7)-(3.9)."""
        m11, m12 = self._inertia(math.cos(q[1]))
        return np.array([[m11, m12], [m12, self._m22]])            # (3.8) on the diagonal

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q'), eq. (3.6) with h of (3.10)."""
        c11, c12, c21 = self._coriolis(math.sin(q[1]), float(qd[0]), float(qd[1]))
        return np.array([[c11, c12], [c21, 0.0]])

    def _coriolis(self, s2: float, qd1: float, qd2: float) -> tuple[float, float, float]:
        """C11, C12, C21 of C(q, q') for sin(q2) = s2, eq. (3.6) with h of (3.10); C22 = 0."""
        h = self._coupling * s2                                     # (3.10)
        return -h * qd2, -h * (qd1 + qd2), h * qd1

    def mass_matrix_rate(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dM/dt along a motion; used to check skew-symmetry of M' - 2C (Property 2)."""
        s = -self._coupling * np.sin(q[1]) * qd[1]
        return np.array([[2.0 * s, s], [s, 0.0]])

    def acceleration(self, q: np.ndarray, qd: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Forward dynamics q'' = M^-1 (torque - C q'), arrays in and out."""
        qd1, qd2 = qd.tolist()
        t1, t2 = np.asarray(torque, dtype=float).tolist()
        return np.array(self.acceleration_of(float(q[1]), qd1, qd2, t1, t2))

    def acceleration_of(self, q2: float, qd1: float, qd2: float, t1: float, t2: float
                        ) -> tuple[float, float]:
        """Forward dynamics of (3.6), q'' = M^-1 (torque - C q'), on plain floats (the
        plant's RK4 calls it four times a sample: numpy's call overhead on 2-element arrays
        was most of its cost). M is symmetric positive definite; the 2 x 2 system is solved
        by elimination with partial pivoting, as LAPACK's LU does."""
        c2, s2 = math.cos(q2), math.sin(q2)
        m11, m12 = self._inertia(c2)
        m22 = self._m22
        c11, c12, c21 = self._coriolis(s2, qd1, qd2)
        r1 = t1 - (c11 * qd1 + c12 * qd2)                                # torque - C q'
        r2 = t2 - c21 * qd1
        return _solve2(m11, m12, m12, m22, r1, r2)


def _solve2(a: float, b: float, c: float, d: float, r1: float, r2: float) -> tuple[float, float]:
    """x of [[a, b], [c, d]] x = [r1, r2] by Gaussian elimination with partial pivoting."""
    if abs(c) > abs(a):
        a, b, c, d, r1, r2 = c, d, a, b, r2, r1
    m = c / a
    x2 = (r2 - m * r1) / (d - m * b)
    return (r1 - b * x2) / a, x2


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
