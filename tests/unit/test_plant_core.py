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


def test_lockstep_stall_names_the_topic_sample_k_waits_for():
    core, _, _ = _core("lockstep", clock_period=0.002)
    core.begin(0)
    core.command(0, np.array([0.0]))
    line = core.stalled(2.0)
    assert "/master/command for sample 1 (t = 0.001 s) within 2 s" in line
    assert line.endswith("is the controller running?")
    stats = core.stats(wall_s=0.5)
    assert stats["samples"] == 1 and stats["real_time_factor"] == pytest.approx(0.001 / 0.5)


def test_realtime_loop_runs_what_came_due_and_notes_each_sample_against_its_deadline():
    from telerehab_plant.realtime_loop import RealtimeLoop
    core, _, _ = _core("realtime", duration=0.02)
    core.begin(0)
    rt = RealtimeLoop({**core.p, "max_catch_up": 0.002}, wall_epoch=10.0)
    emitted = []
    rt.run_due(9.9995, core, emitted.extend)               # before the epoch: nothing
    assert core.k == 0 and emitted == []
    clock = iter([10.0051, 10.0052, 10.0053])
    rt.run_due(10.005, core, emitted.extend, now=lambda: next(clock))
    # 6 samples were due (0..5); a burst is 1 + 2 catch-up samples, the rest slips
    assert core.k == 3 and [e.k for e in emitted] == [0, 1, 2]
    assert rt.summary()["slipped_samples"] == 3
    # the slip moved the deadlines 3 periods on: sample 0 is due at 10.003
    # lateness 2.0, 1.1 and 0.2 ms (percentiles within one histogram bin)
    res = rt.timer.RESOLUTION * 1e3
    st = rt.summary()
    assert st["ticks"] == 3 and st["lateness_max_ms"] == pytest.approx(2.0)
    assert st["lateness_p50_ms"] == pytest.approx(1.1, abs=res)


def test_realtime_loop_names_a_low_real_time_factor_once_judged():
    from telerehab_plant.realtime_loop import START_GRACE_S, RealtimeLoop
    core, _, _ = _core("realtime", min_rtf=0.9, rtf_window=1.0)
    rt = RealtimeLoop(core.p, wall_epoch=0.0)
    assert rt.rtf_fault(START_GRACE_S, 0) is None                       # the window opens
    line = rt.rtf_fault(START_GRACE_S + 1.0, 500)                       # half of real time
    assert line.startswith("realtime: real-time factor 0.50 over the last 1.0 s")
    assert "min_rtf 0.9" in line and "zero torque" in line


def test_start_gate_names_what_the_master_and_the_slave_wait_for():
    from telerehab_plant.start_gate import StartGate
    values = {"expected_nodes": ["master_controller", ""], "recorder_node": "recorder",
              "recorded_topics": ["/master/joint_states", "/master/human_torque"],
              "observer_nodes": [""], "observed_topics": [""], "start_timeout": 2.0}
    gate = StartGate(values, "/master/command")
    subs = {"/master/joint_states": ["recorder", "master_controller"]}
    listening = lambda topic: subs.get(topic, [])                       # noqa: E731
    assert gate.master_blocker([], listening, True) == "nodes master_controller not up"
    assert gate.master_blocker(["master_controller"], listening, True) == \
        "recorder not subscribed to /master/human_torque"
    subs["/master/human_torque"] = ["recorder"]
    assert gate.master_blocker(["master_controller"], listening, False) == \
        "no controller connected to /master/command"
    assert gate.master_blocker(["master_controller"], listening, True) is None
    assert gate.slave_blocker(False, listening) == "no /telerehab/start from the master plant"
    assert gate.slave_blocker(True, listening) is None
    assert gate.timed_out(1.9, "x") is None
    assert gate.timed_out(2.1, "x") == "start timeout after 2 s: x"
    unrecorded = StartGate({**values, "recorder_node": ""}, "/master/command")
    assert unrecorded.unheard(lambda topic: []) is None                # no recorder: no wait
    # an observer (a live view started before the run) is waited for like the recorder
    observed = StartGate({**values, "observer_nodes": ["view", ""],
                          "observed_topics": ["/master/joint_states", "/slave/joint_states"]},
                         "/master/command")
    assert observed.master_blocker(["master_controller"], listening, True) == \
        "view not subscribed to /master/joint_states, /slave/joint_states"
    subs["/master/joint_states"].append("view")
    assert observed.slave_blocker(True, listening) == "view not subscribed to /slave/joint_states"
    subs["/slave/joint_states"] = ["view"]
    assert observed.master_blocker(["master_controller"], listening, True) is None


def test_realtime_stats_count_the_command_lag_of_each_step():
    """A step on the command of the sample just before is lag 0 (what lockstep always
    does); the command of the one before that is lag 1; older is lag 2+."""
    core, _, _ = _core("realtime", command_timeout=1.0, duration=1.0)
    core.begin(0)
    period = core.grid.period
    core.realtime_sample(0.0)
    core.command(core.grid.stamp(0), np.array([1.0]))
    core.realtime_sample(period)                  # step 1 on sample 0's command: lag 0
    core.realtime_sample(2 * period)              # sample 1 unanswered: lag 1
    core.realtime_sample(3 * period)              # lag 2
    core.command(core.grid.stamp(2), np.array([1.0]))
    core.realtime_sample(4 * period)              # sample 3 unanswered, 2 answered: lag 1
    stats = core.stats(wall_s=4 * period)
    assert (stats["command_lag_0"], stats["command_lag_1"], stats["command_lag_2_plus"]) == (
        0.25, 0.5, 0.25)
    assert "command_lag_0" not in _core("lockstep")[0].stats(wall_s=1.0)
