"""Delay, loss and reordering math of the channel node (SPEC section 5, issue 3). No ROS imports.

Conventions: delays are seconds (float) when drawn from a law and integer nanoseconds once
applied to a stamp (``seconds_to_ns``); every random law owns the ``numpy.random.Generator``
it is given, so the same seed gives the same delays and losses.

The last section puts them together: ``ChannelStream`` is one direction of the channel,
``LockstepStream`` and ``RealtimeStream`` decide when its outputs are published, and
``StampJoin`` pairs the messages of two topics that belong to one sample.
"""
from __future__ import annotations

import bisect
import heapq
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Optional, Protocol

import numpy as np

from telerehab_common.timing import SampleGrid

__all__ = [
    "ChannelConfigError",
    "DelayLaw",
    "ConstantDelay",
    "UniformDelay",
    "NormalDelay",
    "TraceDelay",
    "BoundedDelay",
    "make_delay_law",
    "DELAY_KINDS",
    "LossModel",
    "NoLoss",
    "BernoulliLoss",
    "GilbertElliottLoss",
    "make_loss_model",
    "LOSS_MODELS",
    "DelayLine",
    "POLICIES",
    "ChannelStats",
    "seconds_to_ns",
    "Output",
    "Receipt",
    "ChannelStream",
    "LockstepStream",
    "RealtimeStream",
    "StampJoin",
    "MISSING",
]

DELAY_KINDS = ("constant", "uniform", "normal", "trace")
LOSS_MODELS = ("none", "bernoulli", "gilbert_elliott")
POLICIES = ("stamp_order", "drop_late")


class ChannelConfigError(ValueError):
    """Bad channel configuration (law parameters, trace file, policy); one-line message."""


def seconds_to_ns(delay_s: float) -> int:
    """Delay in seconds -> integer nanoseconds (rounded to the nearest ns)."""
    return int(round(delay_s * 1e9))


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ChannelConfigError(msg)


def _finite_nonneg(name: str, value: float) -> float:
    value = float(value)
    _check(math.isfinite(value) and value >= 0.0, f"{name} must be finite and >= 0, got {value!r}")
    return value


# --------------------------------------------------------------------------- delay laws


class DelayLaw(Protocol):
    def sample(self, t_s: float) -> float:
        """Delay (s) of a message stamped at t_s."""


@dataclass
class ConstantDelay:
    """T(t) = delay."""

    delay: float

    def __post_init__(self):
        self.delay = _finite_nonneg("constant delay", self.delay)

    def sample(self, t_s: float) -> float:
        return self.delay


class UniformDelay:
    """T ~ U[mean - half_width, mean + half_width], i.i.d. per message.

    ``half_width > mean`` (negative delays) is a configuration error, so the law is exact.
    """

    def __init__(self, mean: float, half_width: float, rng: np.random.Generator):
        self.mean = _finite_nonneg("uniform mean", mean)
        self.half_width = _finite_nonneg("uniform half_width", half_width)
        _check(self.half_width <= self.mean,
               f"uniform half_width {self.half_width} > mean {self.mean} gives negative delays")
        self.rng = rng

    def sample(self, t_s: float) -> float:
        return float(self.rng.uniform(self.mean - self.half_width, self.mean + self.half_width))


class NormalDelay:
    """T ~ N(mean, std^2), i.i.d. per message; raw (may be < 0): wrap it in BoundedDelay."""

    def __init__(self, mean: float, std: float, rng: np.random.Generator):
        self.mean = _finite_nonneg("normal mean", mean)
        self.std = _finite_nonneg("normal std", std)
        self.rng = rng

    def sample(self, t_s: float) -> float:
        return float(self.rng.normal(self.mean, self.std))


_SPLIT = re.compile(r"[,\s]+")


class TraceDelay:
    """Measured delay trace: piecewise-linear in time, held constant outside [t_0, t_last].

    ``t_s`` of :meth:`sample` is on the trace's time axis (the node passes the stamp time
    since the run epoch).
    """

    def __init__(self, times: list[float], delays: list[float], source: str = "<trace>"):
        _check(len(times) == len(delays), f"{source}: {len(times)} times but {len(delays)} delays")
        _check(len(times) >= 1, f"trace {source}: no data rows")
        self.times = [float(t) for t in times]
        self.delays = [float(d) for d in delays]
        for i in range(len(self.times)):
            _check(math.isfinite(self.times[i]) and math.isfinite(self.delays[i]),
                   f"trace {source}: row {i + 1}: non-finite value")
            _check(self.delays[i] >= 0.0, f"trace {source}: row {i + 1}: negative delay {self.delays[i]}")
            _check(i == 0 or self.times[i] > self.times[i - 1],
                   f"trace {source}: row {i + 1}: time {self.times[i]} not > previous {self.times[i - 1]}")
        self.source = source

    @classmethod
    def from_file(cls, path: str | Path) -> "TraceDelay":
        """Read ``time_s delay_s`` rows (comma or whitespace separated, '#' starts a comment).

        Any problem (missing file, not two numeric columns, time not strictly increasing,
        negative or non-finite delay, no rows) raises ChannelConfigError naming path and line.
        """
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ChannelConfigError(f"trace file {str(path)!r}: cannot read ({exc.strerror or exc})") from None
        times: list[float] = []
        delays: list[float] = []
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            where = f"trace file {str(path)!r} line {lineno}"
            cols = _SPLIT.split(line)
            _check(len(cols) == 2, f"{where}: expected 2 columns (time_s, delay_s), got {len(cols)}: {line!r}")
            try:
                t, d = float(cols[0]), float(cols[1])
            except ValueError:
                raise ChannelConfigError(f"{where}: not a number: {line!r}") from None
            _check(math.isfinite(t) and math.isfinite(d), f"{where}: non-finite value: {line!r}")
            _check(d >= 0.0, f"{where}: negative delay {d}")
            if times and t <= times[-1]:
                raise ChannelConfigError(f"{where}: time {t} not > previous time {times[-1]}")
            times.append(t)
            delays.append(d)
        _check(bool(times), f"trace file {str(path)!r}: no data rows")
        return cls(times, delays, source=str(path))

    def sample(self, t_s: float) -> float:
        ts, ds = self.times, self.delays
        if t_s <= ts[0]:
            return ds[0]
        if t_s >= ts[-1]:
            return ds[-1]
        i = bisect.bisect_right(ts, t_s)  # ts[i-1] <= t_s < ts[i]
        w = (t_s - ts[i - 1]) / (ts[i] - ts[i - 1])
        return ds[i - 1] + w * (ds[i] - ds[i - 1])


class BoundedDelay:
    """Clips the delay of ``law`` to [minimum, maximum]; ``clipped`` counts clipped samples."""

    def __init__(self, law: DelayLaw, minimum: float = 0.0, maximum: float = math.inf):
        _check(minimum >= 0.0 and not math.isnan(maximum) and maximum >= minimum,
               f"delay bounds need 0 <= minimum <= maximum, got [{minimum}, {maximum}]")
        self.law = law
        self.minimum = float(minimum)
        self.maximum = float(maximum)
        self.clipped = 0

    def sample(self, t_s: float) -> float:
        d = self.law.sample(t_s)
        if d > self.maximum:
            self.clipped += 1
            return self.maximum
        if d < self.minimum:
            self.clipped += 1
            return self.minimum
        return d


def make_delay_law(kind: str, *, mean: float = 0.0, jitter: float = 0.0, maximum: float = math.inf,
                   trace_file: Optional[str] = None,
                   rng: Optional[np.random.Generator] = None) -> BoundedDelay:
    """Delay law from node parameters, always wrapped in BoundedDelay(minimum=0, maximum).

    ``jitter`` is the half width for 'uniform' and the std for 'normal'; 'trace' reads
    ``trace_file`` (``mean``/``jitter`` unused). Raises ChannelConfigError on bad input.
    """
    if kind == "constant":
        law: DelayLaw = ConstantDelay(mean)
    elif kind in ("uniform", "normal"):
        _check(rng is not None, f"delay law {kind!r} needs an rng")
        law = UniformDelay(mean, jitter, rng) if kind == "uniform" else NormalDelay(mean, jitter, rng)
    elif kind == "trace":
        _check(bool(trace_file), "delay law 'trace' needs trace_file")
        law = TraceDelay.from_file(trace_file)
    else:
        raise ChannelConfigError(f"unknown delay law {kind!r}, expected one of {DELAY_KINDS}")
    return BoundedDelay(law, minimum=0.0, maximum=maximum)


# --------------------------------------------------------------------------- loss models


def _prob(name: str, p: float) -> float:
    p = float(p)
    _check(0.0 <= p <= 1.0, f"{name} must be a probability in [0, 1], got {p!r}")
    return p


class LossModel(Protocol):
    def lost(self) -> bool:
        """True when the next message is lost."""


class NoLoss:
    """Never loses a message."""

    def lost(self) -> bool:
        return False


class BernoulliLoss:
    """Each message is lost independently with probability p."""

    def __init__(self, p: float, rng: np.random.Generator):
        self.p = _prob("loss p", p)
        self.rng = rng

    def lost(self) -> bool:
        return bool(self.rng.random() < self.p)


class GilbertElliottLoss:
    """Two-state (good/bad) Markov loss: per message, lose with the state's probability, then
    move good->bad with p_good_to_bad, bad->good with p_bad_to_good.

    The first state is drawn from the stationary distribution, so the loss process is
    stationary from the first message. Two rng draws per message.
    """

    def __init__(self, p_good_to_bad: float, p_bad_to_good: float, loss_good: float,
                 loss_bad: float, rng: np.random.Generator):
        self.p_gb = _prob("p_good_to_bad", p_good_to_bad)
        self.p_bg = _prob("p_bad_to_good", p_bad_to_good)
        self.loss_good = _prob("loss_good", loss_good)
        self.loss_bad = _prob("loss_bad", loss_bad)
        self.rng = rng
        self.bad = bool(rng.random() < self.pi_bad)

    @property
    def pi_bad(self) -> float:
        """Stationary probability of the bad state (0 if the chain never moves)."""
        s = self.p_gb + self.p_bg
        return self.p_gb / s if s > 0.0 else 0.0

    @property
    def stationary_loss_rate(self) -> float:
        """pi_good * loss_good + pi_bad * loss_bad."""
        pb = self.pi_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    @property
    def mean_burst_length(self) -> float:
        """Mean length of a run of consecutive lost messages (stationary).

        = P(lost) / P(lost, next not lost); 1 / p_bad_to_good for the pure Gilbert model
        (loss_good = 0, loss_bad = 1); inf if a burst never ends, 0 if nothing is lost.
        """
        pb = self.pi_bad
        pg = 1.0 - pb
        lg, lb = self.loss_good, self.loss_bad
        keep_g = (1.0 - self.p_gb) * (1.0 - lg) + self.p_gb * (1.0 - lb)  # P(next kept | now good)
        keep_b = self.p_bg * (1.0 - lg) + (1.0 - self.p_bg) * (1.0 - lb)
        p_lost = pg * lg + pb * lb
        p_end = pg * lg * keep_g + pb * lb * keep_b
        if p_lost == 0.0:
            return 0.0
        return p_lost / p_end if p_end > 0.0 else math.inf

    def lost(self) -> bool:
        u_loss, u_move = self.rng.random(2)
        lost = bool(u_loss < (self.loss_bad if self.bad else self.loss_good))
        if self.bad:
            self.bad = not (u_move < self.p_bg)
        else:
            self.bad = bool(u_move < self.p_gb)
        return lost


def make_loss_model(kind: str, *, rate: float = 0.0, p_good_to_bad: float = 0.0,
                    p_bad_to_good: float = 1.0, loss_good: float = 0.0, loss_bad: float = 1.0,
                    rng: Optional[np.random.Generator] = None) -> LossModel:
    """Loss model from node parameters: 'none', 'bernoulli' (``rate``) or 'gilbert_elliott'.

    Raises ChannelConfigError on bad input.
    """
    if kind == "none":
        return NoLoss()
    _check(rng is not None, f"loss model {kind!r} needs an rng")
    if kind == "bernoulli":
        return BernoulliLoss(rate, rng)
    if kind == "gilbert_elliott":
        return GilbertElliottLoss(p_good_to_bad, p_bad_to_good, loss_good, loss_bad, rng)
    raise ChannelConfigError(f"unknown loss model {kind!r}, expected one of {LOSS_MODELS}")


# --------------------------------------------------------------------------- delay line


class DelayLine:
    """Holds items until stamp + delay (integer ns) and releases them by a reordering policy.

    * ``'drop_late'``: an item is due at its own release = stamp + delay. Due items come out
      in release order (ties by stamp); an item whose stamp is older than the last delivered
      stamp (it was overtaken) is dropped and counted in ``dropped_late``. Every delivered
      item has exactly its requested delay.
    * ``'stamp_order'``: an item is due when its own release has passed *and* every
      earlier-stamped item pushed so far has been released; its release is then
      max(own release, release of its predecessor), so delivery order = stamp order and the
      effective delay can exceed the requested one. No drops, except an item pushed with a
      stamp older than one already delivered (input out of order), which is dropped late.

    ``pop_due`` returns (release_ns, stamp_ns, item) with that release (= stamp + delay, the
    arrival time); the receiver sample that uses it is the first t_k >= release_ns
    (``LockstepStream``), and in realtime the node's timer fires at ``next_release_ns()``.
    """

    def __init__(self, policy: str):
        _check(policy in POLICIES, f"unknown reordering policy {policy!r}, expected one of {POLICIES}")
        self.policy = policy
        self._heap: list[tuple[int, int, int, int, int, Any]] = []  # key0, key1, seq, release, stamp, item
        self._seq = itertools.count()
        self.last_stamp_ns: Optional[int] = None
        self.last_release_ns: Optional[int] = None
        self.dropped_late = 0

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, stamp_ns: int, delay_ns: int, item: Any) -> int:
        """Schedule item at stamp_ns + delay_ns (delay_ns >= 0); returns the requested release.

        With 'stamp_order', an item older than the last delivered stamp is dropped here.
        """
        if delay_ns < 0:
            raise ValueError(f"delay_ns must be >= 0, got {delay_ns}")
        stamp_ns, release = int(stamp_ns), int(stamp_ns) + int(delay_ns)
        if self.policy == "stamp_order" and self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns:
            self.dropped_late += 1  # can never be delivered in stamp order: drop now, block nothing
            return release
        key = (release, stamp_ns) if self.policy == "drop_late" else (stamp_ns, release)
        heapq.heappush(self._heap, (key[0], key[1], next(self._seq), release, stamp_ns, item))
        return release

    def next_release_ns(self) -> Optional[int]:
        """Earliest time at which pop_due can return something (None if empty)."""
        if not self._heap:
            return None
        release = self._heap[0][3]
        if self.policy == "stamp_order" and self.last_release_ns is not None:
            release = max(release, self.last_release_ns)
        return release

    def pop_due(self, now_ns: int) -> list[tuple[int, int, Any]]:
        """Everything due at now_ns, in delivery order; overtaken items are dropped (counted)."""
        out: list[tuple[int, int, Any]] = []
        heap = self._heap
        while heap and heap[0][3] <= now_ns:
            _, _, _, release, stamp, item = heapq.heappop(heap)
            if self.last_stamp_ns is not None and stamp < self.last_stamp_ns:
                self.dropped_late += 1
                continue
            if self.policy == "stamp_order" and self.last_release_ns is not None:
                release = max(release, self.last_release_ns)
            self.last_stamp_ns = stamp
            self.last_release_ns = release
            out.append((release, stamp, item))
        return out


# --------------------------------------------------------------------------- statistics


@dataclass
class ChannelStats:
    """Counters and applied-delay summary (release - stamp of delivered items, seconds).

    received counts every message entering the channel (lost ones included), so
    received = delivered + dropped_loss + dropped_late + still pending. ``clipped`` counts
    delays clipped by the bound. Delay fields are NaN before the first delivery.
    """

    received: int = 0
    delivered: int = 0
    dropped_loss: int = 0
    dropped_late: int = 0
    clipped: int = 0
    _sum_ns: int = field(default=0, repr=False)
    _min_ns: Optional[int] = field(default=None, repr=False)
    _max_ns: Optional[int] = field(default=None, repr=False)
    _last_ns: Optional[int] = field(default=None, repr=False)

    def record_delivery(self, stamp_ns: int, release_ns: int) -> None:
        """One delivered item; its applied delay is release_ns - stamp_ns."""
        d = int(release_ns) - int(stamp_ns)
        self.delivered += 1
        self._sum_ns += d
        self._min_ns = d if self._min_ns is None else min(self._min_ns, d)
        self._max_ns = d if self._max_ns is None else max(self._max_ns, d)
        self._last_ns = d

    @staticmethod
    def _s(ns: Optional[int]) -> float:
        return math.nan if ns is None else ns * 1e-9

    @property
    def delay_min(self) -> float:
        return self._s(self._min_ns)

    @property
    def delay_max(self) -> float:
        return self._s(self._max_ns)

    @property
    def delay_last(self) -> float:
        return self._s(self._last_ns)

    @property
    def delay_mean(self) -> float:
        return self._sum_ns * 1e-9 / self.delivered if self.delivered else math.nan

    def as_dict(self) -> dict:
        return {
            "received": self.received,
            "delivered": self.delivered,
            "dropped_loss": self.dropped_loss,
            "dropped_late": self.dropped_late,
            "clipped": self.clipped,
            "delay_min": self.delay_min,
            "delay_mean": self.delay_mean,
            "delay_max": self.delay_max,
            "delay_last": self.delay_last,
        }


# --------------------------------------------------------------------------- streams


class Output(NamedTuple):
    """What a stream hands its receiver for one receiver sample."""

    stamp_ns: int            # the receiver sample this output is for
    sent_ns: Optional[int]   # stamp of the carried sample; None while nothing was delivered
    item: Any                # the carried sample (None while nothing was delivered)
    new: bool                # a sample was delivered since the previous output


class Receipt(NamedTuple):
    """Result of one input: outputs now ready, why the input was refused (None: it was not),
    and the events of its trip ('lost', 'clipped', 'floored', 'late')."""

    outputs: list
    reason: Optional[str]
    events: tuple


class ChannelStream:
    """One direction of the channel: delay law, loss model, DelayLine and statistics.

    Inputs are stamped on ``grid``. :meth:`admit` refuses a stamp that repeats, goes back or
    precedes the epoch, and flags one off the grid. :meth:`offer` draws the delay
    T = law.sample(t), t = stamp time since the epoch, for every sample, lost or not (so the
    delays of the kept samples do not depend on the loss model), then the loss; a kept sample
    waits in the line until stamp + max(T, floor). :meth:`release` delivers what is due and
    keeps the newest delivered sample for the receiver (zero-order hold). ``rejected`` counts
    refused inputs, which never enter ``stats`` (so stats.received counts only used ones).
    """

    def __init__(self, name: str, law: DelayLaw, loss: LossModel, policy: str, grid: SampleGrid,
                 floor_ns: int = 0):
        self.name = name
        self.law = law
        self.loss = loss
        self.grid = grid
        self.floor_ns = int(floor_ns)
        self.line = DelayLine(policy)
        self.stats = ChannelStats()
        self.rejected = 0
        self.floored = 0
        self.latest: Optional[tuple[int, Any]] = None   # (stamp_ns, item) last delivered
        self._last_input_ns: Optional[int] = None

    def set_model(self, law: DelayLaw, loss: LossModel) -> None:
        """New law and loss model for samples offered from now on (in-flight ones keep theirs)."""
        self.law, self.loss = law, loss

    def admit(self, stamp_ns: int) -> tuple[Optional[int], Optional[str]]:
        """(j, reason) of an input stamp: j is its sample index, reason why it cannot be used.

        j is None (ignore the input altogether) for a stamp that repeats, goes back or precedes
        the epoch; an off-grid stamp gets the index of the sample before it and a reason.
        """
        stamp_ns = int(stamp_ns)
        g = self.grid
        if stamp_ns < g.epoch_ns:
            self.rejected += 1
            return None, f"stamp {stamp_ns} ns is before the epoch ({g.epoch_ns} ns)"
        if self._last_input_ns is not None and stamp_ns <= self._last_input_ns:
            self.rejected += 1
            return None, (f"stamp {stamp_ns} ns is not after the previous input "
                          f"({self._last_input_ns} ns)")
        self._last_input_ns = stamp_ns
        j, off = divmod(stamp_ns - g.epoch_ns, g.period_ns)
        if off:
            self.rejected += 1
            return j, f"stamp {stamp_ns} ns is not on the sample grid (period {g.period_ns} ns)"
        return j, None

    def offer(self, stamp_ns: int, item: Any) -> tuple:
        """Send one admitted sample into the channel; returns its events."""
        law = self.law
        clipped_before = getattr(law, "clipped", 0)
        delay = law.sample((stamp_ns - self.grid.epoch_ns) * 1e-9)
        clipped = getattr(law, "clipped", 0) > clipped_before
        self.stats.received += 1
        if self.loss.lost():
            self.stats.dropped_loss += 1
            return ("lost",)
        events = []
        if clipped:
            self.stats.clipped += 1
            events.append("clipped")
        delay_ns = seconds_to_ns(delay)
        if delay_ns < self.floor_ns:
            delay_ns = self.floor_ns
            self.floored += 1
            events.append("floored")
        late_before = self.line.dropped_late
        self.line.push(stamp_ns, delay_ns, item)
        if self.line.dropped_late > late_before:
            events.append("late")
        self.stats.dropped_late = self.line.dropped_late
        return tuple(events)

    def release(self, now_ns: int) -> list[tuple[int, int, Any]]:
        """Deliver everything due at now_ns (recorded in stats); returns (release, stamp, item)."""
        out = self.line.pop_due(now_ns)
        for release, stamp, _ in out:
            self.stats.record_delivery(stamp, release)
        if out:
            self.latest = (out[-1][1], out[-1][2])
        self.stats.dropped_late = self.line.dropped_late
        return out

    def output(self, stamp_ns: int, new: bool) -> Output:
        if self.latest is None:
            return Output(stamp_ns, None, None, new)
        return Output(stamp_ns, self.latest[0], self.latest[1], new)

    def _take(self, stamp_ns: int, item: Any) -> tuple[Optional[int], Optional[str], tuple]:
        """admit + offer; item None is an input refused for its content (counted)."""
        j, reason = self.admit(stamp_ns)
        if j is None or reason is not None:
            return j, reason, ()
        if item is None:
            self.rejected += 1
            return j, None, ()
        return j, None, self.offer(stamp_ns, item)


class LockstepStream:
    """Lockstep timing: exactly one Output per receiver sample k = 0 .. n_steps - 1, in order,
    each published as soon as it is determined.

    The stream's floor is one period (T >= period), so the input stamped t_j arrives at
    t_j + T >= t_{j+1}: output k depends only on inputs stamped up to t_{k-1}. Output 0 is
    ready at the start, and the input stamped t_j - used, lost, or refused for its content or
    an off-grid stamp alike - releases the outputs up to k = j + 1. The outputs depend only on
    the input streams and the seeded laws, never on timing.
    """

    def __init__(self, stream: ChannelStream, n_steps: int):
        if stream.floor_ns < stream.grid.period_ns:
            raise ValueError("lockstep needs the stream's delay floored at one period")
        self.stream = stream
        self.n_steps = int(n_steps)
        self.next_k = 0

    @property
    def finished(self) -> bool:
        return self.next_k >= self.n_steps

    def start(self) -> list[Output]:
        """Output 0 (nothing can have arrived by t_0)."""
        return self._emit_upto(0)

    def receive(self, stamp_ns: int, item: Any) -> Receipt:
        """One input (item None: refused for its content); returns the outputs it releases."""
        if self.finished:
            return Receipt([], None, ())
        j, reason, events = self.stream._take(stamp_ns, item)
        outputs = [] if j is None else self._emit_upto(j + 1)
        return Receipt(outputs, reason, events)

    def _emit_upto(self, k_last: int) -> list[Output]:
        s = self.stream
        out = []
        for k in range(self.next_k, min(k_last, self.n_steps - 1) + 1):
            t = s.grid.stamp(k)
            out.append(s.output(t, bool(s.release(t))))
        self.next_k = max(self.next_k, min(k_last, self.n_steps - 1) + 1)
        return out


class RealtimeStream:
    """Realtime timing: the caller polls :meth:`tick` with the wall clock (ns, the clock of the
    stamps); it returns an Output only when something new was delivered, stamped with the
    first receiver sample at or after now. The release error now - release of every delivered
    sample is collected (``release_error_max_s``, ``release_error_mean_s``).
    """

    def __init__(self, stream: ChannelStream, n_steps: int):
        self.stream = stream
        self.end_ns = stream.grid.stamp(int(n_steps))
        self._err_max_ns = 0
        self._err_sum_ns = 0
        self._err_n = 0

    def receive(self, stamp_ns: int, item: Any) -> Receipt:
        j, reason, events = self.stream._take(stamp_ns, item)
        return Receipt([], reason, events)

    def tick(self, now_ns: int) -> Optional[Output]:
        out = self.stream.release(now_ns)
        if not out:
            return None
        for release, _, _ in out:
            err = now_ns - release
            self._err_max_ns = max(self._err_max_ns, err)
            self._err_sum_ns += err
            self._err_n += 1
        g = self.stream.grid
        k = -(-(now_ns - g.epoch_ns) // g.period_ns)     # first sample at or after now
        return self.stream.output(g.stamp(k), True)

    def ended(self, now_ns: int) -> bool:
        """True once now is past the last receiver sample (epoch + duration)."""
        return now_ns >= self.end_ns

    @property
    def release_error_max_s(self) -> float:
        return self._err_max_ns * 1e-9 if self._err_n else math.nan

    @property
    def release_error_mean_s(self) -> float:
        return self._err_sum_ns * 1e-9 / self._err_n if self._err_n else math.nan


MISSING = object()   # a StampJoin part that never came


class StampJoin:
    """Pairs the messages of ``parts`` topics that carry the same sample stamp.

    Each topic's stamps must increase (a repeated or older one is refused). A stamp is
    resolved, in stamp order, when every topic delivered it, or when the others have moved
    past it: then the absent parts are MISSING. A part value None (refused content) is kept
    as None. ``max_pending`` bounds the unresolved stamps (the oldest are resolved first).
    """

    def __init__(self, parts: int = 2, max_pending: int = 10_000):
        self.parts = parts
        self.max_pending = max_pending
        self._last: list[Optional[int]] = [None] * parts
        self._pending: dict[int, list] = {}

    def add(self, part: int, stamp_ns: int,
            value: Any) -> tuple[list[tuple[int, tuple]], Optional[str]]:
        """Add one message; returns the stamps it resolves [(stamp, parts)] and a refusal reason."""
        stamp_ns = int(stamp_ns)
        last = self._last[part]
        if last is not None and stamp_ns <= last:
            return [], f"stamp {stamp_ns} ns is not after the previous one ({last} ns)"
        self._last[part] = stamp_ns
        self._pending.setdefault(stamp_ns, [MISSING] * self.parts)[part] = value
        return self._resolve(), None

    def _resolve(self) -> list[tuple[int, tuple]]:
        out = []
        for stamp in sorted(self._pending):
            values = self._pending[stamp]
            done = all(v is not MISSING or (lp is not None and lp > stamp)
                       for v, lp in zip(values, self._last))
            if not done and len(self._pending) <= self.max_pending:
                break
            out.append((stamp, tuple(self._pending.pop(stamp))))
        return out
