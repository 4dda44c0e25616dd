"""Therapist input: axis mapping, the evdev reader on raw event FIFOs/files, force feedback,
and the integral model (4.19) of the therapist node."""
from __future__ import annotations

import errno
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
from evdev import ecodes

from telerehab_common.checks import InputError
from telerehab_common.spec import ParamError, resolve
from telerehab_common.timing import SampleGrid
from telerehab_plant.humans import GatedIntegralTherapist, IntegralTherapist
from telerehab_plant.axes import AxisMap, clip_torque, out_of_range
from telerehab_plant.evdev_input import EvdevReader, RawEventFile, pack_events
from telerehab_plant.force_feedback import ConstantForce
from telerehab_plant.therapist_config import THERAPIST_PARAMS, therapist_config

ABS, SYN = ecodes.EV_ABS, ecodes.EV_SYN


def _expected(raw, lo, hi, dz, sign, gain, tmax):
    """The mapping written out independently of AxisMap (outside [lo, hi]: no deflection)."""
    if not lo <= raw <= hi:
        return 0.0
    u = (raw - lo) / (hi - lo) * 2.0 - 1.0
    d = 0.0 if abs(u) <= dz else np.sign(u) * (abs(u) - dz) / (1.0 - dz)
    return float(np.clip(sign * gain * d, -tmax, tmax))


# -- AxisMap --------------------------------------------------------------------------

@pytest.mark.parametrize("raw", [-1000.0, -700.0, -101.0, -100.0, 0.0, 99.0, 250.0, 1000.0, 5e4,
                                 -1000.5])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_axis_map_follows_the_written_out_mapping(raw, sign):
    """Range -> [-1, 1], dead zone, sign, gain and clip, value by value."""
    m = AxisMap(gain=3.0, torque_max=2.0, sign=sign, dead_zone=0.1, minimum=-1000, maximum=1000)
    assert m.torque(raw) == pytest.approx(_expected(raw, -1000, 1000, 0.1, sign, 3.0, 2.0))


def test_axis_map_dead_zone_is_continuous_and_reaches_full_gain():
    """Zero inside the dead zone, no step at its edge, full gain at the range ends."""
    m = AxisMap(gain=2.0, torque_max=10.0, dead_zone=0.2, minimum=0.0, maximum=255.0)
    centre, edge = 127.5, 127.5 + 0.2 * 127.5
    assert m.torque(centre) == 0.0 and m.torque(edge) == 0.0
    assert m.torque(edge + 1e-6) == pytest.approx(0.0, abs=1e-6)
    assert 0.0 < m.torque(edge + 1e-3) < 1e-3 * 2.0 / 127.5 / 0.8 * 1.01
    assert m.torque(255.0) == 2.0 and m.torque(0.0) == -2.0
    xs = np.linspace(0.0, 255.0, 2001)
    ys = np.array([m.torque(x) for x in xs])
    assert np.all(np.diff(ys) >= 0.0)                           # monotone, no jump
    assert np.max(np.abs(np.diff(ys))) <= 2.0 / 127.5 / 0.8 * (xs[1] - xs[0]) * 1.0001


def test_axis_map_sign_gain_clip_and_bad_values():
    """The sign flips, the clip holds whatever the gain, missing/NaN/inf give zero."""
    m = AxisMap(gain=8.0, torque_max=1.5, sign=-1.0, dead_zone=0.0)
    assert m.torque(0.5) == -1.5 and m.torque(-0.5) == 1.5
    assert AxisMap(gain=8.0, torque_max=1.5, sign=1.0).torque(0.1) == pytest.approx(0.8)
    for bad in (None, math.nan, math.inf, -math.inf):
        assert m.torque(bad) == 0.0
    assert AxisMap(1.0, 1.0, minimum=5.0, maximum=5.0).torque(7.0) == 0.0   # degenerate range
    assert clip_torque([math.nan, 9.0, -9.0, 0.3], np.array([1.0, 2.0, 2.0, 2.0])).tolist() == \
        [0.0, 2.0, -2.0, 0.3]


def test_a_value_outside_the_device_range_is_no_deflection():
    """Issue #33 item 2: 1e30 on a [-1, 1] axis gave the full gain; outside the range is
    refused like NaN (zero), the range ends themselves are full deflection."""
    m = AxisMap(gain=2.0, torque_max=5.0, sign=-1.0)
    assert m.torque(1.0) == -2.0 and m.torque(-1.0) == 2.0
    for bad in (1e30, -1e30, 1.0 + 1e-9, -1.5, math.nan):
        assert not m.accepts(bad) and m.torque(bad) == 0.0
    assert out_of_range([m, m, m], [0.5, 1e30, None]) == [1]


# -- raw event sources ---------------------------------------------------------------

def _reader(path, logs, **kw):
    maps = [AxisMap(gain=2.0, torque_max=1.5, sign=-1.0, dead_zone=0.1, minimum=-1000, maximum=1000)]
    return EvdevReader(str(path), [ecodes.ABS_X], maps, reconnect_period=1.0,
                       info=lambda s: logs.append(("info", s)),
                       error=lambda s: logs.append(("error", s)),
                       rejected=lambda key, s: logs.append(("rejected", s)), **kw)


def _abs_x(value):
    return pack_events([(ABS, ecodes.ABS_X, value), (SYN, ecodes.SYN_REPORT, 0)])


def test_raw_records_round_trip_and_partial_records_wait(tmp_path):
    """pack_events writes the kernel's 24-byte records; a half record waits for the rest."""
    path = tmp_path / "events"
    data = pack_events([(ABS, ecodes.ABS_Y, -7, 12, 34), (SYN, ecodes.SYN_REPORT, 0)])
    assert len(data) == 48
    path.write_bytes(data[:30])
    src = RawEventFile(str(path))
    try:
        ev = src.read()
        assert [(e.sec, e.usec, e.type, e.code, e.value) for e in ev] == [(12, 34, ABS, ecodes.ABS_Y, -7)]
        with pytest.raises(BlockingIOError):
            src.read()
        with open(path, "ab") as f:
            f.write(data[30:])
        assert [(e.type, e.code) for e in src.read()] == [(SYN, ecodes.SYN_REPORT)]
    finally:
        src.close()


def test_fifo_axis_motion_loss_and_reconnect(tmp_path):
    """Torque follows ABS_X at SYN_REPORT; EOF (writer closed) is a lost device with zero
    torque and one log line; a new writer after reconnect_period brings the torque back."""
    fifo = tmp_path / "wheel"
    os.mkfifo(fifo)
    logs = []
    r = _reader(fifo, logs)
    r.poll(now=0.0)                                   # open: no writer yet, not connected
    assert not r.connected and r.torque().tolist() == [0.0]
    w = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)   # succeeds: the reader holds the FIFO
    try:
        os.write(w, pack_events([(ABS, ecodes.ABS_X, 500)]))      # no SYN_REPORT yet
        r.poll(now=0.1)
        assert r.connected and r.torque().tolist() == [0.0]
        os.write(w, pack_events([(SYN, ecodes.SYN_REPORT, 0)]))
        r.poll(now=0.2)
        assert r.torque()[0] == pytest.approx(_expected(500, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
        for raw in (50, -400, 1000, -1000):          # dead zone, negative, clipped both ways
            os.write(w, _abs_x(raw))
            r.poll(now=0.3)
            assert r.torque()[0] == pytest.approx(_expected(raw, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
        os.write(w, _abs_x(700))
    finally:
        os.close(w)
    r.poll(now=0.4)                                   # reads 700, then end of file
    assert not r.connected and r.torque().tolist() == [0.0]
    lost = [s for lvl, s in logs if lvl == "error"]
    assert len(lost) == 1 and str(fifo) in lost[0] and "end of file" in lost[0]
    os.unlink(fifo)
    os.mkfifo(fifo)                                   # the FIFO re-created
    r.poll(now=0.9)                                   # before reconnect_period: no attempt
    assert r.device is None
    with pytest.raises(OSError) as no_reader:
        os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    assert no_reader.value.errno == errno.ENXIO
    r.poll(now=1.5)                                   # reopened, waiting for a writer
    w = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    try:
        os.write(w, _abs_x(-800))
        r.poll(now=1.6)
        assert r.connected
        assert r.torque()[0] == pytest.approx(_expected(-800, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
    finally:
        os.close(w)
        r.close()
    assert [lvl for lvl, _ in logs] == ["info", "error", "info"]


def test_regular_file_deleted_is_lost_and_recreated_reconnects(tmp_path):
    """A recorded file is read to its end; removing it is a lost device, a new file at the
    same path reconnects and is read from the start."""
    path = tmp_path / "recording"
    path.write_bytes(_abs_x(-300) + _abs_x(600))
    logs = []
    r = _reader(path, logs)
    r.poll(now=0.0)
    assert r.connected
    assert r.torque()[0] == pytest.approx(_expected(600, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
    r.poll(now=0.1)                                   # end of a regular file: just no data
    assert r.connected
    path.unlink()
    r.poll(now=0.2)
    assert not r.connected and r.torque().tolist() == [0.0]
    r.poll(now=0.5)
    r.poll(now=1.3)                                   # file still missing: no new log line
    path.write_bytes(_abs_x(-600))
    r.poll(now=2.4)
    assert r.connected
    assert r.torque()[0] == pytest.approx(_expected(-600, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
    r.close()
    errors = [s for lvl, s in logs if lvl == "error"]
    assert len(errors) == 1 and "lost" in errors[0] and "file gone" in errors[0]


class FakeDevice:
    """An InputDevice stand-in: queued event batches, AbsInfo, FF calls recorded."""

    def __init__(self, batches, absinfo=None, ff=True):
        self.batches = list(batches)
        self._absinfo = absinfo or {}
        self.name = "fake wheel"
        self.calls = []
        self.ff = ff

    def fileno(self):
        return -1

    def read(self):
        if not self.batches:
            raise BlockingIOError(errno.EAGAIN, "no events")
        b = self.batches.pop(0)
        if isinstance(b, Exception):
            raise b
        return iter(b)

    def absinfo(self, code):
        return self._absinfo[code]

    def close(self):
        self.calls.append(("close",))

    def capabilities(self):
        return {ecodes.EV_ABS: [ecodes.ABS_X], **({ecodes.EV_FF: [ecodes.FF_CONSTANT]} if self.ff else {})}

    def upload_effect(self, effect):
        self.calls.append(("upload", effect.type, effect.id, effect.direction,
                           effect.u.ff_constant_effect.level))
        return 3 if effect.id < 0 else effect.id

    def write(self, etype, code, value):
        self.calls.append(("write", etype, code, value))

    def erase_effect(self, ff_id):
        self.calls.append(("erase", ff_id))


def _ev(etype, code, value):
    return SimpleNamespace(type=etype, code=code, value=value)


def test_device_absinfo_range_and_enodev():
    """The AbsInfo range replaces axis_min/axis_max and gives the initial value; ENODEV on
    read is a lost device: zero torque, the device closed, one line naming it."""
    info = {ecodes.ABS_X: SimpleNamespace(value=200, min=0, max=1023, fuzz=0, flat=0, resolution=0)}
    dev = FakeDevice([], absinfo=info)
    logs = []
    r = _reader("/dev/input/event7", logs, opener=lambda path: dev)
    r.poll(now=0.0)
    assert r.connected and (r.maps[0].minimum, r.maps[0].maximum) == (0.0, 1023.0)
    assert r.torque()[0] == pytest.approx(_expected(200, 0, 1023, 0.1, -1.0, 2.0, 1.5))
    dev.batches.append([_ev(ABS, ecodes.ABS_X, 900), _ev(SYN, ecodes.SYN_REPORT, 0)])
    r.poll(now=0.1)
    assert r.torque()[0] == pytest.approx(_expected(900, 0, 1023, 0.1, -1.0, 2.0, 1.5))
    dev.batches.append(OSError(errno.ENODEV, "No such device"))
    r.poll(now=0.2)
    assert not r.connected and r.torque().tolist() == [0.0]
    assert ("close",) in dev.calls
    errors = [s for lvl, s in logs if lvl == "error"]
    assert len(errors) == 1 and "/dev/input/event7 lost" in errors[0] and "No such device" in errors[0]


def test_device_syn_dropped_resyncs_from_absinfo():
    """Events between SYN_DROPPED and the next SYN_REPORT are not used; AbsInfo is."""
    info = {ecodes.ABS_X: SimpleNamespace(value=700, min=0, max=1000, fuzz=0, flat=0, resolution=0)}
    dev = FakeDevice([[_ev(ABS, ecodes.ABS_X, 900), _ev(SYN, ecodes.SYN_REPORT, 0)]], absinfo=info)
    r = _reader("/dev/input/event7", [], opener=lambda path: dev)
    r.poll(now=0.0)
    assert r.values == [900]
    dev.batches.append([_ev(ABS, ecodes.ABS_X, 10), _ev(SYN, ecodes.SYN_DROPPED, 0),
                        _ev(ABS, ecodes.ABS_X, 20), _ev(SYN, ecodes.SYN_REPORT, 0)])
    r.poll(now=0.1)
    assert r.values == [700]
    assert r.torque()[0] == pytest.approx(_expected(700, 0, 1000, 0.1, -1.0, 2.0, 1.5))


def test_device_value_outside_its_absinfo_range_gives_zero_and_a_line():
    """Issue #33 item 2 on the evdev path: a value beyond AbsInfo's max is no deflection."""
    info = {ecodes.ABS_X: SimpleNamespace(value=0, min=-1000, max=1000, fuzz=0, flat=0,
                                          resolution=0)}
    dev = FakeDevice([[_ev(ABS, ecodes.ABS_X, 900), _ev(SYN, ecodes.SYN_REPORT, 0)]], absinfo=info)
    logs = []
    r = _reader("/dev/input/event7", logs, opener=lambda path: dev)
    r.poll(now=0.0)
    assert r.torque()[0] == pytest.approx(_expected(900, -1000, 1000, 0.1, -1.0, 2.0, 1.5))
    dev.batches.append([_ev(ABS, ecodes.ABS_X, 2**31 - 1), _ev(SYN, ecodes.SYN_REPORT, 0)])
    r.poll(now=0.1)
    assert r.torque().tolist() == [0.0]
    said = [s for lvl, s in logs if lvl == "rejected"]
    assert said and "outside its range [-1000, 1000]" in said[0] and "event7" in said[0]


def test_another_device_at_the_path_after_a_loss_is_refused():
    """Exactly the configured source: after an unplug the event node may name another
    device (a keyboard, a second wheel); it is refused with one line, zero torque, and the
    first device is taken again when it is back."""
    info = {ecodes.ABS_X: SimpleNamespace(value=600, min=-1000, max=1000, fuzz=0, flat=0,
                                          resolution=0)}
    wheel = FakeDevice([], absinfo=info)
    wheel.info = SimpleNamespace(bustype=3, vendor=0x046D, product=0xC24F, version=0x111)
    other = FakeDevice([], absinfo=info)
    other.name = "usb keyboard"
    other.info = SimpleNamespace(bustype=3, vendor=0x1234, product=0x5678, version=1)
    again = FakeDevice([], absinfo=info)
    again.info = wheel.info
    devices = [wheel, other, other, again]
    logs = []
    r = _reader("/dev/input/event7", logs, opener=lambda path: devices.pop(0))
    r.poll(now=0.0)
    assert r.connected and r.torque()[0] != 0.0
    wheel.batches.append(OSError(errno.ENODEV, "No such device"))
    r.poll(now=0.1)                                   # ENODEV: lost
    r.poll(now=1.2)                                   # the keyboard at the path: refused
    assert not r.connected and r.device is None and r.torque().tolist() == [0.0]
    assert ("close",) in other.calls
    r.poll(now=2.3)                                   # still the keyboard: no new line
    refused = [s for lvl, s in logs if lvl == "error" and "refused" in s]
    assert len(refused) == 1 and "'usb keyboard' 1234:5678" in refused[0]
    assert "'fake wheel' 046d:c24f" in refused[0]
    r.poll(now=3.4)                                   # the wheel is back
    assert r.connected and r.device is again and r.torque()[0] != 0.0


def test_missing_device_is_reported_once_and_retried_every_period():
    """An absent device: one line, then silent attempts every reconnect_period."""
    attempts, logs = [], []

    def opener(path):
        attempts.append(path)
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", path)

    r = _reader("/dev/input/by-id/usb-wheel-event-joystick", logs, opener=opener)
    for now in np.arange(0.0, 3.05, 0.1):
        r.poll(now=float(now))
    assert len(attempts) == 4                         # t = 0, 1, 2, 3
    assert len(logs) == 1 and "usb-wheel" in logs[0][1] and "not available" in logs[0][1]


# -- force feedback ------------------------------------------------------------------

def test_constant_force_upload_update_and_erase():
    """First render uploads and starts an FF_CONSTANT effect; a changed level re-uploads it
    with its id; an unchanged level does nothing; stop erases it; a new device starts over."""
    dev = FakeDevice([])
    f = ConstantForce(full_scale=4.0)
    assert ConstantForce.supported(dev) and not ConstantForce.supported(FakeDevice([], ff=False))
    f.render(dev, 1.0)
    assert dev.calls == [("upload", ecodes.FF_CONSTANT, -1, 0x4000, round(0.25 * 0x7FFF)),
                         ("write", ecodes.EV_FF, 3, 1)]
    f.render(dev, 1.0)
    assert len(dev.calls) == 2
    f.render(dev, -10.0)                              # beyond full scale: clipped level
    assert dev.calls[-1] == ("upload", ecodes.FF_CONSTANT, 3, 0x4000, -0x7FFF)
    f.render(dev, math.nan)
    assert dev.calls[-1][-1] == 0
    f.render(None, 2.0)                               # device lost: nothing to talk to
    other = FakeDevice([])
    f.render(other, 2.0)
    assert other.calls[0] == ("upload", ecodes.FF_CONSTANT, -1, 0x4000, round(0.5 * 0x7FFF))
    f.stop()
    assert other.calls[-1] == ("erase", 3)
    assert ConstantForce(-4.0).level_of(1.0) == -round(0.25 * 0x7FFF)


# -- integral model and configuration ---------------------------------------------------

def test_gated_integral_equals_the_in_process_loop():
    """GatedIntegralTherapist gives exactly tau_t = -IntegralTherapist.update(where(t >=
    start, q_desL, q_s), q_s, dt), the loop of telerehab_launch.bilateral_sim."""
    rng = np.random.default_rng(4)
    grid = SampleGrid.of(0, 0.001)
    gain, start = np.array([0.5, 0.8]), np.array([0.05, 0.08])
    ref = IntegralTherapist(gain, np.zeros(2))
    law = GatedIntegralTherapist.of(gain, start)
    for k in range(200):
        t = grid.time(k)
        q_s, q_desl = rng.normal(size=2), rng.normal(size=2)
        want = -ref.update(np.where(t >= start, q_desl, q_s), q_s, grid.period)
        got = law.update(t, q_desl, q_s, grid.period)
        assert np.array_equal(got, want)
        if k < 50:
            assert np.all(got == 0.0)
    assert np.all(law.law.integral != 0.0)


def _cfg(**values):
    values.setdefault("testbed", "qube")
    values.setdefault("joint_names", ["joint1"])
    return therapist_config(resolve(THERAPIST_PARAMS, values))


def test_config_cuts_joint_lists_and_refuses_bad_values():
    """Per-joint lists use their first n entries; bad signs, axes, ranges are one line."""
    cfg = _cfg(gain=[0.5, 9.0], bilateral_start=[0.05, 1.0])
    assert cfg.gain.tolist() == [0.5] and cfg.start.tolist() == [0.05] and cfg.codes == [ecodes.ABS_X]
    assert _cfg(testbed="exo", joint_names=["e", "w"], axes=["ABS_RZ", "ABS_Y"]).codes == \
        [ecodes.ABS_RZ, ecodes.ABS_Y]
    for bad, msg in [(dict(sign=[0.5]), "sign"), (dict(axes=["KEY_A"]), "axes"),
                     (dict(axis_min=[10], axis_max=[10]), "axis_min"), (dict(joy_axes=[1.5]), "joy_axes"),
                     (dict(joint_names=["a", "b"]), "joint_names"), (dict(ff_scale=0.0), "ff_scale"),
                     (dict(testbed="exo", joint_names=["e", "w"], gain=[1.0]), "gain")]:
        with pytest.raises(ParamError, match=msg):
            _cfg(**bad)
    assert all(s.description and s.name for s in THERAPIST_PARAMS)


# -- device sources (what the therapist node asks once per slave sample) ----------------

def _host(clock):
    from telerehab_common.core import Host
    return Host.collecting(lambda: 0, wall=lambda: clock[0])


def test_joy_source_refuses_a_missing_axis_and_zeroes_a_stale_joystick():
    from telerehab_plant.device_source import JoySource
    clock = [0.0]
    host = _host(clock)
    values = resolve(THERAPIST_PARAMS, {"testbed": "exo", "joint_names": ["e", "w"],
                                        "source": "joy", "joy_axes": [0, 3], "gain": [2.0, 2.0],
                                        "joy_timeout": 0.5})
    src = JoySource(values, therapist_config(values), host)
    assert src.torque().tolist() == [0.0, 0.0]                        # nothing arrived yet
    src.axes([0.5, 0.0])                                              # no index 3
    tau = src.torque()
    assert tau[0] != 0.0 and tau[1] == 0.0
    assert any("no index 3" in text for _, text in host.lines)
    clock[0] = 0.6
    src.poll()
    src.poll()
    assert src.torque().tolist() == [0.0, 0.0]
    stale = [text for _, text in host.lines if "no Joy message" in text]
    assert len(stale) == 1                                            # said once
    src.axes([0.5, 0.0, 0.0, -0.5])
    assert src.torque()[1] != 0.0 and any("are back" in text for _, text in host.lines)


def test_joy_source_refuses_out_of_range_axes_and_a_foreign_source():
    """Issue #33 items 1-2: an axis outside [-1, 1] (1e30) gave the full gain; it gives
    zero for its joint and a line (the node's KeyedThrottle rate-limits it), the other
    joint goes on. A message the node says is not from its one source is zero on all."""
    from telerehab_plant.device_source import JoySource
    host = _host([0.0])
    values = resolve(THERAPIST_PARAMS, {"testbed": "exo", "joint_names": ["e", "w"],
                                        "source": "joy", "joy_axes": [0, 1], "gain": [2.0, 2.0]})
    src = JoySource(values, therapist_config(values), host)
    src.axes([1e30, 0.5])
    tau = src.torque()
    assert tau[0] == 0.0 and tau[1] != 0.0
    assert any("axis 0 = 1e+30 is not a deflection" in t for k, t in host.lines if k == "rejected")
    src.axes([float("-inf"), -1e30])
    assert src.torque().tolist() == [0.0, 0.0]
    src.axes([0.5, 0.5], source_fault="2 publishers on /joy (exactly one source expected)")
    assert src.torque().tolist() == [0.0, 0.0]
    assert any("rejected Joy on /joy: 2 publishers" in t for _, t in host.lines)
    src.axes([0.5, 0.5])
    assert all(src.torque() != 0.0)


def test_evdev_source_renders_the_feedback_torque_and_zero_once_it_is_stale():
    from telerehab_plant.device_source import EvdevSource
    clock = [0.0]
    host = _host(clock)
    info = {ecodes.ABS_X: SimpleNamespace(value=0, min=-1000, max=1000, fuzz=0, flat=0,
                                          resolution=0)}
    dev = FakeDevice([], absinfo=info)
    values = resolve(THERAPIST_PARAMS, {"testbed": "qube", "joint_names": ["joint1"],
                                        "source": "evdev", "force_feedback": True,
                                        "ff_scale": 4.0, "feedback_timeout": 0.1})
    src = EvdevSource(values, therapist_config(values), host,
                      reader=_reader("/dev/input/event7", [], opener=lambda path: dev))
    src.feedback_torque(np.array([1.0]))
    level = round(0.25 * 0x7FFF) * int(therapist_config(values).sign[0])
    assert dev.calls[0][-1] == level
    src.feedback_torque(InputError("bad", "non-finite"))             # refused: zero
    assert dev.calls[-1][-1] == 0
    src.feedback_torque(np.array([2.0]))
    clock[0] = 0.2
    src.poll()                                                        # 0.2 s old: stale
    assert dev.calls[-1][-1] == 0
    src.close()
    assert ("erase", 3) in dev.calls
