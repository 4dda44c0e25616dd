"""Force/torque sensor model of section 4.4.1 (OptoForce noise signature). No ROS imports."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SensorNoise", "NoisySensor"]


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian bias/noise plus quantization measured on the OptoForce sensor (section 4.4.1).

    ``variance_scale`` multiplies the variance (case study 5 of Tables 7.1/7.3 doubles it).
    """

    mean: float = 0.0129
    std: float = 0.0076
    quantization: float = 0.012
    variance_scale: float = 1.0
    enabled: bool = True


class NoisySensor:
    """Adds the noise of :class:`SensorNoise` to a true signal and quantizes the reading."""

    def __init__(self, noise: SensorNoise, rng: np.random.Generator):
        self.noise = noise
        self.rng = rng
        self._std = noise.std * np.sqrt(noise.variance_scale)

    def measure(self, true_value: np.ndarray) -> np.ndarray:
        """One sample of reading = Q(true + N(mean, std^2))."""
        n = self.noise
        if not n.enabled:
            return np.array(true_value, dtype=float)
        value = true_value + self.rng.normal(n.mean, self._std, size=np.shape(true_value))
        if n.quantization > 0.0:
            value = np.round(value / n.quantization) * n.quantization
        return value
