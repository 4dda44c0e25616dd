"""A plant's sample sequencing, without ROS: which command and therapist torque drive which
integration step. Used by the plant node (master and slave) and by the in-process engine.

lockstep: the plant owns time. Sample k is published, the command (and on the slave the
therapist torque) stamped with sample k is awaited, the plant integrates one period and
sample k+1 is published; /clock every ``clock_period``. realtime: :meth:`PlantCore.realtime_sample`
(called on the wall-clock deadlines by the node) integrates with the latest command
(zero-order hold); a command missing for ``command_timeout`` gives zero torque (the
watchdog), a therapist torque older than ``command_timeout`` is zero. In both modes a
command stamped past the newest published sample is refused (never held), a refused
command is zero torque, a therapist torque beyond the plant's limit is clipped, and a joint
past its hard stops ends the run (:class:`PlantFault`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from telerehab_common.checks import InputError
from telerehab_common.core import Host
from telerehab_common.timing import SampleGrid

__all__ = ["PlantCore", "PlantEmit", "PlantFault"]


class PlantFault(RuntimeError):
    """The run must end now with zero torque (the message is one line)."""


class PlantEmit(NamedTuple):
    """``sample``: publish the measurement of sample k; ``clock``: publish /clock at t_k;
    ``finished``: the run's last sample was integrated."""

    kind: str
    k: int


class PlantCore:
    def __init__(self, values: dict, plant, host: Host, command_topic: str,
                 therapist_topic: str = ""):
        self.p = values
        self.plant = plant
        self.host = host
        self.n = len(values["joint_names"])
        self.lockstep = values["mode"] == "lockstep"
        self.command_topic = command_topic
        self.therapist_topic = therapist_topic
        self.grid: SampleGrid | None = None
        self.k = 0
        self.n_steps = 0
        self.finished = False
        self.clock_every = max(1, int(round(values["clock_period"] / values["period"])))
        self.pending_u: dict[int, np.ndarray] = {}
        self.therapist: dict[int, np.ndarray] = {}
        self.latest_u = np.zeros(self.n)
        self.latest_tt = (np.zeros(self.n), -np.inf)    # realtime: (tau_t, wall time)
        self.answered = -1                     # newest sample a command was received for
        self.command_lag = [0, 0, 0]           # realtime steps by command lag: 0, 1, 2+
        self.publish_wall: dict[int, float] = {}
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.rejected = 0
        self.future_stamps = 0
        self.clipped_inputs = 0

    # -- start ------------------------------------------------------------------------
    def begin(self, epoch_ns: int) -> list[PlantEmit]:
        """The epoch: lockstep publishes /clock and sample 0 at once."""
        self.grid = SampleGrid.of(epoch_ns, self.p["period"])
        self.n_steps = self.grid.steps(self.p["duration"])
        return [PlantEmit("clock", 0), PlantEmit("sample", 0)] if self.lockstep else []

    # -- inputs -----------------------------------------------------------------------
    def _torque(self, value, topic: str) -> np.ndarray:
        if isinstance(value, InputError):
            self.rejected += 1
            self.host.rejected(f"{topic}:{value.kind}", f"{value}; applying zero torque")
            return np.zeros(self.n)
        return value

    def _future(self, k: int, topic: str, newest: int) -> bool:
        """A stamp past the newest sample this plant has published is a fault, never torque
        (it would otherwise count as answered and be held until the run ends)."""
        if k <= newest:
            return False
        self.future_stamps += 1
        self.host.rejected(f"{topic}:future", f"rejected {topic} stamped for sample {k} "
                           f"(t = {self.grid.time(k):.3f} s): the plant is at sample {newest}; "
                           "a stamp from the future (another graph or a stray publisher?)")
        return True

    def _admit(self, ns: int, value, topic: str):
        """(sample index, torque) of an input stamped ``ns``, or None when it has no place:
        before the start, after the end, or from the future. Lockstep awaits only sample
        self.k; in realtime samples up to self.k - 1 are out."""
        if self.grid is None or self.finished:
            return None
        value = self._torque(value, topic)
        k = self.grid.tick(ns)
        if self._future(k, topic, self.k if self.lockstep else self.k - 1):
            return None
        return k, value

    def command(self, ns: int, u: np.ndarray | InputError) -> list[PlantEmit]:
        """The command stamped ``ns`` (or why it was refused: zero torque)."""
        admitted = self._admit(ns, u, self.command_topic)
        if admitted is None:
            return []
        k, u = admitted
        if not self.lockstep:
            if k > self.answered:
                self.answered = k
                self.latest_u = u
            return []
        if k != self.k:
            self.host.rejected(f"{self.command_topic}:order",
                               f"ignoring command for sample {k} (expecting {self.k})")
            return []
        self.pending_u[k] = u
        return self._try_step()

    def therapist_torque(self, ns: int, tau_t: np.ndarray | InputError,
                         wall: float) -> list[PlantEmit]:
        """Slave: the therapist torque stamped ``ns``, received at steady time ``wall``."""
        admitted = self._admit(ns, tau_t, self.therapist_topic)
        if admitted is None:
            return []
        k, tau_t = admitted
        if not self.lockstep:
            self.latest_tt = (tau_t, wall)
            return []
        if k < self.k:
            return []
        self.therapist[k] = tau_t
        return self._try_step()

    def missing(self) -> list[str]:
        """Lockstep: the topics sample k still waits for."""
        return ([self.command_topic] if self.k not in self.pending_u else []) + (
            [self.therapist_topic] if self.therapist_topic and self.k not in self.therapist
            else [])

    def stalled(self, timeout_s: float) -> str:
        """Lockstep: the one line that ends a run whose sample k waited ``timeout_s``."""
        missing = self.missing()
        who = "controller" if self.command_topic in missing else "therapist"
        return (f"no {' and '.join(missing)} for sample {self.k} "
                f"(t = {self.grid.time(self.k):.3f} s) within {timeout_s:g} s; "
                f"is the {who} running?")

    def stats(self, wall_s: float) -> dict:
        """The run so far: samples, simulated and wall time, the refusal counters."""
        sim = self.grid.time(self.k) if self.grid else 0.0
        out = {"samples": self.k, "sim_time_s": sim, "wall_time_s": wall_s,
               "real_time_factor": sim / wall_s if wall_s > 0 else 0.0,
               "steps_per_s": self.k / wall_s if wall_s > 0 else 0.0,
               "rejected_commands": self.rejected, "future_stamps": self.future_stamps,
               "clipped_inputs": self.clipped_inputs, "watchdog_trips": self.watchdog_trips}
        if not self.lockstep:
            # the loop delay the plant saw, in samples beyond lockstep's: the share of steps
            # integrated with the command of the sample just before (lag 0, as lockstep
            # always is), of the one before that (lag 1), or older (lag 2+, or none yet)
            steps = max(1, sum(self.command_lag))
            out.update({f"command_lag_{name}": n / steps for name, n in
                        zip(("0", "1", "2_plus"), self.command_lag)})
        return out

    # -- steps ------------------------------------------------------------------------
    def _set_therapist(self, tau_t: np.ndarray) -> None:
        """The therapist torque of the next step, within limits.human_torque_max."""
        if self.plant.set_therapist_torque(tau_t):
            self.clipped_inputs += 1
            self.host.rejected(f"{self.therapist_topic}:limit",
                               f"{self.therapist_topic} {np.asarray(tau_t).tolist()} N m exceeds "
                               f"the plant's limit +-{self.plant.limits.human_torque_max.tolist()} "
                               "N m: clipped")

    def _step(self, u: np.ndarray) -> None:
        """One period with ``u``; a joint past its hard stops (by limits.position_tolerance)
        ends the run."""
        self.plant.step(u, self.grid.period)
        reason = self.plant.range_fault()
        if reason:
            self.finished = True
            self.plant.applied = np.zeros(self.n)
            raise PlantFault(f"plant fault at t = {self.grid.time(self.k):.3f} s: {reason}; "
                             "stopped with zero torque")

    def _try_step(self) -> list[PlantEmit]:
        """Lockstep: integrate sample k once its command (and therapist torque) are in."""
        k = self.k
        if k not in self.pending_u or (self.therapist_topic and k not in self.therapist):
            return []
        u = self.pending_u.pop(k)
        if self.therapist_topic:
            self._set_therapist(self.therapist.pop(k))
        self._step(u)
        self.k += 1
        out = []
        if self.k % self.clock_every == 0 or self.k >= self.n_steps:
            out.append(PlantEmit("clock", self.k))
        if self.k >= self.n_steps:
            self.finished = True
            return out + [PlantEmit("finished", self.k)]
        return out + [PlantEmit("sample", self.k)]

    def realtime_sample(self, wall: float) -> list[PlantEmit]:
        """Realtime: sample k at steady time ``wall``: one step on the latest command (zero
        while the watchdog holds), then its measurement."""
        # The watchdog measures from the first sample the controller has not answered:
        # a stall of the plant itself is not a missing command.
        unanswered = self.publish_wall.get(self.answered + 1)
        stale = (self.k > 0 and unanswered is not None
                 and wall - unanswered > self.p["command_timeout"])
        if stale and not self.watchdog_tripped:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            self.host.warning(
                f"command watchdog: no {self.command_topic} for "
                f"{self.p['command_timeout'] * 1e3:g} ms, holding zero torque")
        elif not stale and self.watchdog_tripped:
            self.watchdog_tripped = False
            self.host.info("command watchdog: commands are back")
        if self.therapist_topic:
            tau_t, at = self.latest_tt
            fresh = wall - at <= self.p["command_timeout"]
            self._set_therapist(tau_t if fresh else np.zeros(self.n))
        if self.k > 0:
            self.command_lag[min(2, max(0, self.k - 1 - self.answered))] += 1
            self._step(np.zeros(self.n) if stale else self.latest_u)
        out = [PlantEmit("sample", self.k)]
        self.publish_wall[self.k] = wall
        self.publish_wall.pop(self.k - 10_000, None)
        self.k += 1
        if self.k >= self.n_steps:
            self.finished = True
            out.append(PlantEmit("finished", self.k))
        return out
