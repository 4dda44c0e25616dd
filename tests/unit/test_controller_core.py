"""ControllerCore's sample sequencing (no ROS): the inputs of a sample in any order."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from telerehab_common.checks import InputError
from telerehab_common.core import Host
from telerehab_control.config import build_controller
from telerehab_control.controller_core import ControllerCore
from telerehab_control.reference import Sample
from telerehab_launch.scenario import load
from telerehab_launch.simulate import resolve_single

MS = 1_000_000


def _core(missing: tuple = ()) -> tuple[ControllerCore, Host]:
    """A lockstep master controller with the reference of samples 0-19 but ``missing``."""
    _pv, cv, _rv = resolve_single(load("exo-single"))
    host = Host.collecting(lambda: 0)
    core = ControllerCore({**cv, "mode": "lockstep", "period": 0.001}, build_controller(cv), host)
    core.start(0)
    hold = np.array([0.0, -0.785])
    core.reference([(k * MS, Sample(hold, np.zeros(2), np.zeros(2))) for k in range(20)
                    if k not in missing])
    return core, host


def _stepped(outputs) -> list[int]:
    return [o.stamp_ns // MS for o in outputs if o.step is not None]


def _interleavings(a: list, b: list) -> list[tuple]:
    """Every order of a's and b's items that keeps each list's own order."""
    n = len(a) + len(b)
    out = []
    for slots in itertools.combinations(range(n), len(a)):
        ia, ib = iter(a), iter(b)
        out.append(tuple(next(ia) if i in slots else next(ib) for i in range(n)))
    return out


@pytest.mark.parametrize("order", _interleavings(["state 2", "state 7"],
                                                 ["torque 2", "torque 7"]))
def test_a_repeated_stamp_never_holds_the_next_sample(order):
    """Samples 0-6 stepped; then sample 2 again and sample 7, their four inputs in any
    order (each topic in its own order, as DDS keeps it): 7 is stepped, 2 is refused as
    stale and gets no command. Before: with the torque of the refused sample 1 still
    pending, the torques of 2 and 7 first pruned the torque of 2, its state then waited
    for it, and lockstep held sample 7 behind it (seen once in the suite:
    test_node_inputs.py::test_controller_never_turns_bad_input_into_torque); in another
    order the repeated 2 got a zero command for a reference already used."""
    core, host = _core()
    q = np.array([0.01, -0.785])
    for k in range(7):
        # sample 1's state is refused (a zero command): its torque stays pending
        state = InputError("joint state: non-finite value") if k == 1 else q
        out = core.state(k * MS, state, np.zeros(2)) + core.human_torque(k * MS, np.zeros(2))
        assert _stepped(out) == ([] if k == 1 else [k])
    out = []
    for item in order:
        what, k = item.split()
        if what == "state":
            out += core.state(int(k) * MS, q, np.zeros(2))
        else:
            out += core.human_torque(int(k) * MS, np.zeros(2))
    assert _stepped(out) == [7]
    assert [o for o in out if o.stamp_ns == 2 * MS] == []          # no command for 2
    assert any("stale or repeated stamp (sample 2 after 6)" in text
               for kind, text in host.lines if kind == "rejected")
    assert core.states == {}


def test_a_sample_whose_reference_never_comes_is_refused_not_held():
    """A sample without a reference, a later one in: it is answered with a zero command
    and the next is stepped, also when the reference of a sample whose state was refused
    is still kept (before: that older reference made the core wait for ever)."""
    core, host = _core(missing=(3,))
    q = np.array([0.01, -0.785])
    out = []
    for k in range(5):
        state = InputError("joint state: non-finite value") if k == 1 else q
        out += core.state(k * MS, state, np.zeros(2)) + core.human_torque(k * MS, np.zeros(2))
    assert _stepped(out) == [0, 2, 4]
    assert [o.rejected for o in out if o.stamp_ns == 3 * MS] == [
        "sample: no reference for stamp 3000000 ns"]
