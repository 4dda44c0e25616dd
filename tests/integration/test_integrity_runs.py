"""Nothing lost, nothing mixed, nothing silently ignored (issue 23): real lockstep runs on
their own domains."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from harness import read_in_other_process, telerehab

QUIET = ("--quiet", "--no-progress", "--no-plot")


def test_a_second_run_into_the_same_folder_changes_nothing(tmp_path, domain_id):
    """The issue's reproduction: a recorded run, then a --no-record one with another seed
    into the same --out: refused with one line (exit 2), the first run's files intact;
    --force replaces the folder whole (its bag too)."""
    out = tmp_path / "R"
    first = telerehab("run", "qube-single", "--duration", "0.5", "--out", str(out),
                      "--domain-id", str(domain_id), *QUIET)
    assert first.returncode == 0, first.stderr[-2000:]
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = telerehab("run", "qube-single", "--duration", "0.5", "--no-record", "--seed", "7",
                      "--out", str(out), "--domain-id", str(domain_id), *QUIET)
    assert again.returncode == 2
    assert again.stderr.strip().splitlines() == [
        f"telerehab: error: {out} holds an earlier output (bag, logs, metrics.json, "
        "params.yaml); a run folder is never written twice: choose another --out, or "
        "--force to replace it whole"]
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    forced = telerehab("run", "qube-single", "--duration", "0.5", "--no-record", "--seed", "7",
                       "--out", str(out), "--force", "--domain-id", str(domain_id), *QUIET)
    assert forced.returncode == 0, forced.stderr[-2000:]
    assert json.loads((out / "metrics.json").read_text())["seed"] == 7
    assert not (out / "bag").exists()       # nothing of the first run is left beside it
    assert forced.stderr.count("--force: replacing") == 1


def _launch(out, domain_id, *args):
    exe = str(Path(sys.prefix) / "bin" / "telerehab")
    return subprocess.Popen([exe, "run", "qube-single", "--out", str(out), "--domain-id",
                             str(domain_id), "--no-plot", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _until_started(proc) -> list[str]:
    """The launcher's stderr up to its plant's start line (the run's time started)."""
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if "[master_plant]" in line and "start:" in line:
            return lines
    raise AssertionError(f"the run ended (code {proc.wait()}) before time started:\n"
                         + "".join(lines))


def _rtfs(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"RTF (\d+\.\d+)", text)]


def test_a_bag_replayed_onto_a_live_run_is_kept_out_of_its_bag(tmp_path, domain_id):
    """The issue's reproduction, made deterministic: another run's bag replayed onto a
    live run's domain (its /telerehab/start of another run id, its samples from stamp 0).
    The live run stops with a graph fault; its bag holds only its own start and samples
    (it scores: no 'holds 2 runs', no repeated stamps), its recorder names what it left
    out, and its progress shows no impossible real-time factor."""
    other = telerehab("run", "qube-single", "--duration", "1", "--out", str(tmp_path / "other"),
                      "--domain-id", str(domain_id), *QUIET)
    assert other.returncode == 0, other.stderr[-2000:]
    live = _launch(tmp_path / "A", domain_id, "--duration", "60")
    head = _until_started(live)
    replay = telerehab("replay", str(tmp_path / "other" / "bag"), "--rate", "0",
                       "--domain-id", str(domain_id), "--no-progress")
    err = "".join(head) + live.communicate()[1]
    assert replay.returncode == 0, replay.stderr[-2000:]
    last = err.splitlines()[-1]
    # the graph guard's first finding ends the run: the replay's start of another run id, or
    # its publisher on a loop topic (whichever the guard sees first)
    assert live.returncode == 1 and "graph fault" in last and (
        "another" in last or "two runs" in last), err[-3000:]
    log = (tmp_path / "A" / "logs" / "graph.log").read_text()
    # whether the replay's messages reach the recorder before the guard ends the run is a
    # race (the intra-process path made the live run faster): when they did, they were left
    # out and named; either way the bag below holds one run
    if "another publisher" in log:
        assert re.search(r"not recorded \d+ messages of another publisher of run 'run-", log), \
            log[-3000:]
    seen = read_in_other_process(tmp_path / "A" / "bag")
    assert seen["counts"]["/telerehab/start"] == 1, seen["counts"]
    score = telerehab("score", str(tmp_path / "A" / "bag"), "--json")
    assert score.returncode == 0, score.stderr
    result = json.loads(score.stdout)
    assert result["joints"][0]["samples"] > 0
    assert not any("repeat a stamp" in w for w in result["warnings"]), result["warnings"]
    assert all(r < 20.0 for r in _rtfs(err)), _rtfs(err)


def test_score_refuses_another_runs_parameters_and_takes_the_mcap_file(tmp_path, domain_id):
    """The issue's reproductions: DIR/bag/bag.mcap scores with DIR/params.yaml (as the
    bag folder does); an exo parameter file on a QUBE bag, or the run's own file with
    another duration, is refused with one line and exit 2."""
    import yaml
    from telerehab_launch.scenario import available
    out = tmp_path / "R"
    run = telerehab("run", "qube-single", "--duration", "0.5", "--out", str(out),
                    "--domain-id", str(domain_id), *QUIET)
    assert run.returncode == 0, run.stderr[-2000:]
    folder = telerehab("score", str(out / "bag"), "--json")
    mcap = telerehab("score", str(out / "bag" / "bag.mcap"), "--json")
    assert folder.returncode == 0 and mcap.returncode == 0, mcap.stderr
    assert json.loads(mcap.stdout)["joints"] == json.loads(folder.stdout)["joints"]
    exo = telerehab("score", str(out / "bag"), "--params", str(available()["exo-single"]))
    assert exo.returncode == 2
    assert exo.stderr.strip().splitlines() == [
        f"telerehab: error: {out / 'bag'}: the parameters are not this bag's run: scenario "
        "'exo-single', the bag's is 'qube-single'"]
    # issue #33 item 15: a bilateral scenario's parameters said 'no messages on
    # /master/tau_refl (telepresence is on)'; the scenario is named as the other way round
    tele = telerehab("score", str(out / "bag"), "--params", str(available()["qube-tele"]))
    assert tele.returncode == 2
    assert tele.stderr.strip().splitlines() == [
        f"telerehab: error: {out / 'bag'}: the parameters are not this bag's run: scenario "
        "'qube-tele', the bag's is 'qube-single'"]
    doc = yaml.safe_load((out / "params.yaml").read_text())
    doc["/**"]["ros__parameters"]["duration"] = 2.0
    (tmp_path / "other.yaml").write_text(yaml.safe_dump(doc))
    longer = telerehab("score", str(out / "bag"), "--params", str(tmp_path / "other.yaml"))
    assert longer.returncode == 2 and len(longer.stderr.strip().splitlines()) == 1
    assert "duration 2 s, the bag's run 0.5 s" in longer.stderr


def test_a_graph_run_whose_channel_clips_says_so(tmp_path, domain_id):
    """channel.m2s.mean 3 s past the 2 s maximum: the result names the clipping."""
    out = tmp_path / "clip"
    res = telerehab("run", "qube-tele", "--duration", "1", "--set", "channel.m2s.mean:=3.0",
                    "--out", str(out), "--domain-id", str(domain_id), *QUIET)
    assert res.returncode == 0, res.stderr[-2000:]
    channel = json.loads((out / "metrics.json").read_text())["channel"]
    assert channel["master_to_slave"]["clipped"] == channel["master_to_slave"]["received"] > 0
    assert channel["slave_to_master"]["clipped"] == 0
    assert "warning: channel master_to_slave: " in res.stdout


def _children_of(out: Path) -> list[int]:
    res = subprocess.run(["pgrep", "-f", str(out / "params.yaml")], capture_output=True,
                         text=True)
    return [int(x) for x in res.stdout.split()]


@pytest.mark.parametrize("sig, moment", [
    (signal.SIGINT, "telerehab: qube-single"),     # the nodes just spawned, importing
    (signal.SIGTERM, "telerehab: qube-single"),
    (signal.SIGTERM, "start:"),                    # time running
])
def test_a_signal_at_any_moment_is_one_line_and_a_defined_exit_code(tmp_path, domain_id, sig,
                                                                     moment):
    """SIGINT or SIGTERM while the nodes start up or while the run runs, one process per
    node: no traceback (the launcher's or a node's), the last line 'telerehab: error:
    interrupted (SIG...)', exit code 128 + the signal, no node process left."""
    out = tmp_path / "sig"
    proc = _launch(out, domain_id, "--duration", "60", "--compose", "none", "--no-progress")
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if moment in line:
            break
    proc.send_signal(sig)
    err = "".join(lines) + proc.communicate()[1]
    assert proc.returncode == 128 + sig, err[-3000:]
    assert "Traceback" not in err and "C extension" not in err, err[-3000:]
    assert err.strip().splitlines()[-1] == f"telerehab: error: interrupted ({sig.name})"
    assert _children_of(out) == []


def test_view_errors_have_the_commands_prefix(domain_id):
    """`telerehab view` on a taken port: one line with the prefix of every subcommand, exit
    2 (refused before the start, README exit codes)."""
    import socket
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = telerehab("view", "--port", str(port), "--domain-id", str(domain_id))
    lines = [line for line in res.stderr.splitlines() if "error" in line.lower()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith(
        f"telerehab: error: view: cannot serve on 127.0.0.1:{port}: "), res.stderr


def test_a_run_started_beside_another_shows_no_impossible_rtf(tmp_path, domain_id):
    """The issue's 'RTF 453.39': a second run on the domain of one whose time is 6 s in
    took the first one's start and /clock for its own. It fails with its graph fault and
    shows no progress of the other run, also when the first one found it first and left the
    domain at once (it hands its start over before it leaves). The second run may show
    progress lines of its own before discovery brings it the first one's start (on a fast
    machine its first 6 s take less than that); each must be its own: the simulated times
    of its own start, at a real-time factor a lockstep run can have."""
    # long enough to be still running when the second has started (it is stopped below)
    first = _launch(tmp_path / "A", domain_id, "--duration", "600")
    for line in first.stderr:             # its first progress line: 6 s simulated
        if line.startswith("progress:"):
            break
    second = _launch(tmp_path / "B", domain_id, "--duration", "60")
    err = second.communicate()[1]
    first.send_signal(signal.SIGINT)
    first.communicate()
    assert second.returncode == 1 and "graph fault" in err and (
        "another" in err or "two runs" in err), err[-2000:]
    assert all(r < 20.0 for r in _rtfs(err)), err[-2000:]
    own = [float(m) for m in re.findall(r"^progress: ([0-9.]+)/60\.0 s", err, re.M)]
    # each line at the next 10 % of its own 60 s: 6.x, 12.x, ... (never another run's time)
    assert [int(t // 6.0) for t in own] == list(range(1, len(own) + 1)), err[-2000:]

