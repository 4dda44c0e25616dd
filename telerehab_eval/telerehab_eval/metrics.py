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

from telerehab_common import compiled
from telerehab_common.compiled import kernel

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


@kernel
def impedance_error(q, q_imp, xi) -> None:
    """xi~ = q - q_d,imp, eq. (5.13), per joint, into xi."""
    for i in range(len(xi)):
        xi[i] = q[i] - q_imp[i]


@kernel
def tracking_add(q, q_imp, s, xi) -> None:
    """One sample of (4.23)-(4.24): its xi~ (5.13) into xi, and per joint the sum of xi~^2
    (row 0 of ``s``), max |xi~| (row 1) and the range of q_d,imp (rows 2, 3); NaN wins, as
    with np.maximum / np.minimum."""
    impedance_error(q, q_imp, xi)
    for i in range(len(xi)):
        x, y = xi[i], q_imp[i]
        s[0][i] += x * x
        a = abs(x)
        if a > s[1][i] or a != a:
            s[1][i] = a
        if y > s[2][i] or y != y:
            s[2][i] = y
        if y < s[3][i] or y != y:
            s[3][i] = y


@kernel
def telepresence_add(t: float, q_imp, tau_p, tau_refl, c, s) -> None:
    """One sample of (4.25)-(4.26) at time t. ``c``: each joint's start of region E, then
    the F threshold; ``s`` rows: q_d,imp at the start of E, the start of F (NaN before),
    the count, the sum of (tau_p + tau_refl)^2 and its max |.|, from F on. F starts at the
    first sample of E where q_d,imp has moved more than the threshold from its E value."""
    n = len(q_imp)
    for i in range(n):
        if t < c[i]:
            continue
        if math.isnan(s[0][i]):
            s[0][i] = q_imp[i]
        if math.isnan(s[1][i]) and abs(q_imp[i] - s[0][i]) > c[n]:
            s[1][i] = t
        if not math.isnan(s[1][i]):
            tp = tau_p[i] + tau_refl[i]
            s[2][i] += 1.0
            s[3][i] += tp * tp
            a = abs(tp)
            if a > s[4][i]:
                s[4][i] = a


@kernel
def region_sample(s, n: int, i: int, r: int, x: float) -> None:
    """xi~ ``x`` of joint i counted in region r: rows i (count), n + i (sum of xi~^2) and
    2n + i (max |xi~|) of ``s``, column r."""
    s[i][r] += 1.0
    s[n + i][r] += x * x
    a = abs(x)
    if a > s[2 * n + i][r]:
        s[2 * n + i][r] = a


@kernel
def region_add(t: float, xi, c, s, telepresence: bool, tc, ts) -> None:
    """One sample's xi~ at time t in its region of A-D (``c``: each joint's starts of B, C,
    D) and, with ``telepresence`` (its constants and state, after their update of t), in
    E from its start and in F once it started."""
    n = len(xi)
    for i in range(n):
        x = xi[i]
        r = 0
        for j in range(3):
            if t >= c[i][j]:
                r += 1
        region_sample(s, n, i, r, x)
        if telepresence:
            if t >= tc[i]:
                region_sample(s, n, i, 4, x)
            if not math.isnan(ts[1][i]):
                region_sample(s, n, i, 5, x)


@kernel
def score_sample(t: float, q, q_imp, tau_p, tau_refl, track, xi, telepresence: bool, tc, ts,
                 regions: bool, rc, rs) -> None:
    """One complete sample of a run in one call: :func:`tracking_add`, then with
    ``telepresence`` :func:`telepresence_add`, then with ``regions`` :func:`region_add`
    (after it: F may start at this sample)."""
    tracking_add(q, q_imp, track, xi)
    if telepresence:
        telepresence_add(t, q_imp, tau_p, tau_refl, tc, ts)
    if regions:
        region_add(t, xi, rc, rs, telepresence, tc, ts)


def _no_telepresence(names: list[str]) -> "TelepresenceScore":
    """A telepresence score whose region E never starts: the kernels' argument where a run
    scores no telepresence (its E and F stay empty)."""
    return TelepresenceScore(names, [math.inf] * len(names))


def _checked(x, n: int, what: str):
    """A sample's per-joint vector as a kernel argument, refused when its length is not n."""
    v = compiled.arg(x)
    if len(v) != n:
        raise ValueError(f"{what}: {len(v)} values for {n} joints")
    return v


class TrackingScore:
    """xi~_max = max |xi~| (4.24) and xi~_RMSE = sqrt(mean xi~^2) (4.23) per joint.

    Fed one sample at a time with the measured position q and the controller's q_d,imp of
    the same stamp; also tracks the range of q_d,imp. O(1) per sample (:func:`tracking_add`).
    """

    def __init__(self, names: list[str]):
        self.names = list(names)
        self.n = n = len(self.names)
        self.count = 0
        self.state = compiled.matrix(4, n)
        for i in range(n):
            self.state[2][i], self.state[3][i] = -math.inf, math.inf
        self.xi = compiled.vector(n)

    def update(self, q, q_imp) -> list[float]:
        """Add one sample; returns its xi~ (5.13)."""
        self.count += 1
        tracking_add(_checked(q, self.n, "q"), _checked(q_imp, self.n, "q_imp"), self.state,
                     self.xi)
        return [float(x) for x in self.xi]

    def result(self) -> list[JointMetrics]:
        out = []
        sum_sq, abs_max, imp_max, imp_min = ([float(x) for x in row] for row in self.state)
        for i, name in enumerate(self.names):
            if self.count:
                rmse = math.sqrt(sum_sq[i] / self.count)
                out.append(JointMetrics(name, math.degrees(abs_max[i]), math.degrees(rmse),
                                        math.degrees(imp_max[i]), math.degrees(imp_min[i]),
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
    therapist (Table 5.9). The metrics cover F to the end of the run
    (:func:`telepresence_add`).
    """

    def __init__(self, names: list[str], region_e_start, threshold_rad: float = math.radians(0.5)):
        self.names = list(names)
        self.n = n = len(self.names)
        self.e_start = np.asarray(region_e_start, dtype=float)
        if self.e_start.shape != (n,):
            raise ValueError(f"region_e_start: expected {n} values")
        self.threshold = threshold_rad
        self.const = compiled.vector([*self.e_start.tolist(), float(threshold_rad)])
        self.state = compiled.matrix(5, n)
        for i in range(n):
            self.state[0][i] = self.state[1][i] = math.nan

    @property
    def f_start(self) -> list[float]:
        """Each joint's start of region F [s] (NaN before it)."""
        return [float(x) for x in self.state[1]]

    def update(self, t: float, q_imp, tau_p, tau_refl) -> None:
        n = self.n
        telepresence_add(float(t), _checked(q_imp, n, "q_imp"), _checked(tau_p, n, "tau_p"),
                         _checked(tau_refl, n, "tau_refl"), self.const, self.state)

    def result(self) -> list[dict]:
        out = []
        at_e, f_start, count, sum_sq, abs_max = ([float(x) for x in row] for row in self.state)
        for i, name in enumerate(self.names):
            c = int(count[i])
            out.append({"name": name,
                        "tp_max_nm": abs_max[i] if c else None,
                        "tp_rmse_nm": math.sqrt(sum_sq[i] / c) if c else None,
                        # NaN (None) until the run has reached region E
                        "region_e_start_s": (None if math.isnan(at_e[i])
                                             else float(self.e_start[i])),
                        "region_f_start_s": None if math.isnan(f_start[i]) else f_start[i],
                        "tp_samples": c})
        return out


class RegionScore:
    """xi~_max (4.24) and xi~_RMSE (4.23) per joint and region of Tables 5.1/5.6/5.11.

    ``starts``: per joint the starts of B, C and D [s] (regions.region_starts); A-D split
    the run by time. With a TelepresenceScore, E (from its region E start) and F (from
    its detected start) are scored too, to the end of the run. O(1) per sample and joint
    (:func:`region_add`).
    """

    def __init__(self, names: list[str], starts, telepresence: "TelepresenceScore | None" = None):
        self.names = list(names)
        self.n = n = len(self.names)
        self.starts = [tuple(float(x) for x in s) for s in starts]
        if len(self.starts) != n or any(len(s) != 3 for s in self.starts):
            raise ValueError(f"region starts: expected {n} joints x (B, C, D)")
        self.telepresence = telepresence
        self.regions = TIMED_REGIONS + (("E", "F") if telepresence is not None else ())
        self.const = compiled.matrix(n, 3)
        for i, row in enumerate(self.starts):
            for j, x in enumerate(row):
                self.const[i][j] = x
        self.state = compiled.matrix(3 * n, 6)       # count, sum of xi~^2, max |xi~| by joint
        self._tp = telepresence if telepresence is not None else _no_telepresence(self.names)

    def update(self, t: float, xi) -> None:
        """One sample's xi~ at time t (after the TelepresenceScore's update of t)."""
        region_add(float(t), _checked(xi, self.n, "xi"), self.const, self.state,
                   self.telepresence is not None, self._tp.const, self._tp.state)

    def result(self) -> list[dict]:
        """Per joint {region: {start_s, end_s, xi_max_deg, xi_rmse_deg, samples}} (None
        where a region has no samples; end_s None: the end of the run); F also carries
        TP_max/TP_RMSE (4.25-4.26), which are scored from F."""
        tp = self.telepresence.result() if self.telepresence is not None else None
        n = self.n
        rows = [[float(x) for x in row] for row in self.state]
        out = []
        for i in range(n):
            b, c, d = self.starts[i]
            bounds = [(0.0, b), (b, c), (c, d), (d, None)]
            if tp is not None:
                bounds += [(float(self.telepresence.e_start[i]), None),
                           (tp[i]["region_f_start_s"], None)]
            joint = {}
            for r, name in enumerate(self.regions):
                cnt = int(rows[i][r])
                sum_sq, abs_max = rows[n + i][r], rows[2 * n + i][r]
                joint[name] = {"start_s": bounds[r][0], "end_s": bounds[r][1],
                               "xi_max_deg": math.degrees(abs_max) if cnt else None,
                               "xi_rmse_deg": (math.degrees(math.sqrt(sum_sq / cnt))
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
        # the kernel's arguments for what this run does not score, and its scratch copies
        no_regions = [(math.inf,) * 3] * len(names)
        self._tp = telepresence or _no_telepresence(names)
        self._regions = self.regions or RegionScore(names, no_regions)
        z = compiled.vector(len(names))
        scratch_tp, scratch_regions = _no_telepresence(names), RegionScore(names, no_regions)
        compiled.prepare("the run's scores", [(score_sample, (
            0.0, z, z, z, z, TrackingScore(names).state, z.copy(), True, scratch_tp.const,
            scratch_tp.state, True, scratch_regions.const, scratch_regions.state))])
        self.rejected = 0
        self.unscored = 0

    @property
    def count(self) -> int:
        return self.tracking.count + self.unscored

    def update(self, t: float, got: dict) -> None:
        for v in got.values():
            if v is BAD:
                self.unscored += 1
                return
        if got["q_imp"][0] is BAD:
            self.unscored += 1
            return
        q_imp, rejected = got["q_imp"]
        self.rejected += int(bool(rejected))
        track, tp, regions, n = self.tracking, self.telepresence, self.regions, self.tracking.n
        q_imp = _checked(q_imp, n, "q_imp")
        tau_p, tau_refl = ((_checked(got["tau_p"], n, "tau_p"),
                            _checked(got["tau_refl"], n, "tau_refl")) if tp is not None
                           else (q_imp, q_imp))
        track.count += 1
        score_sample(float(t), _checked(got["q"], n, "q"), q_imp, tau_p, tau_refl, track.state,
                     track.xi, tp is not None, self._tp.const, self._tp.state,
                     regions is not None, self._regions.const, self._regions.state)
