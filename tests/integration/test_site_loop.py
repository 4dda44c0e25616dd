"""A realtime site's loop owns the clock (issue #31), on real site processes: the command of
a sample reaches its plant inside that sample on every step, and a parameter service call
during the run is answered in the slack without slipping the schedule.

The periods leave a slow, shared machine room (the QUBE at 10 ms; the exoskeleton's loop is
stable up to 2 ms, the rate the README names for two cores); nothing bounds wall time.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from harness import ChildProcess, PeerNode
from telerehab_common.process import fifo_allowed
from telerehab_common.ros.qos import SAMPLE_QOS

PERIOD = {"qube-tele": 0.01, "exo-tele": 0.002}

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux")


def _argv(scenario, out, domain_id, duration):
    return [str(Path(sys.prefix) / "bin" / "telerehab"), "run", scenario, "--mode", "realtime",
            "--compose", "site", "--duration", str(duration),
            "--set", f"/**.period:={PERIOD[scenario]}",
            "--out", str(out), "--domain-id", str(domain_id), "--quiet", "--no-progress",
            "--no-plot"]


@pytest.mark.parametrize("scenario", ["qube-tele", "exo-tele"])
def test_the_command_of_each_sample_reaches_the_plant_in_that_sample(tmp_path, domain_id,
                                                                     scenario):
    run = ChildProcess(_argv(scenario, tmp_path / "out", domain_id, 2))
    try:
        rc = run.proc.wait(timeout=300)
    finally:
        run.stop()
    assert rc == 0, run.output[-3000:]
    run_ = json.loads((tmp_path / "out" / "metrics.json").read_text())["run"]
    plant = run_["plant"]
    assert plant["samples"] == round(2 / PERIOD[scenario])
    assert plant["command_lag_0"] == 1.0, plant          # every step on its own sample's u
    assert plant["watchdog_trips"] == 0
    # one wake-up per sample in each site process (the kernel's count of its main thread);
    # judged at the exoskeleton's 2 ms: at the QUBE's 10 ms the site's slower timers and the
    # slack's waits (tens per second, not per sample) weigh ten times as much per sample
    if PERIOD[scenario] <= 0.002:
        wakes = run_["wakeups_per_sample"]
        assert 0 < wakes["master_site"] <= 1.2 and 0 < wakes["slave_site"] <= 1.2, wakes


@pytest.mark.skipif(not fifo_allowed(), reason="the loop's schedule is judged on SCHED_FIFO")
def test_a_parameter_set_during_a_realtime_run_is_answered_and_slips_nothing(tmp_path,
                                                                            domain_id):
    run = ChildProcess(_argv("qube-tele", tmp_path / "out", domain_id, 4))
    peer = PeerNode(domain_id)
    try:
        states = peer.collect(JointState, "/master/joint_states", SAMPLE_QOS)
        client = peer.node.create_client(SetParameters, "/channel/set_parameters")
        peer.spin_until(lambda: len(states) >= 20, 120, "the run's first samples")
        peer.spin_until(client.service_is_ready, 30, "the channel's parameter service")
        req = SetParameters.Request(parameters=[Parameter("m2s.mean", value=0.05)
                                                .to_parameter_msg()])
        future = client.call_async(req)
        peer.spin_until(future.done, 30, "the answer to setting m2s.mean")
        answer = future.result().results[0]
        running = run.proc.poll() is None
        rc = run.proc.wait(timeout=300)
    finally:
        peer.close()
        run.stop()
    assert answer.successful, answer.reason
    assert running                                       # answered during the run
    assert rc == 0, run.output[-3000:]
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    plant = metrics["run"]["plant"]
    assert plant["samples"] == 400 and plant["slipped_samples"] == 0, plant
    assert plant["watchdog_trips"] == 0
    log = (tmp_path / "out" / "logs").glob("*.log")
    assert any("m2s: now" in p.read_text() for p in log), "the channel took the new mean"
