"""End-to-end runs of the telerehab CLI: real node processes on DDS."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness import read_in_other_process, telerehab
from telerehab_launch.scenario import load
from telerehab_launch.simulate import simulate_single

KEYS = ("name", "xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "q_imp_min_deg", "samples")


def _run(tmp_path, name, *args, domain_id):
    out = tmp_path / name
    res = telerehab("run", *args, "--out", str(out), "--domain-id", str(domain_id), "--quiet",
                    "--no-progress", "--no-plot")
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), res


def _joints(metrics):
    return [{k: j[k] for k in KEYS} for j in metrics["joints"]]


def test_scenarios_lists_both():
    res = telerehab("scenarios")
    assert res.returncode == 0
    names = [line.split()[0] for line in res.stdout.splitlines() if line.strip()]
    assert {"qube-single", "exo-single"} <= set(names)


def test_lockstep_is_deterministic_and_equals_in_process(tmp_path, domain_id):
    args = ("qube-single", "--controller", "arii", "--duration", "2", "--seed", "7")
    a, res = _run(tmp_path, "a", *args, domain_id=domain_id)
    b, _ = _run(tmp_path, "b", *args, domain_id=domain_id)
    assert _joints(a) == _joints(b)
    assert a["joints"][0]["samples"] == 2000
    assert set(a) >= {"scenario", "controller", "strategy", "mode", "seed", "duration_s", "joints"}
    assert (a["scenario"], a["controller"], a["mode"], a["seed"]) == ("qube-single", "arii", "lockstep", 7)
    assert "xi_max [deg]" in res.stdout
    sc = load("qube-single")
    sc.set("/**", "duration", 2.0)
    sc.set("master_plant", "seed", 7)
    ref = simulate_single(sc)["joints"]
    # the DDS graph and the in-process loop feed the law the same numbers: bit-identical
    assert _joints(a) == [{k: j[k] for k in KEYS} for j in ref]


def test_a_split_bag_holds_every_sample_once_and_scores_as_live(tmp_path, domain_id):
    """Issue #34: --set recorder.max_bag_size:=500000 on a lockstep run splits its bag (by
    size: a piece's bytes do not depend on the machine's speed, its wall-clock duration
    does; the duration rule is tested in test_split_bag with given receive times); each
    piece read alone (rosbags' reader on the .mcap) holds a share of every per-sample
    topic, and their shares add up to the plant's steps, no stamp twice, none missing
    (nothing lost or doubled at a boundary); `score` of the folder gives the live score and
    `plot` draws it."""
    from rosbags.rosbag2 import Reader

    from telerehab_eval.recorder_core import STAMPED_STREAMS, cdr_stamp
    live, _ = _run(tmp_path, "split", "qube-single", "--duration", "5", "--set",
                   "recorder.max_bag_size:=500000", domain_id=domain_id)
    bag = tmp_path / "split" / "bag"
    pieces = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.split("_")[-1]))
    assert len(pieces) >= 3 and pieces[0].name == "bag_0.mcap"
    stamps: dict[str, list[int]] = {}
    for piece in pieces:
        with Reader(piece) as r:
            for conn, _, data in r.messages():
                if conn.topic in STAMPED_STREAMS - {"/clock"}:
                    stamps.setdefault(conn.topic, []).append(cdr_stamp(bytes(data)))
    steps = live["run"]["plant"]["samples"]
    assert set(stamps) >= {"/master/joint_states", "/master/command",
                           "/master/controller_state", "/master/human_torque"}
    for topic, got in stamps.items():
        assert len(got) == len(set(got)) == steps, topic
    res = telerehab("score", str(bag), "--json")
    assert res.returncode == 0, res.stderr
    offline = json.loads(res.stdout)
    assert offline["joints"] == live["joints"] and offline["regions"] == live["regions"]
    res = telerehab("plot", str(bag))
    assert res.returncode == 0 and "positions.png" in res.stdout, res.stderr
    with Reader(bag) as r:                      # the folder: one bag of every piece
        assert [f["path"] for f in r.storage.files] == [p.name for p in pieces]
    # the estimate the run printed before it started is the bag's size within 15 %
    from telerehab_launch.launcher.estimate import estimate, estimate_bag
    wall, raw = estimate(False, "qube", "lockstep", "one", 5.0, 0.001, True)
    told = estimate_bag(wall, raw, bilateral=False, testbed="qube", layout="one", free_bytes=0,
                        recorder={"compression": "none", "max_bag_size": 500000})
    assert abs(told.bag_bytes / sum(p.stat().st_size for p in pieces) - 1) < 0.15


def test_other_seed_changes_the_noise(tmp_path, domain_id):
    a, _ = _run(tmp_path, "a", "qube-single", "--duration", "1", "--seed", "1", domain_id=domain_id)
    b, _ = _run(tmp_path, "b", "qube-single", "--duration", "1", "--seed", "2", domain_id=domain_id)
    assert _joints(a) != _joints(b)


def test_exo_rbfnn_every_layout_gives_the_same_digits(tmp_path, domain_id):
    args = ("exo-single", "--controller", "rbfnn", "--duration", "1.5")
    a, _ = _run(tmp_path, "procs", *args, "--compose", "none", domain_id=domain_id)
    b, _ = _run(tmp_path, "compose", *args, "--compose", domain_id=domain_id)
    c, _ = _run(tmp_path, "default", *args, domain_id=domain_id)
    assert (a["run"]["compose"], b["run"]["compose"], c["run"]["compose"]) == ("none", "all", "one")
    assert _joints(a) == _joints(b) == _joints(c)
    assert [j["name"] for j in a["joints"]] == ["elbow", "wrist"]
    assert a["controller"] == "rbfnn"


# Realtime at 5 ms: on this 2-core machine five Python nodes at 1 kHz hold both cores and
# the host guard stops them (test_faults.py::test_realtime_run_never_starves_the_host); at
# 2 ms exo-single is at the edge (a CI run tripped the guard 3.2 s in).
RT_PERIOD = ("--set", "/**.period:=0.005")


def test_realtime_reports_rtf_and_jitter(tmp_path, domain_id):
    m, res = _run(tmp_path, "rt", "exo-single", "--mode", "realtime", "--duration", "3",
                  *RT_PERIOD, domain_id=domain_id)
    plant = m["run"]["plant"]
    assert m["mode"] == "realtime"
    # one sample per wall tick; a loaded machine makes late ticks and an RTF below 1
    assert 0.7 <= plant["real_time_factor"] < 1.05, plant      # below 0.7 the plant stops
    assert plant["samples"] == 600 and plant["ticks"] == 600
    for key in ("period_mean_ms", "jitter_p99_ms", "jitter_max_ms", "late_ticks"):
        assert key in plant
    # the controller skips samples it is too late for; the evaluator scores the others
    assert m["run"]["samples_expected"] == 600
    assert 300 <= m["joints"][0]["samples"] <= 600
    assert "jitter p99" in res.stdout


@pytest.mark.parametrize("args, message", [
    (("run", "no-such-scenario"), "unknown scenario 'no-such-scenario'"),
    (("run", "qube-single", "--set", "master_plant.period:=-1"), "master_plant.period"),
    (("run", "qube-single", "--set", "master_plant.no_such:=1"), "unknown parameter 'no_such'"),
    (("run", "qube-single", "--set", "master_controller.arii.lam:=[1.0, 2.0]"), "1 values"),
    (("run", "qube-single", "--set", "nobody.x:=1"), "node 'nobody'"),
    (("run", "qube-single", "--set", "master_plant.seed"), "NODE.PARAM:=VALUE"),
    (("run", "exo-single", "--set", "master_controller.safety.velocity_max:=[.nan, 1.0]"), "not finite"),
])
def test_bad_cli_input_is_one_clear_line(args, message, tmp_path, domain_id):
    res = telerehab(*args, "--out", str(tmp_path / "x"), "--domain-id", str(domain_id))
    assert res.returncode != 0
    assert message in res.stderr
    assert "Traceback" not in res.stderr
    assert len([l for l in res.stderr.splitlines() if l.strip()]) == 1, res.stderr


def test_integers_given_for_doubles_reach_the_nodes_as_doubles(tmp_path, domain_id):
    """Issue #33 item 6: `--set /**.duration:=1` and `kp:=[4]` (integers for DOUBLE
    parameters) started the nodes, which then refused them (InvalidParameterTypeException,
    exit 1); the graph now runs with them as 1.0 and [4.0]."""
    res = telerehab("run", "qube-single", "--set", "/**.duration:=1", "--set",
                    "master_controller.arii.kp:=[4]", "--no-record", "--no-plot", "--quiet",
                    "--no-progress", "--out", str(tmp_path / "R"), "--domain-id", str(domain_id))
    assert res.returncode == 0, res.stderr[-2000:]
    metrics = json.loads((tmp_path / "R" / "metrics.json").read_text())
    assert metrics["duration_s"] == 1.0


def test_unknown_controller_is_refused(tmp_path):
    res = telerehab("run", "qube-single", "--controller", "pid")
    assert res.returncode != 0 and "invalid choice: 'pid'" in res.stderr
    assert "Traceback" not in res.stderr


def test_malformed_scenario_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("telerehab: [unclosed\n")
    res = telerehab("run", str(bad))
    # one line naming the file and its line (telerehab_common.param_file), exit 2 (refused)
    assert res.returncode == 2 and f"{bad}:2: not YAML" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


# exo-single's nodes and the recorder that every run adds
NODES_OF_RUN = len(load("exo-single").nodes) + 1


def _children_of(out: Path) -> list[int]:
    res = subprocess.run(["pgrep", "-f", str(out / "params.yaml")], capture_output=True, text=True)
    return [int(x) for x in res.stdout.split()]


_launched: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_launcher_left():
    """A failing assertion must not leave a 600 s run behind (its nodes die with it)."""
    yield
    while _launched:
        proc = _launched.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def _start_launcher(out: Path, domain_id: int, layout: str = "none"):
    """A 600 s lockstep exo-single run, one process per node unless ``layout`` says."""
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    proc = subprocess.Popen([exe, "run", "exo-single", "--duration", "600", "--out", str(out),
                             "--domain-id", str(domain_id), "--no-progress", "--compose", layout],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _launched.append(proc)
    # wait until the plant reports that time started (its log line, echoed with a prefix)
    lines = []
    deadline = time.monotonic() + 60
    for line in proc.stderr:
        lines.append(line)
        if "[master_plant]" in line and "start:" in line:
            return proc, lines
        assert time.monotonic() < deadline, "".join(lines)
    raise AssertionError(f"the run ended (code {proc.wait()}) before time started:\n"
                         + "".join(lines))


def test_dead_node_fails_fast_and_nothing_is_left(tmp_path, domain_id):
    out = tmp_path / "kill"
    proc, _ = _start_launcher(out, domain_id)
    pids = _children_of(out)
    assert len(pids) == NODES_OF_RUN
    ctrl = [p for p in pids if "controller" in Path(f"/proc/{p}/cmdline").read_text()]
    assert len(ctrl) == 1
    os.kill(ctrl[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "node master_controller was killed by SIGKILL" in err          # how it died
    assert _children_of(out) == []


# layout site: the master site, and the recorder that its record relay feeds
@pytest.mark.parametrize("layout, processes", [("none", NODES_OF_RUN), ("site", 2)])
def test_ctrl_c_stops_everything(tmp_path, domain_id, layout, processes):
    out = tmp_path / "int"
    proc, _ = _start_launcher(out, domain_id, layout)
    assert len(_children_of(out)) == processes
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "interrupted" in err
    assert _children_of(out) == []
    if layout == "site":    # the container let its recorder close the bag: it reads whole
        seen = read_in_other_process(out / "bag")
        assert seen["counts"] == {t: n for t, n in seen["meta"].items() if n}
        assert seen["counts"]["/telerehab/start"] == 1


def test_dead_site_process_fails_fast_and_nothing_is_left(tmp_path, domain_id):
    """--compose site: the site's process killed is named as such; nothing is left."""
    out = tmp_path / "killsite"
    proc, _ = _start_launcher(out, domain_id, "site")
    pids = _children_of(out)
    assert len(pids) == 2            # the master site, the recorder
    site = [p for p in pids if "--node master_plant" in
            Path(f"/proc/{p}/cmdline").read_text().replace("\0", " ")]
    assert len(site) == 1
    os.kill(site[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "node master_site was killed by SIGKILL" in err
    assert _children_of(out) == []
    subprocess.run([str(Path(sys.prefix) / "bin" / "fastdds"), "shm", "clean"],
                   capture_output=True, timeout=30)


def test_realtime_qube_tracks(tmp_path, domain_id):
    """The QUBE loop tolerates tens of samples of loop delay (scripts/loop_delay_study.py),
    so in realtime, with the loop nodes on SCHED_FIFO (the default), it tracks like in
    lockstep even on a loaded machine."""
    m, _ = _run(tmp_path, "rtq", "qube-single", "--mode", "realtime", "--duration", "4",
                *RT_PERIOD, domain_id=domain_id)
    lock, _ = _run(tmp_path, "lsq", "qube-single", "--duration", "4", *RT_PERIOD,
                   domain_id=domain_id)
    assert m["joints"][0]["xi_max_deg"] < 2.0 * lock["joints"][0]["xi_max_deg"], (m, lock)
    assert abs(m["joints"][0]["q_imp_max_deg"] - lock["joints"][0]["q_imp_max_deg"]) < 2.0


def test_killed_launcher_leaves_no_nodes(tmp_path, domain_id):
    out = tmp_path / "sigkill"
    proc, _ = _start_launcher(out, domain_id)
    assert len(_children_of(out)) == NODES_OF_RUN
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 30
    while _children_of(out) and time.monotonic() < deadline:
        time.sleep(0.2)   # polling the process table: nothing to synchronise with
    assert _children_of(out) == []


def test_reproduce_graph_engine_equals_in_process(tmp_path, domain_id):
    """`telerehab reproduce --graph` runs a row as a node graph on its own domain and reads
    its faults from the bag; the digits equal the in-process engine's."""
    from telerehab_launch.reproduce import Job, run_job
    job = Job("qube-single", "rbfnn")
    short = [("/**", "duration", 1.5)]
    graph = run_job((job, False, "graph", str(tmp_path), domain_id, short))
    inproc = run_job((job, False, "inprocess", str(tmp_path), domain_id, short))
    assert graph["fault"] == inproc["fault"] == ""
    assert [{k: j[k] for k in KEYS} for j in graph["joints"]] == \
        [{k: j[k] for k in KEYS} for j in inproc["joints"]]
    # a fault (a software range the reference leaves) is read back from the recording
    tight = short + [("master_controller", "safety.position_max", [0.05])]
    assert run_job((job, False, "graph", str(tmp_path / "f"), domain_id, tight))["fault"]
