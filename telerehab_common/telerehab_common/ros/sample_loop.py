"""A realtime process's loop that owns the clock, as ros2_control's controller manager runs
its control loop: one absolute-deadline sleep per sample, then read, update, write; the rest
of the process in the slack (issue #31).

Per iteration of :meth:`SampleLoop.run_once`:

1. sleep until the earliest deadline of the clocked parts (the plants: their
   ``next_deadline()``, on time.monotonic()); this is the iteration's one wake-up;
2. take what other processes sent, without waiting: every message waiting on the
   subscriptions a publisher elsewhere feeds (WaitSetExecutor.take_remote), so a message
   that came mid-period is used at this deadline;
3. the per-sample parts (the channel's release of what is due now), then each clocked part
   whose deadline has come (``sample(wall)``: the plant's step and measurement), then the
   after-sample parts (work for later samples: the reference's chunks);
4. the deliveries inside the process, in data-flow order (WaitSetExecutor.run_local): the
   controller's command of this sample reaches the plant before the next deadline; what
   leaves the process was written to DDS by the publishing callback;
5. in the slack, every COLD_PERIOD: one zero-timeout wait on everything else (parameter and
   type-description services, the nodes' slower timers, the graph guard, QoS events,
   late-joining publishers), bounded by what is ready.

One thread runs all of it, so the GIL is never contended inside the loop; a service call is
answered within COLD_PERIOD and runs in the slack of the sample it falls in. Lockstep never
uses this loop: its samples are paced by the executor's waits, as before. With no clocked
part registered (lockstep, or before the start), the process spins its executor as usual.
"""
from __future__ import annotations

import time
import weakref
from typing import Callable, Optional, Protocol

__all__ = ["Clocked", "SampleLoop", "sample_loop_of", "LONG_WAIT"]

LONG_WAIT = 0.05    # [s] a deadline further than this away is waited for by the executor


class Clocked(Protocol):
    """A part of the process that runs on the loop's deadlines (a realtime plant)."""

    def next_deadline(self) -> Optional[float]:
        """time.monotonic() of its next sample; None once it has no more."""

    def next_sample(self) -> int:
        """The index of the sample its next deadline is for."""

    def sample(self, wall: float) -> None:
        """Run what is due at ``wall``."""


class SampleLoop:
    """The loop of one process (see the module docstring); ``executor`` is its
    WaitSetExecutor. ``sleeps``/``iterations`` count the loop's own wake-ups."""

    def __init__(self, executor, sleep: Callable[[float], None] = time.sleep,
                 now: Callable[[], float] = time.monotonic):
        # the executor owns its loop: a weak reference back, so no cycle keeps it alive
        self._executor = weakref.ref(executor)
        self.clocked: list[Clocked] = []
        self.per_sample: list[Callable[[], None]] = []
        self.after_sample: list[Callable[[], None]] = []
        self._sleep, self._now = sleep, now
        self.iterations = 0
        self.sleeps = 0
        self.due_sample: Optional[int] = None   # the index of the sample this iteration runs

    @property
    def active(self) -> bool:
        """True while a clocked part has samples left: the loop, not the executor's waits,
        decides when the process runs (the finished parts leave here)."""
        return self.next_deadline() is not None

    def add_clocked(self, part: Clocked) -> None:
        self.clocked.append(part)

    def add_per_sample(self, fn: Callable[[], None]) -> None:
        """``fn()`` runs every iteration, after the remote takes and before the clocked
        parts (the channel: what is due at this deadline reaches this sample);
        ``due_sample`` is then the index of the sample the iteration runs."""
        self.per_sample.append(fn)

    def add_after_sample(self, fn: Callable[[], None]) -> None:
        """``fn()`` runs every iteration right after the clocked parts, before the local
        deliveries (work for later samples, the reference's chunks: it never delays the
        plant's sample of this deadline)."""
        self.after_sample.append(fn)

    def _deadlines(self) -> list[tuple[Clocked, float]]:
        """Each clocked part with its next deadline; the finished ones leave."""
        out = []
        for part in list(self.clocked):
            d = part.next_deadline()
            if d is None:
                self.clocked.remove(part)
            else:
                out.append((part, d))
        return out

    def next_deadline(self) -> Optional[float]:
        """The earliest next deadline of the clocked parts (None: none left)."""
        return min((d for _, d in self._deadlines()), default=None)

    def run_once(self) -> None:
        """One iteration; with no clocked part left, one spin of the executor instead."""
        ex = self._executor()
        parts = self._deadlines()
        if not parts:
            ex.spin_once(timeout_sec=0.1)
            return
        wait = min(d for _, d in parts) - self._now()
        if wait > LONG_WAIT:            # before the epoch, say: the process stays responsive
            ex.spin_once(timeout_sec=min(wait, LONG_WAIT))
            return
        if wait > 0:
            self._sleep(wait)
            self.sleeps += 1
        self.iterations += 1
        self.due_sample = min(parts, key=lambda pd: pd[1])[0].next_sample()
        ex.take_remote()
        for fn in self.per_sample:
            fn()
        wall = self._now()
        for part, d in parts:           # a deadline holds until its part samples
            if d <= wall:
                part.sample(wall)
        for fn in self.after_sample:
            fn()
        ex.run_local()
        if self._now() >= ex.next_cold:
            ex.spin_once(timeout_sec=0.0)


def sample_loop_of(node) -> Optional[SampleLoop]:
    """The SampleLoop of the executor ``node`` spins on when a node of the process runs on
    its deadlines (a plant: it has ``next_deadline``), else None (another executor, or no
    plant in this process): the node then keeps its own timers."""
    executor = node.executor
    loop = getattr(executor, "sample_loop", None)
    if loop is None or not any(hasattr(n, "next_deadline") for n in executor.get_nodes()):
        return None
    return loop
