"""The plant's sample sequencing (telerehab_plant.plant_core), without DDS: which command
drives which step, the realtime watchdog, refusals, the range fault."""
from __future__ import annotations

import numpy as np
import pytest

from telerehab_common.checks import InputError
from telerehab_common.core import Host
from telerehab_common.spec import resolve
from telerehab_launch.scenario import load
from telerehab_plant.config import PLANT_NODE_PARAMS, build_master_plant
from telerehab_plant.plant_core import PlantCore, PlantEmit, PlantFault


def _core(mode: str, **overrides):
    sc = load("qube-single")
    known = {s.name for s in PLANT_NODE_PARAMS}
    values = {k: v for k, v in sc.values_for("master_plant").items() if k in known}
    values.update({"mode": mode, "noise.enabled": False, "duration": 0.01, **overrides})
    values = resolve(PLANT_NODE_PARAMS, values, "master_plant")
    plant = build_master_plant(values)
    host = Host.collecting(lambda: 0)
    core = PlantCore(values, plant, host, "/master/command")
    return core, plant, host


def test_lockstep_sample_k_waits_for_its_own_command():
    core, plant, host = _core("lockstep", clock_period=0.002)
    assert core.begin(0) == [PlantEmit("clock", 0), PlantEmit("sample", 0)]
    period = core.grid.period_ns
    # a command for sample 1 while the plant is at 0 is from the future: refused, not held
    assert core.command(period, np.array([1.0])) == [] and core.future_stamps == 1
    assert core.missing() == ["/master/command"]
    assert core.command(0, np.array([1.0])) == [PlantEmit("sample", 1)]
    assert plant.applied.tolist() == [1.0]
    # a refused command is zero torque, and still steps (the sample is answered)
    assert core.command(period, InputError("non-finite", "non-finite")) == [
        PlantEmit("clock", 2), PlantEmit("sample", 2)]
    assert plant.applied.tolist() == [0.0] and core.rejected == 1
    for k in range(2, 9):
        core.command(k * period, np.array([0.5]))
    assert core.command(9 * period, np.array([0.5]))[-1] == PlantEmit("finished", 10)
    assert core.finished and core.command(10 * period, np.array([0.5])) == []


def test_realtime_watchdog_zeroes_torque_after_command_timeout_and_recovers():
    core, plant, host = _core("realtime", command_timeout=0.05, duration=1.0)
    core.begin(0)
    core.realtime_sample(0.0)                       # sample 0 published at t = 0
    core.command(0, np.array([2.0]))
    core.realtime_sample(0.001)
    assert plant.applied.tolist() == [2.0]
    # sample 1 is never answered: 50 ms after it was published the torque is zero
    core.realtime_sample(0.0505)
    assert plant.applied.tolist() == [2.0] and core.watchdog_trips == 0
    core.realtime_sample(0.0515)
    assert plant.applied.tolist() == [0.0] and core.watchdog_trips == 1
    assert any("command watchdog" in text for _, text in host.lines)
    core.command(core.grid.stamp(3), np.array([1.5]))
    core.realtime_sample(0.052)
    assert plant.applied.tolist() == [1.5] and not core.watchdog_tripped


def test_a_joint_past_its_hard_stops_ends_the_run_with_zero_torque():
    core, plant, _ = _core("lockstep", duration=10.0)
    core.begin(0)
    plant.x[0] = plant.limits.position_max[0] + 2 * plant.limits.position_tolerance
    with pytest.raises(PlantFault, match="beyond its hard stops"):
        core.command(0, np.array([1.0]))
    assert core.finished and plant.applied.tolist() == [0.0]
