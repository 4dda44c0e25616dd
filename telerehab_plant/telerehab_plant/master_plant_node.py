"""Plant nodes: the simulated master (exoskeleton or QUBE with its patient) and slave
(the therapist's exoskeleton or QUBE, eq. 4.2).

Topics (docs/topics.md), SITE = master | slave: publishes /SITE/joint_states
(sensor_msgs/JointState: q, q', applied motor torque as effort), /SITE/human_torque
(measured tau_p on the master, tau_t on the slave) and loop statistics on /diagnostics;
subscribes /SITE/command, and on the slave the therapist torque (/slave/therapist_torque).
The master plant owns the run: it publishes /telerehab/start (the epoch) and, in
lockstep, /clock. The slave plant takes the epoch from /telerehab/start.

lockstep: the plant owns time. It publishes sample k, waits for the command (and on the
slave the therapist torque) stamped with sample k, integrates one period and publishes
sample k+1 - no timer, no sleep; /clock is published every ``clock_period``. A missing command for ``lockstep_timeout`` wall seconds
ends the node with an error naming the topic.
realtime: a wall-clock timer integrates with the latest command (zero-order hold); if no
command arrives for ``command_timeout`` the plant applies zero torque (watchdog); a
therapist torque older than ``command_timeout`` is taken as zero.
"""
from __future__ import annotations

import math
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

import numpy as np

from telerehab_common.endpoints import publisher, subscription
from telerehab_common.checks import InputError, finite_vector, set_stamp, stamp_ns
from telerehab_common.node_main import NodeExit, run_node
from telerehab_common.ratelog import KeyedThrottle
from telerehab_common.qos import CLOCK_QOS, LATCHED_QOS, SAMPLE_QOS, STATUS_QOS, loop_qos
from telerehab_common.ros_params import declare_params
from telerehab_common.spec import ParamSpec
from telerehab_common.timing import DeadlineSchedule, LoopTimer, SampleGrid
from telerehab_msgs.msg import JointTorque

from .config import PLANT_PARAMS, build_master_plant, build_slave_plant

NODE_PARAMS = PLANT_PARAMS + (
    ParamSpec("command_timeout", 0.05, "Realtime watchdog: zero torque when no command arrived "
              "for this long [s]", 1e-3, 60.0),
    ParamSpec("lockstep_timeout", 10.0, "Lockstep: give up when the command of a sample has "
              "not arrived after this many wall seconds [s]", 0.1, 3600.0),
    ParamSpec("start_timeout", 60.0, "Give up when the peers are not up after this many wall "
              "seconds [s]", 0.1, 3600.0),
    ParamSpec("start_lead", 0.5, "Realtime: the epoch is this far after the start signal, so "
              "the reference is in place [s]", 0.0, 10.0),
    ParamSpec("clock_period", 0.01, "Lockstep: /clock is published every this many simulated "
              "seconds [s]", 1e-4, 1.0),
    ParamSpec("expected_nodes", [""], "Node names that must be in the graph before time starts "
              "(empty: only the controller connection is awaited)"),
    ParamSpec("recorder_node", "", "Node that records the run: time starts only once it is "
              "subscribed to every topic of recorded_topics, so the bag misses no sample to "
              "discovery (empty: do not wait for a recorder)"),
    ParamSpec("recorded_topics", [""], "Topics recorder_node must be subscribed to before "
              "time starts (the master plant: both plants' samples; the graph is global, so "
              "a recorder on the other host counts)"),
    ParamSpec("min_rtf", 0.7, "Realtime: the run stops (zero torque, one line) when the "
              "real-time factor over the last rtf_window stays below this: the machine cannot "
              "run the loop at this period (0: never)", 0.0, 1.0),
    ParamSpec("rtf_window", 2.0, "Realtime: window of the min_rtf check [s]; it starts 1 s "
              "after the epoch (start-up grace)", 0.1, 600.0),
    ParamSpec("max_catch_up", 0.0, "Realtime: a late loop runs the samples that came due "
              "back to back (each on the latest command, so with up to this much more loop "
              "delay), up to this long a stretch of them; beyond it the schedule slips (those "
              "samples are never run, the real-time factor falls below 1) [s] (0: never catch "
              "up; keep it within the loop delay the plant tolerates)", 0.0, 1.0),
    ParamSpec("diagnostics_period", 1.0, "Period of the loop statistics on /diagnostics [s]",
              0.01, 60.0),
    ParamSpec("therapist_topic", "/slave/therapist_torque", "Slave plant: topic of the "
              "therapist torque tau_t (empty: no therapist, tau_t = 0)"),
)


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
        self.therapist: dict[int, np.ndarray] = {}
        self.latest_tt = (np.zeros(self.n), -math.inf)
        self.pending_u: dict[int, np.ndarray] = {}
        if self.therapist_topic:
            subscription(self, JointTorque, self.therapist_topic, self.on_therapist, loop)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.grid: SampleGrid | None = None
        self.start_epoch: int | None = None   # slave: the announced epoch, before time starts
        self.k = 0
        self.n_steps = 0
        self.finished = False
        self.latest_u = np.zeros(self.n)
        self.answered = -1                     # newest sample a command was received for
        self.publish_wall: dict[int, float] = {}
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.rejected = 0
        self.future_stamps = 0
        self.clipped_inputs = 0
        self.log_rejected = KeyedThrottle(self.get_logger().error)
        self.created_wall = time.monotonic()
        self.progress_wall = time.monotonic()
        self.run_wall_start = None
        self.loop = LoopTimer(p["period"])
        self.clock_every = max(1, int(round(p["clock_period"] / p["period"])))
        self.monitor = self.create_timer(0.05, self.on_monitor, clock=self.steady)
        self.rt_timer = None
        self.wall_epoch = 0.0
        self.schedule: DeadlineSchedule | None = None
        self.last_diag_wall = time.monotonic()
        self.rtf_marks: deque[tuple[float, int]] = deque()
        self.get_logger().info(
            f"{p['testbed']} plant, {self.n} joint(s), period {p['period'] * 1e3:g} ms, "
            f"{p['mode']}, waiting for peers")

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
        self.grid = SampleGrid.of(epoch, p["period"])
        self.n_steps = self.grid.steps(p["duration"])
        if not self.lockstep:   # the epoch on the steady clock
            self.wall_epoch = time.monotonic() + (epoch - self.get_clock().now().nanoseconds) * 1e-9
        self.run_wall_start = max(time.monotonic(), self.wall_epoch)
        self.progress_wall = self.run_wall_start
        self.get_logger().info(f"start: {self.n_steps} samples of {p['period'] * 1e3:g} ms")
        if self.lockstep:
            self._publish_clock(0)
            self._publish_sample(0)
        else:
            burst = 1 + int(round(p["max_catch_up"] / p["period"]))
            self.schedule = DeadlineSchedule(self.wall_epoch, p["period"], burst)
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

    def _vector(self, msg: JointTorque, topic: str) -> np.ndarray:
        try:
            return finite_vector(msg.torque, self.n, f"{topic} torque")
        except InputError as exc:
            self.rejected += 1
            self.log_rejected(f"{topic}:{exc.kind}", f"{exc}; applying zero torque")
            return np.zeros(self.n)

    def _future(self, k: int, topic: str, newest: int) -> bool:
        """A stamp past the newest sample this plant has published is a fault, never torque
        (it would otherwise count as answered and be held until the run ends)."""
        if k <= newest:
            return False
        self.future_stamps += 1
        self.log_rejected(f"{topic}:future", f"rejected {topic} stamped for sample {k} "
                          f"(t = {self.grid.time(k):.3f} s): the plant is at sample {newest}; "
                          "a stamp from the future (another graph or a stray publisher?)")
        return True

    def on_command(self, msg: JointTorque) -> None:
        if self.grid is None or self.finished:
            return
        u = self._vector(msg, self.command_topic)
        k = self.grid.tick(stamp_ns(msg.header.stamp))
        # lockstep: only sample self.k is awaited; realtime: samples up to self.k - 1 are out
        if self._future(k, self.command_topic, self.k if self.lockstep else self.k - 1):
            return
        if not self.lockstep:
            if k > self.answered:
                self.answered = k
                self.latest_u = u
            return
        if k != self.k:
            self.get_logger().warning(f"ignoring command for sample {k} (expecting {self.k})",
                                      throttle_duration_sec=1.0)
            return
        self.pending_u[k] = u
        self._try_step()

    def on_therapist(self, msg: JointTorque) -> None:
        if self.grid is None or self.finished:
            return
        tau_t = self._vector(msg, self.therapist_topic)
        k = self.grid.tick(stamp_ns(msg.header.stamp))
        if self._future(k, self.therapist_topic, self.k if self.lockstep else self.k - 1):
            return
        if not self.lockstep:
            self.latest_tt = (tau_t, time.monotonic())
            return
        if k < self.k:
            return
        self.therapist[k] = tau_t
        self._try_step()

    def _set_therapist(self, tau_t: np.ndarray) -> None:
        """The therapist torque of the next step, within limits.human_torque_max."""
        if self.plant.set_therapist_torque(tau_t):
            self.clipped_inputs += 1
            self.log_rejected(f"{self.therapist_topic}:limit",
                              f"{self.therapist_topic} {np.asarray(tau_t).tolist()} N m exceeds "
                              f"the plant's limit +-{self.plant.limits.human_torque_max.tolist()} "
                              "N m: clipped")

    def _check_range(self) -> None:
        """A joint past its hard stops (by limits.position_tolerance) ends the run."""
        reason = self.plant.limits.range_fault(self.plant.measure_position())
        if reason:
            self._stop_on_fault(f"plant fault at t = {self.grid.time(self.k):.3f} s: {reason}; "
                                "stopped with zero torque")

    def _stop_on_fault(self, reason: str) -> None:
        """End the run now: no more steps, zero torque, final statistics, one line."""
        self.finished = True
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        self.plant.applied = np.zeros(self.n)
        self._publish_diagnostics(final=True)
        raise NodeExit(1, reason)

    def _try_step(self) -> None:
        """Lockstep: integrate sample k once its command (and therapist torque) are in."""
        k = self.k
        if k not in self.pending_u or (self.therapist_topic and k not in self.therapist):
            return
        u = self.pending_u.pop(k)
        if self.therapist_topic:
            self._set_therapist(self.therapist.pop(k))
        self.plant.step(u, self.grid.period)
        self._check_range()
        self.k += 1
        self.progress_wall = time.monotonic()
        if self.k % self.clock_every == 0 or self.k >= self.n_steps:
            self._publish_clock(self.k)
        if self.k >= self.n_steps:
            self._finish()
            return
        self._publish_sample(self.k)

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
        # The watchdog measures from the first sample the controller has not answered:
        # a stall of the plant itself is not a missing command.
        unanswered = self.publish_wall.get(self.answered + 1)
        stale = (self.k > 0 and unanswered is not None
                 and wall - unanswered > self.p["command_timeout"])
        if stale and not self.watchdog_tripped:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            self.get_logger().warning(
                f"command watchdog: no {self.command_topic} for {self.p['command_timeout'] * 1e3:g} ms, "
                "holding zero torque")
        elif not stale and self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info("command watchdog: commands are back")
        if self.therapist_topic:
            tau_t, at = self.latest_tt
            fresh = wall - at <= self.p["command_timeout"]
            self._set_therapist(tau_t if fresh else np.zeros(self.n))
        if self.k > 0:
            self.plant.step(np.zeros(self.n) if stale else self.latest_u, self.grid.period)
            self._check_range()
        self._publish_sample(self.k)
        self.publish_wall[self.k] = wall
        self.publish_wall.pop(self.k - 10_000, None)
        self.loop.tick(wall, self.schedule.deadline(self.k))
        self.k += 1
        if self.k >= self.n_steps:
            self._finish()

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
            missing = ([self.command_topic] if self.k not in self.pending_u else []) + (
                [self.therapist_topic] if self.therapist_topic and self.k not in self.therapist else [])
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
        self.rtf_marks.append((wall, self.k))
        window = self.p["rtf_window"]
        while len(self.rtf_marks) > 2 and wall - self.rtf_marks[1][0] >= window:
            self.rtf_marks.popleft()
        then, k_then = self.rtf_marks[0]
        if self.p["min_rtf"] <= 0 or wall - then < window or then < self.wall_epoch + 1.0:
            return
        rtf = (self.k - k_then) * self.grid.period / (wall - then)
        if rtf < self.p["min_rtf"]:
            self._stop_on_fault(
                f"realtime: real-time factor {rtf:.2f} over the last {wall - then:.1f} s is below "
                f"min_rtf {self.p['min_rtf']:g}: this machine cannot run the loop at "
                f"{self.grid.period * 1e3:g} ms; stopped with zero torque (use lockstep, a longer "
                "period, or split the sites over two hosts)")

    def _stats(self) -> dict:
        wall = time.monotonic() - (self.run_wall_start or time.monotonic())
        sim = self.grid.time(self.k) if self.grid else 0.0
        stats = {"samples": self.k, "sim_time_s": sim, "wall_time_s": wall,
                 "real_time_factor": sim / wall if wall > 0 else 0.0,
                 "steps_per_s": self.k / wall if wall > 0 else 0.0,
                 "rejected_commands": self.rejected, "future_stamps": self.future_stamps,
                 "clipped_inputs": self.clipped_inputs, "watchdog_trips": self.watchdog_trips}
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
        self.finished = True
        if self.rt_timer is not None:
            self.rt_timer.cancel()
        stats = self._stats()
        self._publish_diagnostics(final=True)
        self.get_logger().info(
            f"run finished: {self.k} samples, {stats['wall_time_s']:.2f} s wall, "
            f"RTF {stats['real_time_factor']:.2f}; holding zero torque")


class SlavePlantNode(MasterPlantNode):
    SITE = "slave"

    def __init__(self, name: str = "slave_plant", **kwargs):
        super().__init__(name, **kwargs)


def main(args=None) -> int:
    return run_node(MasterPlantNode, args)


def slave_main(args=None) -> int:
    return run_node(SlavePlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
