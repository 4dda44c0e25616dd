"""The channel's passivity controller in its sample sequencing (``passivity: tdpa``, issue
#13), without ROS: which port variable scales which output, and the energy each sample
carries. The law is laws.passivity.PassivityPort.

- s2m outputs (tau_refl) leave at the master port; their port variable is the master's
  velocity q_m' of the same sample. m2s outputs (q_sd, q_sd') leave at the slave port; their
  port variable is the therapist torque tau_t the slave measured in the same sample.
- Each input sample carries the energy that had entered at its sender's port up to and
  including that sample (the port's record for the sample's stamp): the receiving port
  takes the energy of the sample its output carries (Output.sent_ns), so a lost or late
  sample brings none. Keyed by the sample, not by when the input came in, so the energy
  does not depend on which site ran ahead (lockstep lets them be one sample apart) and a
  lockstep graph gives the in-process loop's digits.
- lockstep: an output waits until its receiver's port variable of the same sample is in
  (the plant publishes it before the sample's loop needs the output, so this never stalls),
  then it is scaled and its power counted: the observers are exact. realtime: an output is
  scaled with the newest port variable when it is released, and every receiver sample
  counts the power of the output it holds.
"""
from __future__ import annotations

import numpy as np

from .laws import Output, PassivityPort

__all__ = ["ChannelPassivity", "PASSIVITY_MODES", "PASSIVITY_PORTS"]

PASSIVITY_MODES = ("none", "tdpa")
PASSIVITY_PORTS = ("both", "s2m", "m2s")


class ChannelPassivity:
    def __init__(self, n: int, grid, lockstep: bool, emit_type, reserve: float = 0.0,
                 ports: str = "both", in_flight_s: float = 10.0):
        self.n, self.grid, self.lockstep, self.Emit = n, grid, lockstep, emit_type
        # the streams whose outputs the controller scales (the observers run on both)
        self.controlled = {"both": ("m2s", "s2m"), "s2m": ("s2m",), "m2s": ("m2s",)}[ports]
        self.dt = grid.period
        # energy records kept per stream: every sample that can be in flight, and margin
        self.keep = int(in_flight_s / self.dt) + 1000
        # the port each stream's outputs leave at: m2s at the slave (P = -tau_t q_sd'),
        # s2m at the master (P = tau_refl q_m')
        self.ports = {"m2s": PassivityPort(n, -1.0, reserve), "s2m": PassivityPort(n, +1.0, reserve)}
        self.sender = {"m2s": "s2m", "s2m": "m2s"}          # the port a stream's inputs enter at
        # per port: the energy entered there up to and including each sample (by stamp)
        self.history: dict[str, dict[int, np.ndarray]] = {"m2s": {}, "s2m": {}}
        self.port_value: dict[str, dict[int, np.ndarray]] = {"m2s": {}, "s2m": {}}
        self.held: dict[str, list] = {"m2s": [], "s2m": []}
        self.newest_value = {p: np.zeros(n) for p in self.ports}
        self.applied = {p: np.zeros(n) for p in self.ports}     # output of the newest sample
        self.arrived = {p: np.zeros(n) for p in self.ports}
        self.drift = np.zeros(n)                                # slave position moved [rad]

    # -- inputs ---------------------------------------------------------------
    def _record(self, prefix: str, ns: int) -> None:
        """Port ``prefix`` has counted its sample ``ns``: keep the energy entered so far."""
        record = self.history[prefix]
        record[ns] = self.ports[prefix].energy.entered.copy()
        if len(record) > self.keep:
            record.pop(next(iter(record)))

    def port_sample(self, prefix: str, ns: int, value) -> list:
        """The receiver's port variable of sample ``ns`` for stream ``prefix``'s outputs
        (q_m' for s2m, tau_t for m2s); returns the outputs it releases (lockstep)."""
        value = np.asarray(value, dtype=float)
        self.newest_value[prefix] = value
        if not self.lockstep:        # the sample ran with the output the receiver holds
            self.ports[prefix].add(self.applied[prefix], value, self.arrived[prefix], self.dt)
            self._record(prefix, ns)
            return []
        self.port_value[prefix][ns] = value
        return self._release(prefix)

    # -- outputs --------------------------------------------------------------
    def outputs(self, emits: list) -> list:
        """The core's emits with every output through its port's controller (lockstep:
        held until the receiver's port variable of its sample is in, and the stream's
        other emits kept behind its held outputs, in order)."""
        out = []
        for e in emits:
            if self.lockstep and e.prefix in self.held:
                self.held[e.prefix].append(e)
                out += self._release(e.prefix)
            elif e.kind == "output":
                out.append(self._scaled(e, self.newest_value[e.prefix], count=False))
            else:
                out.append(e)
        return out

    def _release(self, prefix: str) -> list:
        out, held, values = [], self.held[prefix], self.port_value[prefix]
        while held and (held[0].kind != "output" or held[0].stamp_ns in values):
            e = held.pop(0)
            out.append(e if e.kind != "output"
                       else self._scaled(e, values.pop(e.stamp_ns), count=True))
        return out

    def _scaled(self, e, value: np.ndarray, count: bool):
        o: Output = e.output
        if o.item is None:                  # nothing has arrived yet: no flow, no energy
            arrived, flow, item = np.zeros(self.n), np.zeros(self.n), None
        else:
            arrived = self.history[self.sender[e.prefix]].get(o.sent_ns, self.arrived[e.prefix])
            flow, item = self._flow(e.prefix, o.item, value, arrived)
        self.arrived[e.prefix] = arrived
        self.applied[e.prefix] = flow
        if count:
            self.ports[e.prefix].add(flow, value, arrived, self.dt)
            self._record(e.prefix, e.stamp_ns)
        return e._replace(output=o._replace(item=item))

    def _flow(self, prefix: str, item, value: np.ndarray, arrived: np.ndarray):
        """(the flow the output applies, the output's item): s2m scales tau_refl itself,
        m2s the velocity q_sd' (the position follows the scaled velocity: ``drift``)."""
        port, controlled = self.ports[prefix], prefix in self.controlled
        if prefix == "s2m":
            flow = (port.scale(item, value, arrived, self.dt) if controlled
                    else np.asarray(item, dtype=float))
            return flow, flow.tolist()
        q, dq, *rest = item
        flow = (port.scale(dq, value, arrived, self.dt) if controlled
                else np.asarray(dq, dtype=float))
        self.drift += (flow - np.asarray(dq, dtype=float)) * self.dt
        return flow, ((np.asarray(q, dtype=float) + self.drift).tolist(), flow.tolist(), *rest)

    # -- statistics -----------------------------------------------------------
    def stats(self, prefix: str) -> dict:
        """The port of stream ``prefix``'s outputs: observed energy W and what the
        controller dissipated per joint [J], and how many outputs it scaled."""
        port = self.ports[prefix]
        return {"observed_j": port.observed.tolist(), "observed_min_j": port.observed_min.tolist(),
                "dissipated_j": port.dissipated.tolist(),
                "scaled": port.scaled, "drift_rad": self.drift.tolist() if prefix == "m2s" else []}
