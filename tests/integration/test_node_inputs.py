"""Bad input and faults at the node level: each node started alone, the test plays its peers."""
from __future__ import annotations

import math

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harness import NodeProcess, REPO, PeerNode
from telerehab_common.ros.qos import LATCHED_QOS, REFERENCE_QOS, SAMPLE_QOS
from telerehab_msgs.msg import ControllerState, JointTorque

SCENARIO = REPO / "scripts" / "telerehab_launch" / "config"


def _plant(domain_id, *extra):
    return NodeProcess("telerehab_plant", "master_plant", domain_id,
                       ["-r", "__node:=master_plant", "--params-file", str(SCENARIO / "exo-single.yaml"),
                        "-p", "noise.enabled:=false", *extra])


def test_plant_turns_bad_commands_into_zero_torque(domain_id):
    plant = _plant(domain_id)
    t = PeerNode(domain_id)
    try:
        states = []
        t.node.create_subscription(JointState, "/master/joint_states", states.append, SAMPLE_QOS)
        cmd = t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)
        t.spin_until(lambda: states, 30, "the plant's first sample")

        def send(torque):
            n = len(states)
            msg = JointTorque(header=states[-1].header, role="command", name=["elbow", "wrist"],
                              torque=torque)
            cmd.publish(msg)
            t.spin_until(lambda: len(states) > n, 10, "the next sample")
            return list(states[-1].effort)

        assert send([1.0, -0.5]) == [1.0, -0.5]
        assert send([math.nan, 1.0]) == [0.0, 0.0]
        assert send([1.0]) == [0.0, 0.0]
        assert send([math.inf, -math.inf]) == [0.0, 0.0]
        assert send([1e9, -1e9]) == [10.0, -5.0]          # saturated at torque_max
        assert all(math.isfinite(x) for x in states[-1].position)
        assert plant.proc.poll() is None                     # still running
    finally:
        t.close()
        plant.stop()
    assert "non-finite value" in plant.output and "expected 2 values" in plant.output
    assert "Traceback" not in plant.output


RECORDED = ["-p", "recorder_node:=recorder",
            "-p", "recorded_topics:=[/master/joint_states,/master/human_torque]"]


def test_plant_waits_for_the_recorder_and_names_it(domain_id):
    """A node's name is in the graph before its subscriptions: the plant starts time only
    once the recorder is subscribed to its sample topics (before: the recorder's name was
    enough, and the bag of a run now and then lacked the first joint states), and a
    recorder that never subscribes is named in the start timeout."""
    plant = _plant(domain_id, *RECORDED, "-p", "start_timeout:=2.0")
    t = PeerNode(domain_id, name="master_controller")
    try:
        t.node.create_subscription(JointState, "/master/joint_states", lambda m: None, SAMPLE_QOS)
        t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)
        t.spin_until(lambda: plant.proc.poll() is not None, 30, "the plant's start timeout")
    finally:
        t.close()
    assert plant.stop() == 1
    assert ("start timeout after 2 s: recorder not subscribed to /master/joint_states, "
            "/master/human_torque") in plant.output

    plant = _plant(domain_id, *RECORDED)
    t = PeerNode(domain_id, name="master_controller")
    rec = PeerNode(domain_id, name="recorder")
    try:
        states = rec.collect(JointState, "/master/joint_states", SAMPLE_QOS)
        torques = rec.collect(JointTorque, "/master/human_torque", SAMPLE_QOS)
        t.node.create_subscription(JointState, "/master/joint_states", lambda m: None, SAMPLE_QOS)
        t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)
        rec.spin_until(lambda: states and torques, 30, "the plant's first sample")
        first = states[0].header.stamp
        assert (first.sec, first.nanosec) == (0, 0)       # sample 0 reached the recorder
    finally:
        t.close()
        rec.close()
        plant.stop()


def test_realtime_watchdog_zeroes_torque_and_recovers(domain_id):
    plant = _plant(domain_id, "-p", "mode:=realtime", "-p", "command_timeout:=0.05",
                   "-p", "start_lead:=0.0")
    t = PeerNode(domain_id)
    try:
        states = []
        answering = {"on": True}
        cmd = t.node.create_publisher(JointTorque, "/master/command", SAMPLE_QOS)

        def on_state(msg):
            states.append(msg)
            if answering["on"]:       # a controller that answers every sample with 0.5 Nm
                cmd.publish(JointTorque(header=msg.header, role="command",
                                        name=["elbow", "wrist"], torque=[0.5, 0.0]))

        t.node.create_subscription(JointState, "/master/joint_states", on_state, SAMPLE_QOS)
        t.spin_until(lambda: len(states) > 5 and states[-1].effort[0] == 0.5, 30,
                     "the command to be applied")
        answering["on"] = False
        n = len(states)
        t.spin_until(lambda: len(states) > n and states[-1].effort[0] == 0.0, 10,
                     "the watchdog to zero the torque")
        n = len(states)
        t.spin_until(lambda: len(states) > n + 200, 10, "the plant to keep running")
        assert all(s.effort[0] == 0.0 for s in states[-100:])
        answering["on"] = True
        t.spin_until(lambda: states[-1].effort[0] == 0.5, 10, "commands to be used again")
        # a command for an old sample is stale and is not applied
        answering["on"] = False
        old = states[-50].header
        cmd.publish(JointTorque(header=old, role="command", name=["elbow", "wrist"], torque=[2.0, 0.0]))
        n = len(states)
        t.spin_until(lambda: len(states) > n + 100, 10, "more samples")
        assert all(s.effort[0] != 2.0 for s in states[n:])
    finally:
        t.close()
        plant.stop()
    assert "command watchdog" in plant.output and "commands are back" in plant.output


def _controller(domain_id, *extra):
    return NodeProcess("telerehab_control", "controller", domain_id,
                       ["-r", "__node:=master_controller", "--params-file",
                        str(SCENARIO / "exo-single.yaml"), *extra])


def test_controller_never_turns_bad_input_into_torque(domain_id):
    ctrl = _controller(domain_id)
    t = PeerNode(domain_id)
    try:
        node = t.node
        commands, ctrl_states = [], []
        node.create_subscription(JointTorque, "/master/command", commands.append, SAMPLE_QOS)
        node.create_subscription(ControllerState, "/master/controller_state", ctrl_states.append, SAMPLE_QOS)
        start = node.create_publisher(Header, "/telerehab/start", LATCHED_QOS)
        ref = node.create_publisher(JointTrajectory, "/master/reference", REFERENCE_QOS)
        js = node.create_publisher(JointState, "/master/joint_states", SAMPLE_QOS)
        tau = node.create_publisher(JointTorque, "/master/human_torque", SAMPLE_QOS)
        t.spin_until(lambda: js.get_subscription_count() and ref.get_subscription_count()
                     and start.get_subscription_count(), 30, "the controller's subscriptions")
        start.publish(Header())                                  # epoch 0
        chunk = JointTrajectory(joint_names=["elbow", "wrist"])
        for i in range(20):
            pt = JointTrajectoryPoint(positions=[0.0, -0.785], velocities=[0.0, 0.0],
                                      accelerations=[0.0, 0.0])
            pt.time_from_start.nanosec = i * 1_000_000
            chunk.points.append(pt)
        ref.publish(chunk)

        def sample(k, position, torque=(0.0, 0.0), velocity=(0.0, 0.0), wait=True):
            n = len(commands)
            h = Header()
            h.stamp.nanosec = k * 1_000_000
            js.publish(JointState(header=h, name=["elbow", "wrist"], position=list(position),
                                  velocity=list(velocity), effort=[0.0, 0.0]))
            tau.publish(JointTorque(header=h, role="patient", name=["elbow", "wrist"],
                                    torque=list(torque)))
            if wait:
                t.spin_until(lambda: len(commands) > n, 10, f"the command of sample {k}")
                return list(commands[-1].torque)

        u = sample(0, [0.01, -0.785])
        assert all(math.isfinite(x) for x in u) and u != [0.0, 0.0]
        assert sample(1, [math.nan, -0.785]) == [0.0, 0.0]
        # the rejected sample still has its ControllerState: command zero, q_d,imp held
        t.spin_until(lambda: len(ctrl_states) >= 2, 10, "the state of the rejected sample")
        held = ctrl_states[1]
        assert held.rejected and "joint state" in held.rejected_reason
        assert list(held.command) == [0.0, 0.0]
        assert list(held.position_impedance) == list(ctrl_states[0].position_impedance)
        assert sample(2, [0.0]) == [0.0, 0.0]
        assert sample(3, [0.0, -0.785], torque=[math.inf, 0.0]) == [0.0, 0.0]
        u = sample(4, [0.02, -0.785], torque=[500.0, -500.0])
        assert abs(u[0]) <= 10.0 and abs(u[1]) <= 5.0           # saturated, never beyond
        u = sample(5, [2.5, -0.785])                            # far outside the software range
        assert u == [0.0, 0.0]
        t.spin_until(lambda: ctrl_states and ctrl_states[-1].fault, 10, "the fault state")
        assert "joint 1" in ctrl_states[-1].fault_reason
        assert sample(6, [0.0, -0.785]) == [0.0, 0.0]           # the fault is latched
        # a stale (repeated) stamp gets no command at all; the next fresh sample does
        sample(2, [0.0, -0.785], wait=False)
        sample(7, [0.0, -0.785])
        assert commands[-1].header.stamp.nanosec == 7 * 1_000_000
        assert [c.header.stamp.nanosec for c in commands].count(2 * 1_000_000) == 1
        assert ctrl.proc.poll() is None
    finally:
        t.close()
        ctrl.stop()
    assert "rejected" in ctrl.output and "fault latched" in ctrl.output
    assert "Traceback" not in ctrl.output


@pytest.mark.parametrize("override, message", [
    ("period:=-1.0", "period"),
    ("testbed:=moon", "testbed"),
    ("input_timeout:=-1.0", "input_timeout"),
    ("no_such_param:=1", "unknown parameter 'no_such_param'"),
])
def test_node_refuses_bad_parameters(domain_id, override, message):
    ctrl = _controller(domain_id, "-p", override)
    try:
        rc = ctrl.proc.wait(timeout=60)
    finally:
        ctrl.stop()
    assert rc == 2
    assert message in ctrl.output
    assert "Traceback" not in ctrl.output


def test_evaluator_rejects_bad_samples_and_scores_the_rest(domain_id):
    ev = NodeProcess("telerehab_eval", "evaluator", domain_id,
                     ["-r", "__node:=evaluator", "--params-file", str(SCENARIO / "exo-single.yaml"),
                      "-p", "duration:=0.006"])
    t = PeerNode(domain_id)
    try:
        from telerehab_msgs.msg import Score
        scores = []
        t.node.create_subscription(Score, "/eval/score", scores.append, LATCHED_QOS)
        start = t.node.create_publisher(Header, "/telerehab/start", LATCHED_QOS)
        js = t.node.create_publisher(JointState, "/master/joint_states", SAMPLE_QOS)
        cs = t.node.create_publisher(ControllerState, "/master/controller_state", SAMPLE_QOS)
        t.spin_until(lambda: js.get_subscription_count() and cs.get_subscription_count()
                     and start.get_subscription_count(), 30, "the evaluator's subscriptions")
        start.publish(Header())
        samples = [([0.1, -0.5], [0.1, -0.5]), ([math.nan, 0.0], [0.0, 0.0]),
                   ([0.2, -0.4], [0.0]), ([0.3, -0.3], [0.2, -0.3]),
                   ([0.0, 0.0], [0.0, 0.0]), ([0.4, -0.2], [0.4, -0.1])]
        for k, (q, q_imp) in enumerate(samples):
            h = Header()
            h.stamp.nanosec = k * 1_000_000
            js.publish(JointState(header=h, name=["elbow", "wrist"], position=q,
                                  velocity=[0.0, 0.0], effort=[0.0, 0.0]))
            cs.publish(ControllerState(header=h, name=["elbow", "wrist"], position_impedance=q_imp,
                                       rejected=k == 5))
        t.spin_until(lambda: scores and scores[-1].final, 30, "the final score")
        final = scores[-1]
        # samples 1 (NaN q) and 2 (short q_imp) are unusable: counted, not scored; sample 5
        # was rejected by the controller (zero command): scored as it happened, counted;
        # the run of 6 samples ends with its final score (issue #12 item 6)
        assert [j.samples for j in final.joints] == [4, 4]
        assert (final.unscored_samples, final.rejected_samples) == (2, 1)
        assert final.joints[0].xi_max_deg == pytest.approx(math.degrees(0.1))
        assert final.joints[1].xi_max_deg == pytest.approx(math.degrees(0.1))
        assert ev.proc.poll() is None
    finally:
        t.close()
        ev.stop()
    assert "non-finite value" in ev.output and "expected 2 values" in ev.output
    assert "Traceback" not in ev.output
