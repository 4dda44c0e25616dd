"""Human torque synthesis on the master: tau_net from tau_p and tau_refl. No ROS.

Strategies (section 5.6):

* ``direct``  tau_net = tau_p + tau_refl                       (5.52)
* ``scaled``  tau_net = tau_p + alpha tau_refl (alpha = 3)      (5.53)
* ``htr``     Human Torque Regulator                           (5.54): while the therapist's
  reflected torque is smaller in magnitude than the patient's, the master feels the
  patient only (tau_net = tau_p, "switching region"); once |tau_refl| >= |tau_p| the net
  torque integrates psi (tau_refl + tau_p) ("linear region").

Two choices the printed law leaves open (docs/design.md):

* Period independence. The thesis' psi is a gain per control sample; here ``psi`` is
  given per sample of ``psi_period`` (the thesis' 1 ms loop), and the update uses
  psi / psi_period * dt, so results do not change with the node's period.
* Chatter. Taken literally, (5.54) returns to tau_p whenever |tau_refl| dips below |tau_p|,
  and the regulator drives the system onto exactly that boundary. ``hysteresis`` [Nm]
  keeps the linear region until |tau_refl| < |tau_p| - hysteresis; 0 is the literal law.

* Fast pass-through (beyond the thesis). In the linear region tau_net is an integral, so
  the master no longer yields to quick changes of the cuff torque. On the exoskeleton the
  pHMI cuff resonance (about 6 Hz, cuff stiffness against the patient arm's inertia) then
  loses the damping that the admittance path gave it, and it can grow (docs/design.md).
  With ``passthrough_hz`` > 0, the part of tau_p above that corner frequency (tau_p minus
  its first-order low-pass, which starts at tau_p on entry) is added to tau_net in the
  linear region; the slow behaviour is (5.54). 0 is the literal law.

Limits apply to the reflected torque (clipped to +-refl_max) and to tau_net (+-net_max).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from telerehab_common import compiled
from telerehab_common.compiled import kernel, layout

__all__ = ["STRATEGIES", "SynthesisConfig", "TorqueSynthesis", "synthesis_step"]

STRATEGIES = ("direct", "scaled", "htr")


@dataclass(frozen=True)
class SynthesisConfig:
    strategy: str = "htr"
    alpha: float = 3.0
    psi: np.ndarray | float = 0.01
    psi_period: float = 0.001
    hysteresis: float = 0.2
    passthrough_hz: float = 0.0
    refl_max: np.ndarray | float = 2.0
    net_max: np.ndarray | float = 2.0

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy '{self.strategy}' (choose from {', '.join(STRATEGIES)})")
        if (self.psi_period <= 0 or np.any(np.asarray(self.psi) < 0) or self.hysteresis < 0
                or self.passthrough_hz < 0):
            raise ValueError("psi >= 0, psi_period > 0, hysteresis >= 0 and passthrough_hz >= 0 "
                             "are required")


class SynthesisConst(NamedTuple):
    """The fields of the synthesis' constant vector (per-joint blocks of two joints)."""

    strategy: int          # index in STRATEGIES
    alpha: float
    hysteresis: float
    passthrough_hz: float
    rate: float            # psi / psi_period per joint [1/s]
    refl_max: float        # per joint
    net_max: float


SL, SYNTHESIS_SIZE = layout(SynthesisConst, rate=2, refl_max=2, net_max=2)


# blocks of n of the synthesis state
NET, LINEAR, INTEGRAL, SLOW_P = range(4)


@kernel
def htr_joint(c, state, n: int, i: int, tau_p: float, refl: float,
              dt: float) -> float:
    """(5.54) for joint i, with the entry/exit rule and the per-second psi of the module
    docstring: the switching region gives tau_p, the linear region integrates
    psi (tau_refl + tau_p) from what the master felt on entry."""
    mag_p, mag_r = abs(tau_p), abs(refl)
    was_linear = state[LINEAR * n + i] != 0.0
    if was_linear:
        linear = mag_r >= mag_p - c[SL.hysteresis]
    else:
        linear = mag_r >= mag_p and mag_r > 0.0    # a silent channel never enters
    state[LINEAR * n + i] = 1.0 if linear else 0.0
    base = state[INTEGRAL * n + i] if was_linear else tau_p
    integral = base + c[SL.rate + i] * dt * (refl + tau_p) if linear else tau_p
    state[INTEGRAL * n + i] = integral
    fast = 0.0
    if c[SL.passthrough_hz] > 0.0:
        a = 1.0 - math.exp(-2.0 * math.pi * c[SL.passthrough_hz] * dt)
        slow = state[SLOW_P * n + i]
        slow = slow + a * (tau_p - slow) if was_linear else tau_p
        state[SLOW_P * n + i] = slow
        fast = tau_p - slow
    return integral + fast if linear else tau_p                       # linear | switching


@kernel
def synthesis_step(c, state, tau_p, tau_refl, dt: float) -> None:
    """tau_net of (5.52)-(5.54) into the first n entries of ``state``: tau_refl within
    +-refl_max, tau_net within +-net_max."""
    n = len(tau_p)
    for i in range(n):
        refl = min(max(tau_refl[i], -c[SL.refl_max + i]), c[SL.refl_max + i])
        if c[SL.strategy] == 0:
            net = tau_p[i] + refl                                          # (5.52)
        elif c[SL.strategy] == 1:
            net = tau_p[i] + c[SL.alpha] * refl                                # (5.53)
        else:
            net = htr_joint(c, state, n, i, tau_p[i], refl, dt)            # (5.54)
        state[NET * n + i] = min(max(net, -c[SL.net_max + i]), c[SL.net_max + i])


class TorqueSynthesis:
    """Stateful tau_net law; call :meth:`update` once per sample (one call of the
    :func:`synthesis_step` kernel)."""

    def __init__(self, config: SynthesisConfig, n_joints: int):
        self.config = c = config
        self.n = n = n_joints

        def per_joint(x):
            return np.broadcast_to(np.asarray(x, dtype=float), (n,))

        self.const = compiled.pack(
            SL, SYNTHESIS_SIZE, strategy=STRATEGIES.index(c.strategy), alpha=c.alpha,
            hysteresis=c.hysteresis, passthrough_hz=c.passthrough_hz,
            rate=per_joint(np.asarray(c.psi, dtype=float) / c.psi_period),
            refl_max=per_joint(c.refl_max), net_max=per_joint(c.net_max))
        self.state = compiled.vector(4 * n)
        z = compiled.vector(n)
        compiled.prepare("the torque synthesis",
                         [(synthesis_step, (self.const, compiled.vector(4 * n), z, z, 1e-3))])

    def reset(self) -> None:
        for i in range(4 * self.n):
            self.state[i] = 0.0

    def _block(self, k: int) -> np.ndarray:
        return np.array(self.state[k * self.n:(k + 1) * self.n], dtype=float)

    @property
    def tau_net(self) -> np.ndarray:
        return self._block(NET)

    @property
    def linear(self) -> np.ndarray:
        """HTR: the joints in the linear region."""
        return self._block(LINEAR) != 0.0

    @property
    def integral(self) -> np.ndarray:
        """HTR: the (5.54) part of tau_net."""
        return self._block(INTEGRAL)

    def update(self, tau_p, tau_refl, dt: float) -> np.ndarray:
        """tau_net for the measured patient torque and the reflected therapist torque."""
        synthesis_step(self.const, self.state, compiled.arg(tau_p), compiled.arg(tau_refl),
                       float(dt))
        return self._block(NET)
