"""ROS-free parts of the two-site launcher: node split, network settings, handshake
comparison, clock probe and peer liveness."""
from __future__ import annotations

import pytest

from telerehab_common.checks import PeerWatch
from telerehab_launch.launcher.plan import RunOptions, prepare
from telerehab_launch.site import (ClockProbe, SiteError, SiteOptions, compare,
                                   shared_hash)

NODES = ["master_plant", "master_controller", "reference", "synthesis", "channel",
         "slave_plant", "slave_controller", "therapist", "evaluator", "recorder"]


def test_each_site_starts_its_nodes_and_the_channel_where_asked():
    assert SiteOptions("master").nodes(NODES) == [
        "master_plant", "master_controller", "reference", "synthesis", "channel", "evaluator",
        "recorder"]
    assert SiteOptions("slave").nodes(NODES) == ["slave_plant", "slave_controller", "therapist"]
    assert "channel" in SiteOptions("slave", channel="slave").nodes(NODES)


def test_default_stays_on_the_host_and_peers_force_udp():
    env = SiteOptions("master").env()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_STATIC_PEERS"] == ""
    assert "FASTDDS_BUILTIN_TRANSPORTS" not in env
    env = SiteOptions("master", peers=["10.0.0.2"]).env()
    assert env["ROS_STATIC_PEERS"] == "10.0.0.2" and env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert SiteOptions("slave", discovery="subnet").env()["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    with pytest.raises(SiteError, match="--peer"):
        SiteOptions("master", peers=["a b"]).check()


def test_compare_names_the_first_difference():
    mine = {"scenario": "qube-tele", "testbed": "qube", "joints": 1, "mode": "lockstep",
            "params_hash": "aa"}
    assert compare(mine, dict(mine), "slave") is None
    assert "joint count mismatch" in compare(mine, dict(mine, joints=2), "slave")
    assert "parameter mismatch" in compare(mine, dict(mine, params_hash="bb"), "slave")


def test_hash_ignores_local_settings_only():
    a = {"master_plant": {"period": 0.001, "thread_priority": 50, "expected_nodes": ["x"]},
         "recorder": {"output": "/here"}}
    b = {"master_plant": {"period": 0.001, "thread_priority": 0, "expected_nodes": []},
         "recorder": {"output": "/there"}}
    assert shared_hash(a) == shared_hash(b)
    assert shared_hash(a) != shared_hash({"master_plant": {"period": 0.002}})


def test_clock_probe_recovers_offset_and_round_trip():
    probe = ClockProbe()
    offset, oneway = 3_000_000, 500_000          # peer 3 ms ahead, 0.5 ms each way
    for i in range(20):
        t1 = 10**12 + i * 10**8
        t2 = t1 + oneway + offset
        t3 = t2 + 1_000_000                       # the peer answers 1 ms later
        t4 = t3 - offset + oneway
        probe.add(t1, t2, t3, t4)
    s = probe.summary()
    assert s["rtt_p50_ms"] == pytest.approx(1.0)
    assert s["peer_clock_offset_ms"] == pytest.approx(3.0)


def test_peer_watch_lost_and_back():
    w = PeerWatch(0.5)
    assert w.check(0.0) is None                   # never heard: nothing to lose
    w.heard(1.0)
    assert w.check(1.4) is None and w.check(1.6) == "lost" and w.lost
    assert w.check(2.0) is None                   # reported once
    assert w.heard(3.0) == "back" and not w.lost
    assert [e["event"] for e in w.events] == ["lost", "back"]


def test_the_master_plant_awaits_the_recorder_on_every_plant_topic():
    plants = ["/master/joint_states", "/master/human_torque", "/slave/joint_states",
              "/slave/human_torque"]
    for site in (None, SiteOptions("master")):
        _, v = prepare(RunOptions(scenario="qube-tele", site=site))
        assert (v["master_plant"]["recorder_node"], v["master_plant"]["recorded_topics"]) == (
            "recorder", plants)
        assert v["slave_plant"]["recorded_topics"] == plants[2:]
    # a slave site cannot know whether the master site records: its plant waits for no one
    _, v = prepare(RunOptions(scenario="qube-tele", site=SiteOptions("slave")))
    assert v["slave_plant"]["recorder_node"] == ""
    _, v = prepare(RunOptions(scenario="qube-single", record=False))
    assert v["master_plant"]["recorder_node"] == ""


def test_the_plants_await_the_runs_view_and_named_observers_on_their_samples():
    """`telerehab run --view` (RunOptions.observers) or observer_nodes given to a plant with
    --set (for both plants): the master plant waits for them on both plants' topics, the slave plant on its
    own, as for the recorder (a view started before the run then misses no first sample to
    discovery); a single system's plant only on the topics it publishes; none: no wait."""
    plants = ["/master/joint_states", "/master/human_torque", "/slave/joint_states",
              "/slave/human_torque"]
    _, v = prepare(RunOptions(scenario="qube-tele", observers=["view"]))
    assert (v["master_plant"]["observer_nodes"], v["master_plant"]["observed_topics"]) == (
        ["view"], plants)
    assert (v["slave_plant"]["observer_nodes"], v["slave_plant"]["observed_topics"]) == (
        ["view"], plants[2:])
    _, v = prepare(RunOptions(scenario="qube-single", observers=["view"],
                              sets=["master_plant.observer_nodes:=[logger]"]))
    assert (v["master_plant"]["observer_nodes"], v["master_plant"]["observed_topics"]) == (
        ["logger", "view"], plants[:2])
    _, v = prepare(RunOptions(scenario="qube-tele", sets=["master_plant.observer_nodes:=[view]"]))
    assert v["slave_plant"]["observer_nodes"] == ["view"]         # given once, both plants
    _, v = prepare(RunOptions(scenario="qube-tele"))
    assert [x for x in v["master_plant"]["observer_nodes"] if x] == []


def test_a_mismatching_peer_of_a_running_site_is_named_once():
    """SiteLink._ignore: the first stray peer is logged with its reason, later ones not."""
    from types import SimpleNamespace

    from telerehab_launch.site import SiteLink
    lines = []
    link = SimpleNamespace(ignored=False, opts=SimpleNamespace(peer_role="slave"),
                           log=lines.append)
    SiteLink._ignore(link, "scenario: qube-tele here, exo-tele there")
    SiteLink._ignore(link, "testbed differs")
    assert link.ignored
    assert lines == ["ignoring a slave site that does not match: scenario: qube-tele here, "
                     "exo-tele there"]
