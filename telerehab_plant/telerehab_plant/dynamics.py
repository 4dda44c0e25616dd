"""Rigid-body models of the testbeds (thesis ch. 3-4). No ROS imports.

* :class:`PlanarTwoLink` - horizontal 2-DOF elbow-wrist arm, eq. (3.6)-(3.11). Used for
  the exoskeleton and, with the patient column of Table 4.1, for the patient's forearm
  and hand.
* :class:`QubeModel` - identified 1-DOF Quanser QUBE voltage model, eq. (4.20)-(4.22).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telerehab_common.compiled import kernel, layout, pack

__all__ = ["TwoLinkParams", "TwoLinkConst", "PlanarTwoLink", "QubeParams", "QubeConst",
           "QubeModel", "EXO_TABLE_4_1", "PATIENT_TABLE_4_1", "two_link_acceleration",
           "qube_acceleration", "solve2"]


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


class TwoLinkConst(NamedTuple):
    """The constant parts of M(q) and C(q, q') of a two-link arm, eq. (3.7)-(3.10): the
    fields of its block of a law's constant vector (telerehab_common.compiled.layout)."""

    m11_const: float     # m1 lc1^2 + I1 + m2 (l1^2 + lc2^2) + I2 of (3.7)
    m22: float           # m2 lc2^2 + I2, (3.8)
    coupling: float      # m2 l1 lc2 of (3.7), (3.9), (3.10)


TL, TWO_LINK_SIZE = layout(TwoLinkConst)


@kernel
def two_link_inertia(k, o: int, c2: float) -> tuple[float, float]:
    """m11 and m12 of M(q) for cos(q2) = c2 (the arm's block at k[o:]), eq. (3.7) and
    (3.9); m22 (3.8) is constant."""
    return (k[o + TL.m11_const] + 2.0 * k[o + TL.coupling] * c2,        # (3.7)
            k[o + TL.coupling] * c2 + k[o + TL.m22])                    # (3.9)


@kernel
def two_link_coriolis(k, o: int, s2: float, qd1: float, qd2: float
                      ) -> tuple[float, float, float]:
    """C11, C12, C21 of C(q, q') for sin(q2) = s2, eq. (3.6) with h of (3.10); C22 = 0."""
    h = k[o + TL.coupling] * s2                                        # (3.10)
    return -h * qd2, -h * (qd1 + qd2), h * qd1


@kernel
def solve2(a: float, b: float, c: float, d: float, r1: float, r2: float
           ) -> tuple[float, float]:
    """x of [[a, b], [c, d]] x = [r1, r2] by Gaussian elimination with partial pivoting,
    as LAPACK's LU does."""
    if abs(c) > abs(a):
        a, b, c, d, r1, r2 = c, d, a, b, r2, r1
    m = c / a
    x2 = (r2 - m * r1) / (d - m * b)
    return (r1 - b * x2) / a, x2


@kernel
def two_link_acceleration(k, o: int, q2: float, qd1: float, qd2: float, t1: float,
                          t2: float) -> tuple[float, float]:
    """Forward dynamics of (3.6), q'' = M^-1 (torque - C q'); M is symmetric positive
    definite."""
    c2, s2 = math.cos(q2), math.sin(q2)
    m11, m12 = two_link_inertia(k, o, c2)
    c11, c12, c21 = two_link_coriolis(k, o, s2, qd1, qd2)
    r1 = t1 - (c11 * qd1 + c12 * qd2)                                  # torque - C q'
    r2 = t2 - c21 * qd1
    return solve2(m11, m12, m12, k[o + TL.m22], r1, r2)


class PlanarTwoLink:
    """M(q) q'' + C(q, q') q' of a horizontal two-link arm (no gravity); arrays in and out
    around the kernels above."""

    def __init__(self, params: TwoLinkParams):
        self.params = p = params
        self.block = TwoLinkConst(p.m1 * p.lc1**2 + p.i1 + p.m2 * (p.l1**2 + p.lc2**2) + p.i2,
                                  p.m2 * p.lc2**2 + p.i2, p.m2 * p.l1 * p.lc2)
        self.const = pack(TL, TWO_LINK_SIZE, **self.block._asdict())

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q), eq. (3.7)-(3.9)."""
        m11, m12 = two_link_inertia(self.const, 0, math.cos(q[1]))
        return np.array([[m11, m12], [m12, self.block.m22]])       # (3.8) on the diagonal

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q'), eq. (3.6) with h of (3.10)."""
        c11, c12, c21 = two_link_coriolis(self.const, 0, math.sin(q[1]), float(qd[0]), float(qd[1]))
        return np.array([[c11, c12], [c21, 0.0]])

    def mass_matrix_rate(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """dM/dt along a motion; used to check skew-symmetry of M' - 2C (Property 2)."""
        s = -self.block.coupling * np.sin(q[1]) * qd[1]
        return np.array([[2.0 * s, s], [s, 0.0]])

    def acceleration(self, q: np.ndarray, qd: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """Forward dynamics q'' = M^-1 (torque - C q'), arrays in and out."""
        qd1, qd2 = np.asarray(qd, dtype=float).tolist()
        t1, t2 = np.asarray(torque, dtype=float).tolist()
        return np.array(two_link_acceleration(self.const, 0, float(q[1]), qd1, qd2, t1, t2))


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


class QubeConst(NamedTuple):
    """The QUBE's (4.22) solved for q'': inertia c2/c1, damping 1/c1, Coulomb c3 by
    direction, and the smoothing velocity of sgn(): the fields of its block of a law's
    constant vector."""

    inertia: float
    damping: float
    c3_ccw: float
    c3_cw: float
    coulomb_velocity: float


QL, QUBE_SIZE = layout(QubeConst)


@kernel
def qube_friction(k, o: int, qd: float) -> float:
    """Direction-dependent Coulomb term c3 sgn(q') of (4.22), smoothed near rest (the
    QUBE's block at k[o:])."""
    c3 = k[o + QL.c3_ccw] if qd >= 0.0 else k[o + QL.c3_cw]
    return c3 * math.tanh(qd / k[o + QL.coulomb_velocity])


@kernel
def qube_acceleration(k, o: int, qd: float, torque: float) -> float:
    """q'' from (4.22) solved for the acceleration."""
    return (torque - k[o + QL.damping] * qd - qube_friction(k, o, qd)) / k[o + QL.inertia]


class QubeModel:
    """1-DOF QUBE with asymmetric Coulomb friction, eq. (4.20)-(4.22)."""

    def __init__(self, params: QubeParams):
        self.params = p = params
        self.inertia = p.c2 / p.c1
        self.damping = 1.0 / p.c1
        self.block = QubeConst(self.inertia, self.damping, p.c3_ccw, p.c3_cw, p.coulomb_velocity)
        self.const = pack(QL, QUBE_SIZE, **self.block._asdict())

    def friction(self, qd: float) -> float:
        return qube_friction(self.const, 0, float(qd))

    def acceleration(self, qd: float, torque: float) -> float:
        return qube_acceleration(self.const, 0, float(qd), float(torque))
