"""Fixed-step integration kept apart from the models (python-control style). No ROS.

The classical Runge-Kutta step of the project is :func:`rk4_stage` and :func:`rk4_combine`
(law kernels, telerehab_common.compiled) around four derivative evaluations: the plants'
compiled step (plants.plant_step) and :func:`rk4_step`, the same step for array functions
f(x, u), both call them in this order.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from telerehab_common.compiled import kernel

__all__ = ["rk4_stage", "rk4_combine", "rk4_step"]

Derivative = Callable[[np.ndarray, np.ndarray], np.ndarray]


@kernel
def rk4_stage(x, k, a: float, out) -> None:
    """The state of an RK4 stage, out = x + a k."""
    for i in range(len(x)):
        out[i] = x[i] + a * k[i]


@kernel
def rk4_combine(x, h: float, k1, k2, k3, k4) -> None:
    """The RK4 step x += h/6 (k1 + 2 k2 + 2 k3 + k4), in place."""
    w = h / 6.0
    for i in range(len(x)):
        x[i] = x[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def rk4_step(f: Derivative, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical RK4 step of x' = f(x, u) with u held (zero-order hold); returns the
    new state."""
    x = np.array(x, dtype=float)
    xt = np.empty_like(x)
    k1 = f(x, u)
    rk4_stage(x, k1, 0.5 * dt, xt)
    k2 = f(xt, u)
    rk4_stage(x, k2, 0.5 * dt, xt)
    k3 = f(xt, u)
    rk4_stage(x, k3, dt, xt)
    k4 = f(xt, u)
    rk4_combine(x, dt, *(np.asarray(k, dtype=float) for k in (k1, k2, k3, k4)))
    return x
