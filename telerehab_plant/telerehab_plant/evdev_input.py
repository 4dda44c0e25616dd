"""Therapist input from a Linux input device (evdev): the reader, raw event files and
the axis codes. No ROS.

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
from typing import Callable, Iterable, Sequence

import numpy as np
from evdev import InputEvent, ecodes

from telerehab_common.spec import ParamError

from .axes import AxisMap, axis_torques, out_of_range

__all__ = ["EVENT_FORMAT", "axis_code", "pack_events", "RawEventFile", "open_event_source",
           "EvdevReader", "device_identity"]

EVENT_FORMAT = "llHHi"                    # struct input_event on 64-bit Linux (see above)
_EVENT = struct.Struct(EVENT_FORMAT)


def axis_code(name: str) -> int:
    """evdev ABS code of a name such as 'ABS_X', or ParamError."""
    code = ecodes.ecodes.get(name) if name.startswith("ABS_") else None
    if code is None:
        raise ParamError(f"axes: '{name}' is not an absolute axis code (ABS_X, ABS_RZ, ...)")
    return int(code)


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


def device_identity(device) -> tuple:
    """What tells one input device from another at the same path: (name, bustype, vendor,
    product, version, unique id); a raw event file has only its name."""
    info = getattr(device, "info", None)
    ids = tuple(getattr(info, k, None) for k in ("bustype", "vendor", "product", "version"))
    return (getattr(device, "name", None), *ids, getattr(device, "uniq", None))


def _describe(ident: tuple) -> str:
    name, _bus, vendor, product, _version, uniq = ident
    ids = "" if vendor is None else f" {vendor:04x}:{product:04x}"
    return f"'{name}'{ids}{f' ({uniq})' if uniq else ''}"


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

    Exactly the configured source: the device connected first (its name, bus, vendor,
    product, version and unique id) is the only one taken; another device found at the path
    later (an event node reassigned after an unplug) is refused, zero torque, one ``error``
    line, and tried again every period. An axis value outside the axis range (AbsInfo, or
    ``axis_min``/``axis_max``) is no deflection: that joint gives zero, one ``rejected`` line
    (throttled by the caller's key).
    """

    def __init__(self, path: str, codes: Sequence[int], maps: Sequence[AxisMap],
                 reconnect_period: float, info: Callable[[str], None] = lambda s: None,
                 error: Callable[[str], None] = lambda s: None, opener=open_event_source,
                 clock: Callable[[], float] = time.monotonic,
                 rejected: Callable[[str, str], None] = lambda key, s: None):
        self.path = path
        self.codes = list(codes)
        self._index = {c: i for i, c in enumerate(self.codes)}
        self.template = list(maps)
        self.maps = list(maps)
        self.reconnect_period = reconnect_period
        self.info, self.error, self.rejected = info, error, rejected
        self.identity = None              # the device connected first (device_identity)
        self._refused = None              # the other device last refused at the path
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
            self._refused = None
            self.info(f"therapist device {self.path} connected "
                      f"({getattr(self.device, 'name', '?')}), axis ranges "
                      f"{[(m.minimum, m.maximum) for m in self.maps]}")

    def torque(self) -> np.ndarray:
        """Torque per joint of the latest axis values; zero while not connected."""
        if not self.connected:
            return np.zeros(len(self.codes))
        return axis_torques(self.maps, self._in_range(self.values))

    def close(self) -> None:
        if self.device is not None:
            try:
                self.device.close()
            except OSError:
                pass
        self.device = None
        self.connected = False

    # -- internals -----------------------------------------------------------------
    def _in_range(self, values: list) -> list:
        """``values`` with those outside their axis range refused (None), said (throttled)."""
        bad = out_of_range(self.maps, values)
        if not bad:
            return values
        values = list(values)
        for i in bad:
            m = self.maps[i]
            self.rejected("evdev:range", f"rejected {self.path}: axis {self.codes[i]} = "
                          f"{values[i]} is outside its range [{m.minimum:g}, {m.maximum:g}]; "
                          "zero torque for that joint")
            values[i] = None
        return values

    def _open(self) -> None:
        try:
            dev = self.opener(self.path)
        except OSError as exc:
            if not self._quiet:
                self._quiet = True
                self.error(f"therapist device {self.path} not available: {exc}; zero torque, "
                           f"retrying every {self.reconnect_period:g} s")
            return
        ident = device_identity(dev)
        if self.identity is None:
            self.identity = ident
        elif ident != self.identity:
            try:
                dev.close()
            except OSError:
                pass
            if ident != self._refused:    # once per device found there
                self._refused, self._quiet = ident, True
                self.error(f"therapist device {self.path} is now {_describe(ident)}, not the "
                           f"{_describe(self.identity)} this run started with: refused, zero "
                           f"torque, retrying every {self.reconnect_period:g} s")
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
