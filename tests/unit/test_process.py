"""Scheduling helper of the realtime nodes (telerehab_common.process)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux scheduler")

_CHILD = textwrap.dedent("""
    import os, threading
    from telerehab_common.process import set_fifo_priority
    gate = threading.Event()
    t = threading.Thread(target=gate.wait)     # a thread started before the call, like DDS's
    t.start()
    reason = set_fifo_priority({prio})
    policies = {{os.sched_getscheduler(int(tid)) for tid in os.listdir("/proc/self/task")}}
    gate.set(); t.join()
    print(reason if reason else "ok", sorted(policies) == [os.SCHED_FIFO])
""")


def _child(prio: int) -> str:
    res = subprocess.run([sys.executable, "-c", _CHILD.format(prio=prio)], capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def _may_fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def test_every_thread_goes_fifo_or_one_line_reason():
    out = _child(10)
    if _may_fifo():
        assert out == "ok True"
    else:
        assert "refused" in out and "\n" not in out


def test_out_of_range_priority_is_refused_with_a_reason():
    out = _child(200)            # above sched_get_priority_max(SCHED_FIFO) == 99
    assert "refused" in out and "\n" not in out
