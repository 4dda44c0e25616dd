"""Force/torque sensor model of section 4.4.1 (OptoForce noise signature). No ROS imports."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel

__all__ = ["SensorNoise", "NoisySensor", "sensor_reading"]

_DRAW_AHEAD = 256      # noise values drawn per call of the generator


@kernel
def sensor_reading(true: float, noise: float, quantization: float) -> float:
    """One reading Q(true + noise) of section 4.4.1, quantized to steps of ``quantization``
    (none when 0; rounding half to even, as numpy's round)."""
    value = true + noise
    if quantization > 0.0:
        value = np.rint(value / quantization) * quantization
    return value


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
        self._drawn = np.zeros(0)      # values drawn ahead, in the generator's order
        self._next = 0

    def draw(self, n: int):
        """The noise of one reading of n values, N(mean, std^2) (nothing drawn when the
        noise is disabled), as a kernel argument. The generator's values are drawn
        _DRAW_AHEAD at a time and handed out in order: a normal of size k gives the values
        k draws of size 1 would (each value takes its own bits of the stream), so every
        reading is the one a draw per reading gives, at a fraction of the numpy calls."""
        if not self.noise.enabled:
            return compiled.vector(n)
        if self._next + n > len(self._drawn):
            ahead = self.rng.normal(self.noise.mean, self._std, size=max(_DRAW_AHEAD, n))
            self._drawn = np.concatenate([self._drawn[self._next:], ahead])
            self._next = 0
        out = self._drawn[self._next:self._next + n]
        self._next += n
        return compiled.arg(out)

    def measure(self, true_value: np.ndarray) -> np.ndarray:
        """One sample of reading = Q(true + N(mean, std^2)) (:func:`sensor_reading`)."""
        true = np.asarray(true_value, dtype=float)
        if not self.noise.enabled:
            return true.copy()
        noise = self.draw(true.size)
        return np.array([float(sensor_reading(t, e, self.noise.quantization))
                         for t, e in zip(true.ravel().tolist(), noise)]).reshape(true.shape)
