"""Delay laws T(t) of one channel direction: constant, uniform, normal, a measured trace,
and the bound that clips them (BoundedDelay); ``make_delay_law`` picks one by name.

Delays are seconds (float) when drawn from a law and integer nanoseconds once applied to
a stamp (``seconds_to_ns``); a random law owns the ``numpy.random.Generator`` it is given.
"""
from __future__ import annotations

import bisect
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Protocol

import numpy as np

from .errors import ChannelConfigError, check

__all__ = ["DelayLaw", "ConstantDelay", "UniformDelay", "NormalDelay", "TraceDelay",
           "BoundedDelay", "make_delay_law", "DELAY_KINDS", "seconds_to_ns"]

DELAY_KINDS = ("constant", "uniform", "normal", "trace")


def seconds_to_ns(delay_s: float) -> int:
    """Delay in seconds -> integer nanoseconds (rounded to the nearest ns)."""
    return int(round(delay_s * 1e9))


def _finite_nonneg(name: str, value: float) -> float:
    value = float(value)
    check(math.isfinite(value) and value >= 0.0, f"{name} must be finite and >= 0, got {value!r}")
    return value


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
        check(self.half_width <= self.mean,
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
        check(len(times) == len(delays), f"{source}: {len(times)} times but {len(delays)} delays")
        check(len(times) >= 1, f"trace {source}: no data rows")
        self.times = [float(t) for t in times]
        self.delays = [float(d) for d in delays]
        for i in range(len(self.times)):
            check(math.isfinite(self.times[i]) and math.isfinite(self.delays[i]),
                   f"trace {source}: row {i + 1}: non-finite value")
            check(self.delays[i] >= 0.0, f"trace {source}: row {i + 1}: negative delay {self.delays[i]}")
            check(i == 0 or self.times[i] > self.times[i - 1],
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
            check(len(cols) == 2, f"{where}: expected 2 columns (time_s, delay_s), got {len(cols)}: {line!r}")
            try:
                t, d = float(cols[0]), float(cols[1])
            except ValueError:
                raise ChannelConfigError(f"{where}: not a number: {line!r}") from None
            check(math.isfinite(t) and math.isfinite(d), f"{where}: non-finite value: {line!r}")
            check(d >= 0.0, f"{where}: negative delay {d}")
            if times and t <= times[-1]:
                raise ChannelConfigError(f"{where}: time {t} not > previous time {times[-1]}")
            times.append(t)
            delays.append(d)
        check(bool(times), f"trace file {str(path)!r}: no data rows")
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
        check(minimum >= 0.0 and not math.isnan(maximum) and maximum >= minimum,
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
        check(rng is not None, f"delay law {kind!r} needs an rng")
        law = UniformDelay(mean, jitter, rng) if kind == "uniform" else NormalDelay(mean, jitter, rng)
    elif kind == "trace":
        check(bool(trace_file), "delay law 'trace' needs trace_file")
        law = TraceDelay.from_file(trace_file)
    else:
        raise ChannelConfigError(f"unknown delay law {kind!r}, expected one of {DELAY_KINDS}")
    return BoundedDelay(law, minimum=0.0, maximum=maximum)
