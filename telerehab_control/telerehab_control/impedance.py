"""Impedance model of section 5.2. No ROS imports."""
from __future__ import annotations

import numpy as np

__all__ = ["ImpedanceModel", "damping_for_ratio"]


def damping_for_ratio(inertia: np.ndarray, stiffness: np.ndarray, zeta: float) -> np.ndarray:
    """b_i = sqrt(4 zeta^2 j_i k_i), eq. (5.7)."""
    return np.sqrt(4.0 * zeta**2 * inertia * stiffness)


class ImpedanceModel:
    """Per-joint (J s^2 + B s + K) q~_tau_net = -tau_net, eq. (5.5)-(5.6).

    The printed (5.5) has +tau_net on the right. With tau_p signed as in (4.1) (positive
    when the patient resists positive motion) that would push q_d,imp *past* q_d; the
    thesis' figures (q_d,imp peaks at 68.2 deg for q_d = 90 deg) need the resisting torque
    to pull q_d,imp back toward rest, hence the minus sign (docs/design.md).

    The state (q~, q~') is integrated with RK4 in sub-steps of at most
    :attr:`max_step` (half the inverse of the fastest pole, ~10 ms with the thesis values,
    so one sub-step at the usual 1 ms): a long dt, e.g. a realtime loop that skipped
    samples, stays accurate instead of leaving RK4's stability region (h |pole| > 2.8).
    """

    def __init__(self, inertia, damping, stiffness):
        self.j = np.asarray(inertia, dtype=float)
        self.b = np.asarray(damping, dtype=float)
        self.k = np.asarray(stiffness, dtype=float)
        if np.any(self.j <= 0) or np.any(self.b < 0) or np.any(self.k < 0):
            raise ValueError("impedance J must be > 0 and B, K >= 0")
        self._jbk = (self.j.tolist(), self.b.tolist(), self.k.tolist())
        self.position = np.zeros_like(self.j)   # q~_tau_net
        self.velocity = np.zeros_like(self.j)   # q~_tau_net'
        self.max_step = 0.5 / float(np.max(self.fastest_pole()))

    @property
    def damping_ratio(self) -> np.ndarray:
        """zeta = b / (2 sqrt(j k)), inverse of (5.7)."""
        return self.b / (2.0 * np.sqrt(self.j * self.k))

    def fastest_pole(self) -> np.ndarray:
        """|s| of the fastest root of J s^2 + B s + K per joint [rad/s]."""
        disc = self.b**2 - 4.0 * self.j * self.k
        real = (self.b + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * self.j)
        return np.maximum(np.where(disc >= 0.0, real, np.sqrt(self.k / self.j)), 1e-9)

    def acceleration(self, position, velocity, tau_net) -> np.ndarray:
        """q~'' of (5.5), arrays in and out."""
        return np.array(self.accelerations(*(np.asarray(x, dtype=float).tolist()
                                             for x in (position, velocity, tau_net))))

    def accelerations(self, position: list[float], velocity: list[float],
                      tau_net: list[float]) -> list[float]:
        """q~'' = (-tau_net - B q~' - K q~) / J, eq. (5.5), per joint on plain floats (the
        controller calls it five times a sample: numpy's call overhead on 1-2 element
        arrays was most of its cost)."""
        return [(-t - b * v - k * p) / j
                for j, b, k, p, v, t in zip(self._jbk[0], self._jbk[1], self._jbk[2],
                                            position, velocity, tau_net)]

    def step(self, tau_net, dt: float) -> np.ndarray:
        """Advance by dt with tau_net held; returns q~'' at the start of the step."""
        tau = np.asarray(tau_net, dtype=float).tolist()
        n = max(1, int(np.ceil(dt / self.max_step - 1e-9)))
        first = self._rk4(tau, dt / n)
        for _ in range(n - 1):
            self._rk4(tau, dt / n)
        return np.array(first)

    def _rk4(self, tau: list[float], dt: float) -> list[float]:
        """One classical RK4 step of (5.5) for every joint (the joints are independent)."""
        f = self.accelerations
        p0, v0 = self.position.tolist(), self.velocity.tolist()
        half = 0.5 * dt
        k1p, k1v = v0, f(p0, v0, tau)
        p, v = [x + half * k for x, k in zip(p0, k1p)], [x + half * k for x, k in zip(v0, k1v)]
        k2p, k2v = v, f(p, v, tau)
        p, v = [x + half * k for x, k in zip(p0, k2p)], [x + half * k for x, k in zip(v0, k2v)]
        k3p, k3v = v, f(p, v, tau)
        p, v = [x + dt * k for x, k in zip(p0, k3p)], [x + dt * k for x, k in zip(v0, k3v)]
        k4p, k4v = v, f(p, v, tau)
        w = dt / 6.0
        self.position = np.array([x + w * (a + 2 * b + 2 * c + d)
                                  for x, a, b, c, d in zip(p0, k1p, k2p, k3p, k4p)])
        self.velocity = np.array([x + w * (a + 2 * b + 2 * c + d)
                                  for x, a, b, c, d in zip(v0, k1v, k2v, k3v, k4v)])
        return k1v

    def reset(self) -> None:
        self.position = np.zeros_like(self.j)
        self.velocity = np.zeros_like(self.j)
