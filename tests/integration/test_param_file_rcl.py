"""telerehab_common.param_file against rcl itself: a node given the file with
``--params-file`` declares every parameter with the value and type our reader gives."""
from __future__ import annotations

import math

import pytest

from telerehab_common.param_file import read_param_file

# plain scalars whose type YAML 1.1 and rcl disagree on, and some they agree on
TEXTS = ["1e-3", ".5", "1.0e+3", "-.5", "08", "0x1f", "017", "-3", "null", "~", "1_000",
         "1:30", "yes", "Off", "y", "1e400", "9223372036854775808", "0x1p3", ".inf", "-.INF",
         "inf", "htr", "2.5", "true"]


def _rcl_values(path, domain_id):
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx, domain_id=domain_id)
    try:
        node = rclpy.create_node("probe", context=ctx,
                                 automatically_declare_parameters_from_overrides=True)
        try:
            return {name: node.get_parameter(name).value for name in node._parameters}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_every_scalar_and_list_reads_as_rcl_reads_it(tmp_path, domain_id):
    lines = [f"    p{i}: {text}" for i, text in enumerate(TEXTS)]
    lines += ["    q0: [1e-3, .5, 1.0e+3]", "    q1: ['1e-3', x]", "    q2: [0x10, 017]",
              "    q3: ' 5'", "    q4: .nan"]
    path = tmp_path / "probe.yaml"
    path.write_text("probe:\n  ros__parameters:\n" + "\n".join(lines) + "\n")
    ours = read_param_file(path)["probe"]["ros__parameters"]
    theirs = _rcl_values(path, domain_id)
    for name, mine in ours.items():
        rcl = theirs[name]
        rcl = list(rcl) if not isinstance(rcl, (str, bytes)) and hasattr(rcl, "__len__") else rcl
        assert type(rcl) is type(mine), name
        assert rcl == mine or (math.isnan(rcl) and math.isnan(mine)), name


@pytest.mark.parametrize("body", ["    a: [1, 2.5]\n", "    a: &x 1.0\n    b: *x\n"])
def test_what_we_refuse_rcl_refuses(tmp_path, domain_id, body):
    from rclpy._rclpy_pybind11 import RCLError
    path = tmp_path / "bad.yaml"
    path.write_text("probe:\n  ros__parameters:\n" + body)
    with pytest.raises(RCLError, match="Couldn't parse params file"):
        _rcl_values(path, domain_id)
