"""What the launcher sees of the run: its own ROS node (the start signal, /clock, the final
score, the plant's loop statistics and the channel's), the clock follower that keeps
another run's /clock out of the progress, and the progress line.
"""
from __future__ import annotations

import sys
import time

from .layout import LAUNCHER_NODE

__all__ = ["Monitor", "ClockFollower", "Progress"]

class Monitor:
    """The launcher's own node: start signal, progress, final score, loop statistics."""

    def __init__(self, context, mode: str, name: str = LAUNCHER_NODE,
                 plant: str = "master_plant", run_id: str = "", period: float = 0.001):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header

        from telerehab_common.ros.qos import LATCHED_QOS, STATUS_QOS
        from telerehab_msgs.msg import ChannelStats, Score

        self.node = Node(name, context=context)
        self.plant = plant
        self.started_wall = None
        self.sim_time = 0.0
        self.last_progress = time.monotonic()
        self.score = None
        self.plant_stats = None
        self.rtf = None           # realtime: the plant's own real-time factor, newest
        self.mode = mode
        self.epoch_ns = None
        self.run_id = run_id
        # the own run's /clock (realtime: diagnostics); 20000 steps/s is 15x what a
        # lockstep qube-single gives on this machine (docs/results.md "Speed")
        self.clock = ClockFollower(max_rtf=20000.0 * period)
        n = self.node
        n.create_subscription(Header, "/telerehab/start", self._on_start, LATCHED_QOS)
        n.create_subscription(Clock, "/clock", self._on_clock,
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        n.create_subscription(Score, "/eval/score", self._on_score, LATCHED_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS_QOS)
        self.channel: dict[str, dict] = {}   # stream -> its newest statistics
        n.create_subscription(ChannelStats, "/channel/stats", self._on_channel, STATUS_QOS)

    def _on_start(self, msg) -> None:
        # only the own run's start (another graph's is the nodes' fault to name)
        if self.started_wall is None and (not self.run_id or msg.frame_id == self.run_id):
            self.started_wall = time.monotonic()
            self.epoch_ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
            self.last_progress = self.started_wall
            self.clock.start(0.0, self.started_wall)    # (lockstep: /clock from 0)

    def _on_clock(self, msg) -> None:
        if self.clock.update(msg.clock.sec + msg.clock.nanosec * 1e-9, time.monotonic()):
            self.sim_time = self.clock.t
            self.last_progress = time.monotonic()

    def _on_score(self, msg) -> None:
        if msg.final:
            self.score = msg
            self.last_progress = time.monotonic()

    def _on_channel(self, msg) -> None:
        # the statistics are cumulative: the newest of each stream (its final one at the
        # end) says what the run's channel did
        if self.started_wall is not None and msg.received >= self.channel.get(
                msg.stream, {}).get("received", 0):
            self.channel[msg.stream] = {"received": int(msg.received),
                                        "delivered": int(msg.delivered),
                                        "clipped": int(msg.clipped)}

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name != self.plant:
                continue
            values = {kv.key: kv.value for kv in st.values}
            try:
                sim = float(values.get("sim_time_s", self.sim_time))
            except ValueError:
                sim = self.sim_time
            if self.started_wall is None:
                continue          # another run's plant (the own one has not started)
            # lockstep: the own /clock is the progress (another run's plant has this
            # name too); realtime: no faster than the wall clock since the own start
            plausible = self.mode != "lockstep" and (
                sim <= time.monotonic() - self.started_wall + 2.0)
            if (sim > self.sim_time and plausible) or values.get("final") == "True":
                self.sim_time = max(sim, self.sim_time)
                self.last_progress = time.monotonic()
                # the plant's figure (its simulated time over its wall time since its own
                # epoch): the launcher's sim / wall counted from the start message, with a
                # sim time a diagnostics period old, read 0.65 or 1.8 where the plant had 1.00
                rtf = _parse(values.get("real_time_factor", ""))
                self.rtf = float(rtf) if isinstance(rtf, (int, float)) else self.rtf
            if values.get("final") == "True":
                self.plant_stats = {k: _parse(v) for k, v in values.items() if k != "final"}


class ClockFollower:
    """The simulated time of the own run's progress: from the run's start it moves forward
    no faster than ``max_rtf`` times the wall clock (plus ``slack_s``), so another run's
    /clock on the domain, ahead or behind, is not taken for the own run's (no impossible
    real-time factor in the progress)."""

    def __init__(self, max_rtf: float = 100.0, slack_s: float = 0.5):
        self.max_rtf = max_rtf
        self.slack_s = slack_s
        self.t: float | None = None
        self.wall = 0.0

    def start(self, t: float, wall: float) -> None:
        self.t, self.wall = t, wall

    def update(self, t: float, wall: float) -> bool:
        """Take ``t`` (at monotonic time ``wall``) if it continues the own clock."""
        if self.t is None or not 0.0 < t - self.t <= self.slack_s + self.max_rtf * (wall - self.wall):
            return False
        self.t, self.wall = t, wall
        return True


def _parse(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


class Progress:
    """tqdm bar on a terminal, a line every 10 % otherwise."""

    def __init__(self, total: float, enabled: bool):
        self.total = total
        self.enabled = enabled
        self.bar = None
        self.next_line = 0.1
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=round(total, 3), unit="s sim", file=sys.stderr,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}{postfix}]")

    def update(self, sim: float, wall: float, rtf: float | None = None) -> None:
        """Progress to ``sim`` simulated seconds, ``wall`` s after the start; ``rtf``: the
        plant's own real-time factor (realtime), else sim / wall (lockstep)."""
        if rtf is None:
            rtf = sim / wall if wall > 0 else 0.0
        if self.bar is not None:
            self.bar.n = round(min(sim, self.total), 3)
            self.bar.set_postfix_str(f"RTF {rtf:.2f}", refresh=True)
        elif self.enabled and self.total > 0 and sim >= self.next_line * self.total:
            print(f"progress: {sim:.1f}/{self.total:.1f} s simulated, RTF {rtf:.2f}",
                  file=sys.stderr, flush=True)
            while sim >= self.next_line * self.total:
                self.next_line += 0.1

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

