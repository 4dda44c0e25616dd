"""Therapist input (issue #3): the therapist node's parameter table and its checked
configuration. No ROS.

The therapist node (therapist_node.py) picks its source:
- ``source: integral``: the integral model (4.19) of humans.GatedIntegralTherapist, from
  each joint's ``bilateral_start`` (region E; a COMMON_PARAMS entry shared with the
  synthesis node and the evaluator), sequenced by therapist_core.TherapistCore;
- ``source: evdev``: a Linux input device (wheel, joystick) read by
  evdev_input.EvdevReader;
- ``source: joy``: sensor_msgs/Joy axes (already in [-1, 1]);
both device sources map each joint's axis through an axes.AxisMap (range -> [-1, 1], dead
zone, sign, gain, clip) to tau_t, signed like tau_p (docs/design.md); ``force_feedback``
renders a torque on the device (force_feedback.ConstantForce, beyond the thesis).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from telerehab_common.run_params import COMMON_PARAMS, n_joints_of
from telerehab_common.spec import ParamError, ParamSpec, check_topic

from .axes import AxisMap
from .evdev_input import axis_code
from .humans import GatedIntegralTherapist

__all__ = ["THERAPIST_PARAMS", "SOURCES", "TherapistConfig", "therapist_config"]

SOURCES = ("integral", "evdev", "joy")
_S32 = (-2**31, 2**31 - 1)

THERAPIST_PARAMS = COMMON_PARAMS + (
    ParamSpec("source", "integral", "Therapist input: 'integral' (model 4.19), 'evdev' (Linux "
              "input device) or 'joy' (sensor_msgs/Joy)", choices=SOURCES),
    ParamSpec("gain", [0.2, 0.2], "Per joint: integral K_t of (4.19) [Nm/(rad s)]; evdev/joy: "
              "torque at full deflection [Nm]", 0.0, 1e3),
    ParamSpec("torque_max", [5.0, 5.0], "Clip of the published tau_t per joint, every source [Nm]",
              1e-3, 1e3),
    ParamSpec("reference_timeout", 0.25, "Realtime integral: a /slave/reference older than "
              "this (the master site is lost) stops the integration, tau_t is held [s]",
              1e-3, 60.0),
    ParamSpec("device", "/dev/input/event0", "evdev: input device path (a char device, or a "
              "file/FIFO of raw struct input_event records)"),
    ParamSpec("axes", ["ABS_X", "ABS_Y"], "evdev: absolute axis code name per joint (ABS_*)"),
    ParamSpec("axis_min", [-32768, -32768], "evdev: raw axis minimum per joint, used when the "
              "device gives no AbsInfo (raw files)", *_S32),
    ParamSpec("axis_max", [32767, 32767], "evdev: raw axis maximum per joint, used when the "
              "device gives no AbsInfo (raw files)", *_S32),
    ParamSpec("joy_topic", "/joy", "joy: sensor_msgs/Joy topic"),
    ParamSpec("joy_publisher", "joy_node", "joy: the node (its name) that must be the one "
              "publisher on joy_topic, e.g. joy_node of the ROS joy package; a message while "
              "another or a second publisher is there gives zero torque, and with graph_check "
              "the run ends on a graph fault naming it"),
    ParamSpec("joy_axes", [0, 1], "joy: index into Joy.axes per joint (integers)", 0, 255),
    ParamSpec("joy_timeout", 0.5, "joy: zero torque when no Joy message came for this long [s]",
              0.01, 60.0),
    ParamSpec("dead_zone", 0.05, "evdev/joy: fraction of the half range around the centre that "
              "gives zero torque (the rest is rescaled, continuous)", 0.0, 0.5),
    ParamSpec("sign", [-1, -1], "evdev/joy: +1 or -1 per joint, tau_t = sign gain deflection; "
              "-1: a positive deflection pushes the joint toward larger angles", -1.0, 1.0),
    ParamSpec("reconnect_period", 1.0, "evdev: retry opening a lost device this often [s]",
              0.01, 60.0),
    ParamSpec("force_feedback", False, "evdev: render the feedback torque on the device with "
              "an FF_CONSTANT effect (when the device supports it)"),
    ParamSpec("feedback_topic", "/slave/feedback_torque", "Force feedback: telerehab_msgs/"
              "JointTorque topic of the torque to render"),
    ParamSpec("ff_joint", 0, "Force feedback: joint whose feedback torque is rendered (one "
              "FF motor)", 0, 1),
    ParamSpec("ff_scale", 5.0, "Force feedback: torque rendered at full effect level [Nm]; "
              "negative reverses the direction (|value| >= 0.001)", -1e3, 1e3),
    ParamSpec("feedback_timeout", 0.1, "Force feedback: render zero when no feedback came for "
              "this long [s]", 1e-3, 60.0),
)



# -- configuration -------------------------------------------------------------------

@dataclass(frozen=True)
class TherapistConfig:
    """Checked THERAPIST_PARAMS values, per-joint lists cut to the joint count (their first
    n entries are used); ``start`` is bilateral_start."""

    source: str
    names: list
    gain: np.ndarray
    start: np.ndarray
    torque_max: np.ndarray
    sign: np.ndarray
    dead_zone: float
    codes: list                 # evdev ABS codes per joint
    joy_axes: list              # Joy.axes indices per joint
    ranges: list                # (axis_min, axis_max) per joint, for devices without AbsInfo
    ff_joint: int
    ff_scale: float

    @property
    def n(self) -> int:
        return len(self.names)

    def integral(self) -> GatedIntegralTherapist:
        """The integral model (4.19) from the start of region E."""
        return GatedIntegralTherapist.of(self.gain, self.start)

    def axis_maps(self, ranges: Sequence[tuple[float, float]] | None = None) -> list["AxisMap"]:
        """One AxisMap per joint over ``ranges`` (default: the axis_min/axis_max values)."""
        ranges = self.ranges if ranges is None else ranges
        return [AxisMap(float(g), float(m), float(s), self.dead_zone, float(lo), float(hi))
                for g, m, s, (lo, hi) in zip(self.gain, self.torque_max, self.sign, ranges)]


def _first(values: dict, name: str, n: int) -> list:
    v = list(values[name])
    if len(v) < n:
        raise ParamError(f"{name}: expected at least {n} values (one per joint), got {len(v)}")
    return v[:n]


def therapist_config(values: dict) -> TherapistConfig:
    """TherapistConfig from resolved THERAPIST_PARAMS values, or ParamError (one line)."""
    names = list(values["joint_names"])
    n = len(names)
    if n != n_joints_of(values["testbed"]):
        raise ParamError(f"joint_names: testbed '{values['testbed']}' has "
                         f"{n_joints_of(values['testbed'])} joint(s), got {n} names")
    for name in ("joy_topic", "feedback_topic"):
        check_topic(values[name], name)
    sign = _first(values, "sign", n)
    if any(abs(s) != 1.0 for s in sign):
        raise ParamError(f"sign: expected +1 or -1 per joint, got {sign}")
    joy = _first(values, "joy_axes", n)
    ranges = list(zip(_first(values, "axis_min", n), _first(values, "axis_max", n)))
    if any(lo >= hi for lo, hi in ranges):
        raise ParamError(f"axis_min must be below axis_max, got {ranges}")
    if values["ff_joint"] >= n:
        raise ParamError(f"ff_joint: {values['ff_joint']} is not a joint index below {n}")
    if abs(values["ff_scale"]) < 1e-3:
        raise ParamError("ff_scale: |ff_scale| must be at least 0.001 Nm")
    return TherapistConfig(
        source=values["source"], names=names,
        gain=np.asarray(_first(values, "gain", n), dtype=float),
        start=np.asarray(_first(values, "bilateral_start", n), dtype=float),
        torque_max=np.asarray(_first(values, "torque_max", n), dtype=float),
        sign=np.asarray(sign, dtype=float), dead_zone=float(values["dead_zone"]),
        codes=[axis_code(a) for a in _first(values, "axes", n)],
        joy_axes=[int(i) for i in joy], ranges=ranges,
        ff_joint=int(values["ff_joint"]), ff_scale=float(values["ff_scale"]))
