"""Parameter tables, scenario files and metrics: pure Python, no DDS."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from telerehab_common.spec import ParamError, ParamSpec, check_value, flatten, resolve
from telerehab_common.timing import SampleGrid
from telerehab_eval.metrics import TrackingScore
from telerehab_launch.launcher.plan import RunOptions, prepare
from telerehab_launch.scenario import ScenarioError, available, load, parse_set


def test_check_value_kinds_and_ranges():
    f = ParamSpec("x", 1.0, "", low=0.0, high=2.0)
    assert check_value(f, 2) == 2.0
    for bad in (-0.1, 2.5, math.nan, "1", True):
        with pytest.raises(ParamError):
            check_value(f, bad)
    arr = ParamSpec("v", [1.0, 2.0], "", low=0.0, length=2)
    assert check_value(arr, [0, 3]) == [0.0, 3.0]
    with pytest.raises(ParamError, match="expected 2 values"):
        check_value(arr, [1.0])
    with pytest.raises(ParamError, match=r"v\[1\]"):
        check_value(arr, [1.0, -1.0])
    s = ParamSpec("s", "a", "", choices=("a", "b"))
    with pytest.raises(ParamError, match="not one of a, b"):
        check_value(s, "c")
    with pytest.raises(ParamError, match="unknown parameter 'y'"):
        resolve([f], {"y": 1})


def test_flatten_matches_ros_naming():
    assert flatten({"a": {"b": 1, "c": {"d": [1, 2]}}, "e": "x"}) == {"a.b": 1, "a.c.d": [1, 2], "e": "x"}


def test_parse_set():
    assert parse_set("master_plant.noise.std:=0.1") == ("master_plant", "noise.std", 0.1)
    assert parse_set("/**.duration:=5") == ("/**", "duration", 5)
    assert parse_set("n.v:=[1, 2]") == ("n", "v", [1, 2])
    for bad in ("n.v=1", "v:=1", ".v:=1"):
        with pytest.raises(ScenarioError):
            parse_set(bad)


@pytest.mark.parametrize("text, value", [
    ("1e-3", 0.001), ("1E-3", 0.001), ("-1e-3", -0.001), ("1e3", 1000.0), ("1.5e3", 1500.0),
    ("-.5", -0.5), ("+1.5e+3", 1500.0), ("1_000e-3", "1_000e-3"), ("[1e-3, 2e-3]", [0.001, 0.002]),
    ("[8.0, 1e-3]", [8.0, 0.001]),
    # what YAML reads itself is unchanged; quoted and non-number strings stay strings
    ("0.002", 0.002), ("5", 5), (".inf", math.inf), ("true", True), ("'1e-3'", "1e-3"),
    ('"1e-3"', "1e-3"), ("htr", "htr"), ("1e", "1e"), ("e3", "e3"), ("1e-3x", "1e-3x"),
    ("08", 8.0), ("1.2.3", "1.2.3"), ("[a, '2e-3']", ["a", "2e-3"]),
])
def test_parse_set_reads_float_literals_as_floats(text, value):
    """YAML 1.1 leaves 1e-3 (no dot) a string: rcl's rule (strtod) reads a double, also in
    a list; 08 is a double to strtod, 1_000e-3 a string (no underscores in C)."""
    got = parse_set(f"/**.period:={text}")[2]
    assert got == value and type(got) is type(value)
    if isinstance(value, list):
        assert [type(x) for x in got] == [type(x) for x in value]


def test_set_with_an_exponent_reaches_the_nodes():
    """--set '/**.period:=1e-3' and a list with exponents validate (ParamSpec wants numbers)."""
    _, values = prepare(RunOptions(scenario="qube-single", sets=[
        "/**.period:=1e-3", "master_controller.arii.kp:=[2.5e1]"]))
    assert values["master_plant"]["period"] == 0.001
    assert values["master_controller"]["arii.kp"] == [25.0]


@pytest.mark.parametrize("name", sorted(available()))
def test_every_scenario_validates_and_round_trips(name):
    sc, values = prepare(RunOptions(scenario=name))
    assert values["master_plant"]["testbed"] in ("qube", "exo")
    for method in ("arii", "rbfnn"):
        prepare(RunOptions(scenario=name, controller=method))
    doc = yaml.safe_load(sc.to_yaml())
    assert all("ros__parameters" in body for body in doc.values())
    assert set(doc) == {"telerehab", "/**", *sc.nodes}
    assert doc["master_plant"]["ros__parameters"]["expected_nodes"][-1] == "telerehab_launcher"


def test_overrides_reach_the_right_node():
    sc, values = prepare(RunOptions(scenario="exo-single", controller="rbfnn", seed=9, duration=3.0,
                                    sets=["master_controller.rbfnn.kp:=[1.0, 2.0]"]))
    assert values["master_controller"]["rbfnn.kp"] == [1.0, 2.0]
    assert values["master_plant"]["seed"] == 9 and values["evaluator"]["seed"] == 9
    assert all(values[n]["duration"] == 3.0 for n in sc.nodes)
    assert values["evaluator"]["controller"] == "rbfnn"


def test_unknown_scenario_names_the_available_ones():
    with pytest.raises(ScenarioError, match="available: .*qube-single"):
        load("nope")


def test_sample_grid_is_exact():
    g = SampleGrid.of(1_700_000_000_123_000_000, 0.001)
    for k in (0, 1, 999, 150_000):
        assert g.tick(g.stamp(k)) == k
        assert g.tick(g.stamp(k) + 400_000) == k      # nearest sample
    assert g.steps(150.0) == 150_000


def test_tracking_score_against_numpy():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(500, 2))
    q_imp = rng.normal(size=(500, 2))
    s = TrackingScore(["a", "b"])
    for a, b in zip(q, q_imp):
        s.update(a, b)
    res = s.result()
    xi = q - q_imp
    for i, m in enumerate(res):
        assert m.xi_max_deg == pytest.approx(np.degrees(np.abs(xi[:, i]).max()), rel=1e-12)
        assert m.xi_rmse_deg == pytest.approx(np.degrees(np.sqrt((xi[:, i] ** 2).mean())), rel=1e-12)
        assert m.q_imp_max_deg == pytest.approx(np.degrees(q_imp[:, i].max()), rel=1e-12)
        assert m.samples == 500


def test_telepresence_score_regions_and_metrics():
    from telerehab_eval.metrics import TelepresenceScore
    s = TelepresenceScore(["j"], [1.0], threshold_rad=0.01)
    # before E nothing counts; F starts when q_imp has moved more than 0.01 rad from its E value
    data = [(0.5, 0.0, 1.0, 0.0), (1.0, 0.5, 1.0, -0.2), (1.1, 0.505, 1.0, -0.5),
            (1.2, 0.52, 1.0, -0.9), (1.3, 0.6, 1.2, -1.0)]
    for t, q_imp, p, r in data:
        s.update(t, [q_imp], [p], [r])
    res = s.result()[0]
    assert res["region_e_start_s"] == 1.0 and res["region_f_start_s"] == 1.2
    assert res["tp_samples"] == 2
    assert res["tp_max_nm"] == pytest.approx(0.2)
    assert res["tp_rmse_nm"] == pytest.approx(math.sqrt((0.1**2 + 0.2**2) / 2))


def test_the_feedback_torque_is_recorded_only_when_the_channel_publishes_it():
    """A bag holds no empty topic: /slave/feedback_torque only with channel.feedback on; a
    single system records no slave topic; a recorder topic list that is set wins."""
    sc, _ = prepare(RunOptions(scenario="qube-tele"))
    assert "/slave/reference" in sc.get("recorder", "topics")
    assert "/slave/feedback_torque" not in sc.get("recorder", "topics")
    sc, _ = prepare(RunOptions(scenario="qube-tele", sets=["channel.feedback:=true"]))
    assert "/slave/feedback_torque" in sc.get("recorder", "topics")
    sc, _ = prepare(RunOptions(scenario="qube-single"))
    assert not any(t.startswith("/slave/") for t in sc.get("recorder", "topics"))
    sc, _ = prepare(RunOptions(scenario="qube-tele", sets=["recorder.topics:=[/clock]"]))
    assert sc.get("recorder", "topics") == ["/clock"]
