"""The cores compiled from their one source (telerehab_common.cores_compiled): a core module
is taken from its extension module only while its .py is the one it was built from; the
build says what it compiles; without Cython the cores run as Python and say so."""
from __future__ import annotations

import importlib.machinery
import os
import subprocess
import sys
import textwrap

import pytest

from telerehab_common import cores_compiled

pytest.importorskip("Cython")

SO = importlib.machinery.EXTENSION_SUFFIXES[0]
WHERE = textwrap.dedent("""
    from telerehab_common import cores_compiled
    cores_compiled.install()
    import telerehab_common.core as m
    print(m.__file__)
""")


def _python(code: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env={**os.environ, **env})


def test_a_core_runs_compiled_only_from_its_current_source(tmp_path):
    cache = {"XDG_CACHE_HOME": str(tmp_path), "TELEREHAB_LAWS": "", "TELEREHAB_CORES": ""}
    assert _python(WHERE, **cache).stdout.strip().endswith(".py")      # nothing built yet
    built = _python("from telerehab_common import cores_compiled as c; "
                    "print(repr(c.build(names=('telerehab_common.core',))))", **cache)
    assert built.returncode == 0, built.stderr
    lines = built.stdout.splitlines()
    assert lines[0] == "compiling 1 core modules with Cython (2 at a time)"
    assert lines[1].startswith("  [1/1] telerehab_common.core: ") and lines[-1] == "''"
    assert _python(WHERE, **cache).stdout.strip().endswith(SO)          # the build
    for off in ({"TELEREHAB_CORES": "python"}, {"TELEREHAB_LAWS": "interpreted"}):
        assert _python(WHERE, **{**cache, **off}).stdout.strip().endswith(".py")
    (so,) = (tmp_path / "telerehab" / "cores").rglob(f"*{SO}")
    so.rename(so.with_name(so.name.replace("telerehab_common.core-", "telerehab_common.core-0")))
    assert _python(WHERE, **cache).stdout.strip().endswith(".py")       # not this source's


def test_a_build_key_is_the_source():
    a = cores_compiled._built("telerehab_common.core", b"x = 1\n")
    assert a != cores_compiled._built("telerehab_common.core", b"x = 2\n")
    assert a == cores_compiled._built("telerehab_common.core", b"x = 1\n")
    assert a.name.startswith("telerehab_common.core-") and a.name.endswith(SO)


def test_without_cython_the_cores_run_as_python_and_say_why(tmp_path):
    fake = tmp_path / "fake"
    (fake / "Cython").mkdir(parents=True)
    (fake / "Cython" / "__init__.py").write_text("raise ImportError('no Cython here')\n")
    out = _python("from telerehab_common import cores_compiled as c\n"
                  "print(c.build(names=('telerehab_common.core',)))\nprint(c.status())",
                  XDG_CACHE_HOME=str(tmp_path), TELEREHAB_LAWS="", TELEREHAB_CORES="",
                  PYTHONPATH=os.pathsep.join([str(fake), os.environ.get("PYTHONPATH", "")]))
    assert out.returncode == 0, out.stderr
    assert "FAILED: ImportError: no Cython here" in out.stdout
    assert "the cores run as Python: 17 of 17 modules not built" in out.stdout.splitlines()[-1]


def test_a_node_host_logs_two_severities_from_one_caller():
    """rclpy refuses two severities from one caller frame; a compiled core has none of its
    own, so its info and warning would share the node's frame (core_host wraps each)."""
    out = _python(textwrap.dedent("""
        import rclpy
        from rclpy.node import Node
        from telerehab_common.ros.endpoints import core_host
        rclpy.init()
        node = Node("log_check")
        host = core_host(node)
        for log in (host.warning, host.info, host.error, host.info):
            log("one caller, another severity")
        print("logged")
        node.destroy_node()
        rclpy.try_shutdown()
    """), ROS_DOMAIN_ID="97", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    assert out.returncode == 0 and "logged" in out.stdout, out.stderr[-500:]
