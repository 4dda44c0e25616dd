"""Therapist input: force feedback on the device, one FF_CONSTANT effect (beyond the
thesis). No ROS."""
from __future__ import annotations

import math

from evdev import ecodes, ff

__all__ = ["ConstantForce"]


class ConstantForce:
    """One FF_CONSTANT effect that renders a torque on a force-feedback device.

    level = round(clip(torque / full_scale, -1, 1) * 0x7fff). The first render uploads
    the effect and starts it (EV_FF write, value 1); later renders re-upload the effect
    with its id, which the kernel treats as an update of the playing effect, and only when
    the level changed. Replay length 0 plays until the effect is erased. ``direction``
    0x4000 is the usual choice for wheels (drivers such as hid-lg4ff scale the level by
    sin(direction)); a negative ``full_scale`` reverses the force.
    """

    def __init__(self, full_scale: float, direction: int = 0x4000):
        self.full_scale = float(full_scale)
        self.direction = int(direction)
        self.device = None
        self.effect = None
        self.level: int | None = None

    @staticmethod
    def supported(device) -> bool:
        try:
            caps = device.capabilities()
        except (AttributeError, OSError):
            return False
        return ecodes.FF_CONSTANT in caps.get(ecodes.EV_FF, [])

    def level_of(self, torque: float) -> int:
        x = float(torque) / self.full_scale
        if not math.isfinite(x):
            return 0
        return int(round(min(1.0, max(-1.0, x)) * 0x7FFF))

    def render(self, device, torque: float) -> None:
        """Show ``torque`` [Nm] on ``device`` (None: the device is gone; nothing to do)."""
        if device is not self.device:            # new device (or none): old effect is gone
            self.device, self.effect, self.level = device, None, None
        if device is None:
            return
        level = self.level_of(torque)
        if level == self.level:
            return
        if self.effect is None:
            constant = ff.Constant(level, ff.Envelope(0, 0, 0, 0))
            effect = ff.Effect(ecodes.FF_CONSTANT, -1, self.direction, ff.Trigger(0, 0),
                               ff.Replay(0, 0), ff.EffectType(ff_constant_effect=constant))
            effect.id = device.upload_effect(effect)
            device.write(ecodes.EV_FF, effect.id, 1)
            self.effect = effect
        else:
            self.effect.u.ff_constant_effect.level = level
            device.upload_effect(self.effect)
        self.level = level

    def stop(self) -> None:
        """Erase the effect (stops the force)."""
        if self.device is not None and self.effect is not None:
            try:
                self.device.erase_effect(self.effect.id)
            except OSError:
                pass
        self.device, self.effect, self.level = None, None, None
