"""Parameter files typed as rcl types them (telerehab_common.param_file)."""
from __future__ import annotations

import math

import pytest

from telerehab_common.param_file import ParamFileError, dump_params, parse_params, scalar_value
from telerehab_eval.offline import load_params
from telerehab_launch.scenario import ScenarioError, load, parse_set

# (text, value): rcl's answer for each (tests/integration/test_param_file_rcl.py asks rcl)
SCALARS = [("1e-3", 0.001), (".5", 0.5), ("1.0e+3", 1000.0), ("-.5", -0.5), ("08", 8.0),
           ("0x1f", 31), ("017", 15), ("-3", -3), ("null", "null"), ("~", "~"),
           ("1_000", "1_000"), ("1:30", "1:30"), ("yes", True), ("Off", False),
           ("y", True), ("1e400", "1e400"), ("9223372036854775808", 9223372036854775808.0),
           ("0x1p3", 8.0), (".inf", math.inf), ("-.INF", -math.inf), ("inf", math.inf),
           ("htr", "htr")]


@pytest.mark.parametrize("text, value", SCALARS)
def test_a_plain_scalar_gets_rcls_type(text, value):
    got = scalar_value(text)
    assert type(got) is type(value) and got == value


def test_quoted_is_a_string_and_nan_is_a_double():
    assert scalar_value("1e-3", quoted=True) == "1e-3"
    assert math.isnan(scalar_value(".nan")) and math.isnan(scalar_value("nan"))


def _scenario(tmp_path, body: str):
    path = tmp_path / "mine.yaml"
    path.write_text("telerehab:\n  ros__parameters:\n    nodes: [master_plant]\n"
                    "master_plant:\n  ros__parameters:\n" + body)
    return path


def test_a_scenario_with_exponents_and_leading_dots_loads_doubles(tmp_path):
    """`period: 1e-3`, `.5`, `1.0e+3` are doubles, as the nodes get them from rcl."""
    sc = load(str(_scenario(tmp_path, "    period: 1e-3\n    duration: 1.0e+3\n"
                                      "    gain: .5\n    name: '1e-3'\n")))
    assert sc.params["master_plant"] == {"period": 0.001, "duration": 1000.0, "gain": 0.5,
                                         "name": "1e-3"}


@pytest.mark.parametrize("body, line, match", [
    ("    a: [1, 2.5]\n", 6, "a sequence's items must be of one type: '2.5' is double"),
    ("    a:\n", 6, "no value"),
    ("    a: [[1, 2], [3, 4]]\n", 6, "a sequence inside a sequence"),
    ("    a: [{b: 1}]\n", 6, "a mapping inside a sequence"),
    ("    a: &x 1.0\n    b: *x\n", 7, r"an alias \(\*x\)"),
    ("    a: []\n", 6, "an empty sequence has no type"),
    ("    a: [1\n", 7, "not YAML"),
])
def test_what_rcl_refuses_is_refused_with_file_and_line(tmp_path, body, line, match):
    path = _scenario(tmp_path, body)
    with pytest.raises(ScenarioError, match=rf"^{path}:{line}: .*{match}"):
        load(str(path))


def test_score_params_are_read_the_same_way(tmp_path):
    (tmp_path / "p.yaml").write_text("/**:\n  ros__parameters:\n    period: 1e-3\n"
                                     "evaluator:\n  ros__parameters:\n    duration: 2e1\n")
    assert load_params(tmp_path / "p.yaml") == {"period": 0.001, "duration": 20.0}
    (tmp_path / "bad.yaml").write_text("evaluator:\n  ros__parameters:\n    a: [1, x]\n")
    from telerehab_eval.bag import BagError
    with pytest.raises(BagError, match=rf"^{tmp_path / 'bad.yaml'}:3: a sequence's items"):
        load_params(tmp_path / "bad.yaml")


def test_set_values_take_the_same_rule():
    assert parse_set("/**.period:=1e-3") == ("/**", "period", 0.001)
    assert parse_set("master_controller.arii.kp:=[8, 2]") == ("master_controller", "arii.kp", [8, 2])
    with pytest.raises(ScenarioError, match="a sequence's items must be of one type"):
        parse_set("master_controller.arii.kp:=[8, 2.5]")


def test_written_parameters_read_back_to_the_same_values():
    """dump_params quotes a string rcl would read as a number or a bool."""
    doc = {"n": {"ros__parameters": {"s": "1e-3", "t": "yes", "u": "08", "v": "htr",
                                     "x": 0.001, "y": [1.5, 2.0], "z": True, "w": ""}}}
    assert parse_params(dump_params(doc)) == doc
