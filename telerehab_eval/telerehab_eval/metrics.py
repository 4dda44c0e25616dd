"""Thesis performance metrics (eq. 4.23-4.26), computed incrementally. No ROS.

The same accumulator scores a run live (evaluator node), offline from a bag and in
in-process runs, so the numbers agree to the last bit when fed the same samples in the
same order.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["JointMetrics", "TrackingScore", "TelepresenceScore", "RegionScore", "SampleJoin",
           "RunScore", "BAD", "longest_run_s"]


@dataclass
class JointMetrics:
    """Per-joint results in report units (degrees, N m)."""

    name: str
    xi_max_deg: float
    xi_rmse_deg: float
    q_imp_max_deg: float
    q_imp_min_deg: float
    samples: int
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {"name": self.name, "xi_max_deg": self.xi_max_deg, "xi_rmse_deg": self.xi_rmse_deg,
             "q_imp_max_deg": self.q_imp_max_deg, "q_imp_min_deg": self.q_imp_min_deg,
             "samples": self.samples}
        d.update(self.extra)
        return d


def longest_run_s(flags, period: float) -> float:
    """The longest stretch of consecutive true flags in seconds (count x period): how long
    a command stayed saturated, the sweep's lock-up criterion (docs/design.md)."""
    longest = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    return longest * period


def impedance_error(q, q_imp) -> list[float]:
    """xi~ = q - q_d,imp, eq. (5.13), per joint (plain floats: it runs every sample)."""
    return [a - b for a, b in zip(_floats(q), _floats(q_imp))]


def _floats(x) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


def _max(m: float, x: float) -> float:
    """np.maximum of two floats (NaN wins), without a numpy call."""
    return x if (x > m or x != x) else m


def _min(m: float, x: float) -> float:
    """np.minimum of two floats (NaN wins)."""
    return x if (x < m or x != x) else m


class TrackingScore:
    """xi~_max = max |xi~| (4.24) and xi~_RMSE = sqrt(mean xi~^2) (4.23) per joint.

    Fed one sample at a time with the measured position q and the controller's q_d,imp of
    the same stamp; also tracks the range of q_d,imp. O(1) per sample, plain floats.
    """

    def __init__(self, names: list[str]):
        self.names = list(names)
        n = len(self.names)
        self.count = 0
        self.sum_sq = [0.0] * n
        self.abs_max = [0.0] * n
        self.imp_max = [-math.inf] * n
        self.imp_min = [math.inf] * n

    def update(self, q, q_imp) -> list[float]:
        """Add one sample; returns its xi~ (5.13)."""
        imp = _floats(q_imp)
        xi = impedance_error(q, imp)
        self.count += 1
        sum_sq, abs_max, imp_max, imp_min = self.sum_sq, self.abs_max, self.imp_max, self.imp_min
        for i, x in enumerate(xi):
            sum_sq[i] += x * x
            abs_max[i] = _max(abs_max[i], abs(x))
            imp_max[i] = _max(imp_max[i], imp[i])
            imp_min[i] = _min(imp_min[i], imp[i])
        return xi

    def result(self) -> list[JointMetrics]:
        out = []
        for i, name in enumerate(self.names):
            if self.count:
                rmse = math.sqrt(self.sum_sq[i] / self.count)
                out.append(JointMetrics(name, math.degrees(self.abs_max[i]), math.degrees(rmse),
                                        math.degrees(self.imp_max[i]), math.degrees(self.imp_min[i]),
                                        self.count))
            else:
                nan = float("nan")
                out.append(JointMetrics(name, nan, nan, nan, nan, 0))
        return out


class TelepresenceScore:
    """TP_max (4.26) and TP_RMSE (4.25) of tau_p + tau_refl per joint, from region F.

    Region E (bilateral operation possible) starts at a given time per joint; region F
    starts at the first sample of E where q_d,imp has moved more than ``threshold`` from
    its value at the start of E, i.e. when the master begins to move in response to the
    therapist (Table 5.9). The metrics cover F to the end of the run.
    """

    def __init__(self, names: list[str], region_e_start, threshold_rad: float = math.radians(0.5)):
        self.names = list(names)
        n = len(self.names)
        self.e_start = np.asarray(region_e_start, dtype=float)
        if self.e_start.shape != (n,):
            raise ValueError(f"region_e_start: expected {n} values")
        self.threshold = threshold_rad
        self.q_imp_at_e = [math.nan] * n
        self.f_start = [math.nan] * n
        self.count = [0] * n
        self.sum_sq = [0.0] * n
        self.abs_max = [0.0] * n
        self._e_start = self.e_start.tolist()

    def update(self, t: float, q_imp, tau_p, tau_refl) -> None:
        q_imp, tau_p, tau_refl = _floats(q_imp), _floats(tau_p), _floats(tau_refl)
        for i in range(len(self.names)):
            if t < self._e_start[i]:
                continue
            if math.isnan(self.q_imp_at_e[i]):
                self.q_imp_at_e[i] = q_imp[i]
            if math.isnan(self.f_start[i]) and abs(q_imp[i] - self.q_imp_at_e[i]) > self.threshold:
                self.f_start[i] = t
            if not math.isnan(self.f_start[i]):
                tp = tau_p[i] + tau_refl[i]
                self.count[i] += 1
                self.sum_sq[i] += tp * tp
                self.abs_max[i] = max(self.abs_max[i], abs(tp))

    def result(self) -> list[dict]:
        out = []
        for i, name in enumerate(self.names):
            c = int(self.count[i])
            out.append({"name": name,
                        "tp_max_nm": float(self.abs_max[i]) if c else None,
                        "tp_rmse_nm": math.sqrt(self.sum_sq[i] / c) if c else None,
                        # NaN (None) until the run has reached region E
                        "region_e_start_s": (None if math.isnan(self.q_imp_at_e[i])
                                             else float(self.e_start[i])),
                        "region_f_start_s": None if math.isnan(self.f_start[i]) else float(self.f_start[i]),
                        "tp_samples": c})
        return out


class RegionScore:
    """xi~_max (4.24) and xi~_RMSE (4.23) per joint and region of Tables 5.1/5.6/5.11.

    ``starts``: per joint the starts of B, C and D [s] (regions.region_starts); A-D split
    the run by time. With a TelepresenceScore, E (from its region E start) and F (from
    its detected start) are scored too, to the end of the run. O(1) per sample and joint,
    plain floats (no allocation per sample).
    """

    def __init__(self, names: list[str], starts, telepresence: "TelepresenceScore | None" = None):
        self.names = list(names)
        n = len(self.names)
        self.starts = [tuple(float(x) for x in s) for s in starts]
        if len(self.starts) != n or any(len(s) != 3 for s in self.starts):
            raise ValueError(f"region starts: expected {n} joints x (B, C, D)")
        self.telepresence = telepresence
        self.regions = TIMED_REGIONS + (("E", "F") if telepresence is not None else ())
        k = len(self.regions)
        self.count = [[0] * k for _ in range(n)]
        self.sum_sq = [[0.0] * k for _ in range(n)]
        self.abs_max = [[0.0] * k for _ in range(n)]

    def _add(self, i: int, r: int, x: float) -> None:
        self.count[i][r] += 1
        self.sum_sq[i][r] += x * x
        a = abs(x)
        if a > self.abs_max[i][r]:
            self.abs_max[i][r] = a

    def update(self, t: float, xi) -> None:
        """One sample's xi~ at time t (after the TelepresenceScore's update of t)."""
        tp = self.telepresence
        for i in range(len(self.names)):
            x = float(xi[i])
            b, c, d = self.starts[i]
            self._add(i, (t >= b) + (t >= c) + (t >= d), x)
            if tp is not None:
                if t >= tp._e_start[i]:
                    self._add(i, 4, x)
                if not math.isnan(tp.f_start[i]):
                    self._add(i, 5, x)

    def result(self) -> list[dict]:
        """Per joint {region: {start_s, end_s, xi_max_deg, xi_rmse_deg, samples}} (None
        where a region has no samples; end_s None: the end of the run); F also carries
        TP_max/TP_RMSE (4.25-4.26), which are scored from F."""
        tp = self.telepresence.result() if self.telepresence is not None else None
        out = []
        for i in range(len(self.names)):
            b, c, d = self.starts[i]
            bounds = [(0.0, b), (b, c), (c, d), (d, None)]
            if tp is not None:
                bounds += [(float(self.telepresence.e_start[i]), None),
                           (tp[i]["region_f_start_s"], None)]
            joint = {}
            for r, name in enumerate(self.regions):
                cnt = self.count[i][r]
                joint[name] = {"start_s": bounds[r][0], "end_s": bounds[r][1],
                               "xi_max_deg": math.degrees(self.abs_max[i][r]) if cnt else None,
                               "xi_rmse_deg": (math.degrees(math.sqrt(self.sum_sq[i][r] / cnt))
                                               if cnt else None),
                               "samples": cnt}
            if tp is not None:
                joint["F"]["tp_max_nm"] = tp[i]["tp_max_nm"]
                joint["F"]["tp_rmse_nm"] = tp[i]["tp_rmse_nm"]
            out.append(joint)
        return out


TIMED_REGIONS = ("A", "B", "C", "D")


BAD = None
"""A part of a sample that arrived but was unusable (non-finite, wrong length)."""


class SampleJoin:
    """The parts of each sample (q, q_d,imp, tau_p, tau_refl), joined by stamp.

    :meth:`add` returns the sample's parts once all of them are in. The first value of a
    part wins; a part that arrives again for a stamp already complete is counted in
    ``duplicates`` (two publishers, or two runs merged on one domain) and ignored.

    A consumer that uses samples in stamp order says so with :meth:`forget_upto`: the join
    then holds only the samples still open, whatever the length of the run.
    """

    def __init__(self, parts: tuple[str, ...]):
        self.parts = parts
        self.pending: dict[int, dict] = {}
        self.done: set[int] = set()
        self.duplicates = 0
        self.floor: int | None = None     # forget_upto: nothing at or before it is joined
        self.late = 0                      # parts stamped at or before the floor
        self._open: list[int] = []         # once forgetting: heap of the pending stamps

    def forget_upto(self, ns: int) -> None:
        """Nothing stamped at or before ``ns`` will be used any more: its pending parts
        (in realtime, of samples the controller skipped, which never complete) and its
        completed stamps are dropped, and a part stamped at or before ``ns`` is from now
        on counted in ``late`` instead of joined. O(log n) per dropped sample: pending
        is not in stamp order (a part may open a sample long before the others come)."""
        if self.floor is None:
            self._open = list(self.pending)
            heapq.heapify(self._open)
        self.floor = ns
        while self._open and self._open[0] <= ns:
            self.pending.pop(heapq.heappop(self._open), None)
        if self.done:
            if len(self.done) == 1 and ns in self.done:     # scored in order: the usual case
                self.done.clear()
            else:
                self.done = {s for s in self.done if s > ns}

    def add(self, ns: int, part: str, value) -> dict | None:
        if self.floor is not None and ns <= self.floor:
            self.late += 1
            return None
        if ns in self.done:
            self.duplicates += 1
            return None
        got = self.pending.get(ns)
        if got is None:
            got = self.pending[ns] = {}
            if self.floor is not None:
                heapq.heappush(self._open, ns)
        if part in got:
            self.duplicates += 1
            return None
        got[part] = value
        if len(got) < len(self.parts):
            return None
        self.done.add(ns)
        return self.pending.pop(ns)


class RunScore:
    """Tracking (4.23-4.24) and telepresence (4.25-4.26) scores of one run, fed one
    complete sample at a time, with the samples that could not be taken as they are.

    ``q_imp`` of a sample is (q_d,imp, rejected): a sample the controller rejected (its
    command was zero and q_d,imp held) is scored as what happened and counted in
    ``rejected``; a sample with an unusable part (:data:`BAD`) is counted in ``unscored``.
    Both count towards :attr:`count`, so a run with bad samples still ends.
    """

    def __init__(self, names: list[str], telepresence: TelepresenceScore | None = None,
                 region_starts=None):
        self.tracking = TrackingScore(names)
        self.telepresence = telepresence
        self.regions = (RegionScore(names, region_starts, telepresence)
                        if region_starts is not None else None)
        self.rejected = 0
        self.unscored = 0

    @property
    def count(self) -> int:
        return self.tracking.count + self.unscored

    def update(self, t: float, got: dict) -> None:
        if any(v is BAD for v in got.values()) or got["q_imp"][0] is BAD:
            self.unscored += 1
            return
        q_imp, rejected = got["q_imp"]
        self.rejected += int(bool(rejected))
        xi = self.tracking.update(got["q"], q_imp)
        if self.telepresence is not None:
            self.telepresence.update(t, q_imp, got["tau_p"], got["tau_refl"])
        if self.regions is not None:
            self.regions.update(t, xi)
