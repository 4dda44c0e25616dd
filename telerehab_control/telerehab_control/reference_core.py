"""The reference's chunking, without ROS: q_d, q_d', q_d'' (5.49-5.51) sent ahead of time.

The reference is open loop, so it goes out in chunks of ``chunk_length`` (one sample per
period, stamped on the run's sample grid) up to ``horizon`` seconds ahead of the clock;
it is never a sequential hop of the control loop. Used by the reference node (one
trajectory_msgs/JointTrajectory per chunk) and by the in-process engine (the same chunks,
handed to the controller core).
"""
from __future__ import annotations

from telerehab_common.spec import ParamError
from telerehab_common.timing import SampleGrid

from .reference import Sample

__all__ = ["ReferenceCore"]


class ReferenceCore:
    def __init__(self, values: dict, trajectory, name: str = "reference"):
        if values["horizon"] < 2.0 * values["chunk_length"]:
            raise ParamError(f"{name}.horizon must be at least twice chunk_length")
        self.p = values
        self.trajectory = trajectory
        self.chunk = max(1, int(round(values["chunk_length"] / values["period"])))
        self.ahead_k = int(round(values["horizon"] / values["period"]))
        self.grid: SampleGrid | None = None
        self.next_k = 0
        self.n_steps = 0

    def start(self, epoch_ns: int) -> bool:
        """The epoch (the first one counts); False when already started."""
        if self.grid is not None:
            return False
        self.grid = SampleGrid.of(epoch_ns, self.p["period"])
        self.n_steps = self.grid.steps(self.p["duration"]) + 1
        return True

    @property
    def done(self) -> bool:
        return self.grid is not None and self.next_k >= self.n_steps

    def ahead(self, now_ns: int) -> list[list[tuple[int, Sample]]]:
        """The chunks that cover the horizon ahead of ``now_ns``, each [(stamp, Sample)]."""
        if self.grid is None:
            return []
        limit = self.grid.tick(now_ns) + self.ahead_k
        chunks = []
        while self.next_k < self.n_steps and self.next_k <= limit:
            ks = range(self.next_k, min(self.next_k + self.chunk, self.n_steps))
            chunks.append(list(zip(map(self.grid.stamp, ks),
                                   self.trajectory.samples(map(self.grid.time, ks)))))
            self.next_k += self.chunk
        return chunks
