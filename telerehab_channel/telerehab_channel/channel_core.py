"""The channel's sample sequencing, without ROS: the two streams of the channel node and
the in-process engine alike.

master_to_slave (m2s): the master's joint state (q_m, q_m') and controller state (q_d) of
one sample, and with ``feedback`` its measured patient torque tau_p, are joined by stamp
(StampJoin) and sent as one item (q_m, q_m', q_d[, tau_p]); slave_to_master (s2m):
the slave's measured therapist torque. Inputs from before the start signal wait for it; a
stamp far ahead of the clock is refused. lockstep: each stream answers exactly one Output
per receiver sample (LockstepStream), its statistics every ``stats_period`` and once at the
end; realtime: :meth:`ChannelCore.tick` with the wall clock releases what is due
(RealtimeStream). What to publish comes back as :class:`Emit` records.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Optional

from telerehab_common.checks import InputError, future_stamp
from telerehab_common.core import Host
from telerehab_common.spec import ParamError
from telerehab_common.timing import SampleGrid

from .config import build_stream, reconfigured
from .laws import MISSING, ChannelStream, LockstepStream, RealtimeStream, StampJoin
from .passivity import ChannelPassivity

__all__ = ["ChannelCore", "Emit"]

_MAX_EARLY = 10_000
_PARTS = ("master_joint_states", "master_controller_state", "master_human_torque")


class Emit(NamedTuple):
    """``output``: publish ``output`` of stream ``prefix``; ``stats``: its statistics
    stamped ``stamp_ns``; ``done``: the stream has answered its last receiver sample."""

    kind: str
    prefix: str
    stamp_ns: int
    output: Any = None


class ChannelCore:
    def __init__(self, values: dict, models: dict, host: Host):
        self.p = values
        self.models = models
        self.host = host
        self.lockstep = values["mode"] == "lockstep"
        self.topics = {key[len("topics."):]: v for key, v in values.items()
                       if key.startswith("topics.")}
        self.grid: SampleGrid | None = None
        self.streams: dict[str, ChannelStream] = {}
        self.timing: dict = {}                 # prefix -> LockstepStream | RealtimeStream
        self.feedback = bool(values.get("feedback", False))
        self.parts = _PARTS[:3 if self.feedback else 2]    # the m2s join's topic keys
        self.join = StampJoin(len(self.parts))
        self.tdpa = values.get("passivity", "none") == "tdpa"
        self.passivity: ChannelPassivity | None = None      # with tdpa, from the start
        self.early: list = []                  # inputs received before the start signal
        self.done: set[str] = set()
        self.end_ns = 0
        self.stats_every = max(1, int(round(values["stats_period"] / values["period"])))
        self.release_at_input = True           # realtime: an input releases what is due
        self._inputs = {prefix: f"{prefix} input" for prefix in models}   # names in the log

    @property
    def finished(self) -> bool:
        return bool(self.streams) and self.done == set(self.streams)

    def _bad(self, what: str, reason) -> None:
        kind = getattr(reason, "kind", "stamp")
        self.host.rejected(f"{what}:{kind}", f"rejected {what}: {reason}")

    # -- start ----------------------------------------------------------------
    def start(self, epoch_ns: int) -> list[Emit]:
        if self.grid is not None:
            return []
        self.grid = grid = SampleGrid.of(epoch_ns, self.p["period"])
        n_steps = grid.steps(self.p["duration"])
        floor = grid.period_ns if self.lockstep else 0
        for prefix, m in self.models.items():
            self.streams[prefix] = s = ChannelStream(m.name, m.law, m.loss, m.policy, grid, floor)
            self.timing[prefix] = (LockstepStream(s, n_steps) if self.lockstep
                                   else RealtimeStream(s, n_steps))
        self.end_ns = grid.stamp(n_steps)
        if self.tdpa:
            self.passivity = ChannelPassivity(len(self.p["joint_names"]), grid, self.lockstep,
                                              Emit, self.p.get("passivity_reserve", 0.0),
                                              self.p.get("passivity_ports", "both"),
                                              max(self.p[f"{d}.maximum"] for d in ("m2s", "s2m")))
        out: list[Emit] = []
        if self.lockstep:
            for prefix, timing in self.timing.items():
                out += self._lockstep_outputs(prefix, timing.start())
        early, self.early = self.early, []
        for method, args in early:
            out += method(*args)
        return out

    def _defer(self, method, *args) -> bool:
        if self.grid is not None:
            return False
        if len(self.early) < _MAX_EARLY:
            self.early.append((method, args))
        return True

    # -- inputs ---------------------------------------------------------------
    def _usable(self, value, topic_key: str):
        """The decoded value, or None for an input refused for its content (logged)."""
        if isinstance(value, InputError):
            self._bad(self.topics[topic_key], value)
            return None
        return value

    def master_state(self, ns: int, value) -> list[Emit]:
        """(q_m, q_m') of master sample ``ns`` (or why it was refused)."""
        if self._defer(self.master_state, ns, value):
            return []
        value = self._usable(value, "master_joint_states")
        released = self._port_sample("s2m", ns, None if value is None else value[1])
        return released + self._join(0, self.topics["master_joint_states"], ns, value)

    def master_port(self, ns: int, velocity) -> list[Emit]:
        """With tdpa: q_m' of master sample ``ns`` (None: its state was refused) as the port
        variable of the s2m output, which :meth:`master_state` takes from its joint state;
        with :meth:`master_sample`, the in-process engine's form of it."""
        if self._defer(self.master_port, ns, velocity):
            return []
        return self._port_sample("s2m", ns, velocity)

    def master_sample(self, ns: int, state, control, torque=None) -> list[Emit]:
        """The m2s parts of master sample ``ns`` at once (the in-process engine, with
        :meth:`master_port`): each as :meth:`master_state`, :meth:`master_control` and, with
        feedback, :meth:`master_torque` take it, joined once (a stamp from the future is
        refused once, in the joint state's name)."""
        if self._defer(self.master_sample, ns, state, control, torque):
            return []
        values = [self._usable(v, key) for v, key in zip((state, control, torque), self.parts)]
        topic = self.topics[self.parts[0]]
        if self._future(topic, ns):
            return []
        return self._resolved(topic, *self.join.add_all(ns, values))

    def master_control(self, ns: int, value) -> list[Emit]:
        """q_d of master sample ``ns`` (or why it was refused)."""
        return self._master(1, self.master_control, ns, value)

    def master_torque(self, ns: int, value) -> list[Emit]:
        """With ``feedback``: tau_p of master sample ``ns`` (or why it was refused)."""
        return self._master(2, self.master_torque, ns, value) if self.feedback else []

    def _master(self, part: int, method, ns: int, value) -> list[Emit]:
        """Part ``part`` of the m2s join (self.parts), held until the start signal."""
        if self._defer(method, ns, value):
            return []
        key = self.parts[part]
        return self._join(part, self.topics[key], ns, self._usable(value, key))

    def slave_torque(self, ns: int, value) -> list[Emit]:
        """The measured therapist torque of slave sample ``ns`` (or why it was refused)."""
        if self._defer(self.slave_torque, ns, value):
            return []
        value = self._usable(value, "slave_human_torque")
        return self._port_sample("m2s", ns, value) + self._input("s2m", ns, value)

    def _port_sample(self, prefix: str, ns: int, value) -> list[Emit]:
        """With tdpa: the receiver's port variable of sample ``ns`` (zero when refused)."""
        if self.passivity is None:
            return []
        n = len(self.p["joint_names"])
        return self.passivity.port_sample(prefix, ns, [0.0] * n if value is None else value)

    def _join(self, part: int, topic: str, ns: int, value) -> list[Emit]:
        if self._future(topic, ns):
            return []
        return self._resolved(topic, *self.join.add(part, ns, value))

    def _resolved(self, topic: str, resolved, reason) -> list[Emit]:
        """The m2s items of the samples the join resolved (a refused part logged)."""
        if reason:
            self._bad(topic, reason)
        out: list[Emit] = []
        for stamp, parts in resolved:
            item = None
            missing = None
            complete = True                  # every part came and none was refused (None)
            for key, v in zip(self.parts, parts):
                if v is MISSING:
                    missing = key
                    break
                if v is None:
                    complete = False
            if missing is not None:
                what = missing
                text = f"no {self.topics[what]} for stamp {stamp} ns"
                if self.lockstep:
                    self._bad("master sample", text)
                else:       # realtime: a part lost in a stall beyond the 64-sample backlog
                    self.host.rejected(f"missing:{what}", f"dropped master sample: {text}")
            elif complete:
                (q, dq), desired, *tau_p = parts
                item = (q, dq, desired, *tau_p)
            out += self._input("m2s", stamp, item)
        return out

    def feedback_torque(self, output) -> list | None:
        """With ``feedback``: the torque the therapist is to feel with an m2s output,
        feedback_gain * tau_p as it arrived (zero before anything arrived); else None."""
        if not self.feedback:
            return None
        if output.item is None:
            return [0.0] * len(self.p["joint_names"])
        return [self.p["feedback_gain"] * x for x in output.item[3]]

    def _future(self, topic: str, ns: int) -> bool:
        """A stamp far ahead of this node's clock is refused (never becomes the newest)."""
        now, horizon = self.host.now_ns(), int(self.p["future_horizon"] * 1e9)
        if ns <= now + horizon:
            return False
        try:
            future_stamp(ns, now, horizon, topic)
        except InputError as exc:
            self._bad(topic, exc)
        return True

    def _input(self, prefix: str, ns: int, item) -> list[Emit]:
        if prefix in self.done or self._future(self._inputs[prefix], ns):
            return []
        receipt = self.timing[prefix].receive(ns, item)
        if receipt.reason:
            self._bad(f"{prefix} input", receipt.reason)
        for event in receipt.events:
            if event in ("clipped", "floored"):
                bound = (f"the maximum {self.p[prefix + '.maximum']:g} s" if event == "clipped"
                         else f"one period ({self.grid.period:g} s, lockstep)")
                self.host.rejected(f"{prefix}:{event}", f"{prefix}: delay {event} to {bound}")
        if self.lockstep:
            return self._lockstep_outputs(prefix, receipt.outputs)
        if not self.release_at_input:          # the process's loop releases it (on_sample)
            return []
        return self.tick(self.host.now_ns(), only=prefix)

    # -- outputs --------------------------------------------------------------
    def _lockstep_outputs(self, prefix: str, outputs) -> list[Emit]:
        """Each output, the stream's statistics every stats_period and at the end."""
        timing = self.timing[prefix]
        out: list[Emit] = []
        for o in outputs:
            out.append(Emit("output", prefix, o.stamp_ns, o))
            k = self.grid.tick(o.stamp_ns)
            if 0 < k < timing.n_steps - 1 and k % self.stats_every == 0:
                out.append(Emit("stats", prefix, o.stamp_ns))
        if timing.finished and prefix not in self.done:
            out.append(self._stream_done(prefix, self.grid.stamp(max(timing.n_steps - 1, 0))))
        return out if self.passivity is None else self.passivity.outputs(out)

    def tick(self, now_ns: int, only: Optional[str] = None, k: Optional[int] = None,
             upto_ns: Optional[int] = None) -> list[Emit]:
        """Realtime: release what is due at ``now_ns`` (the clock of the stamps; ``upto_ns``:
        what is due by then), for receiver sample ``k`` (the process's loop: the sample it
        runs; None: the first at or after now, RealtimeStream.tick)."""
        out: list[Emit] = []
        for prefix, timing in self.timing.items():
            if only is not None and prefix != only:
                continue
            o = timing.tick(now_ns, k, upto_ns)
            if o is not None:
                out.append(Emit("output", prefix, o.stamp_ns, o))
            # the end: the loop past its last sample (its clock behind the stamps by the
            # schedule's slip), else the wall clock past the last stamp
            ended = timing.ended(now_ns) if k is None else k >= timing.n_steps
            if only is None and ended and prefix not in self.done:
                out.append(self._stream_done(prefix, now_ns))
        return out if self.passivity is None else self.passivity.outputs(out)

    def next_due_ns(self) -> int:
        """Realtime: the next release of either stream, or the end of the run."""
        return min([self.end_ns] + [r for r in (t.next_due_ns() for t in self.timing.values())
                                    if r is not None])

    def _stream_done(self, prefix: str, ns: int) -> Emit:
        self.done.add(prefix)
        return Emit("done", prefix, ns)

    # -- statistics and reconfiguration -----------------------------------------
    def extras(self, prefix: str) -> dict:
        """What /diagnostics adds to the stream's statistics."""
        s = self.streams[prefix]
        out = {"rejected": s.rejected, "floored": s.floored, "pending": len(s.line)}
        timing = self.timing[prefix]
        if isinstance(timing, RealtimeStream):
            out["release_error_max_ms"] = timing.release_error_max_s * 1e3
            out["release_error_mean_ms"] = timing.release_error_mean_s * 1e3
        if self.passivity is not None:      # the energy of the port this stream's outputs leave at
            out.update((f"passivity_{k}", v) for k, v in self.passivity.stats(prefix).items())
        return out

    def diagnostics(self, final: bool) -> dict:
        """The values of /diagnostics: each stream's extras under its prefix, and final."""
        values = {f"{prefix}.{k}": v for prefix in self.streams
                  for k, v in self.extras(prefix).items()}
        values["final"] = final
        return values

    def summary(self, prefix: str) -> str:
        """The stream's final line."""
        s = self.streams[prefix]
        st = s.stats
        ms = "n/a" if math.isnan(st.delay_min) else (
            f"{st.delay_min * 1e3:.3f}/{st.delay_mean * 1e3:.3f}/{st.delay_max * 1e3:.3f} ms")
        extra = self.extras(prefix)
        err = ""
        if "release_error_max_ms" in extra:
            err = (f", release error mean {extra['release_error_mean_ms']:.3f} ms, "
                   f"max {extra['release_error_max_ms']:.3f} ms")
        return (f"{prefix} finished: received {st.received}, delivered {st.delivered}, lost "
                f"{st.dropped_loss}, late {st.dropped_late}, clipped {st.clipped}, rejected "
                f"{s.rejected}, delay min/mean/max {ms}{err}")

    def set_parameters(self, changes, owner: str = "") -> None:
        """A run-time parameter change ((name, value) pairs): the reconfigurable ones are
        checked (config.reconfigured) and applied, one info line per rebuilt stream;
        ParamError, with nothing changed, for a bad value or a stream that cannot be built
        (that one also logged as a warning)."""
        changed = reconfigured(changes, owner)
        if not changed:
            return
        try:
            lines = self.reconfigure(changed)
        except ParamError as exc:
            self.host.warning(f"parameter change refused: {exc}")
            raise
        for line in lines:
            self.host.info(line)

    def reconfigure(self, changed: dict) -> list[str]:
        """New delay law and loss model of each stream whose (checked) parameters changed;
        samples in flight keep their delay. Returns one line per stream; ParamError, with
        nothing changed, when one cannot be built."""
        values = {**self.p, **changed}
        rebuilt = {prefix: build_stream(values, prefix, self.models[prefix].rngs)
                   for prefix in sorted({name.split(".", 1)[0] for name in changed})}
        self.p.update(changed)
        lines = []
        for prefix, model in rebuilt.items():
            old = self.models[prefix].description
            self.models[prefix] = model
            if prefix in self.streams:
                self.streams[prefix].set_model(model.law, model.loss)
            lines.append(f"{prefix}: now {model.description} (was {old})")
        return lines
