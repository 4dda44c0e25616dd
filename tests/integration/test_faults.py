"""Fault matrix of issue #12 (docs/design.md "Faults"): each case injects exactly the input
a tester found harmful - on the graph's own topics, from a second graph, or by killing a
process - and asserts the safe outcome: every applied torque within its limit, the fault
named in one line, the result kept where there is one."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import REPO, NodeProcess, PeerNode, read_in_other_process, telerehab
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_msgs.msg import JointTorque
from telerehab_plant.config import PLANT_NODE_PARAMS

from test_cli_runs import _children_of, _start_launcher

SCENARIO = REPO / "scripts" / "telerehab_launch" / "config"
# the plant's own rule for keeping real time (below it a run stops itself)
_MIN_RTF = next(s.default for s in PLANT_NODE_PARAMS if s.name == "min_rtf")


def _plant(domain_id, scenario, *extra, node="master_plant", exe="master_plant",
           graph_check=False):
    return NodeProcess("telerehab_plant", exe, domain_id,
                       ["-r", f"__node:={node}", "--params-file", str(SCENARIO / scenario),
                        "-p", "noise.enabled:=false", *extra], graph_check=graph_check)


def _cmd(header, torque):
    return JointTorque(header=header, role="command", name=["joint1"], torque=list(torque))


def test_future_stamped_command_is_never_held(domain_id):
    """Item 1: one /master/command stamped 100 s ahead in realtime is rejected and named;
    the controller's commands keep being applied, and when they stop the watchdog still
    zeroes the torque (before: +5 N m held to the end, watchdog never tripped)."""
    plant = _plant(domain_id, "qube-single.yaml", "-p", "mode:=realtime", "-p", "start_lead:=0.0",
                   "-p", "thread_priority:=0", graph_check=True)
    t = PeerNode(domain_id, name="master_controller")     # plays the one expected publisher
    try:
        states, answering = [], {"on": True}
        pub = t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)

        def on_state(msg):
            states.append(msg)
            if answering["on"]:
                pub.publish(_cmd(msg.header, [0.5]))

        t.node.create_subscription(JointState, "/master/joint_states", on_state, SAMPLE_QOS)
        t.spin_until(lambda: len(states) > 5 and states[-1].effort[0] == 0.5, 30, "commands")
        future = Header(stamp=states[-1].header.stamp)
        future.stamp.sec += 100
        n = len(states)
        # the realtime loop QoS keeps the newest message only: send it until it is taken
        for _ in range(20):
            pub.publish(_cmd(future, [5.0]))
            t.executor.spin_once(timeout_sec=0.01)
        t.spin_until(lambda: len(states) > n + 200 and states[-1].effort[0] == 0.5, 10,
                     "the plant to go on with the controller's commands")
        # the future command is never applied; a zero is the watchdog's, when this process
        # stalled longer than command_timeout (seen once in CI on a loaded machine)
        after = Counter(s.effort[0] for s in states[n + 5:])
        assert set(after) <= {0.5, 0.0}, after
        answering["on"] = False
        n = len(states)
        t.spin_until(lambda: len(states) > n and states[-1].effort[0] == 0.0, 10,
                     "the watchdog to zero the torque")
        assert all(s.effort[0] != 5.0 for s in states)
        assert plant.proc.poll() is None
    finally:
        t.close()
        plant.stop()
    assert "a stamp from the future" in plant.output and "command watchdog" in plant.output


def test_absurd_therapist_torque_is_clipped_and_named(domain_id):
    """Item 2: /slave/therapist_torque = 1e9 N m (lockstep) is applied as the plant's limit
    (5 N m on the QUBE), named, and the slave joint stays within its stops (before: the
    joint went to -615 198 rad and 1e9 was recorded as applied)."""
    plant = _plant(domain_id, "qube-tele.yaml", node="slave_plant", exe="slave_plant")
    t = PeerNode(domain_id)
    try:
        states, torques = [], []
        t.node.create_subscription(JointState, "/slave/joint_states", states.append, SAMPLE_QOS)
        t.node.create_subscription(JointTorque, "/slave/human_torque", torques.append, SAMPLE_QOS)
        start, cmd, ther = t.connect((Header, "/telerehab/start", LATCHED_QOS),
                                     (JointTorque, "/slave/command", SAMPLE_QOS),
                                     (JointTorque, "/slave/therapist_torque", SAMPLE_QOS))
        start.publish(Header())
        for k in range(300):
            t.spin_until(lambda: len(states) > k or plant.proc.poll() is not None, 10,
                         f"slave sample {k}")
            if len(states) <= k:
                break            # 5 N m flings the light QUBE disk into its stop: named fault
            h = states[k].header
            cmd.publish(_cmd(h, [0.0]))
            ther.publish(JointTorque(header=h, role="therapist", name=["joint1"], torque=[1e9]))
        t.spin_until(lambda: len(torques) >= len(states), 10, "the applied therapist torques")
        assert max(abs(m.torque[0]) for m in torques) == 5.0
        assert all(-3.1416 - 0.2 <= s.position[0] <= 3.1416 + 0.2 for s in states)
        assert plant.proc.poll() is None or "is beyond its hard stops" in plant.output
    finally:
        t.close()
        plant.stop()
    assert "exceeds the plant's limit" in plant.output


def test_joint_past_its_stops_stops_the_plant(domain_id):
    """Joint range: a joint driven past a hard stop by more than limits.position_tolerance
    ends the plant with one line and zero torque (here: full torque into a stop with a
    0.5 deg tolerance)."""
    plant = _plant(domain_id, "qube-single.yaml", "-p", "limits.position_tolerance:=0.01")
    t = PeerNode(domain_id)
    try:
        states = []
        cmd = t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)
        t.node.create_subscription(
            JointState, "/master/joint_states",
            lambda m: (states.append(m), cmd.publish(_cmd(m.header, [5.0]))), SAMPLE_QOS)
        t.spin_until(lambda: plant.proc.poll() is not None, 60, "the plant to stop")
    finally:
        t.close()
        plant.stop()
    assert plant.proc.returncode == 1
    assert "is beyond its hard stops" in plant.output and "stopped with zero torque" in plant.output
    assert all(abs(s.effort[0]) <= 5.0 for s in states)


def test_two_runs_on_one_domain_never_merge(tmp_path, domain_id):
    """Item 5: two runs on one ROS_DOMAIN_ID at once (before: both exit 0 with each
    other's samples in their bags). The run that sees the other fails with a graph fault
    and writes no metrics; a run that ends with metrics (its peer stopped before they
    met) has one run in its bag: one /telerehab/start, no stamp twice."""
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    runs = [subprocess.Popen([exe, "run", "qube-single", "--duration", "4", "--seed", str(seed),
                              "--out", str(tmp_path / f"run{seed}"), "--domain-id", str(domain_id),
                              "--quiet", "--no-progress", "--no-plot"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for seed in (1, 7)]
    try:
        results = [p.communicate(timeout=180) for p in runs]
    finally:
        for p in runs:
            if p.poll() is None:
                p.kill()
    codes = [p.returncode for p in runs]
    assert 1 in codes, [err[-1500:] for _, err in results]
    for code, (_, err), seed in zip(codes, results, (1, 7)):
        out = tmp_path / f"run{seed}"
        if code == 1:
            assert "graph fault" in err and "ROS_DOMAIN_ID" in err, err[-2000:]
            assert not (out / "metrics.json").exists()
        else:
            assert code == 0, err[-2000:]
            bag = read_in_other_process(out / "bag")
            assert bag["counts"]["/telerehab/start"] == 1
            js = "/master/joint_states"
            assert bag["counts"][js] == bag["distinct_stamps"][js], bag


def test_stray_publisher_on_a_loop_topic_stops_the_run(tmp_path, domain_id):
    """Item 5: a publisher that is not the graph's node on /master/command (a stray tool)
    is named and stops the run; nothing it sent was applied."""
    out = tmp_path / "stray"
    proc, _ = _start_launcher(out, domain_id)
    t = PeerNode(domain_id, name="rogue_tool")
    try:
        pub = t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)
        for _ in range(20):
            pub.publish(JointTorque(role="command", name=["elbow", "wrist"], torque=[10.0, 5.0]))
            t.executor.spin_once(timeout_sec=0.05)
        _, err = proc.communicate(timeout=60)
    finally:
        t.close()
    assert proc.returncode == 1
    assert "node 'rogue_tool'" in err and "/master/command" in err
    assert _children_of(out) == []


def test_killed_plant_is_named_and_its_bag_holds_what_it_sent(tmp_path, domain_id):
    """Item 7: a plant killed with SIGKILL is reported as such (before: its last log line),
    and the bag holds its joint states up to then."""
    out = tmp_path / "killplant"
    proc, _ = _start_launcher(out, domain_id)
    plant = [p for p in _children_of(out) if "__node:=master_plant" in
             Path(f"/proc/{p}/cmdline").read_text().replace("\0", " ")]
    assert len(plant) == 1
    os.kill(plant[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "node master_plant was killed by SIGKILL" in err
    subprocess.run([str(Path(sys.prefix) / "bin" / "fastdds"), "shm", "clean"],
                   capture_output=True, timeout=30)
    bag = read_in_other_process(out / "bag")
    assert bag["counts"].get("/master/joint_states", 0) > 0, bag["counts"]


def test_realtime_run_never_starves_the_host():
    """Item 3 (the issue's own measurement, scripts/host_guard_probe.py): realtime
    qube-tele on SCHED_FIFO beside one busy loop per core either keeps real time or stops
    itself with one line; a normal-scheduler heartbeat beside it never stalls for 1 s
    (before: load 114, the shell starved for 10 minutes). The heartbeat is the safety
    property: the guard trips when the host starves, which with one process per site
    (issue #10) came 1.0-5.4 s after the start, not at once."""
    probe = subprocess.run([sys.executable, str(REPO / "scripts" / "host_guard_probe.py"),
                            "qube-tele", "--duration", "8", "--busy", "2"],
                           capture_output=True, text=True, timeout=300)
    assert probe.returncode == 0, probe.stderr[-2000:]
    got = json.loads(probe.stdout[:probe.stdout.rindex("}") + 1])
    assert got["heartbeat_max_gap_s"] < 1.0, got
    if got["exit_code"] == 0:      # it kept real time by the plant's own rule (min_rtf)
        assert got["real_time_factor"] >= _MIN_RTF, got
    else:
        line = got["last_line"]
        assert line.startswith("telerehab: error: ") and (
            "host guard" in line or "real-time factor" in line or "RLIMIT_RTTIME" in line), got
        after = float(line.rsplit("(", 1)[1].split(" s after")[0]) if "s after the start" in line \
            else None
        assert after is None or after <= 8.0, got          # within the 8 s run
