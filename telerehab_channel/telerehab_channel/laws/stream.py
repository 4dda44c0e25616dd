"""One direction of the channel (ChannelStream: delay law, loss model, delay line and
statistics) and the two timings that decide when its outputs are published
(LockstepStream, RealtimeStream)."""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Optional

from telerehab_common.timing import SampleGrid

from .delay import DelayLaw, seconds_to_ns
from .line import DelayLine
from .loss import LossModel
from .stats import ChannelStats

__all__ = ["Output", "Receipt", "ChannelStream", "LockstepStream", "RealtimeStream"]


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
        if self.next_k >= self.n_steps:         # finished
            return Receipt([], None, ())
        j, reason, events = self.stream._take(stamp_ns, item)
        outputs = [] if j is None else self._emit_upto(j + 1)
        return Receipt(outputs, reason, events)

    def _emit_upto(self, k_last: int) -> list[Output]:
        s, stamp = self.stream, self.stream.grid.stamp
        end = min(k_last, self.n_steps - 1) + 1
        out = [s.output(t, bool(s.release(t))) for t in map(stamp, range(self.next_k, end))]
        if end > self.next_k:
            self.next_k = end
        return out


class RealtimeStream:
    """Realtime timing: the caller polls :meth:`tick` with the wall clock (ns, the clock of the
    stamps); it returns an Output when something new was delivered, stamped with the
    receiver sample it is for: the one given (a process's loop: the sample it is running),
    else the first at or after now. A stamp is never given twice: while its sample has its
    output, what is due waits for the next sample's, so the stamps increase. Until the
    first delivery every sample given gets an empty output (item None), so a receiver
    sample has one from the start. The release error now - release of every
    delivered sample is collected (``release_error_max_s``, ``release_error_mean_s``).
    """

    def __init__(self, stream: ChannelStream, n_steps: int):
        self.stream = stream
        self.n_steps = int(n_steps)
        self.end_ns = stream.grid.stamp(self.n_steps)
        self.next_k = 0                     # the first receiver sample without its output
        self._err_max_ns = 0
        self._err_sum_ns = 0
        self._err_n = 0

    def receive(self, stamp_ns: int, item: Any) -> Receipt:
        j, reason, events = self.stream._take(stamp_ns, item)
        return Receipt([], reason, events)

    def tick(self, now_ns: int, k: Optional[int] = None,
             upto_ns: Optional[int] = None) -> Optional[Output]:
        """The output due at ``now_ns`` for receiver sample ``k`` (None: the first sample at
        or after now), or None; ``upto_ns``: what is due by then (default now)."""
        s, g = self.stream, self.stream.grid
        upto = now_ns if upto_ns is None else upto_ns
        due = s.line.next_release_ns()
        if (due is None or due > upto) and not (k is not None and s.latest is None):
            return None                     # nothing due (and the given sample not empty)
        if k is None:
            k = -(-(now_ns - g.epoch_ns) // g.period_ns)
        if k < self.next_k or k >= self.n_steps:
            return None                     # that sample has its output: what is due waits
        out = s.release(upto)
        if not out and s.latest is not None:
            return None
        for release, _, _ in out:
            err = now_ns - release
            if err > self._err_max_ns:
                self._err_max_ns = err
            self._err_sum_ns += err
            self._err_n += 1
        self.next_k = k + 1
        return s.output(g.stamp(k), bool(out))

    def next_due_ns(self) -> Optional[int]:
        """When a tick next has something to publish: the next release, but not before the
        sample after the newest output's begins."""
        due = self.stream.line.next_release_ns()
        if due is None or not self.next_k:
            return due
        return max(due, self.stream.grid.stamp(self.next_k - 1) + 1)

    def ended(self, now_ns: int) -> bool:
        """True once now is past the last receiver sample (epoch + duration)."""
        return now_ns >= self.end_ns

    @property
    def release_error_max_s(self) -> float:
        return self._err_max_ns * 1e-9 if self._err_n else math.nan

    @property
    def release_error_mean_s(self) -> float:
        return self._err_sum_ns * 1e-9 / self._err_n if self._err_n else math.nan
