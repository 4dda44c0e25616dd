"""A controller's sample sequencing, without ROS: when one sample is complete it calls the
control law (ARII or RBFNN-I, chapters 5-6) once. Used by the controller node and by the
in-process engine alike.

Inputs, each for one sample stamp: the joint state (q, q'), the measured human torque,
tau_net when it comes from a topic, and the reference: the master's trajectory samples
(chunks of /master/reference), the slave's master motion that came over the channel
(/slave/reference; one per sample in lockstep, the newest in realtime). The core steps a
sample when all of them are in, in stamp order (lockstep), or only the newest complete
sample (realtime: older ones are stale). Until the first master motion arrived the slave
holds its first measured position; in realtime a master motion older than
``reference_timeout`` makes the slave hold the last master position with zero velocity
("peer lost", and "peer back" when it returns). A sample whose input was refused is answered
with a zero command (:class:`ControlOutput` with ``rejected``), never with torque.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from telerehab_common.checks import FUTURE_HORIZON_NS, InputError, PeerWatch, future_stamp
from telerehab_common.core import Host
from telerehab_common.timing import SampleGrid

from .controller import AdaptiveImpedanceController, ControlStep, tau_net_of
from .reference import Sample

__all__ = ["ControlOutput", "ControllerCore", "complete_sample"]

_MAX_PENDING = 5000
_REALTIME_KEEP = 8          # realtime: samples of parts kept behind the newest state
_NOT_GIVEN = object()       # ControllerCore.sample: a part the sample does not have


class ControlOutput(NamedTuple):
    """What to publish for one sample: the law's step (command, ControllerState), or, when
    ``rejected`` says why, a zero command."""

    stamp_ns: int
    step: Optional[ControlStep]
    reference: Optional[Sample]
    tau_net: Optional[np.ndarray]
    rejected: Optional[str] = None


def complete_sample(outputs: list[ControlOutput]) -> ControlOutput:
    """The output of a sample fed whole, in one go (the in-process engine): exactly one,
    never a refusal."""
    if len(outputs) != 1 or outputs[0].rejected is not None:
        raise RuntimeError(f"a whole sample gave {outputs} (expected one step)")
    return outputs[0]


class ControllerCore:
    def __init__(self, values: dict, law: AdaptiveImpedanceController, host: Host):
        self.p = values
        self.law = law
        self.host = host
        self.n = len(values["joint_names"])
        self.lockstep = values["mode"] == "lockstep"
        self.source = values["tau_net_source"]
        self.slave = values["site"] == "slave"
        # what a sample waits for, fixed by the mode and the source
        self._waits_tau_net = self.source == "topic" and self.lockstep
        self._any_ref = self.slave and not self.lockstep     # the newest motion serves
        self.grid: SampleGrid | None = None
        self.states: dict[int, tuple] = {}
        self.torques: dict[int, np.ndarray | None] = {}
        self.refs: dict[int, Sample | None] = {}     # None: nothing has come over the channel
        self.tau_nets: dict[int, np.ndarray | None] = {}
        self.latest_ref: Sample | None = None        # slave, realtime
        self.ref_watch = PeerWatch(values["reference_timeout"])   # slave, realtime
        self.latest_tau_net = np.zeros(self.n)       # realtime
        self.hold: np.ndarray | None = None          # slave: first measured position
        self.zero = np.zeros(self.n)
        self.last_k = -1
        self.fault_logged = False

    # -- inputs -----------------------------------------------------------------
    def _bad(self, what: str, exc: Exception) -> str:
        self.host.rejected(f"{what}:{getattr(exc, 'kind', '')}", f"rejected {what}: {exc}")
        return f"{what}: {exc}"

    def start(self, epoch_ns: int) -> list[ControlOutput]:
        if self.grid is not None:
            return []
        self.grid = SampleGrid.of(epoch_ns, self.p["period"])
        return self.try_step()

    def reference(self, samples: list[tuple[int, Sample]] | InputError) -> list[ControlOutput]:
        """Master: the trajectory samples of one chunk [(stamp, Sample)], or why it was refused."""
        if isinstance(samples, InputError):
            self._bad("/master/reference chunk", samples)
            return []
        if self.last_k >= 0:       # drop reference samples already passed
            cut, refs = self.grid.stamp(self.last_k), self.refs
            while refs:            # chunks come in stamp order: the oldest are first
                ns = next(iter(refs))
                if ns > cut:
                    break
                del refs[ns]
        for ns, s in samples:
            self.refs[ns] = s
        return self.try_step()

    def state(self, ns: int, q: np.ndarray | InputError, qd: np.ndarray | None = None
              ) -> list[ControlOutput]:
        """The joint state of sample ``ns`` (q, q'), or why it was refused."""
        return self._put_state(ns, q, qd) or self.try_step()

    def human_torque(self, ns: int, tau: np.ndarray | InputError) -> list[ControlOutput]:
        self._put_torque(ns, tau)
        return self.try_step()

    def site_motion(self, ns: int, ref: Sample | InputError | None) -> list[ControlOutput]:
        """Slave: the master motion of sample ``ns`` (None: nothing arrived yet; an
        InputError holds the last good one)."""
        self._put_motion(ns, ref)
        return self.try_step()

    def tau_net(self, ns: int, tau: np.ndarray | InputError) -> list[ControlOutput]:
        self._put_tau_net(ns, tau)
        return self.try_step()

    def sample(self, ns: int, q, qd, tau, motion=_NOT_GIVEN, tau_net=_NOT_GIVEN
               ) -> list[ControlOutput]:
        """The parts of sample ``ns`` at once (the in-process engine): what :meth:`state`,
        :meth:`human_torque` and, when given, :meth:`site_motion` and :meth:`tau_net` take,
        checked as they check them, with one step attempt after the last."""
        refused = self._put_state(ns, q, qd)
        self._put_torque(ns, tau)
        if motion is not _NOT_GIVEN:
            self._put_motion(ns, motion)
        if tau_net is not _NOT_GIVEN:
            self._put_tau_net(ns, tau_net)
        return refused + self.try_step()

    def _put_state(self, ns: int, q, qd) -> list[ControlOutput]:
        """Keep the joint state of sample ``ns``; a refused one is answered at once."""
        if isinstance(q, InputError):
            return [ControlOutput(ns, None, None, None, self._bad("joint state", q))]
        self.states[ns] = (q, qd)
        if not self.lockstep:
            self._prune_realtime(ns)
        return []

    def _put_torque(self, ns: int, tau) -> None:
        if isinstance(tau, InputError):
            self._bad("human torque", tau)
            tau = None
        self.torques[ns] = tau
        if not self.lockstep:
            self._prune_realtime(ns)

    def _put_motion(self, ns: int, ref) -> None:
        if isinstance(ref, InputError):
            self._bad("/slave/reference", ref)
            ref = self.latest_ref
        if ref is not None:
            self.latest_ref = ref
            # the peer watch is realtime's (lockstep never checks it, so never loses it)
            if not self.lockstep and self.ref_watch.heard(self.host.wall()) == "back":
                self.host.info("peer back: /slave/reference is back")
        if self.lockstep:
            self.refs[ns] = ref

    def _put_tau_net(self, ns: int, tau) -> None:
        if isinstance(tau, InputError):
            self._bad("tau_net", tau)
            tau = None
        if self.lockstep:
            self.tau_nets[ns] = tau
        elif tau is not None:
            self.latest_tau_net = tau

    # -- the control step -------------------------------------------------------
    def try_step(self) -> list[ControlOutput]:
        out: list[ControlOutput] = []
        if self.grid is None:
            return out
        if not self.lockstep:
            # realtime: only the newest complete sample matters; older ones are stale
            ready = [ns for ns in self.states if ns in self.torques
                     and (not self._waits_tau_net or ns in self.tau_nets)
                     and (self._any_ref or ns in self.refs)]
            if ready:
                newest = max(ready)
                for ns in [x for x in self.states if x < newest]:
                    self.states.pop(ns)
                    self.torques.pop(ns, None)
        states, grid = self.states, self.grid
        for ns in sorted(states) if len(states) > 1 else list(states):
            k = grid.tick(ns)
            if 0 <= self.last_k and k <= self.last_k:
                self._stale(ns, k)
                continue
            if ns not in self.torques or (self._waits_tau_net and ns not in self.tau_nets):
                break               # its inputs are not all in
            if not (self._any_ref or ns in self.refs):
                if self._ref_passed(ns):
                    why = self._bad("sample", InputError(f"no reference for stamp {ns} ns"))
                    self.states.pop(ns)
                    self.torques.pop(ns, None)
                    self.tau_nets.pop(ns, None)
                    out.append(ControlOutput(ns, None, None, None, why))
                    continue
                break
            step = self._step(ns, k)
            if step is not None:
                out.append(step)
        if len(states) > _MAX_PENDING or (
                self.last_k >= 0 and (len(self.torques) > 2 or len(self.tau_nets) > 2)):
            self._prune()
        return out

    def _ref_passed(self, ns: int) -> bool:
        """The reference of sample ``ns`` will never come: one of a later stamp is in
        (references come in stamp order). Those of samples at or before the last one stepped
        do not count: one left by a sample whose state was refused would otherwise hold a
        sample without a reference forever."""
        cut = self.grid.stamp(self.last_k) if self.last_k >= 0 else -1
        later = [x for x in self.refs if x > cut]
        return bool(later) and min(later) > ns

    def _stale(self, ns: int, k: int) -> None:
        """The state of sample ``ns`` (index ``k``), at or before the last one stepped, is
        refused (logged, no command) as soon as it comes, whether its other parts came or
        not: its torque may have been pruned already (_prune), and in lockstep a stale
        state waiting for it would hold every later sample behind it."""
        self.states.pop(ns)
        for pending in (self.torques, self.tau_nets, self.refs):
            pending.pop(ns, None)
        self._bad("sample", InputError(f"stale or repeated stamp (sample {k} after {self.last_k})"))

    def _prune(self) -> None:
        if len(self.states) > _MAX_PENDING:
            for ns in sorted(self.states)[:-_MAX_PENDING]:
                self.states.pop(ns)
        if self.last_k >= 0 and (len(self.torques) > 2 or len(self.tau_nets) > 2):
            cut = self.grid.stamp(self.last_k)
            for pending in (self.torques, self.tau_nets):
                for ns in [x for x in pending if x <= cut]:
                    pending.pop(ns)

    def _step(self, ns: int, k: int) -> ControlOutput | None:
        q, qd = self.states.pop(ns)
        tau_p = self.torques.pop(ns)
        ref = self.refs.pop(ns) if self.lockstep or not self.slave else self._realtime_ref()
        now = self.host.now_ns()
        if ns > now + FUTURE_HORIZON_NS:
            try:      # a future sample taken as the newest would make every real one stale
                future_stamp(ns, now, FUTURE_HORIZON_NS, "sample")
            except InputError as exc:
                self._bad("sample", exc)
                return None
        topic = None
        if self.source == "topic":
            topic = self.tau_nets.pop(ns, None) if self.lockstep else self.latest_tau_net
        tau_net = None if tau_p is None else tau_net_of(self.source, tau_p, topic)
        if tau_p is None or tau_net is None:
            return ControlOutput(ns, None, None, None,
                                 "human torque" if tau_p is None else "tau_net")
        if self.hold is None:
            self.hold = q.copy()
        if ref is None:                  # slave before the first master motion arrived
            ref = Sample(self.hold, self.zero, self.zero)
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        t = self.grid.time(k)
        step = self.law.update(q, qd, ref, tau_p, tau_net, dt, adapt=t < self.p["adaptation_end"])
        if step.fault and not self.fault_logged:
            self.fault_logged = True
            self.host.error(f"fault latched, command held at zero: {step.fault}")
        return ControlOutput(ns, step, ref, tau_net)

    def _realtime_ref(self) -> Sample | None:
        """Slave, realtime: the newest master motion, or its position held still when it
        is older than reference_timeout."""
        ref = self.latest_ref
        if self.ref_watch.check(self.host.wall()) == "lost":
            self.host.warning(
                f"peer lost: no /slave/reference for {self.p['reference_timeout'] * 1e3:g} ms; "
                "holding the last master position")
        if self.ref_watch.lost:
            return Sample(ref.position, self.zero, self.zero)
        return ref

    def _prune_realtime(self, ns: int) -> None:
        """Realtime: parts older than the newest state by more than a few periods can never
        be used (only the newest complete sample is stepped); dropping them keeps each
        arrival O(1), where a backlog made every message scan thousands (issue #12)."""
        if self.lockstep or self.grid is None:
            return
        cut = ns - _REALTIME_KEEP * self.grid.period_ns
        for pending in (self.states, self.torques):
            if len(pending) > _REALTIME_KEEP:
                for old in [x for x in pending if x < cut]:
                    pending.pop(old)
