"""Fault cases of issue #12 at the level of the pure laws (no DDS): graph identity, the
plant's torque and range limits, the impedance model over long gaps, the controller's
reference check, and the scoring of rejected and unusable samples."""
from __future__ import annotations

import math

import numpy as np
import pytest

from telerehab_common.identity import (LOOP_PUBLISHERS, PUBLISHED_WITH, SoleSource,
                                       StartCheck, publisher_fault, topics_of)
from telerehab_control.impedance import ImpedanceModel
from telerehab_eval.metrics import BAD, RunScore, SampleJoin, TelepresenceScore
from telerehab_plant.plants import JointLimits, SlavePlant
from telerehab_plant.dynamics import QubeParams
from telerehab_plant.sensor import SensorNoise

from test_controller import make_controller, ref
from test_impedance import analytic_step


# ------------------------------------------------------------------ graph identity
def test_the_expected_publisher_alone_is_no_fault():
    """One publisher with the node name of docs/topics.md passes, also namespaced."""
    assert publisher_fault("/master/command", ["/master_controller"]) is None
    assert publisher_fault("/master/command", ["/lab/master_controller"]) is None
    assert publisher_fault("/master/command", []) is None            # gone: the watchdogs' case
    assert publisher_fault("/not/a/loop/topic", ["/anyone", "/else"]) is None


def test_a_stray_publisher_is_named():
    """A publisher of another name is a fault that names it."""
    why = publisher_fault("/master/command", ["/master_controller", "/rogue_tool"])
    assert "node 'rogue_tool'" in why and "/master/command" in why


def test_a_second_graph_is_two_publishers_of_one_name():
    """Two graphs on one domain show every loop topic twice with the same node name."""
    why = publisher_fault("/master/joint_states", ["/master_plant", "/master_plant"])
    assert "2 publishers, 2 of them named master_plant" in why and "another graph" in why


def test_a_publisher_not_yet_discovered_is_counted_not_named():
    """Fast DDS reports a publisher before its node name: alone it is no fault (yet), next
    to the expected one it is a second publisher."""
    unknown = "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"
    assert publisher_fault("/clock", [unknown]) is None
    assert "2 publishers, 1 of them named master_plant" in publisher_fault(
        "/clock", ["/master_plant", unknown])
    assert publisher_fault("/clock", ["/master_plant", unknown], wait_for_names=True) is None


def test_a_device_topic_message_counts_only_from_its_one_named_source():
    """Issue #33 item 1: a Joy message commands torque only while exactly one publisher is
    matched and the graph names it the configured node; the graph is asked again when the
    count changes and, while unclear, at most every ``recheck`` s."""
    graph, asked, now = [["/joy_node"]], [], [0.0]

    def names():
        asked.append(now[0])
        return graph[0]

    src = SoleSource("/joy", "joy_node", names, recheck=0.1, clock=lambda: now[0])
    assert src.fault(1) is None and src.fault(1) is None and len(asked) == 1
    assert "2 publishers on /joy" in src.fault(2)
    graph[0] = ["/rogue"]
    assert "not joy_node: node 'rogue'" in src.fault(1)           # count changed: asked
    graph[0] = ["/_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"]
    now[0] = 0.05
    assert "not joy_node" in src.fault(1)                          # unclear: cached
    now[0] = 0.2
    assert "not known as joy_node yet" in src.fault(1)
    graph[0] = ["/joy_node"]
    now[0] = 0.35
    assert src.fault(1) is None
    assert "0 publishers" in src.fault(0)
    assert SoleSource("/joy", None, names).fault(1) is None        # no name: count only
    assert "2 publishers" in SoleSource("/joy", None, names).fault(2)


def test_every_loop_topic_has_one_publisher_node():
    assert LOOP_PUBLISHERS["/master/command"] == "master_controller"
    assert LOOP_PUBLISHERS["/slave/therapist_torque"] == "therapist"
    assert all(t.startswith("/") and n for t, n in LOOP_PUBLISHERS.items())


def test_a_topic_published_only_with_a_parameter_follows_that_parameter():
    nodes = ("channel", "slave_plant")
    params = {("channel", "feedback"): False}
    def lookup(node, name, default):
        return params.get((node, name), default)
    assert set(PUBLISHED_WITH) <= set(LOOP_PUBLISHERS)
    off = topics_of(nodes, LOOP_PUBLISHERS, lookup)
    assert "/slave/feedback_torque" not in off and "/slave/reference" in off
    params[("channel", "feedback")] = True
    assert "/slave/feedback_torque" in topics_of(nodes, LOOP_PUBLISHERS, lookup)
    # without a lookup every topic of the nodes is theirs (the graph guard's view)
    assert "/slave/feedback_torque" in topics_of(nodes)


def test_start_check_takes_one_run():
    """The node's run is accepted (again when re-delivered); any other start is a fault."""
    check = StartCheck("abc")
    assert check.check(10, "abc") is None and check.check(10, "abc") is None
    assert "second /telerehab/start" in check.check(20, "xyz")
    other = StartCheck("abc")
    assert "another run" in other.check(10, "xyz")
    anyone = StartCheck("")
    assert anyone.check(5, "r1") is None
    assert "two runs" in anyone.check(5, "r2")


# ------------------------------------------------------------------ plant limits
def _qube_slave(human_max=5.0):
    limits = JointLimits(np.array([5.0]), np.array([-3.1416]), np.array([3.1416]),
                         position_tolerance=0.2, human_torque_max=np.array([human_max]))
    return SlavePlant(limits, SensorNoise(enabled=False), qube=QubeParams(10.0, 0.5, 0.13, 0.15, 0.01))


def test_therapist_torque_is_clipped_to_the_plant_limit():
    """A finite but absurd therapist torque (1e9 N m) is applied as the limit, and said."""
    plant = _qube_slave()
    assert plant.set_therapist_torque([1e9]) is True
    np.testing.assert_array_equal(plant.tau_t, [5.0])
    assert plant.set_therapist_torque([-2.0]) is False
    np.testing.assert_array_equal(plant.tau_t, [-2.0])
    assert plant.set_therapist_torque([math.nan]) is True
    np.testing.assert_array_equal(plant.tau_t, [0.0])


def test_clipped_therapist_keeps_the_slave_in_its_stops():
    """Held at 1e9 N m for 5 s, the slave stays within its hard stops + tolerance (before
    the limit it went to -615 198 rad)."""
    plant = _qube_slave()
    for _ in range(5000):
        plant.set_therapist_torque([1e9])
        plant.step(np.array([-5.0]), 1e-3)
    q = plant.measure_position()
    assert plant.limits.range_fault(q) == ""
    assert -3.1416 - 0.2 <= q[0] <= -3.1416 + 0.01


def test_range_fault_names_the_joint():
    lim = JointLimits(np.array([1.0, 1.0]), np.array([0.0, -1.0]), np.array([1.0, 1.0]),
                      position_tolerance=0.1)
    assert lim.range_fault(np.array([1.05, 0.0])) == ""
    why = lim.range_fault(np.array([0.5, -1.2]))
    assert why.startswith("joint 2 at -68.8 deg is beyond its hard stops")


# ------------------------------------------------------------------ impedance over long gaps
@pytest.mark.parametrize("dt", [0.001, 0.02, 0.07, 0.3])
def test_impedance_model_matches_the_closed_form_for_any_dt(dt):
    """(5.5) with the QUBE's J, B, K, stepped with dt up to 0.3 s (a realtime loop that
    skipped samples; RK4 alone diverges from dt ~ 0.06 s), follows the analytic step
    response."""
    j, b, k, tau = 0.013, 0.667, 2.667, 0.8
    model = ImpedanceModel([j], [b], [k])
    t = 0.0
    for _ in range(int(round(3.0 / dt))):
        model.step([tau], dt)
        t += dt
    want, _ = analytic_step(j, b, k, tau, t)
    assert model.position[0] == pytest.approx(want, abs=1e-4)


def test_impedance_model_keeps_one_substep_at_the_control_period():
    """At 1 ms the model takes one RK4 step, as before (the published digits stand)."""
    assert ImpedanceModel([0.013], [0.667], [2.667]).max_step > 0.001


# ------------------------------------------------------------------ controller reference
def test_impedance_reference_leaving_the_range_is_a_fault():
    """A tau_net that drives q_d,imp out of the software range latches a fault with zero
    command, naming the reference, while q itself is still inside."""
    ctl = make_controller("arii")
    step = None
    for _ in range(3000):
        step = ctl.update(np.array([0.5, 0.0]), np.zeros(2), ref(), np.zeros(2),
                          np.array([-50.0, 0.0]), 1e-3)
        if step.fault:
            break
    assert "impedance reference q_d,imp of joint 1" in step.fault
    np.testing.assert_array_equal(step.command, np.zeros(2))


# ------------------------------------------------------------------ scoring
def test_rejected_and_unusable_samples_are_counted_and_the_run_ends():
    """A rejected sample is scored with its held q_d,imp and counted; an unusable one is
    counted, not scored; both count towards the end of the run."""
    join = SampleJoin(("q", "q_imp"))
    score = RunScore(["j"])
    samples = [(np.array([0.1]), (np.array([0.1]), False)),
               (np.array([0.2]), (np.array([0.1]), True)),
               (BAD, (np.array([0.1]), False)),
               (np.array([0.3]), (BAD, False))]
    for k, (q, q_imp) in enumerate(samples):
        assert join.add(k, "q", q) is None
        score.update(k * 1e-3, join.add(k, "q_imp", q_imp))
    assert (score.count, score.tracking.count, score.rejected, score.unscored) == (4, 2, 1, 2)
    assert score.tracking.result()[0].xi_max_deg == pytest.approx(math.degrees(0.1))
    assert join.add(0, "q", np.array([9.0])) is None and join.duplicates == 1


def test_region_e_is_nan_until_the_run_reaches_it():
    """JointScore promises NaN for a region E the run never reached."""
    tp = TelepresenceScore(["j"], [1.0])
    tp.update(0.5, [0.0], [0.0], [0.0])
    assert tp.result()[0]["region_e_start_s"] is None
    tp.update(1.0, [0.0], [0.0], [0.0])
    assert tp.result()[0]["region_e_start_s"] == 1.0


def test_future_stamp_is_refused_beyond_the_horizon():
    """A stamp more than the horizon ahead of the clock is an InputError of kind 'future'."""
    from telerehab_common.checks import InputError, future_stamp
    future_stamp(1_500, 1_000, 1_000, "/x")               # within: nothing
    with pytest.raises(InputError, match="stamp from the future") as err:
        future_stamp(100 * 10**9, 0, 10**9, "/master/joint_states")
    assert err.value.kind == "future"
