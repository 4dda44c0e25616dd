"""Impedance model of section 5.2. No ROS imports."""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel, layout, pack

__all__ = ["ImpedanceModel", "ImpedanceConst", "IL", "IMPEDANCE_SIZE", "damping_for_ratio", "impedance_acceleration",
           "impedance_advance"]


def damping_for_ratio(inertia: np.ndarray, stiffness: np.ndarray, zeta: float) -> np.ndarray:
    """b_i = sqrt(4 zeta^2 j_i k_i), eq. (5.7)."""
    return np.sqrt(4.0 * zeta**2 * inertia * stiffness)


class ImpedanceConst(NamedTuple):
    """The fields of the impedance model's block of a law's constant vector: the longest
    RK4 sub-step of :func:`impedance_advance` and J, B, K per joint."""

    max_step: float
    j: float
    b: float
    k: float


IL, IMPEDANCE_SIZE = layout(ImpedanceConst, j=2, b=2, k=2)


@kernel
def impedance_acceleration(j: float, b: float, k: float, p: float, v: float, t: float) -> float:
    """q~'' = (-tau_net - B q~' - K q~) / J, eq. (5.5), of one joint."""
    return (-t - b * v - k * p) / j


@kernel
def impedance_advance(c, o: int, state, tau, dt: float) -> None:
    """Advance the state [q~ (n), q~' (n)] of (5.5) by dt with tau_net held, in RK4
    sub-steps of at most max_step (the block at c[o:]); the joints are independent."""
    n = len(tau)
    steps = max(1, int(math.ceil(dt / c[o + IL.max_step] - 1e-9)))
    h = dt / steps
    half = 0.5 * h
    w = h / 6.0
    for i in range(n):
        j, b, k, t = c[o + IL.j + i], c[o + IL.b + i], c[o + IL.k + i], tau[i]
        p0, v0 = state[i], state[n + i]
        for _ in range(steps):
            k1p, k1v = v0, impedance_acceleration(j, b, k, p0, v0, t)
            p, v = p0 + half * k1p, v0 + half * k1v
            k2p, k2v = v, impedance_acceleration(j, b, k, p, v, t)
            p, v = p0 + half * k2p, v0 + half * k2v
            k3p, k3v = v, impedance_acceleration(j, b, k, p, v, t)
            p, v = p0 + h * k3p, v0 + h * k3v
            k4p, k4v = v, impedance_acceleration(j, b, k, p, v, t)
            p0 = p0 + w * (k1p + 2 * k2p + 2 * k3p + k4p)
            v0 = v0 + w * (k1v + 2 * k2v + 2 * k3v + k4v)
        state[i], state[n + i] = p0, v0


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
    The state is the law vector :attr:`state` = [q~, q~'] (telerehab_common.compiled).
    """

    def __init__(self, inertia, damping, stiffness):
        self.j = np.asarray(inertia, dtype=float)
        self.b = np.asarray(damping, dtype=float)
        self.k = np.asarray(stiffness, dtype=float)
        if np.any(self.j <= 0) or np.any(self.b < 0) or np.any(self.k < 0):
            raise ValueError("impedance J must be > 0 and B, K >= 0")
        self.n = self.j.shape[0]
        self.max_step = 0.5 / float(np.max(self.fastest_pole()))
        self.const = pack(IL, IMPEDANCE_SIZE, max_step=self.max_step, j=self.j, b=self.b,
                          k=self.k)
        self.state = compiled.vector(2 * self.n)

    @property
    def position(self) -> np.ndarray:
        """q~_tau_net"""
        return np.array(self.state[:self.n], dtype=float)

    @property
    def velocity(self) -> np.ndarray:
        """q~_tau_net'"""
        return np.array(self.state[self.n:], dtype=float)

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
        return np.array([impedance_acceleration(j, b, k, p, v, t) for j, b, k, p, v, t in zip(
            *(np.asarray(x, dtype=float).tolist() for x in (self.j, self.b, self.k, position,
                                                            velocity, tau_net)))])

    def step(self, tau_net, dt: float) -> np.ndarray:
        """Advance by dt with tau_net held; returns q~'' at the start of the step."""
        first = self.acceleration(self.position, self.velocity, tau_net)
        impedance_advance(self.const, 0, self.state, compiled.arg(tau_net), float(dt))
        return first

    def reset(self) -> None:
        for i in range(2 * self.n):
            self.state[i] = 0.0
