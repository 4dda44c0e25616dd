"""Model estimates used by the adaptive impedance controllers. No ROS imports.

An estimator supplies the model term  M^ a + C^ b  of the control laws (5.16)/(6.7), with
a = v' + q~''_tau_net and b = v + q~'_tau_net, and adapts itself from the sliding error r.

* :class:`SlotineLiEstimator` - ARII: M^ a + C^ b = Y p^, adaptive law (5.44).
* :class:`RbfEstimator` - RBFNN-I: element-wise Gaussian RBF networks for M^ and C^,
  eq. (6.1)-(6.2), (6.19)-(6.20), weight laws (6.35)-(6.36).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["QubeRegressor", "TwoLinkRegressor", "SlotineLiEstimator", "RbfEstimator",
           "gaussian_layer"]


class QubeRegressor:
    """1-DOF: u = m q'' + c q', so Y = [a, b] and p = [m, c] (an inertia/damping pair)."""

    names = ("m", "c")

    def __call__(self, q, qd, a, b) -> np.ndarray:
        return np.array(self.rows(q, qd, a, b))

    def rows(self, q, qd, a, b) -> list[list[float]]:
        """Y as rows of plain floats."""
        return [[a[0], b[0]]]


class TwoLinkRegressor:
    """Regressor of the planar two-link arm with p = [a1, a2, a3], eq. (5.30)-(5.32).

    Derived from M^(5.30) a + C^(5.31) b. The printed Y12 of (5.32) has the sign of the
    q1' q~'_tau_net,2 product flipped; this form is the one that satisfies (5.28).
    """

    names = ("a1", "a2", "a3")

    def __call__(self, q, qd, a, b) -> np.ndarray:
        return np.array(self.rows(q, qd, a, b))

    def rows(self, q, qd, a, b) -> list[list[float]]:
        """Y of (5.32) as rows of plain floats."""
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        y12 = (2 * a[0] + a[1]) * c2 - (qd[1] * b[0] + (qd[0] + qd[1]) * b[1]) * s2
        y22 = a[0] * c2 + qd[0] * b[0] * s2
        return [[a[0], y12, a[1]],
                [0.0, y22, a[0] + a[1]]]                             # (5.32)


class SlotineLiEstimator:
    """ARII parameter estimate p^ with the adaptive law p^' = -Gamma^-1 Y^T r (5.44)."""

    def __init__(self, regressor, gamma, initial):
        self.regressor = regressor
        self.gamma_inv = 1.0 / np.asarray(gamma, dtype=float)     # Gamma is diagonal
        self.p = np.array(initial, dtype=float)
        if self.p.shape != self.gamma_inv.shape:
            raise ValueError("gamma and initial estimates must have one entry per parameter")
        self.names = tuple(regressor.names)
        self._gamma_inv = self.gamma_inv.tolist()
        self._last = None         # (inputs, Y) of the last regressor evaluation

    def _rows(self, q, qd, a, b) -> list[list[float]]:
        """Y(q, q', a, b); a control step asks twice (feedforward, then adapt) for the same
        inputs, and gets the rows of the first evaluation the second time."""
        key = (tuple(q), tuple(qd), tuple(a), tuple(b))
        if self._last is None or self._last[0] != key:
            self._last = (key, self.regressor.rows(q, qd, a, b))
        return self._last[1]

    def feedforward(self, q, qd, a, b) -> list[float]:
        """Y p^ = M^ a + C^ b, eq. (5.28), per joint (plain floats)."""
        p = self.p.tolist()
        return [sum(y * x for y, x in zip(row, p)) for row in self._rows(q, qd, a, b)]

    def adapt(self, q, qd, a, b, r, dt: float) -> None:
        """p^ += -Gamma^-1 Y^T r dt, eq. (5.44)."""
        y = self._rows(q, qd, a, b)
        y_t_r = [sum(row[j] * x for row, x in zip(y, r)) for j in range(len(self._gamma_inv))]
        self.p = np.array([p - dt * g * e for p, g, e in zip(self.p.tolist(), self._gamma_inv, y_t_r)])

    def values(self) -> np.ndarray:
        return self.p.copy()


def gaussian_layer(x: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """phi_j = exp(-||x - c_j||^2 / sigma^2), eq. (6.1); centers has one column per node."""
    d = centers - np.asarray(x, dtype=float)[:, None]
    return np.exp(-np.sum(d * d, axis=0) / width**2)


class RbfEstimator:
    """RBF networks M^_ij = W_M,ij^T phi_M(q), C^_ij = W_C,ij^T phi_C(z), z = [q, q'].

    The weight laws follow from the Lyapunov function (6.24): with W~ = W^ - W,
    W^_M,ij' = -Gamma_M phi_M a_j r_i and W^_C,ij' = -Gamma_C phi_C b_j r_i. The printed
    (6.35)/(6.36) carry the opposite sign convention of (6.19) and (6.36) multiplies by
    v' instead of v + q~'_tau_net; see docs/design.md.
    """

    def __init__(self, n_joints: int, m_centers, c_centers, width: float, gamma_m, gamma_c):
        self.n = n_joints
        self.m_centers = np.asarray(m_centers, dtype=float).reshape(n_joints, -1)
        self.c_centers = np.asarray(c_centers, dtype=float).reshape(2 * n_joints, -1)
        nodes = self.m_centers.shape[1]
        if self.c_centers.shape[1] != nodes:
            raise ValueError("M and C networks must have the same number of nodes")
        if width <= 0:
            raise ValueError("Gaussian width must be > 0")
        self.width = float(width)
        self.gamma_m = np.broadcast_to(np.asarray(gamma_m, dtype=float), (nodes,)).copy()
        self.gamma_c = np.broadcast_to(np.asarray(gamma_c, dtype=float), (nodes,)).copy()
        self.w_m = np.zeros((n_joints, n_joints, nodes))
        self.w_c = np.zeros((n_joints, n_joints, nodes))
        ij = [(i, j) for i in range(n_joints) for j in range(n_joints)]
        self.names = tuple(f"M{i + 1}{j + 1}" for i, j in ij) + tuple(f"C{i + 1}{j + 1}" for i, j in ij)
        self._last = None

    def matrices(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M^, C^, phi_M, phi_C) at (q, q'), eq. (6.2)."""
        phi_m = gaussian_layer(q, self.m_centers, self.width)
        phi_c = gaussian_layer(np.concatenate([q, qd]), self.c_centers, self.width)
        return self.w_m @ phi_m, self.w_c @ phi_c, phi_m, phi_c

    def feedforward(self, q, qd, a, b) -> list[float]:
        m_hat, c_hat, phi_m, phi_c = self.matrices(q, qd)
        self._last = (m_hat, c_hat, phi_m, phi_c, np.array(q), np.array(qd))
        return (m_hat @ a + c_hat @ b).tolist()

    def adapt(self, q, qd, a, b, r, dt: float) -> None:
        """Weight laws (6.35)-(6.36) with the signs of the Lyapunov proof."""
        last = self._last
        if last is not None and np.array_equal(last[4], q) and np.array_equal(last[5], qd):
            phi_m, phi_c = last[2], last[3]
        else:
            _, _, phi_m, phi_c = self.matrices(q, qd)
        # W_M,ij -= dt Gamma_M phi_M a_j r_i ; W_C,ij -= dt Gamma_C phi_C b_j r_i
        self.w_m -= dt * np.einsum("i,j,k->ijk", r, a, self.gamma_m * phi_m)
        self.w_c -= dt * np.einsum("i,j,k->ijk", r, b, self.gamma_c * phi_c)

    def values(self) -> np.ndarray:
        if self._last is None:
            return np.zeros(2 * self.n * self.n)
        return np.concatenate([self._last[0].ravel(), self._last[1].ravel()])
