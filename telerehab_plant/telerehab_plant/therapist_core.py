"""The integral therapist's sample sequencing, without ROS: tau_t on the slave site from
q_desL (the master's q_d that came over the channel) and the slave's q_s, (4.19) of
telerehab_plant.humans.GatedIntegralTherapist. Used by the therapist node (source
``integral``) and by the in-process engine.

lockstep: when the joint state and the master motion of one stamp are both in, tau_t of
that sample is answered, in stamp order. realtime: one tau_t per joint state, with the
newest master motion; one older than ``reference_timeout`` (the master site is lost)
integrates nothing, so tau_t is held ("peer lost"/"peer back"). A master motion with an
empty q_desL (nothing arrived yet) means q_desL = q_s. Bad input gives zero torque for that
sample (not integrated); the output is always finite and within torque_max.
"""
from __future__ import annotations

import numpy as np

from telerehab_common.checks import InputError, PeerWatch
from telerehab_common.core import Host
from telerehab_common.timing import SampleGrid

from .humans import GatedIntegralTherapist
from .axes import clip_torque
from .therapist_config import TherapistConfig

__all__ = ["SAME_AS_STATE", "TherapistCore"]

_MAX_PENDING = 5000
SAME_AS_STATE = "q_s"          # a master motion with an empty q_desL: q_desL = q_s


class TherapistCore:
    def __init__(self, values: dict, cfg: TherapistConfig, law: GatedIntegralTherapist,
                 host: Host):
        self.p = values
        self.cfg = cfg
        self.law = law
        self.host = host
        self.n = cfg.n
        self.joined = values["mode"] == "lockstep"
        self.grid: SampleGrid | None = None
        self.states: dict[int, np.ndarray | None] = {}   # lockstep join: stamp -> q_s
        self.refs: dict[int, object] = {}      # stamp -> q_desL, SAME_AS_STATE or None (bad)
        self.done_ns = -1                      # newest stamp answered
        self.last_k = -1                       # newest sample integrated
        self.latest_ref: tuple[int, object] = (-1, SAME_AS_STATE)   # realtime: newest ref
        self.ref_watch = PeerWatch(values["reference_timeout"])   # realtime

    def _bad(self, what: str, exc: Exception) -> None:
        self.host.rejected(f"{what}:{getattr(exc, 'kind', '')}", f"rejected {what}: {exc}")

    def start(self, epoch_ns: int) -> list[tuple[int, np.ndarray]]:
        if self.grid is not None:
            return []
        self.grid = SampleGrid.of(epoch_ns, self.p["period"])
        return self.try_step() if self.joined else []

    def reference(self, ns: int, q_desl) -> list[tuple[int, np.ndarray]]:
        """q_desL of master motion ``ns``: an array, SAME_AS_STATE, or why it was refused."""
        return self.try_step() if self._put_reference(ns, q_desl) else []

    def state(self, ns: int, q: np.ndarray | InputError) -> list[tuple[int, np.ndarray]]:
        """The slave's q_s of sample ``ns`` (or why it was refused)."""
        if isinstance(q, InputError):
            self._bad("joint state", q)
            q = None
        if self.joined:
            self.states[ns] = q
            return self.try_step()
        return self._realtime_step(ns, q)

    def sample(self, ns: int, q_desl, q) -> list[tuple[int, np.ndarray]]:
        """q_desL and q_s of sample ``ns`` at once (the in-process engine), as
        :meth:`reference` and then :meth:`state` take them, with one step attempt."""
        self._put_reference(ns, q_desl)
        return self.state(ns, q)

    def _put_reference(self, ns: int, q_desl) -> bool:
        """Keep q_desL (lockstep: of sample ``ns``; realtime: the newest); whether a
        lockstep sample may be complete now."""
        if isinstance(q_desl, InputError):
            self._bad("/slave/reference", q_desl)
            q_desl = None
        if self.joined:
            if ns > self.done_ns:
                self.refs[ns] = q_desl
                return True
        elif ns > self.latest_ref[0]:
            self.latest_ref = (ns, q_desl)
            if self.ref_watch.heard(self.host.wall()) == "back":
                self.host.info("peer back: /slave/reference is back")
        return False

    def try_step(self) -> list[tuple[int, np.ndarray]]:
        """lockstep: answer the joined samples in stamp order."""
        for pending in (self.states, self.refs):        # unanswerable samples: keep the newest
            while len(pending) > _MAX_PENDING:
                pending.pop(min(pending))
        out: list[tuple[int, np.ndarray]] = []
        if self.grid is None:
            return out
        states = self.states
        for ns in sorted(states) if len(states) > 1 else list(states):
            q = self.states[ns]
            if ns <= self.done_ns:
                self.states.pop(ns)
                self._bad("sample", InputError(f"stale or repeated stamp {ns} ns", "stale"))
                continue
            if q is not None and ns not in self.refs:
                if self.refs and min(self.refs) > ns:      # its reference will never come
                    self._bad("sample", InputError(f"no /slave/reference for stamp {ns} ns",
                                                   "missing"))
                    self.refs[ns] = None
                else:
                    break
            self.states.pop(ns)
            q_desl = self.refs.pop(ns, None)
            self.done_ns = ns
            if q is None or q_desl is None:
                out.append((ns, np.zeros(self.n)))
            else:
                out.append((ns, self._integrate(self.grid.tick(ns), q, q_desl)))
        for ns in [x for x in self.refs if x <= self.done_ns]:
            self.refs.pop(ns)
        return out

    def _realtime_step(self, ns: int, q) -> list[tuple[int, np.ndarray]]:
        if self.grid is None:
            self._bad("sample", InputError("no /telerehab/start yet", "no-start"))
            return [(ns, np.zeros(self.n))]
        k = self.grid.tick(ns)
        if k <= self.last_k:
            self._bad("sample", InputError(f"stale or repeated sample {k}", "stale"))
            return []
        q_desl = self.latest_ref[1]
        if self.ref_watch.check(self.host.wall()) == "lost":
            self.host.warning(
                f"peer lost: no /slave/reference for {self.p['reference_timeout'] * 1e3:g} ms; "
                "tau_t held (no integration)")
        if self.ref_watch.lost and q_desl is not None:
            q_desl = SAME_AS_STATE
        if q is None or q_desl is None:
            return [(ns, np.zeros(self.n))]
        return [(ns, self._integrate(k, q, q_desl))]

    def _integrate(self, k: int, q: np.ndarray, q_desl) -> np.ndarray:
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        q_desl = q if q_desl is SAME_AS_STATE else q_desl
        return clip_torque(self.law.update(self.grid.time(k), q_desl, q, dt), self.cfg.torque_max)
