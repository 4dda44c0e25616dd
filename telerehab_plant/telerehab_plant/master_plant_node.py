"""Plant node: the simulated master (exoskeleton or QUBE with its patient), and on /slave
the therapist's (eq. 4.2; slave_plant_node.py). Topics: docs/topics.md.

Decode, core, encode: which command and therapist torque drive which step is
plant_core.PlantCore; when time may start is start_gate.StartGate (the master then
publishes the epoch on /telerehab/start, and /clock in lockstep); the realtime deadlines
and the real-time-factor guard are realtime_loop.RealtimeLoop. The node owns the timers,
the lockstep timeout (a command missing for ``lockstep_timeout`` wall seconds ends it with
the topic named) and the messages (plant_msgs, /diagnostics).
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

import numpy as np

from telerehab_common.checks import stamp_ns, vector_or_error
from telerehab_common.ros.diagnostics import publish_diagnostics
from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.ros.node_main import NodeExit, run_node
from telerehab_common.ros.qos import STATUS_QOS, loop_qos
from telerehab_common.ros.sample_loop import sample_loop_of
from telerehab_common.ros.ros_params import declare_params
from telerehab_msgs.msg import JointTorque

from .config import PLANT_NODE_PARAMS as NODE_PARAMS
from .config import build_master_plant, build_slave_plant
from .plant_core import PlantCore, PlantEmit, PlantFault
from .plant_msgs import PlantPublishers
from .realtime_loop import RealtimeLoop
from .start_handshake import StartHandshake

# [s] a finished plant repeats its final statistics this often while it holds zero torque,
# so that a reader whose subscription matched after the end (a site's launcher, on a short
# lockstep run across hosts) still learns that the run is over
FINAL_REPEAT_S = 1.0


class MasterPlantNode(Node):
    SITE = "master"

    def __init__(self, name: str = "master_plant", **kwargs):
        super().__init__(name, **kwargs)
        p = self.p = declare_params(self, NODE_PARAMS)
        self.owner = self.SITE == "master"           # owns the epoch and /clock
        self.plant = build_master_plant(p) if self.owner else build_slave_plant(p, p["seed"])
        self.names, self.lockstep = list(p["joint_names"]), p["mode"] == "lockstep"
        self.command_topic = f"/{self.SITE}/command"
        self.therapist_topic = "" if self.owner else p["therapist_topic"]
        self.core = PlantCore(p, self.plant, core_host(self), self.command_topic,
                              self.therapist_topic)
        self.out = PlantPublishers(self, self.SITE, self.names,
                                   "patient" if self.owner else "therapist",
                                   clock=self.owner and self.lockstep)
        self.pub_diag = publisher(self, DiagnosticArray, "/diagnostics", STATUS_QOS)
        self.start = StartHandshake(self, p, self.owner, self.command_topic, self.out.state,
                                    self._begin)
        loop = loop_qos(p["mode"])
        subscription(self, JointTorque, self.command_topic, self.on_command, loop)
        if self.therapist_topic:
            subscription(self, JointTorque, self.therapist_topic, self.on_therapist, loop)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.progress_wall = time.monotonic()
        self.run_wall_start = self.rt = self.rt_timer = None   # rt: the RealtimeLoop
        self.final_stats: dict | None = None       # the end's statistics, once finished
        self.final_next = 0.0                       # monotonic time of their next repeat
        self.create_timer(0.05, self.on_monitor, clock=self.steady)
        self.get_logger().info(f"{p['testbed']} plant, {len(self.names)} joint(s), period "
                               f"{p['period'] * 1e3:g} ms, {p['mode']}, waiting for peers")

    # -- start -----------------------------------------------------------------
    def _begin(self, epoch: int) -> None:
        emits = self.core.begin(epoch)
        wall_epoch = 0.0 if self.lockstep else (    # the epoch on the steady clock
            time.monotonic() + (epoch - self.get_clock().now().nanoseconds) * 1e-9)
        self.run_wall_start = self.progress_wall = max(time.monotonic(), wall_epoch)
        self.get_logger().info(f"start: {self.core.n_steps} samples of "
                               f"{self.p['period'] * 1e3:g} ms")
        if self.lockstep:
            self._emit(emits)
        else:   # the steady clock is time.monotonic()'s: ticks and deadlines cannot drift
            self.rt = RealtimeLoop(self.p, wall_epoch)
            loop = sample_loop_of(self)
            if loop is not None:           # the process's loop sleeps to our deadlines
                loop.add_clocked(self)
            else:
                self.rt_timer = self.create_timer(self.p["period"], self.on_realtime_tick,
                                                  clock=self.steady)

    # -- samples --------------------------------------------------------------
    def on_command(self, msg: JointTorque) -> None:
        u = vector_or_error(msg.torque, len(self.names), f"{self.command_topic} torque")
        self._emit(self._core(self.core.command, stamp_ns(msg.header.stamp), u))

    def on_therapist(self, msg: JointTorque) -> None:
        tau_t = vector_or_error(msg.torque, len(self.names), f"{self.therapist_topic} torque")
        self._emit(self._core(self.core.therapist_torque, stamp_ns(msg.header.stamp), tau_t,
                              time.monotonic()))

    def _core(self, method, *args) -> list[PlantEmit]:
        """What the core asks for; a plant fault ends the run with zero torque."""
        try:
            return method(*args)
        except PlantFault as fault:
            self._stop(str(fault))

    def _emit(self, emits: list[PlantEmit]) -> None:
        for e in emits:
            if e.kind == "sample":
                self.out.sample(self.core.grid.stamp(e.k), self.plant.measure())
                self.progress_wall = time.monotonic()
            elif e.kind == "clock":
                self.out.tick(self.core.grid.stamp(e.k))
            elif e.kind == "finished":
                self._stop(None)

    # realtime on the process's SampleLoop (telerehab_common.ros.sample_loop.Clocked)
    def next_deadline(self) -> float | None:
        """time.monotonic() of the next sample's deadline; None once the run is over."""
        if self.rt is None or self.core.finished:
            return None
        return self.rt.schedule.deadline(self.core.k)

    def next_sample(self) -> int:
        """The index of the sample next_deadline() is for."""
        return self.core.k

    def sample(self, wall: float) -> None:
        """The samples due at ``wall``, each integrated with the latest command."""
        self._core(self.rt.run_due, wall, self.core, self._emit)

    def on_realtime_tick(self) -> None:
        """The samples due on the wall clock, each integrated with the latest command."""
        wall = time.monotonic()
        if self.core.finished or wall < self.rt.schedule.start:
            return
        self._core(self.rt.run_due, wall, self.core, self._emit)
        wait = None if self.core.finished else self.rt.phase(time.monotonic(), self.core.k)
        if wait is not None:   # once: the timer's ticks onto the deadlines
            time.sleep(wait)
            self.rt_timer.reset()
            self._core(self.rt.run_due, time.monotonic(), self.core, self._emit)

    # -- monitoring and the end -----------------------------------------------
    def on_monitor(self) -> None:
        wall = time.monotonic()
        if self.core.grid is None:
            self.start.poll()
        elif self.core.finished:
            if self.final_stats is not None and wall >= self.final_next:
                self.final_next = wall + FINAL_REPEAT_S
                publish_diagnostics(self, self.pub_diag, self.p["testbed"], self.final_stats,
                                    True)
            return
        elif self.lockstep:
            if wall - self.progress_wall > self.p["lockstep_timeout"]:
                raise NodeExit(1, self.core.stalled(self.p["lockstep_timeout"]))
        else:
            fault = self.rt.rtf_fault(wall, self.core.k)
            if fault:
                self._stop(fault)
            if self.rt.diagnostics_due(wall):
                self._publish_diagnostics(final=False)

    def _publish_diagnostics(self, final: bool) -> dict:
        stats = self.core.stats(time.monotonic() - (self.run_wall_start or time.monotonic()))
        if self.rt is not None:
            stats.update(self.rt.summary())
        publish_diagnostics(self, self.pub_diag, self.p["testbed"], stats, final)
        return stats

    def _stop(self, fault: str | None) -> None:
        """End the run: no more steps, zero torque, the final statistics; a fault ends the
        node with its one line."""
        self.core.finished = True
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        if fault:
            self.plant.applied = np.zeros(len(self.names))
        stats = self._publish_diagnostics(final=True)
        if fault:
            raise NodeExit(1, fault)
        self.final_stats, self.final_next = stats, time.monotonic() + FINAL_REPEAT_S
        self.get_logger().info(
            f"run finished: {self.core.k} samples, {stats['wall_time_s']:.2f} s wall, "
            f"RTF {stats['real_time_factor']:.2f}; holding zero torque")


def main(args=None) -> int:
    return run_node(MasterPlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
