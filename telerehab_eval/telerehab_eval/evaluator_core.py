"""The evaluator's sample sequencing, without ROS: the parts of each master sample - q,
(q_d,imp, rejected), and in a bilateral run tau_p and tau_refl - joined by stamp
(metrics.SampleJoin) and fed, in stamp order and once the epoch is known, to the metric
accumulators (4.23-4.26, metrics.RunScore). Used by the evaluator node and by the
in-process engine.
"""
from __future__ import annotations

from telerehab_common.checks import InputError
from telerehab_common.core import Host
from telerehab_common.spec import joint_vector
from telerehab_common.timing import SampleGrid

from .metrics import BAD, RunScore, SampleJoin, TelepresenceScore
from .regions import region_starts

__all__ = ["EvaluatorCore"]


class EvaluatorCore:
    def __init__(self, values: dict, host: Host):
        self.p = values
        self.host = host
        self.names = list(values["joint_names"])
        self.n = len(self.names)
        self.bilateral = values["telepresence"]
        self.score = RunScore(self.names, TelepresenceScore(
            self.names, joint_vector(values, "bilateral_start", self.n),
            values["region_f_threshold"]) if self.bilateral else None,
            region_starts(values, self.n))
        self.join = SampleJoin(("q", "q_imp") + (("tau_p", "tau_refl") if self.bilateral else ()))
        self.complete: dict[int, dict] = {}      # joined, waiting for the epoch
        self.grid: SampleGrid | None = None
        self.expected = 0
        self.refused = 0                         # message parts that could not be used
        self.last_ns: int | None = None          # stamp of the newest scored sample

    @property
    def done(self) -> bool:
        """Every sample of the run is accounted for (scored or counted as unusable)."""
        return bool(self.expected) and self.score.count >= self.expected

    def start(self, epoch_ns: int) -> bool:
        """The epoch; returns :attr:`done`."""
        if self.grid is None:
            self.grid = SampleGrid.of(epoch_ns, self.p["period"])
            self.expected = self.grid.steps(self.p["duration"])
            for ns in sorted(self.complete):
                self._score(ns, self.complete.pop(ns))
        return self.done

    def refuse(self, exc: InputError):
        """A part that cannot be used: logged, counted, and scored as BAD."""
        self.refused += 1
        self.host.rejected(exc.kind, f"rejected {exc}")
        return BAD

    def part(self, ns: int, part: str, value) -> bool:
        """One part of sample ``ns`` (an InputError is refused); returns :attr:`done`."""
        self._put(ns, part, value)
        return self.done

    def sample(self, ns: int, parts: dict) -> bool:
        """Parts of sample ``ns`` at once (the in-process engine), {part: value}, each as
        :meth:`part` takes it; returns :attr:`done`."""
        for part, value in parts.items():
            self._put(ns, part, value)
        return self.done

    def _put(self, ns: int, part: str, value) -> None:
        if isinstance(value, InputError):
            value = self.refuse(value)
        elif part == "q_imp" and isinstance(value[0], InputError):
            value = (self.refuse(value[0]), value[1])
        got = self.join.add(ns, part, value)
        if got is not None:
            if self.grid is None:
                self.complete[ns] = got
            else:
                self._score(ns, got)

    def is_last_sample(self, ns: int) -> bool:
        """The plant's last sample of the run (realtime: the controller may skip late
        samples, so the run may end with it instead of with the count)."""
        return self.grid is not None and self.grid.tick(ns) >= self.expected - 1

    def _score(self, ns: int, got: dict) -> None:
        if self.last_ns is not None and ns <= self.last_ns:
            self.host.rejected("order", f"sample at {ns} ns completed after {self.last_ns} ns: "
                                        "not scored")
            return
        self.last_ns = ns
        self.score.update(self.grid.time(self.grid.tick(ns)), got)
        # scored in stamp order: a sample at or before this one is never scored, so the
        # join forgets it (memory flat over a run of any length, issue #34)
        self.join.forget_upto(ns)

    @property
    def duration_s(self) -> float:
        """Simulated time covered: up to the end of the newest scored sample (in realtime
        the controller may skip samples, so this is not count * period)."""
        return self.grid.time(self.grid.tick(self.last_ns) + 1) if self.last_ns is not None else 0.0

    def joints(self) -> list[dict]:
        """Per joint: tracking (4.23-4.24) and, bilateral, telepresence (4.25-4.26)."""
        tp = (self.score.telepresence.result() if self.score.telepresence is not None
              else [{}] * self.n)
        return [{**m.as_dict(), **{k: v for k, v in t.items() if k != "name"}}
                for m, t in zip(self.score.tracking.result(), tp)]

    def regions(self) -> dict[str, dict]:
        """Per joint name, tracking (and in F telepresence) per region (RegionScore)."""
        return dict(zip(self.names, self.score.regions.result()))
