"""Bilateral nodes one at a time, the test playing their peers: torque synthesis, the
slave plant and the slave controller (issue #3)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from harness import NodeProcess, REPO, PeerNode
from telerehab_common.ros.qos import LATCHED_QOS, SAMPLE_QOS
from telerehab_common.spec import resolve
from telerehab_control.config import SYNTHESIS_PARAMS, build_synthesis
from telerehab_launch.scenario import load
from telerehab_msgs.msg import ControllerState, JointTorque, SiteMotion

SCENARIO = REPO / "scripts" / "telerehab_launch" / "config"
MS = 1_000_000


def _header(k: int) -> Header:
    h = Header()
    h.stamp.sec, h.stamp.nanosec = divmod(k * MS, 1_000_000_000)
    return h


def _synthesis(domain_id, *overrides):
    # node-scoped -p (NODE:NAME:=VALUE): a node's own section of the file beats a global -p
    args = []
    for o in overrides:
        args += ["-p", f"synthesis:{o}"]
    return NodeProcess("telerehab_control", "synthesis", domain_id,
                       ["-r", "__node:=synthesis", "--params-file", str(SCENARIO / "exo-tele.yaml"),
                        *args])


def _synthesis_peer(t: PeerNode):
    out = t.collect(JointTorque, "/master/tau_net", SAMPLE_QOS)
    return (out, *t.connect((Header, "/telerehab/start", LATCHED_QOS),
                            (JointTorque, "/master/human_torque", SAMPLE_QOS),
                            (JointTorque, "/master/tau_refl", SAMPLE_QOS)))


@pytest.mark.parametrize("strategy", ["direct", "scaled", "htr"])
def test_synthesis_node_equals_the_law_sample_by_sample(domain_id, strategy):
    """Lockstep: tau_net of sample k from tau_p(k) and tau_refl(k), exactly as the law gives
    it; tau_refl ignored before each joint's bilateral start; bad tau_p gives zero."""
    node = _synthesis(domain_id, f"strategy:={strategy}", "bilateral_start:=[0.01, 0.03]",
                      "psi:=[0.02, 0.02]")
    t = PeerNode(domain_id)
    try:
        out, start, tau_p, refl = _synthesis_peer(t)
        start.publish(Header())
        rng = np.random.default_rng(7)
        # the law the node should run: the scenario's synthesis section with the overrides
        sc = load("exo-tele")
        for name, value in [("strategy", strategy), ("psi", [0.02, 0.02])]:
            sc.set("synthesis", name, value)
        law = build_synthesis(resolve(SYNTHESIS_PARAMS, sc.values_for("synthesis"), "synthesis"))
        expected = []
        names = ["elbow", "wrist"]
        for k in range(60):
            p = np.array([1.0, 0.5]) + 0.01 * rng.standard_normal(2)
            r = -np.array([1.0, 0.5]) * min(1.0, k / 40) + 0.01 * rng.standard_normal(2)
            if k == 45:
                p[0] = math.nan                      # bad tau_p: zero tau_net, law not called
                expected.append([0.0, 0.0])
            else:
                gated = np.where(k * 0.001 >= np.array([0.01, 0.03]), r, 0.0)
                expected.append(law.update(p, gated, 0.001).tolist())
            n = len(out)
            # tau_refl first for odd samples: the join must not depend on arrival order
            pubs = [(refl, r), (tau_p, p)] if k % 2 else [(tau_p, p), (refl, r)]
            for pub, v in pubs:
                pub.publish(JointTorque(header=_header(k), role="x", name=names, torque=v.tolist()))
            t.spin_until(lambda: len(out) > n, 10, f"tau_net of sample {k}")
        got = [list(m.torque) for m in out]
        assert [m.header.stamp.nanosec for m in out] == [k * MS for k in range(60)]
        assert got == expected
    finally:
        t.close()
        node.stop()
    assert "Traceback" not in node.output


def test_synthesis_falls_back_to_tau_p_when_the_channel_stops(domain_id):
    """Realtime: a tau_refl older than refl_timeout is taken as zero (tau_net = tau_p for
    the direct law), logged once, and used again when it comes back."""
    node = _synthesis(domain_id, "mode:=realtime", "strategy:=direct",
                      "bilateral_start:=[0.0, 0.0]", "refl_timeout:=0.1")
    t = PeerNode(domain_id)
    try:
        out, start, tau_p, refl = _synthesis_peer(t)
        start.publish(Header())
        names = ["elbow", "wrist"]
        k = [0]

        def step(with_refl: bool):
            k[0] += 1
            n = len(out)
            if with_refl:
                refl.publish(JointTorque(header=_header(k[0]), name=names, torque=[-0.4, -0.2]))
            tau_p.publish(JointTorque(header=_header(k[0]), name=names, torque=[1.0, 0.5]))
            t.spin_until(lambda: len(out) > n, 10, "tau_net")
            return list(out[-1].torque)

        t.spin_until(lambda: step(True) == pytest.approx([0.6, 0.3]), 10, "tau_refl to be used")
        # the channel stops: after refl_timeout tau_net is tau_p
        t.spin_until(lambda: step(False) == [1.0, 0.5], 10, "the fallback to tau_p")
        t.spin_until(lambda: step(True) == pytest.approx([0.6, 0.3]), 10, "tau_refl to be back")
    finally:
        t.close()
        node.stop()
    assert "tau_net falls back to tau_p" in node.output and "is back" in node.output


def test_slave_plant_steps_with_command_and_therapist_torque(domain_id):
    """Lockstep: the slave plant integrates sample k only when both its command and the
    therapist torque of sample k are in; it reads the therapist torque on its sensor."""
    plant = NodeProcess("telerehab_plant", "slave_plant", domain_id,
                        ["-r", "__node:=slave_plant", "--params-file", str(SCENARIO / "qube-tele.yaml"),
                         "-p", "noise.enabled:=false"])
    t = PeerNode(domain_id)
    try:
        states, torques = [], []
        t.node.create_subscription(JointState, "/slave/joint_states", states.append, SAMPLE_QOS)
        t.node.create_subscription(JointTorque, "/slave/human_torque", torques.append, SAMPLE_QOS)
        start = t.node.create_publisher(Header, "/telerehab/start", LATCHED_QOS)
        cmd = t.node.create_publisher(JointTorque, "/slave/command", SAMPLE_QOS)
        tt = t.node.create_publisher(JointTorque, "/slave/therapist_torque", SAMPLE_QOS)
        t.spin_until(lambda: start.get_subscription_count(), 30, "the slave plant")
        start.publish(Header())
        t.spin_until(lambda: states, 30, "sample 0")
        cmd.publish(JointTorque(header=states[0].header, name=["joint1"], torque=[0.3]))
        # no therapist torque yet: the plant must wait (sample 1 does not come)
        t.spin_until(lambda: tt.get_subscription_count(), 10, "the therapist subscription")
        for _ in range(20):
            t.executor.spin_once(timeout_sec=0.01)
        assert len(states) == 1
        tt.publish(JointTorque(header=states[0].header, name=["joint1"], torque=[-0.2]))
        t.spin_until(lambda: len(states) == 2 and len(torques) == 2, 10, "sample 1")
        assert torques[1].torque[0] == pytest.approx(-0.2)       # tau_t on the sensor
        assert torques[1].role == "therapist"
        assert states[1].effort[0] == pytest.approx(0.3)
        assert states[1].velocity[0] > 0.0          # u - tau_t = 0.5 > friction pushes it up
    finally:
        t.close()
        plant.stop()
    assert "Traceback" not in plant.output


def test_slave_controller_holds_then_tracks_the_master_motion(domain_id):
    """Until master motion arrives the slave holds its first position; then it tracks the
    SiteMotion of the same sample; a NaN motion keeps the last good one."""
    ctrl = NodeProcess("telerehab_control", "controller", domain_id,
                       ["-r", "__node:=slave_controller", "--params-file",
                        str(SCENARIO / "qube-tele.yaml")])
    t = PeerNode(domain_id)
    try:
        states = t.collect(ControllerState, "/slave/controller_state", SAMPLE_QOS)
        start, js, tau, ref = t.connect((Header, "/telerehab/start", LATCHED_QOS),
                                        (JointState, "/slave/joint_states", SAMPLE_QOS),
                                        (JointTorque, "/slave/human_torque", SAMPLE_QOS),
                                        (SiteMotion, "/slave/reference", SAMPLE_QOS))
        start.publish(Header())
        motions = [None, None, (0.5, 0.1), (math.nan, 0.0), (0.6, 0.2)]
        for k, m in enumerate(motions):
            n = len(states)
            h = _header(k)
            js.publish(JointState(header=h, name=["joint1"], position=[0.05], velocity=[0.0]))
            tau.publish(JointTorque(header=h, name=["joint1"], torque=[0.0]))
            msg = SiteMotion(header=h, name=["joint1"])
            if m is not None:
                msg.position, msg.velocity, msg.desired_position = [m[0]], [m[1]], [m[0]]
            ref.publish(msg)
            t.spin_until(lambda: len(states) > n, 10, f"controller state {k}")
        desired = [(s.position_desired[0], s.velocity_desired[0]) for s in states]
        assert desired == [(0.05, 0.0), (0.05, 0.0), (0.5, 0.1), (0.5, 0.1), (0.6, 0.2)]
        assert all(list(s.tau_net) == [0.0] for s in states)        # no impedance on the slave
    finally:
        t.close()
        ctrl.stop()
    assert "rejected /slave/reference" in ctrl.output
    assert "Traceback" not in ctrl.output
