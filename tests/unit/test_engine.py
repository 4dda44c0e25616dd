"""The in-process loops (telerehab_launch.simulate, .bilateral_sim): no ROS, the channel
node's own streams, every source parameter honoured or refused with one line. That they
equal the graph is tests/integration/test_bilateral_graph.py."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from telerehab_common.timing import SampleGrid
from telerehab_channel.channel_core import ChannelCore
from telerehab_channel.config import build_streams
from telerehab_common.core import Host
from telerehab_launch.bilateral_sim import resolve_bilateral, simulate_bilateral
from telerehab_launch.scenario import load, parse_set
from telerehab_launch.simulate import simulate_single

SHORT = ["/**.duration:=0.6", "/**.bilateral_start:=[0.2]"]


def _scenario(name: str, *sets: str):
    sc = load(name)
    for s in (*SHORT, *sets):
        sc.set(*parse_set(s))
    return sc


def test_engines_run_with_rclpy_unimportable():
    code = ("import sys\n"
            "for m in ('rclpy', 'rclpy.node', 'rosidl_runtime_py'): sys.modules[m] = None\n"
            "from telerehab_launch.scenario import load, parse_set\n"
            "from telerehab_launch.bilateral_sim import simulate_bilateral\n"
            "from telerehab_launch.simulate import simulate_single\n"
            "import telerehab_launch.sweep\n"
            "for name, run in (('qube-tele', simulate_bilateral), ('qube-single', simulate_single)):\n"
            "    sc = load(name); sc.set(*parse_set('/**.duration:=0.05')); run(sc)\n"
            "print('no ROS')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "no ROS", res.stderr[-2000:]


def test_sweep_command_runs_with_rclpy_unimportable(tmp_path):
    """Issue #33 item 20: the sweep's parameter-name check (registry.specs_of) imported the
    node modules, so `telerehab sweep` failed with ImportError where rclpy is missing. The
    command itself, with an rclpy package first on the path that cannot be imported."""
    shim = tmp_path / "shim" / "rclpy"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError('rclpy is not importable here')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(shim.parent), *filter(None, [os.environ.get("PYTHONPATH")])]))
    res = subprocess.run([str(Path(sys.prefix) / "bin" / "telerehab"), "sweep", "qube-tele",
                          "delay", "0.1", "--duration", "5", "--no-progress",
                          "--out", str(tmp_path / "sweep")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    rows = (tmp_path / "sweep" / "sweep.jsonl").read_text().splitlines()
    assert len(rows) == 1 and '"delay": 0.1' in rows[0]


@pytest.mark.parametrize("delay, samples", [(0.0125, 13), (0.1, 100), (0.0004, 1)])
def test_channel_releases_at_stamp_plus_delay(delay, samples):
    """A sample stamped t_j is released at t_j + T (floored at one period in lockstep), so
    receiver sample k carries slave sample k - ceil(T / dt): 12.5 periods are 13."""
    values = resolve_bilateral(_scenario("qube-tele", f"channel.s2m.mean:={delay}",
                                         "/**.duration:=0.2"))["channel"]
    grid = SampleGrid.of(0, 0.001)
    core = ChannelCore({**values, "mode": "lockstep"}, build_streams(values),
                       Host.collecting(lambda: 0))
    emits = core.start(0)
    for j in range(199):
        emits += core.slave_torque(grid.stamp(j), np.array([float(j)]))
    outputs = [e.output for e in emits if e.kind == "output" and e.prefix == "s2m"]
    assert [o.stamp_ns for o in outputs] == [grid.stamp(k) for k in range(200)]
    for k, o in enumerate(outputs):
        want = k - samples
        assert (o.item is None) if want < 0 else (list(o.item) == [float(want)]), k
    assert [e.kind for e in emits if e.prefix == "s2m"][-1] == "done"


def test_tau_net_source_is_honoured():
    """With tau_net = 0 the impedance model (5.9) stays at rest, so q_d,imp == q_d to the
    bit; with the patient's torque it moves away."""
    zero = simulate_single(_scenario("qube-single", "master_controller.tau_net_source:=zero"),
                           record=True)["trace"]
    patient = simulate_single(_scenario("qube-single"), record=True)["trace"]
    # columns: t, q, q_d,imp, q_d, tau_p, u (one joint)
    assert np.array_equal(zero[:, 2], zero[:, 3])
    assert np.max(np.abs(patient[:, 2] - patient[:, 3])) > 1e-4


@pytest.mark.parametrize("run, scenario, sets, message", [
    (simulate_single, "qube-single", ["master_controller.tau_net_source:=topic"],
     "master_controller.tau_net_source 'topic': no node of the single-system graph"),
    (simulate_bilateral, "qube-tele", ["slave_controller.tau_net_source:=topic"],
     "slave_controller.tau_net_source 'topic': no node of the bilateral graph"),
    (simulate_bilateral, "qube-tele", ["therapist.source:=joy"],
     "therapist.source 'joy': in-process runs take the integral therapist model only"),
])
def test_what_the_loop_cannot_play_is_refused_in_one_line(run, scenario, sets, message):
    with pytest.raises(ValueError) as exc:
        run(_scenario(scenario, *sets))
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)
