"""Model estimates used by the adaptive impedance controllers. No ROS imports.

An estimator supplies the model term  M^ a + C^ b  of the control laws (5.16)/(6.7), with
a = v' + q~''_tau_net and b = v + q~'_tau_net, and adapts itself from the sliding error r.

* :class:`SlotineLiEstimator` - ARII: M^ a + C^ b = Y p^, adaptive law (5.44).
* :class:`RbfEstimator` - RBFNN-I: element-wise Gaussian RBF networks for M^ and C^,
  eq. (6.1)-(6.2), (6.19)-(6.20), weight laws (6.35)-(6.36).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel, layout

__all__ = ["QubeRegressor", "TwoLinkRegressor", "SlotineLiEstimator", "RbfEstimator",
           "gaussian_layer", "arii_rows", "arii_feedforward", "arii_adapt", "rbf_feedforward",
           "rbf_adapt"]


@kernel
def two_link_regressor(q, qd, a, b, y) -> None:
    """Y of (5.32) for p = [a1, a2, a3], rows of 3 in the flat y. The printed Y12 has the
    sign of the q1' q~'_tau_net,2 product flipped; this form satisfies (5.28)."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    y[0], y[2] = a[0], a[1]
    y[1] = (2 * a[0] + a[1]) * c2 - (qd[1] * b[0] + (qd[0] + qd[1]) * b[1]) * s2
    y[3] = 0.0
    y[4] = a[0] * c2 + qd[0] * b[0] * s2
    y[5] = a[0] + a[1]                                                 # (5.32)


@kernel
def arii_rows(q, qd, a, b, y) -> None:
    """The regressor Y(q, q', a, b) into the flat y: 1 joint u = m q'' + c q' (Y = [a, b]),
    2 joints the two-link arm (5.32)."""
    if len(q) == 1:
        y[0], y[1] = a[0], b[0]
    else:
        two_link_regressor(q, qd, a, b, y)


@kernel
def arii_feedforward(c, p, y, q, qd, a, b, ff, estimates) -> None:
    """Y p^ = M^ a + C^ b, eq. (5.28), per joint; Y is left in y for the adaptation of
    the same sample; the estimates used go to ``estimates``. c is Gamma^-1 (diagonal)."""
    arii_rows(q, qd, a, b, y)
    m = len(p)
    for j in range(m):
        estimates[j] = p[j]
    for i in range(len(q)):
        acc = 0.0
        for j in range(m):
            acc += y[i * m + j] * p[j]
        ff[i] = acc


@kernel
def arii_adapt(c, p, y, q, qd, a, b, r, dt: float) -> None:
    """p^ += -Gamma^-1 Y^T r dt, eq. (5.44), with the Y of this sample's feedforward."""
    m = len(p)
    for j in range(m):
        acc = 0.0
        for i in range(len(r)):
            acc += y[i * m + j] * r[i]
        p[j] = p[j] - dt * c[j] * acc


class QubeRegressor:
    """1-DOF: u = m q'' + c q', so Y = [a, b] and p = [m, c] (an inertia/damping pair)."""

    names = ("m", "c")

    def __call__(self, q, qd, a, b) -> np.ndarray:
        return np.array(self.rows(q, qd, a, b))

    def rows(self, q, qd, a, b) -> list[list[float]]:
        """Y as rows of plain floats."""
        y = [0.0] * 2
        getattr(arii_rows, "py_func", arii_rows)(q, qd, a, b, y)
        return [y]


class TwoLinkRegressor:
    """Regressor of the planar two-link arm with p = [a1, a2, a3], eq. (5.30)-(5.32)."""

    names = ("a1", "a2", "a3")

    def __call__(self, q, qd, a, b) -> np.ndarray:
        return np.array(self.rows(q, qd, a, b))

    def rows(self, q, qd, a, b) -> list[list[float]]:
        """Y of (5.32) as rows of plain floats."""
        y = [0.0] * 6
        getattr(two_link_regressor, "py_func", two_link_regressor)(
            *(np.asarray(x, dtype=float).tolist() for x in (q, qd, a, b)), y)
        return [y[0:3], y[3:6]]


class SlotineLiEstimator:
    """ARII parameter estimate p^ with the adaptive law p^' = -Gamma^-1 Y^T r (5.44).

    ``const``, ``state`` (p^) and ``scratch`` (Y) are what the controller's compiled step
    hands arii_feedforward and arii_adapt."""

    def __init__(self, regressor, gamma, initial):
        self.regressor = regressor
        self.gamma_inv = 1.0 / np.asarray(gamma, dtype=float)     # Gamma is diagonal
        p = np.array(initial, dtype=float)
        if p.shape != self.gamma_inv.shape:
            raise ValueError("gamma and initial estimates must have one entry per parameter")
        self.names = tuple(regressor.names)
        self.const = compiled.vector(self.gamma_inv)
        self.state = compiled.vector(p)
        self.n_joints = 1 if isinstance(regressor, QubeRegressor) else 2
        self.scratch = compiled.vector(self.n_joints * len(p))
        self.estimates = compiled.vector(len(p))       # the p^ of the last feedforward

    @property
    def p(self) -> np.ndarray:
        return np.array(self.state, dtype=float)

    def _args(self, *vectors):
        return tuple(compiled.arg(v) for v in vectors)

    def feedforward(self, q, qd, a, b) -> list[float]:
        """Y p^ = M^ a + C^ b, eq. (5.28), per joint (plain floats)."""
        ff = compiled.vector(len(q))
        arii_feedforward(self.const, self.state, self.scratch, *self._args(q, qd, a, b), ff,
                         self.estimates)
        return [float(x) for x in ff]

    def adapt(self, q, qd, a, b, r, dt: float) -> None:
        """p^ += -Gamma^-1 Y^T r dt, eq. (5.44)."""
        q, qd, a, b, r = self._args(q, qd, a, b, r)
        arii_rows(q, qd, a, b, self.scratch)
        arii_adapt(self.const, self.state, self.scratch, q, qd, a, b, r, float(dt))

    def values(self) -> np.ndarray:
        return self.p


def gaussian_layer(x: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """phi_j = exp(-||x - c_j||^2 / sigma^2), eq. (6.1); centers has one column per node
    (:func:`gaussian_into`, arrays in and out)."""
    centers = np.asarray(centers, dtype=float)
    out = compiled.vector(centers.shape[1])
    gaussian_into(compiled.arg(x), compiled.arg(centers.ravel()), 0, centers.shape[1], 0,
                  float(width), out)
    return np.array(out)


@kernel
def gaussian_into(x, centers, at: int, nodes: int, offset: int, width: float, out) -> None:
    """phi_k = exp(-||x - c_k||^2 / sigma^2), eq. (6.1), into out[offset:offset + nodes];
    the centers are flat in centers[at:], one row of ``nodes`` per input."""
    w2 = width ** 2
    for k in range(nodes):
        acc = 0.0
        for i in range(len(x)):
            d = centers[at + i * nodes + k] - x[i]
            acc += d * d
        out[offset + k] = math.exp(-acc / w2)


class RbfConst(NamedTuple):
    """The head of an RBF estimator's constant vector; behind it Gamma_M and Gamma_C
    (``nodes`` each), the M network's centers (n rows of ``nodes``) and the C network's
    (2 n rows, inputs z = [q, q'])."""

    nodes: int
    width: float


RL, RBF_HEAD = layout(RbfConst)


@kernel
def rbf_blocks(c, n: int) -> tuple[int, int, int, int, int]:
    """nodes and the offsets of Gamma_M, Gamma_C, the M centers and the C centers in c."""
    nodes = int(c[RL.nodes])
    gm = RBF_HEAD
    return nodes, gm, gm + nodes, gm + 2 * nodes, gm + 2 * nodes + n * nodes


@kernel
def rbf_layers(c, s, q, qd) -> None:
    """phi_M(q) and phi_C(q, q') of (6.1) into s[0:nodes] and s[nodes:2 nodes]."""
    n = len(q)
    nodes, _, _, mc, cc = rbf_blocks(c, n)
    z = np.empty(2 * n)
    for i in range(n):
        z[i], z[n + i] = q[i], qd[i]
    gaussian_into(q, c, mc, nodes, 0, c[RL.width], s)
    gaussian_into(z, c, cc, nodes, nodes, c[RL.width], s)


@kernel
def rbf_feedforward(c, w, s, q, qd, a, b, ff, estimates) -> None:
    """M^ a + C^ b with M^_ij = W_M,ij^T phi_M(q), C^_ij = W_C,ij^T phi_C(q, q'), eq.
    (6.1)-(6.2), (6.7). w = [W_M, W_C] flat (i, j, node); s keeps phi_M, phi_C for the
    adaptation; the estimates are [M^, C^] (row-major)."""
    n = len(q)
    nodes = int(c[RL.nodes])
    rbf_layers(c, s, q, qd)
    half = n * n * nodes
    for i in range(n):
        acc_m, acc_c = 0.0, 0.0
        for j in range(n):
            m_ij, c_ij = 0.0, 0.0
            base = (i * n + j) * nodes
            for k in range(nodes):
                m_ij += w[base + k] * s[k]
                c_ij += w[half + base + k] * s[nodes + k]
            estimates[i * n + j], estimates[n * n + i * n + j] = m_ij, c_ij
            acc_m += m_ij * a[j]
            acc_c += c_ij * b[j]
        ff[i] = acc_m + acc_c


@kernel
def rbf_adapt(c, w, s, q, qd, a, b, r, dt: float) -> None:
    """The weight laws W^_M,ij' = -Gamma_M phi_M a_j r_i, W^_C,ij' = -Gamma_C phi_C b_j r_i
    ((6.35)-(6.36) with the signs of the Lyapunov proof), with the phi of this sample's
    feedforward."""
    n = len(q)
    nodes, gm, gc, _, _ = rbf_blocks(c, n)
    half = n * n * nodes
    for i in range(n):
        for j in range(n):
            base = (i * n + j) * nodes
            for k in range(nodes):
                w[base + k] -= dt * (r[i] * a[j] * (c[gm + k] * s[k]))
                w[half + base + k] -= dt * (r[i] * b[j] * (c[gc + k] * s[nodes + k]))


class RbfEstimator:
    """RBF networks M^_ij = W_M,ij^T phi_M(q), C^_ij = W_C,ij^T phi_C(z), z = [q, q'].

    The weight laws follow from the Lyapunov function (6.24): with W~ = W^ - W,
    W^_M,ij' = -Gamma_M phi_M a_j r_i and W^_C,ij' = -Gamma_C phi_C b_j r_i. The printed
    (6.35)/(6.36) carry the opposite sign convention of (6.19) and (6.36) multiplies by
    v' instead of v + q~'_tau_net; see docs/design.md. The weights are one float64 array
    (``state``) in both forms of the laws; ``w_m`` and ``w_c`` are (n, n, nodes) views of it.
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
        self.const = compiled.vector([nodes, self.width, *self.gamma_m.tolist(),
                                      *self.gamma_c.tolist(), *self.m_centers.ravel().tolist(),
                                      *self.c_centers.ravel().tolist()])
        self.state = np.zeros(2 * n_joints * n_joints * nodes)
        half = n_joints * n_joints * nodes
        self.w_m = self.state[:half].reshape(n_joints, n_joints, nodes)
        self.w_c = self.state[half:].reshape(n_joints, n_joints, nodes)
        self.scratch = np.zeros(2 * nodes)
        self.estimates = np.zeros(2 * n_joints * n_joints)   # [M^, C^] of the last feedforward
        ij = [(i, j) for i in range(n_joints) for j in range(n_joints)]
        self.names = tuple(f"M{i + 1}{j + 1}" for i, j in ij) + tuple(f"C{i + 1}{j + 1}" for i, j in ij)

    def matrices(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(M^, C^, phi_M, phi_C) at (q, q'), eq. (6.2)."""
        phi_m = gaussian_layer(q, self.m_centers, self.width)
        phi_c = gaussian_layer(np.concatenate([q, qd]), self.c_centers, self.width)
        return self.w_m @ phi_m, self.w_c @ phi_c, phi_m, phi_c

    def feedforward(self, q, qd, a, b) -> list[float]:
        ff = np.zeros(self.n)
        rbf_feedforward(self.const, self.state, self.scratch, *(np.asarray(x, dtype=float)
                        for x in (q, qd, a, b)), ff, self.estimates)
        return ff.tolist()

    def adapt(self, q, qd, a, b, r, dt: float) -> None:
        """Weight laws (6.35)-(6.36) with the signs of the Lyapunov proof."""
        q, qd, a, b, r = (np.asarray(x, dtype=float) for x in (q, qd, a, b, r))
        rbf_layers(self.const, self.scratch, q, qd)
        rbf_adapt(self.const, self.state, self.scratch, q, qd, a, b, r, float(dt))

    def values(self) -> np.ndarray:
        return self.estimates.copy()
