"""The launcher's node kinds (telerehab_launch.registry): every kind names a class, a
parameter table, a builder and a console script that exist. No DDS."""
from __future__ import annotations

import re
import subprocess
import sys
from importlib import import_module
from pathlib import Path

import pytest

from telerehab_common.spec import ParamSpec
from telerehab_launch.registry import NODES, node_class, ros_args, specs_of

ROOT = Path(__file__).resolve().parents[2]


def _console_scripts(package: str) -> dict[str, str]:
    """executable -> 'module:function' of the package's setup.py."""
    text = (ROOT / package / "setup.py").read_text()
    return dict(re.findall(r"'(\w+) = ([\w.]+:\w+)'", text))


@pytest.mark.parametrize("name", sorted(NODES))
def test_node_kind_resolves(name):
    """The class is the module's <Executable>Node, the table a tuple of ParamSpec, the
    builder a function, and the package's console script runs the module's main."""
    kind = NODES[name]
    cls = node_class(name)
    assert cls.__name__ == kind.cls and cls.__module__ == kind.module
    assert kind.module == f"{kind.package}.{kind.executable}_node"
    specs = specs_of(name)
    assert specs is getattr(import_module(kind.module), kind.params.split(":")[1], specs)
    assert isinstance(specs, tuple) and specs and all(isinstance(s, ParamSpec) for s in specs)
    if kind.builder:
        module, func = kind.builder.split(":")
        assert module.startswith(f"{kind.package}.") and callable(getattr(import_module(module), func))
    assert _console_scripts(kind.package)[kind.executable] == f"{kind.module}:main"


def test_every_parameter_table_imports_without_rclpy():
    """The tables the launcher checks names against are in ROS-free modules (issue #33
    item 20): every kind's table, with rclpy unimportable."""
    code = ("import sys\n"
            "for m in ('rclpy', 'rclpy.node', 'rosidl_runtime_py'): sys.modules[m] = None\n"
            "from telerehab_launch.registry import NODES, specs_of\n"
            "print(sum(len(specs_of(n)) > 0 for n in NODES), len(NODES))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    done, total = res.stdout.split()
    assert done == total


def test_the_table_of_kinds():
    """Both sites' controllers are one kind; the plants and the recorder keep the wall clock."""
    assert NODES["master_controller"] == NODES["slave_controller"]
    assert NODES["slave_plant"].cls == "SlavePlantNode"
    assert NODES["slave_plant"].builder == "telerehab_plant.config:build_master_plant"
    assert {n for n, k in NODES.items() if not k.sim_time} == {"master_plant", "slave_plant",
                                                               "recorder", "record_relay",
                                                               "master_record_relay"}
    assert {n for n, k in NODES.items() if not k.builder} == {
        "evaluator", "recorder", "record_relay", "master_record_relay"}
    assert NODES["master_record_relay"] == NODES["record_relay"]
    assert ros_args("channel", "p.yaml", "lockstep")[-2:] == ["-p", "use_sim_time:=true"]
    assert "use_sim_time:=true" not in ros_args("master_plant", "p.yaml", "lockstep")
