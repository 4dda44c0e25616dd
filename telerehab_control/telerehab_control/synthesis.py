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

from dataclasses import dataclass

import numpy as np

__all__ = ["STRATEGIES", "SynthesisConfig", "TorqueSynthesis"]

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


class TorqueSynthesis:
    """Stateful tau_net law; call :meth:`update` once per sample."""

    def __init__(self, config: SynthesisConfig, n_joints: int):
        self.config = config
        self.n = n_joints
        self.reset()

    def reset(self) -> None:
        self.tau_net = np.zeros(self.n)
        self.linear = np.zeros(self.n, dtype=bool)     # HTR: joint is in the linear region
        self.integral = np.zeros(self.n)               # HTR: the (5.54) part of tau_net
        self.slow_p = np.zeros(self.n)                 # low-pass of tau_p (pass-through)

    def update(self, tau_p, tau_refl, dt: float) -> np.ndarray:
        """tau_net for the measured patient torque and the reflected therapist torque."""
        c = self.config
        tau_p = np.asarray(tau_p, dtype=float)
        refl = np.clip(np.asarray(tau_refl, dtype=float), -np.asarray(c.refl_max), c.refl_max)
        if c.strategy == "direct":
            net = tau_p + refl                                             # (5.52)
        elif c.strategy == "scaled":
            net = tau_p + c.alpha * refl                                   # (5.53)
        else:
            net = self._htr(tau_p, refl, dt)
        self.tau_net = np.clip(net, -np.asarray(c.net_max), c.net_max)
        return self.tau_net.copy()

    def _htr(self, tau_p: np.ndarray, refl: np.ndarray, dt: float) -> np.ndarray:
        """(5.54) per joint, with the entry/exit rule and the per-second psi above."""
        c = self.config
        mag_p, mag_r = np.abs(tau_p), np.abs(refl)
        enter = (mag_r >= mag_p) & (mag_r > 0.0)   # a silent channel never enters
        stay = mag_r >= mag_p - c.hysteresis
        was_linear = self.linear
        self.linear = np.where(was_linear, stay, enter)
        # entering the linear region, the integration starts from what the master felt
        base = np.where(was_linear, self.integral, tau_p)
        rate = np.asarray(c.psi, dtype=float) / c.psi_period
        self.integral = np.where(self.linear, base + rate * dt * (refl + tau_p), tau_p)
        fast = np.zeros(self.n)
        if c.passthrough_hz > 0.0:
            a = 1.0 - np.exp(-2.0 * np.pi * c.passthrough_hz * dt)
            self.slow_p = np.where(was_linear, self.slow_p + a * (tau_p - self.slow_p), tau_p)
            fast = tau_p - self.slow_p
        return np.where(self.linear, self.integral + fast, tau_p)        # linear | switching
