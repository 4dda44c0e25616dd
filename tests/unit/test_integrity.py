"""Nothing lost, nothing mixed, nothing silently ignored (issue 23): the pure parts."""
from __future__ import annotations

import pytest

from telerehab_launch import cli
from telerehab_launch.launcher import RunInputError, claim_output
from telerehab_launch.reproduce import check_job, jobs_for
from telerehab_launch.sweep import run_sweep
from telerehab_common.spec import ParamError


# -- a run folder is never written twice ----------------------------------------------
def test_an_out_folder_with_earlier_output_is_refused_and_left_as_it_was(tmp_path):
    """--out naming a folder that holds anything is refused, its content untouched."""
    out = tmp_path / "R"
    (out / "logs").mkdir(parents=True)
    (out / "metrics.json").write_text('{"seed": 1}')
    with pytest.raises(RunInputError, match="never written twice.*--force"):
        claim_output(out, tmp_path / "default")
    assert (out / "metrics.json").read_text() == '{"seed": 1}'


def test_force_replaces_a_run_folder_whole(tmp_path):
    """--force removes every earlier file of a run folder, so nothing of it is mixed in."""
    out = tmp_path / "R"
    (out / "bag").mkdir(parents=True)
    (out / "bag" / "bag.mcap").write_bytes(b"old")
    (out / "metrics.json").write_text("{}")
    assert claim_output(out, tmp_path / "default", force=True) == out
    assert sorted(p.name for p in out.iterdir()) == ["logs"]


def test_force_does_not_remove_a_folder_that_is_not_a_run(tmp_path):
    """--force on a folder holding files no run writes is refused, naming one."""
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    with pytest.raises(RunInputError, match="thesis.tex, which no run writes"):
        claim_output(out, tmp_path / "default", force=True)
    assert (out / "thesis.tex").read_text() == "mine"


def test_an_empty_out_folder_is_taken(tmp_path):
    """An existing empty folder holds nothing to lose."""
    (tmp_path / "R").mkdir()
    assert claim_output(tmp_path / "R", tmp_path / "d") == tmp_path / "R"


def test_the_default_folder_name_stays_unique(tmp_path):
    """Two runs in the same second get two folders."""
    default = tmp_path / "runs" / "qube-single-arii-lockstep-20261220-062400"
    a = claim_output(None, default)
    b = claim_output(None, default)
    assert a == default and b == default.with_name(default.name + "-2")
    assert (b / "logs").is_dir()


# -- one parameter check for every command ----------------------------------------------
RUN_LINE = "master_controller: unknown parameter 'nosuch' (known: "


@pytest.mark.parametrize("argv", [
    ["run", "qube-tele", "--set", "master_controller.nosuch:=1", "--duration", "1"],
    ["sweep", "qube-tele", "master_controller.nosuch", "0.5", "--duration", "1"],
    ["sweep", "qube-tele", "delay", "0.5", "--set", "master_controller.nosuch:=1"],
    ["site", "master", "qube-tele", "--set", "master_controller.nosuch:=1"],
])
def test_every_command_refuses_an_unknown_parameter_with_the_line_of_run(argv, capsys):
    """run, sweep (PARAM and --set) and site give the same one line and exit code 2."""
    assert cli.main(argv + ["--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("telerehab: error: " + RUN_LINE), err


def test_sweep_refuses_a_misspelt_channel_parameter_before_any_run():
    """channel.m2s.meen is not swept as repeated baselines."""
    with pytest.raises(ParamError, match="channel: unknown parameter 'm2s.meen'"):
        run_sweep("qube-tele", "channel.m2s.meen", [0.5], [], progress=False)


def test_reproduce_checks_its_rows_as_run_does():
    """reproduce's rows pass the graph's check; an unknown override is refused."""
    job = jobs_for(True)[0]
    check_job(job, True)
    with pytest.raises(ParamError, match="unknown parameter 'nosuch'"):
        check_job(job, True, [("master_controller", "nosuch", 1.0)])
