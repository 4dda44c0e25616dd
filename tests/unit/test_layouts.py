"""Process layouts of the launcher (pure: which nodes share which process)."""
from __future__ import annotations

from telerehab_launch.launcher.layout import default_layout, process_groups
from telerehab_launch.scenario import load


def test_auto_is_one_process_in_lockstep_and_one_per_site_in_realtime():
    assert default_layout("auto", "lockstep") == "one"
    assert default_layout("auto", "realtime") == "site"
    for given in ("none", "site", "one", "all"):
        assert default_layout(given, "realtime") == given


def test_site_layout_puts_each_node_in_its_site_process_once():
    nodes = list(load("qube-tele").nodes) + ["recorder"]
    groups = dict(process_groups(nodes, "site"))
    assert set(groups) == {"master_site", "slave_site"}
    assert set(groups["slave_site"]) == {"slave_plant", "slave_controller", "therapist"}
    assert "channel" in groups["master_site"] and "recorder" in groups["master_site"]
    assert sorted(n for g in groups.values() for n in g) == sorted(nodes)
    moved = dict(process_groups(nodes, "site", channel_site="slave"))
    assert "channel" in moved["slave_site"] and "channel" not in moved["master_site"]


def test_with_the_master_sites_relay_the_recorder_is_a_process_of_its_own():
    nodes = list(load("qube-tele").nodes) + ["recorder", "master_record_relay", "record_relay"]
    groups = dict(process_groups(nodes, "site"))
    assert set(groups) == {"master_site", "slave_site", "recorder"}
    assert groups["recorder"] == ["recorder"]
    assert "master_record_relay" in groups["master_site"]
    assert "record_relay" in groups["slave_site"]
    assert sorted(n for g in groups.values() for n in g) == sorted(nodes)


def test_other_layouts():
    nodes = list(load("qube-single").nodes) + ["recorder"]
    assert process_groups(nodes, "none") == [(n, [n]) for n in nodes]
    assert process_groups(nodes, "one") == [("graph", nodes)]
    assert process_groups(nodes, "all") == []
    # a single system has no slave site: its site layout is one process
    assert process_groups(nodes, "site") == [("master_site", nodes)]
