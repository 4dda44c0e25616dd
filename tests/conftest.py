"""Shared pytest setup: every integration test gets its own ROS_DOMAIN_ID."""
from __future__ import annotations

import itertools
import os
import signal

import pytest

_ids = itertools.count()

# The tests stop the processes they start with SIGINT (Ctrl-C). A suite started in the
# background of a non-interactive shell (`.ci/run &` in a script) inherits SIGINT ignored,
# and so would every child: Python then installs no KeyboardInterrupt and the child never
# stops. A handled signal is reset to its default in an exec'd child, an ignored one is not.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def domain_id() -> int:
    # 101-230, away from the launcher's default range (1-100); one per test in this process
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or "0"
    return 101 + (int(worker) * 40 + next(_ids) + os.getpid()) % 130


@pytest.fixture(autouse=True)
def _localhost_discovery(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture(scope="session")
def script_module():
    """Loads a script of scripts/ as a module by file name (scripts/ is no package)."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"{name}_script", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load
