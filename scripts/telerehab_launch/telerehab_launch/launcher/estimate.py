"""A run's estimated wall time and bag size, and the refusal of a run that will not fit
(longer than MAX_WALL_S, or a bag larger than the free disk) before anything starts; the
bag told before the start (issue #34): its size with the recorder's chunk compression and
the layout's record relays, the files a split makes of it, and the line the run prints.

The uncompressed size comes from :func:`estimate` (bytes per sample of each
testbed, measured); bytes per sample do not depend on the period or the mode (lockstep and
realtime bags within 3 %: lockstep in one process, realtime in the site layout). zstd chunks shrink a bag by a ratio measured
here per testbed and layout: with the sites in processes of their own (layout ``site``, the
realtime default) the record relays hand the recorder batches whose messages share a log
time, which compress better than one receive time per message (the one-process layout, the
lockstep default, and one process per node). Each further piece of a split bag carries its
own summary and first records of its topics (bag.pieces).
"""
from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

from .errors import RunInputError, say
from .layout import RECORDER

__all__ = ["estimate", "size_refusal", "check_size", "MAX_WALL_S", "ZSTD_RATIO", "PIECE_BYTES",
           "BagEstimate", "estimate_bag"]

# lockstep steps/s of the one-process graph (docs/results.md "Speed", quiet 2-core machine;
# one process per node about 0.4 of it) and recorded bytes per sample (bags of 1-3 s runs)
_STEPS_PER_S = {(False, "qube"): 1907.0, (False, "exo"): 1419.0, (True, "qube"): 591.0,
                (True, "exo"): 446.0}
_BAG_BYTES_PER_SAMPLE = {(False, "qube"): 790, (False, "exo"): 990, (True, "qube"): 1890,
                         (True, "exo"): 2430}
MAX_WALL_S = 24 * 3600.0


def estimate(bilateral: bool, testbed: str, mode: str, layout: str, duration: float,
             period: float, record: bool) -> tuple[float, int]:
    """(wall time [s], bag size [bytes]) of a run, from the rates measured here: realtime
    runs at the wall clock, lockstep at _STEPS_PER_S (0.4 of it one process per node)."""
    key, samples = (bilateral, testbed), duration / period
    rate = _STEPS_PER_S[key] * (0.4 if layout == "none" else 1.0)
    wall_s = samples / rate if mode == "lockstep" else duration
    return wall_s, int(samples * _BAG_BYTES_PER_SAMPLE[key]) if record else 0


def _human(seconds: float) -> str:
    if seconds >= 86400:
        return f"{seconds / 86400:.1f} days"
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"


def size_refusal(wall_s: float, bag_bytes: int, free_bytes: int) -> str | None:
    """Why a run of this estimated wall time and bag size will not fit, or None."""
    parts = []
    if wall_s > MAX_WALL_S:
        parts.append(f"about {_human(wall_s)} of wall time (more than {_human(MAX_WALL_S)})")
    if bag_bytes > free_bytes:
        parts.append(f"a bag of about {bag_bytes / 1e9:.1f} GB with {free_bytes / 1e9:.1f} GB "
                     "free")
    if not parts:
        return None
    return "this run would take " + " and ".join(parts)


def check_size(plan) -> None:
    """Refuse (without --force) a run whose estimated wall time or bag will not fit:
    longer than MAX_WALL_S, or a bag larger than the free disk; sets ``plan.estimate`` (a
    BagEstimate, the line the run prints). ``plan`` (plan.Plan, its output folder not yet
    made): its scenario and values, mode, layout, duration, the nodes it starts and its
    options (--out, --force)."""
    sc, where = plan.sc, Path(plan.opts.out or "runs").absolute()
    while not where.exists():
        where = where.parent
    plant = plan.values["master_plant"]
    wall_s, bag_bytes = estimate("slave_plant" in sc.nodes, plant["testbed"], plan.mode,
                                 plan.layout, plan.duration, plant["period"],
                                 RECORDER in plan.started)
    plan.estimate = e = estimate_bag(
        wall_s, bag_bytes, bilateral="slave_plant" in sc.nodes, testbed=plant["testbed"],
        layout=plan.layout, recorder=plan.values.get(RECORDER) if bag_bytes else None,
        free_bytes=shutil.disk_usage(where).free)
    why = size_refusal(e.wall_s, e.bag_bytes, e.free_bytes)
    if why and not plan.opts.force:
        raise RunInputError(f"{why}; --force to start it anyway")
    if why:
        say(f"warning: {why} (--force)")


# compressed / uncompressed bytes of a bag with zstd chunks, (bilateral, testbed) -> (layout
# site, any other layout); `telerehab run SC --set recorder.compression:=zstd` against
# `:=none`: site realtime 20 s at 2 ms, one process lockstep 6 s at 1 ms (docs/results.md
# "Long sessions", second pass; a 90 s exo-tele site run: 0.247)
ZSTD_RATIO = {(False, "qube"): (0.261, 0.301), (False, "exo"): (0.305, 0.338),
              (True, "qube"): (0.247, 0.280), (True, "exo"): (0.267, 0.297)}
# what each further piece of a split bag adds: its summary and its topics' first records
# (an exo-tele bag of 90 s written again in pieces of 10 s: 37 kB a piece, zstd 28 kB)
PIECE_BYTES = 40_000


@dataclass(frozen=True)
class BagEstimate:
    """A run's estimated wall time [s], bag [bytes], files of the bag, and the free disk
    where the bag goes [bytes]."""

    wall_s: float
    bag_bytes: int
    files: int
    compression: str
    free_bytes: int

    def line(self) -> str:
        """What the run says before it starts."""
        wall = (f"{self.wall_s / 3600:.1f} h" if self.wall_s >= 3600
                else f"{self.wall_s / 60:.0f} min" if self.wall_s >= 60
                else f"{self.wall_s:.0f} s")
        if not self.bag_bytes:
            return f"estimate: about {wall} of wall time, no bag"
        comp = " (zstd chunks)" if self.compression == "zstd" else ""
        files = f" in {self.files} files" if self.files > 1 else ""
        return (f"estimate: about {wall} of wall time, a bag of about "
                f"{_bytes(self.bag_bytes)}{comp}{files}, {_bytes(self.free_bytes)} free")


def _bytes(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB" if n >= 1e6 \
        else f"{n / 1e3:.0f} kB"


def estimate_bag(wall_s: float, raw_bytes: int, *, bilateral: bool, testbed: str,
                 layout: str, recorder: dict | None, free_bytes: int) -> BagEstimate:
    """The bag of a run of ``wall_s`` whose uncompressed bag is ``raw_bytes`` (the
    launcher's estimate), written by a recorder with parameters ``recorder`` (None: no
    recording): zstd chunks by the measured ratio of the testbed and layout; split by
    ``max_bag_duration`` (the recorder's receive times are wall-clock times, also in
    lockstep, and span a little more than the run: the start before its first sample and
    the end after its last, so a run of N whole durations makes N + 1 files) or
    ``max_bag_size``, whichever ends a piece first."""
    if recorder is None or not raw_bytes:
        return BagEstimate(wall_s, 0, 0, "none", free_bytes)
    compression = recorder.get("compression", "none")
    size = float(raw_bytes)
    if compression == "zstd":
        site, other = ZSTD_RATIO[(bilateral, testbed)]
        size *= site if layout == "site" else other
    files = 1
    duration, piece = recorder.get("max_bag_duration", 0.0), recorder.get("max_bag_size", 0)
    if duration:
        files = max(files, math.floor(wall_s / duration) + 1)
    if piece:
        files = max(files, math.ceil(size / piece))
    return BagEstimate(wall_s, int(size + (files - 1) * PIECE_BYTES), files, compression,
                       free_bytes)
