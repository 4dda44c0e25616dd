"""The therapist's hand on a device, without ROS: tau_t from an evdev device (evdev_input;
with ``force_feedback``, the slave's torque rendered as FF_CONSTANT, force_feedback) or from
sensor_msgs/Joy axes. Each gives the newest device torque when the node asks (once per
/slave/joint_states sample) and zero when the device is gone or its input stale. Clocks and
log come from a telerehab_common.core.Host.
"""
from __future__ import annotations

import math

import numpy as np

from telerehab_common.checks import InputError
from telerehab_common.core import Host

from .axes import axis_torques, out_of_range
from .evdev_input import EvdevReader
from .force_feedback import ConstantForce
from .therapist_config import TherapistConfig

__all__ = ["EvdevSource", "JoySource", "device_source"]


class EvdevSource:
    """An evdev device (or raw event file), reconnected every ``reconnect_period``; with
    force feedback, the feedback torque of joint ``ff_joint`` (zero once older than
    ``feedback_timeout``) on the device when it has FF_CONSTANT."""

    def __init__(self, values: dict, cfg: TherapistConfig, host: Host, reader=None):
        self.p, self.cfg, self.host = values, cfg, host
        self.reader = reader or EvdevReader(values["device"], cfg.codes, cfg.axis_maps(),
                                            values["reconnect_period"], info=host.info,
                                            error=host.error, rejected=host.rejected)
        self.ff = ConstantForce(cfg.ff_scale) if values["force_feedback"] else None
        self.ff_checked, self.ff_ok = None, False   # the device whose FF support was checked
        self.feedback, self.feedback_wall = 0.0, -math.inf
        self.reader.poll()

    def torque(self) -> np.ndarray:
        self.reader.poll()
        return self.reader.torque()

    def feedback_torque(self, tau: np.ndarray | InputError) -> None:
        """The torque to render (/slave/feedback_torque); a refused one renders zero."""
        if isinstance(tau, InputError):
            self.host.rejected(f"feedback torque:{tau.kind}", f"rejected feedback torque: {tau}")
            tau = np.zeros(self.cfg.n)
        j = self.cfg.ff_joint
        self.feedback, self.feedback_wall = float(self.cfg.sign[j] * tau[j]), self.host.wall()
        self._render()

    def poll(self) -> None:
        self.reader.poll()
        if self.ff is not None:
            if self.host.wall() - self.feedback_wall > self.p["feedback_timeout"]:
                self.feedback = 0.0
            self._render()

    def _render(self) -> None:
        dev = self.reader.device if self.reader.connected else None
        if dev is not None and dev is not self.ff_checked:
            self.ff_checked, self.ff_ok = dev, ConstantForce.supported(dev)
            if not self.ff_ok:
                self.host.warning(f"force feedback: {self.p['device']} has no FF_CONSTANT; "
                                  "input only")
        try:
            self.ff.render(dev if self.ff_ok else None, self.feedback)
        except OSError as exc:
            self.host.rejected("force feedback:", f"rejected force feedback: {exc}")

    def close(self) -> None:
        if self.ff is not None:
            self.ff.stop()
        self.reader.close()


class JoySource:
    """sensor_msgs/Joy axes ``joy_axes`` mapped to torques (each axis in the device's range
    [-1, 1]; a value outside it, NaN or inf is refused: zero for that joint, one throttled
    line); zero torque after ``joy_timeout`` without a message, said once, and once when
    they are back. A message the node says is not from the one configured publisher
    (``source_fault``) gives zero torque on every joint."""

    def __init__(self, values: dict, cfg: TherapistConfig, host: Host):
        self.p, self.cfg, self.host = values, cfg, host
        self.maps = cfg.axis_maps([(-1.0, 1.0)] * cfg.n)
        self.values: list | None = None
        self.wall = host.wall()
        self.stale = False

    def axes(self, axes, source_fault: str | None = None) -> None:
        """A Joy message's axes; a missing index or a value out of [-1, 1] is refused (that
        joint: zero torque); with ``source_fault`` (one line why) the whole message is."""
        topic = self.p["joy_topic"]
        if source_fault is not None:
            self.host.rejected("Joy:source", f"rejected Joy on {topic}: {source_fault}; "
                                             "zero torque")
            values = [None] * len(self.cfg.joy_axes)
        else:
            values = []
            for i in self.cfg.joy_axes:
                if i < len(axes):
                    values.append(axes[i])
                    continue
                self.host.rejected("Joy:index", f"rejected Joy: {len(axes)} axes, no index {i}")
                values.append(None)
            for j in out_of_range(self.maps, values):
                self.host.rejected("Joy:range", f"rejected Joy on {topic}: axis "
                                   f"{self.cfg.joy_axes[j]} = {float(values[j]):g} is not a deflection "
                                   "in [-1, 1]; zero torque for that joint")
                values[j] = None
        self.values, self.wall = values, self.host.wall()
        if self.stale:
            self.stale = False
            self.host.info(f"Joy messages on {topic} are back")

    def _timed_out(self) -> bool:
        return self.host.wall() - self.wall > self.p["joy_timeout"]

    def torque(self) -> np.ndarray:
        if self.values is None or self._timed_out():
            return np.zeros(self.cfg.n)
        return axis_torques(self.maps, self.values)

    def poll(self) -> None:
        if self._timed_out() and not self.stale:
            self.stale = True
            self.host.warning(f"no Joy message on {self.p['joy_topic']} for "
                              f"{self.p['joy_timeout']:g} s; zero torque")

    def close(self) -> None:
        return None


def device_source(values: dict, cfg: TherapistConfig, host: Host):
    """The device source of ``source`` (evdev or joy)."""
    return (EvdevSource if cfg.source == "evdev" else JoySource)(values, cfg, host)
