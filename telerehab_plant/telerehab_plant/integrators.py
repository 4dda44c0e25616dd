"""Fixed-step integration kept apart from the models (python-control style)."""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["rk4_step"]

Derivative = Callable[[np.ndarray, np.ndarray], np.ndarray]


def rk4_step(f: Derivative, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of x' = f(x, u) with u held (zero-order hold)."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
