"""The torque synthesis' sample sequencing, without ROS: tau_net of the master from tau_p and
tau_refl (section 5.6, telerehab_control.synthesis: direct 5.52, scaled 5.53, HTR 5.54).
Used by the synthesis node and by the in-process engine.

lockstep: sample k is computed when tau_p and tau_refl stamped with sample k are both in
(the channel publishes one tau_refl per master sample), in stamp order.
realtime: one tau_net per tau_p sample with the newest tau_refl; a tau_refl older than
``refl_timeout`` is taken as zero (the channel stopped: tau_net falls back to tau_p), and
the log says so once, and again when it comes back.
tau_refl of a joint is ignored before its ``bilateral_start`` (region E). Bad input never
becomes torque: a bad tau_p gives tau_net = 0 for that sample, a bad tau_refl is zero.
"""
from __future__ import annotations

import numpy as np

from telerehab_common.checks import FUTURE_HORIZON_NS, InputError, future_stamp
from telerehab_common.core import Host
from telerehab_common.spec import joint_vector
from telerehab_common.timing import SampleGrid

from .synthesis import TorqueSynthesis

__all__ = ["SynthesisCore"]

_MAX_PENDING = 5000


class SynthesisCore:
    def __init__(self, values: dict, law: TorqueSynthesis, host: Host):
        self.p, self.law, self.host = values, law, host
        self.n = len(values["joint_names"])
        self.start_s = joint_vector(values, "bilateral_start", self.n)
        self._all_started_s = float(np.max(self.start_s))      # region E on every joint
        self._none_started_s = float(np.min(self.start_s))
        self._no_refl = np.zeros(self.n)          # read only (the synthesis' input)
        self.lockstep = values["mode"] == "lockstep"
        self.grid: SampleGrid | None = None
        self.tau_p: dict[int, np.ndarray | None] = {}
        self.tau_refl: dict[int, np.ndarray] = {}
        self.latest_refl = (np.zeros(self.n), -np.inf)    # realtime: (value, wall time)
        self.refl_lost = False
        self.last_k = -1

    def start(self, epoch_ns: int) -> list[tuple[int, np.ndarray]]:
        if self.grid is None:
            self.grid = SampleGrid.of(epoch_ns, self.p["period"])
        return self.try_step()

    def patient_torque(self, ns: int, tau: np.ndarray | InputError) -> list[tuple[int, np.ndarray]]:
        """The measured tau_p of sample ``ns`` (or why it was refused)."""
        self._put_patient(ns, tau)
        return self.try_step()

    def reflected_torque(self, ns: int, tau: np.ndarray | InputError) -> list[tuple[int, np.ndarray]]:
        """tau_refl of master sample ``ns`` as the channel delivered it (refused: zero)."""
        return self.try_step() if self._put_reflected(ns, tau) else []

    def sample(self, ns: int, tau_p, tau_refl) -> list[tuple[int, np.ndarray]]:
        """Both torques of sample ``ns`` at once (the in-process engine), each checked as
        :meth:`patient_torque` and :meth:`reflected_torque` check it, one step attempt."""
        self._put_patient(ns, tau_p)
        self._put_reflected(ns, tau_refl)
        return self.try_step()

    def _put_patient(self, ns: int, tau) -> None:
        if isinstance(tau, InputError):
            self.host.rejected(f"/master/human_torque:{tau.kind}", f"rejected {tau}")
            tau = None
        self.tau_p[ns] = tau

    def _put_reflected(self, ns: int, tau) -> bool:
        """Keep tau_refl (lockstep: for sample ``ns``; realtime: the newest); whether a
        sample may be complete now (lockstep)."""
        if isinstance(tau, InputError):
            self.host.rejected(f"/master/tau_refl:{tau.kind}", f"rejected {tau}")
            tau = np.zeros(self.n)
        if not self.lockstep:
            self.latest_refl = (tau, self.host.wall())
            return False
        self.tau_refl[ns] = tau
        return True

    def _realtime_refl(self) -> np.ndarray:
        refl, at = self.latest_refl
        lost = self.host.wall() - at > self.p["refl_timeout"]
        if lost != self.refl_lost:
            self.refl_lost = lost
            if lost:
                self.host.warning(
                    f"no /master/tau_refl for {self.p['refl_timeout'] * 1e3:g} ms: tau_refl = 0, "
                    "tau_net falls back to tau_p")
            else:
                self.host.info("/master/tau_refl is back")
        return np.zeros(self.n) if lost else refl

    def try_step(self) -> list[tuple[int, np.ndarray]]:
        """(stamp, tau_net) of every sample now complete."""
        out: list[tuple[int, np.ndarray]] = []
        if self.grid is None:
            return out
        if not self.lockstep:
            for ns in sorted(self.tau_p):
                self._step(ns, self._realtime_refl(), out)
            return out
        for ns in sorted(self.tau_p):
            if ns not in self.tau_refl:
                break
            self._step(ns, self.tau_refl.pop(ns), out)
        if len(self.tau_p) > _MAX_PENDING:
            for ns in sorted(self.tau_p)[:-_MAX_PENDING]:
                self.tau_p.pop(ns)
        return out

    def _step(self, ns: int, refl: np.ndarray, out: list) -> None:
        tau_p = self.tau_p.pop(ns)
        k = self.grid.tick(ns)
        try:      # a future sample taken as the newest would make every real one stale
            future_stamp(ns, self.host.now_ns(), FUTURE_HORIZON_NS, "/master/human_torque")
        except InputError as exc:
            self.host.rejected("future", f"rejected {exc}")
            return
        if k <= self.last_k:
            self.host.rejected("stale", f"rejected stale or repeated stamp (sample {k} after "
                                        f"{self.last_k})")
            return
        dt = self.grid.period * (1 if self.last_k < 0 else k - self.last_k)
        self.last_k = k
        if tau_p is None:
            out.append((ns, np.zeros(self.n)))
            return
        t = self.grid.time(k)
        if t < self._none_started_s:
            refl = self._no_refl                             # region E only
        elif t < self._all_started_s:
            refl = np.where(t >= self.start_s, refl, 0.0)
        out.append((ns, self.law.update(tau_p, refl, dt)))
