"""Plant node: the simulated master (exoskeleton or QUBE with its patient); the slave (the
therapist's exoskeleton or QUBE, eq. 4.2) is the same node on /slave (slave_plant_node.py).

Topics (docs/topics.md), SITE = master | slave: publishes /SITE/joint_states
(sensor_msgs/JointState: q, q', applied motor torque as effort), /SITE/human_torque
(measured tau_p on the master, tau_t on the slave) and loop statistics on /diagnostics;
subscribes /SITE/command, and on the slave the therapist torque (/slave/therapist_torque).
The master plant owns the run: it publishes /telerehab/start (the epoch) and, in
lockstep, /clock. The slave plant takes the epoch from /telerehab/start.

Decode, core, encode: which command and therapist torque drive which step (lockstep:
sample k waits for its command, no timer, no sleep; realtime: the latest command, the
watchdog, refused future stamps, the range fault) is plant_core.PlantCore. This node owns
the start handshake, the realtime loop on absolute deadlines (timing.DeadlineSchedule),
the real-time-factor guard, the lockstep timeout (a command missing for
``lockstep_timeout`` wall seconds ends the node with an error naming the topic) and the
loop statistics.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

import numpy as np

from telerehab_common.ros.endpoints import core_host, publisher, subscription
from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.ros.node_main import NodeExit, run_node
from telerehab_common.ros.qos import CLOCK_QOS, LATCHED_QOS, SAMPLE_QOS, STATUS_QOS, loop_qos
from telerehab_common.ros.ros_params import declare_params
from telerehab_common.timing import DeadlineSchedule, LoopTimer, RealTimeFactorWatch
from telerehab_msgs.msg import JointTorque

from .config import PLANT_NODE_PARAMS as NODE_PARAMS
from .config import build_master_plant, build_slave_plant
from .plant_core import PlantCore, PlantEmit, PlantFault



class MasterPlantNode(Node):
    SITE = "master"

    def __init__(self, name: str = "master_plant", **kwargs):
        super().__init__(name, **kwargs)
        p = declare_params(self, NODE_PARAMS)
        self.p = p
        self.owner = self.SITE == "master"           # owns the epoch and /clock
        self.plant = build_master_plant(p) if self.owner else build_slave_plant(p, p["seed"])
        self.names = list(p["joint_names"])
        self.n = len(self.names)
        self.lockstep = p["mode"] == "lockstep"
        self.expected = [x for x in p["expected_nodes"] if x]
        self.recorder = p["recorder_node"]
        self.recorded = [x for x in p["recorded_topics"] if x] if self.recorder else []
        site = f"/{self.SITE}"
        self.command_topic = f"{site}/command"
        self.role = "patient" if self.owner else "therapist"
        self.pub_state = publisher(self, JointState, f"{site}/joint_states", SAMPLE_QOS)
        self.pub_tau = publisher(self, JointTorque, f"{site}/human_torque", SAMPLE_QOS)
        self.pub_diag = publisher(self, DiagnosticArray, "/diagnostics", STATUS_QOS)
        if self.owner:
            self.pub_start = publisher(self, Header, "/telerehab/start", LATCHED_QOS)
            self.pub_clock = (publisher(self, ClockMsg, "/clock", CLOCK_QOS)
                              if self.lockstep else None)
        else:
            self.pub_start = self.pub_clock = None
            subscription(self, Header, "/telerehab/start", self.on_start_signal, LATCHED_QOS)
        loop = loop_qos(p["mode"])
        subscription(self, JointTorque, self.command_topic, self.on_command, loop)
        # therapist torque of the slave, by sample (lockstep) or the latest (realtime)
        self.therapist_topic = "" if self.owner else p["therapist_topic"]
        self.core = PlantCore(p, self.plant, core_host(self), self.command_topic,
                              self.therapist_topic)
        if self.therapist_topic:
            subscription(self, JointTorque, self.therapist_topic, self.on_therapist, loop)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.start_epoch: int | None = None   # slave: the announced epoch, before time starts
        self.created_wall = time.monotonic()
        self.progress_wall = time.monotonic()
        self.run_wall_start = None
        self.loop = LoopTimer(p["period"])
        self.monitor = self.create_timer(0.05, self.on_monitor, clock=self.steady)
        self.rt_timer = None
        self.wall_epoch = 0.0
        self.schedule: DeadlineSchedule | None = None
        self.last_diag_wall = time.monotonic()
        self.rtf_watch: RealTimeFactorWatch | None = None
        self.get_logger().info(
            f"{p['testbed']} plant, {self.n} joint(s), period {p['period'] * 1e3:g} ms, "
            f"{p['mode']}, waiting for peers")

    # the core's sample index, grid and end, read by the loop and the statistics
    k = property(lambda self: self.core.k)
    grid = property(lambda self: self.core.grid)
    n_steps = property(lambda self: self.core.n_steps)
    finished = property(lambda self: self.core.finished)

    # -- start-up -------------------------------------------------------------
    def _peers_ready(self) -> bool:
        if self.pub_state.get_subscription_count() < 1 or self.count_publishers(self.command_topic) < 1:
            return False
        present = {n for n, _ in self.get_node_names_and_namespaces()}
        return all(name in present for name in self.expected) and not self._unrecorded()

    def _unrecorded(self) -> list[str]:
        """The recorded topics the recorder is not subscribed to yet. A node's name is in
        the graph before its subscriptions are: waiting for the name alone lost the first
        joint state of a lockstep run to discovery now and then."""
        return [topic for topic in self.recorded
                if not any(info.node_name == self.recorder
                           for info in self.get_subscriptions_info_by_topic(topic))]

    def _start(self) -> None:
        """Master: choose the epoch, announce it and publish sample 0."""
        p = self.p
        epoch = 0 if self.lockstep else self.get_clock().now().nanoseconds + int(p["start_lead"] * 1e9)
        msg = Header()
        set_stamp(msg.stamp, epoch)
        msg.frame_id = p["run_id"]         # every node checks it (telerehab_common.identity)
        self.pub_start.publish(msg)
        self._begin(epoch)

    def on_start_signal(self, msg: Header) -> None:
        """Slave: the master's epoch (time starts here once the recorder listens)."""
        if self.grid is None:
            self.start_epoch = stamp_ns(msg.stamp)
            if not self._unrecorded():
                self._begin(self.start_epoch)

    def _begin(self, epoch: int) -> None:
        p = self.p
        emits = self.core.begin(epoch)
        if not self.lockstep:   # the epoch on the steady clock
            self.wall_epoch = time.monotonic() + (epoch - self.get_clock().now().nanoseconds) * 1e-9
        self.run_wall_start = max(time.monotonic(), self.wall_epoch)
        self.progress_wall = self.run_wall_start
        self.get_logger().info(f"start: {self.n_steps} samples of {p['period'] * 1e3:g} ms")
        if self.lockstep:
            self._emit(emits)
        else:
            burst = 1 + int(round(p["max_catch_up"] / p["period"]))
            self.schedule = DeadlineSchedule(self.wall_epoch, p["period"], burst)
            # the real-time factor is judged from 1 s after the epoch (start-up grace)
            self.rtf_watch = RealTimeFactorWatch(p["period"], p["rtf_window"], p["min_rtf"],
                                                 self.wall_epoch + 1.0)
            # the steady clock is time.monotonic()'s: the timer's ticks and the deadlines
            # cannot drift apart
            self.rt_timer = self.create_timer(p["period"], self.on_realtime_tick, clock=self.steady)
            self.phased = False

    # -- samples --------------------------------------------------------------
    def _publish_sample(self, k: int) -> None:
        m = self.plant.measure()
        js = JointState()
        set_stamp(js.header.stamp, self.grid.stamp(k))
        js.name = self.names
        js.position = m.position.tolist()
        js.velocity = m.velocity.tolist()
        js.effort = m.applied_torque.tolist()
        tau = JointTorque()
        tau.header = js.header
        tau.role = self.role
        tau.name = self.names
        tau.torque = m.human_torque.tolist()
        self.pub_state.publish(js)
        self.pub_tau.publish(tau)

    def _publish_clock(self, k: int) -> None:
        if self.pub_clock is None:
            return
        msg = ClockMsg()
        set_stamp(msg.clock, self.grid.stamp(k))
        self.pub_clock.publish(msg)

    def _vector(self, msg: JointTorque, topic: str):
        try:
            return finite_vector(msg.torque, self.n, f"{topic} torque")
        except InputError as exc:
            return exc

    def on_command(self, msg: JointTorque) -> None:
        u = self._vector(msg, self.command_topic)
        self._emit(self._core(self.core.command, stamp_ns(msg.header.stamp), u))

    def on_therapist(self, msg: JointTorque) -> None:
        tau_t = self._vector(msg, self.therapist_topic)
        self._emit(self._core(self.core.therapist_torque, stamp_ns(msg.header.stamp), tau_t,
                              time.monotonic()))

    def _core(self, method, *args) -> list[PlantEmit]:
        """What the core asks for; a plant fault ends the run with zero torque."""
        try:
            return method(*args)
        except PlantFault as fault:
            self._stop_on_fault(str(fault))

    def _emit(self, emits: list[PlantEmit]) -> None:
        for e in emits:
            if e.kind == "sample":
                self._publish_sample(e.k)
                self.progress_wall = time.monotonic()
            elif e.kind == "clock":
                self._publish_clock(e.k)
            else:
                self._finish()

    def _stop_on_fault(self, reason: str) -> None:
        """End the run now: no more steps, zero torque, final statistics, one line."""
        self.core.finished = True
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        self.plant.applied = np.zeros(self.n)
        self._publish_diagnostics(final=True)
        raise NodeExit(1, reason)

    def on_realtime_tick(self) -> None:
        """The samples due on the wall clock (DeadlineSchedule), each integrated with the
        latest command (zero-order hold).

        Sample k is due at its absolute deadline; a late wake-up runs the samples that came
        due back to back, up to ``max_catch_up`` of them, so one late wake-up does not make
        the plant drift behind the wall clock. Within such a burst a sample runs on the
        command of an earlier one: ``max_catch_up`` is bounded by the loop delay the plant
        tolerates (the scenarios: 10 ms on the QUBE, one sample on the exoskeleton). A
        longer stall is not caught up (the schedule slips, the real-time factor falls
        below 1): the plant never integrates a long stretch open-loop.
        """
        if self.finished:
            return
        wall = time.monotonic()
        if wall < self.wall_epoch:
            return
        self._run_due(wall)
        if not self.phased and not self.finished:
            # once: the timer's ticks onto the deadlines (its phase was its creation time)
            self.phased = True
            wait = self.schedule.deadline(self.k) - time.monotonic()
            if 0.0 < wait <= self.grid.period:
                time.sleep(wait)
            self.rt_timer.reset()
            self._run_due(time.monotonic())

    def _run_due(self, wall: float) -> None:
        for _ in range(self.schedule.due(wall, self.k)):
            self._realtime_sample(wall)
            if self.finished:
                return
            wall = time.monotonic()

    def _realtime_sample(self, wall: float) -> None:
        emits = self._core(self.core.realtime_sample, wall)
        k = emits[0].k
        self._emit(emits[:1])                 # the sample, then its timing, then the end
        self.loop.tick(wall, self.schedule.deadline(k))
        self._emit(emits[1:])

    # -- monitoring -----------------------------------------------------------
    def on_monitor(self) -> None:
        wall = time.monotonic()
        if self.grid is None:
            if not self.owner:
                if self.start_epoch is not None and not self._unrecorded():
                    self._begin(self.start_epoch)
                elif wall - self.created_wall > self.p["start_timeout"]:
                    unrecorded = self._unrecorded() if self.start_epoch is not None else []
                    raise NodeExit(1, f"start timeout after {self.p['start_timeout']:g} s: " + (
                        f"{self.recorder} not subscribed to {', '.join(unrecorded)}" if unrecorded
                        else "no /telerehab/start from the master plant"))
                return
            if self._peers_ready():
                self._start()
            elif wall - self.created_wall > self.p["start_timeout"]:
                present = {n for n, _ in self.get_node_names_and_namespaces()}
                missing = [x for x in self.expected if x not in present]
                unrecorded = self._unrecorded()
                what = (f"nodes {', '.join(missing)} not up" if missing
                        else f"{self.recorder} not subscribed to {', '.join(unrecorded)}"
                        if unrecorded else f"no controller connected to {self.command_topic}")
                raise NodeExit(1, f"start timeout after {self.p['start_timeout']:g} s: {what}")
            return
        if self.finished:
            return
        if self.lockstep and wall - self.progress_wall > self.p["lockstep_timeout"]:
            missing = self.core.missing()
            raise NodeExit(1, f"no {' and '.join(missing)} for sample {self.k} "
                              f"(t = {self.grid.time(self.k):.3f} s) within "
                              f"{self.p['lockstep_timeout']:g} s; is the "
                              f"{'controller' if self.command_topic in missing else 'therapist'} running?")
        if not self.lockstep:
            self._check_rtf(wall)
        if not self.lockstep and wall - self.last_diag_wall >= self.p["diagnostics_period"]:
            self.last_diag_wall = wall
            self._publish_diagnostics(final=False)

    def _check_rtf(self, wall: float) -> None:
        """Realtime: stop when the loop keeps less than min_rtf of real time over a window
        (the plant says it cannot, instead of running a slowed loop with a human in it)."""
        low = self.rtf_watch.below(wall, self.k)
        if low is not None:
            rtf, span = low
            self._stop_on_fault(
                f"realtime: real-time factor {rtf:.2f} over the last {span:.1f} s is below "
                f"min_rtf {self.p['min_rtf']:g}: this machine cannot run the loop at "
                f"{self.grid.period * 1e3:g} ms; stopped with zero torque (use lockstep, a longer "
                "period, or split the sites over two hosts)")

    def _stats(self) -> dict:
        wall = time.monotonic() - (self.run_wall_start or time.monotonic())
        sim = self.grid.time(self.k) if self.grid else 0.0
        stats = {"samples": self.k, "sim_time_s": sim, "wall_time_s": wall,
                 "real_time_factor": sim / wall if wall > 0 else 0.0,
                 "steps_per_s": self.k / wall if wall > 0 else 0.0,
                 "rejected_commands": self.core.rejected,
                 "future_stamps": self.core.future_stamps,
                 "clipped_inputs": self.core.clipped_inputs,
                 "watchdog_trips": self.core.watchdog_trips}
        if not self.lockstep:
            stats.update(self.loop.summary())
            stats["slipped_samples"] = self.schedule.slipped if self.schedule else 0
        return stats

    def _publish_diagnostics(self, final: bool) -> None:
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.get_name(),
                                  hardware_id=self.p["testbed"],
                                  message="run finished" if final else "running")
        stats = self._stats()
        stats["final"] = final
        status.values = [KeyValue(key=k, value=str(v)) for k, v in stats.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)

    def _finish(self) -> None:
        self.core.finished = True
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        stats = self._stats()
        self._publish_diagnostics(final=True)
        self.get_logger().info(
            f"run finished: {self.k} samples, {stats['wall_time_s']:.2f} s wall, "
            f"RTF {stats['real_time_factor']:.2f}; holding zero torque")


def main(args=None) -> int:
    return run_node(MasterPlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
