"""Therapist input (issue #3): parameter table, axis mapping, evdev reader, force feedback.

No ROS. The therapist node (therapist_node.py) is a thin wrapper around these pieces:
- ``source: integral``: the integral model (4.19) of humans.GatedIntegralTherapist, from
  each joint's ``bilateral_start`` (region E; a COMMON_PARAMS entry shared with the
  synthesis node and the evaluator).
- ``source: evdev``: a Linux input device (wheel, joystick) read with :class:`EvdevReader`;
  each joint's axis goes through an :class:`AxisMap` (range -> [-1, 1], dead zone, sign,
  gain, clip) to the therapist torque tau_t, signed like tau_p (docs/design.md).
- ``source: joy``: sensor_msgs/Joy axes (already in [-1, 1]) through the same AxisMap.
- ``force_feedback``: :class:`ConstantForce` renders a torque on the device with one
  FF_CONSTANT effect (beyond the thesis).

Raw event files. Besides a character device (opened with ``evdev.InputDevice``) the reader
accepts a regular file or a FIFO holding raw kernel ``struct input_event`` records
(linux/input.h; the layout ``evdev.InputEvent`` mirrors). On 64-bit Linux that is
``struct timeval`` (two longs: tv_sec, tv_usec), ``__u16 type``, ``__u16 code``,
``__s32 value``: ``struct`` format "llHHi", 24 bytes, native byte order. This is the
kernel ABI, not a format of ours; ``pack_events`` writes it. Such a file has no AbsInfo,
so the ``axis_min``/``axis_max`` parameters give the axis range. A FIFO is connected while
a writer holds it open (end of file = device lost); a regular file while its path names it.
"""
from __future__ import annotations

import errno
import math
import os
import stat
import struct
import time
from dataclasses import dataclass, replace
from typing import Callable, Iterable, Sequence

import numpy as np
from evdev import InputEvent, ecodes, ff

from telerehab_common.run_params import COMMON_PARAMS, n_joints_of
from telerehab_common.spec import ParamError, ParamSpec

from .humans import GatedIntegralTherapist

__all__ = ["THERAPIST_PARAMS", "SOURCES", "TherapistConfig", "therapist_config", "AxisMap",
           "axis_torques", "clip_torque", "RawEventFile", "open_event_source", "EvdevReader",
           "ConstantForce", "pack_events", "EVENT_FORMAT"]

SOURCES = ("integral", "evdev", "joy")
EVENT_FORMAT = "llHHi"                    # struct input_event on 64-bit Linux (see above)
_EVENT = struct.Struct(EVENT_FORMAT)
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


def axis_code(name: str) -> int:
    """evdev ABS code of a name such as 'ABS_X', or ParamError."""
    code = ecodes.ecodes.get(name) if name.startswith("ABS_") else None
    if code is None:
        raise ParamError(f"axes: '{name}' is not an absolute axis code (ABS_X, ABS_RZ, ...)")
    return int(code)


def therapist_config(values: dict) -> TherapistConfig:
    """TherapistConfig from resolved THERAPIST_PARAMS values, or ParamError (one line)."""
    names = list(values["joint_names"])
    n = len(names)
    if n != n_joints_of(values["testbed"]):
        raise ParamError(f"joint_names: testbed '{values['testbed']}' has "
                         f"{n_joints_of(values['testbed'])} joint(s), got {n} names")
    sign = _first(values, "sign", n)
    if any(abs(s) != 1.0 for s in sign):
        raise ParamError(f"sign: expected +1 or -1 per joint, got {sign}")
    joy = _first(values, "joy_axes", n)
    if any(float(i) != int(i) for i in joy):
        raise ParamError(f"joy_axes: expected integer indices, got {joy}")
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


# -- axis mapping --------------------------------------------------------------------

@dataclass(frozen=True)
class AxisMap:
    """Raw axis value -> therapist torque: [minimum, maximum] -> [-1, 1], dead zone,
    sign, gain [Nm at full deflection], clip to +-torque_max."""

    gain: float
    torque_max: float
    sign: float = 1.0
    dead_zone: float = 0.0
    minimum: float = -1.0
    maximum: float = 1.0

    def with_range(self, minimum: float, maximum: float) -> "AxisMap":
        return replace(self, minimum=float(minimum), maximum=float(maximum))

    def deflection(self, raw) -> float:
        """Deflection in [-1, 1]: zero inside the dead zone, rescaled outside so that it is
        continuous and reaches +-1 at the range ends; zero for a missing or non-finite value."""
        if raw is None:
            return 0.0
        x = float(raw)
        if not math.isfinite(x) or self.maximum <= self.minimum:
            return 0.0
        u = min(1.0, max(-1.0, 2.0 * (x - self.minimum) / (self.maximum - self.minimum) - 1.0))
        a = abs(u)
        if a <= self.dead_zone:
            return 0.0
        return math.copysign((a - self.dead_zone) / (1.0 - self.dead_zone), u)

    def torque(self, raw) -> float:
        """sign * gain * deflection, within +-torque_max."""
        tau = self.sign * self.gain * self.deflection(raw)
        return min(self.torque_max, max(-self.torque_max, tau))


def axis_torques(maps: Sequence[AxisMap], raw: Sequence) -> np.ndarray:
    """Torque per joint of the raw axis values (None: no value yet -> 0)."""
    return np.array([m.torque(v) for m, v in zip(maps, raw)], dtype=float)


def clip_torque(tau, torque_max) -> np.ndarray:
    """``tau`` within +-torque_max, non-finite entries zero: what may be published."""
    tau = np.asarray(tau, dtype=float)
    return np.where(np.isfinite(tau), np.clip(tau, -torque_max, torque_max), 0.0)


# -- event sources -------------------------------------------------------------------

def pack_events(events: Iterable[tuple]) -> bytes:
    """Raw struct input_event records of (type, code, value[, sec, usec]) tuples."""
    out = bytearray()
    for ev in events:
        etype, code, value, *when = ev
        sec, usec = (list(when) + [0, 0])[:2]
        out += _EVENT.pack(sec, usec, etype, code, value)
    return bytes(out)


class RawEventFile:
    """A regular file or FIFO of raw struct input_event records, read like an InputDevice.

    ``read()`` returns the complete records available as evdev.InputEvent, raises
    BlockingIOError when there are none, and OSError when the source is gone: the path
    removed or replaced, or (FIFO) end of file after a writer was seen. ``ready`` tells
    whether it is live (a FIFO only once a writer holds it open).
    """

    name = "raw input_event records"

    def __init__(self, path: str):
        self.path = path
        self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        st = os.fstat(self.fd)
        self._id = (st.st_dev, st.st_ino)
        self.fifo = stat.S_ISFIFO(st.st_mode)
        self.ready = not self.fifo
        self._buf = b""

    def fileno(self) -> int:
        return self.fd

    def read(self) -> list:
        try:
            st = os.stat(self.path)
        except OSError as exc:
            raise OSError(errno.ENODEV, f"file gone ({exc.strerror})") from exc
        if (st.st_dev, st.st_ino) != self._id:
            raise OSError(errno.ENODEV, "file replaced")
        try:
            chunk = os.read(self.fd, _EVENT.size * 256)
        except BlockingIOError:
            self.ready = True             # a FIFO writer is there, no data yet
            raise
        if not chunk:
            if self.fifo and self.ready:
                raise OSError(errno.ENODEV, "end of file: the FIFO writer closed")
            raise BlockingIOError(errno.EAGAIN, "no data")
        self.ready = True
        self._buf += chunk
        whole = len(self._buf) - len(self._buf) % _EVENT.size
        data, self._buf = self._buf[:whole], self._buf[whole:]
        return [InputEvent(*rec) for rec in _EVENT.iter_unpack(data)]

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def open_event_source(path: str):
    """evdev.InputDevice for a character device, RawEventFile for a file or FIFO."""
    mode = os.stat(path).st_mode
    if stat.S_ISCHR(mode):
        from evdev import InputDevice
        return InputDevice(path)
    if stat.S_ISREG(mode) or stat.S_ISFIFO(mode):
        return RawEventFile(path)
    raise OSError(errno.ENODEV, f"not an input device, file or FIFO: {path}")


def _abs_range(device, code: int):
    """(min, max, value) of an axis from the device's AbsInfo, or None."""
    try:
        info = device.absinfo(code)
    except (AttributeError, OSError):
        return None
    if info.max <= info.min:
        return None
    return info.min, info.max, info.value


class EvdevReader:
    """Latest value of each axis of an input device, with loss detection and reconnect.

    ``device`` is opened with ``opener`` (default :func:`open_event_source`); anything with
    ``read()`` (events, BlockingIOError when none), ``fileno()`` and ``close()`` works, and
    ``absinfo(code)`` when it has one. Axis values take effect at SYN_REPORT (the kernel's
    frame protocol); after SYN_DROPPED the frame is discarded and the values re-read from
    AbsInfo. A read error or loss means zero torque at once, one ``error`` line, and a new
    attempt every ``reconnect_period``; a (re)connection is one ``info`` line.
    """

    def __init__(self, path: str, codes: Sequence[int], maps: Sequence[AxisMap],
                 reconnect_period: float, info: Callable[[str], None] = lambda s: None,
                 error: Callable[[str], None] = lambda s: None, opener=open_event_source,
                 clock: Callable[[], float] = time.monotonic):
        self.path = path
        self.codes = list(codes)
        self._index = {c: i for i, c in enumerate(self.codes)}
        self.template = list(maps)
        self.maps = list(maps)
        self.reconnect_period = reconnect_period
        self.info, self.error = info, error
        self.opener, self.clock = opener, clock
        self.device = None
        self.connected = False
        self.values: list = [None] * len(self.codes)
        self._pending: dict[int, int] = {}
        self._dropping = False
        self._next_attempt = -math.inf
        self._quiet = False               # the current outage has been reported

    def poll(self, now: float | None = None) -> None:
        """Read what the device has; open it when due."""
        now = self.clock() if now is None else now
        if self.device is None:
            if now < self._next_attempt:
                return
            self._next_attempt = now + self.reconnect_period
            self._open()
            if self.device is None:
                return
        for _ in range(64):                # bounded: a flood cannot stall the caller
            try:
                events = list(self.device.read())
            except BlockingIOError:
                break
            except OSError as exc:
                self._lose(exc, now)
                return
            self._handle(events)
        if not self.connected and getattr(self.device, "ready", True):
            self.connected = True
            self._quiet = False
            self.info(f"therapist device {self.path} connected "
                      f"({getattr(self.device, 'name', '?')}), axis ranges "
                      f"{[(m.minimum, m.maximum) for m in self.maps]}")

    def torque(self) -> np.ndarray:
        """Torque per joint of the latest axis values; zero while not connected."""
        if not self.connected:
            return np.zeros(len(self.codes))
        return axis_torques(self.maps, self.values)

    def close(self) -> None:
        if self.device is not None:
            try:
                self.device.close()
            except OSError:
                pass
        self.device = None
        self.connected = False

    # -- internals -----------------------------------------------------------------
    def _open(self) -> None:
        try:
            dev = self.opener(self.path)
        except OSError as exc:
            if not self._quiet:
                self._quiet = True
                self.error(f"therapist device {self.path} not available: {exc}; zero torque, "
                           f"retrying every {self.reconnect_period:g} s")
            return
        self.device = dev
        self.values = [None] * len(self.codes)
        self._pending.clear()
        self._dropping = False
        self.maps = []
        for i, (code, m) in enumerate(zip(self.codes, self.template)):
            r = _abs_range(dev, code)
            self.maps.append(m if r is None else m.with_range(r[0], r[1]))
            if r is not None:
                self.values[i] = r[2]

    def _lose(self, exc: OSError, now: float) -> None:
        was = self.connected
        self.close()
        self._next_attempt = now + self.reconnect_period
        if was:
            self.error(f"therapist device {self.path} lost: {exc}; zero torque, retrying "
                       f"every {self.reconnect_period:g} s")
        elif not self._quiet:
            self.error(f"therapist device {self.path} not available: {exc}; zero torque, "
                       f"retrying every {self.reconnect_period:g} s")
        self._quiet = True

    def _handle(self, events) -> None:
        for ev in events:
            if ev.type == ecodes.EV_ABS:
                i = self._index.get(ev.code)
                if i is not None and not self._dropping:
                    self._pending[i] = ev.value
            elif ev.type == ecodes.EV_SYN:
                if ev.code == ecodes.SYN_REPORT:
                    if self._dropping:
                        self._dropping = False
                        self._resync()
                    else:
                        for i, v in self._pending.items():
                            self.values[i] = v
                    self._pending.clear()
                elif ev.code == ecodes.SYN_DROPPED:
                    self._dropping = True
                    self._pending.clear()

    def _resync(self) -> None:
        for i, code in enumerate(self.codes):
            r = _abs_range(self.device, code)
            if r is not None:
                self.values[i] = r[2]


# -- force feedback ------------------------------------------------------------------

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
