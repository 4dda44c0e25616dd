"""Sweeps on single systems, sweeps as data (JSON Lines, CSV, table) and `telerehab map`."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from matplotlib.image import imread

from telerehab_launch import cli
from telerehab_launch.scenario import load
from telerehab_launch.sweep import format_grid, run_sweep
from telerehab_launch.sweep_data import SweepFileError, read_sweep, write_sweep
from telerehab_launch.sweep_map import draw_map
from telerehab_launch.sweep_runs import JOINT_FIELDS, list_widths

SHORT_TELE = ["/**.duration:=3.0", "/**.bilateral_start:=[1.0]", "reference.oscillation_end:=1.0",
              "master_controller.adaptation_end:=1.0", "slave_controller.adaptation_end:=1.0"]


def test_single_system_gain_sweep_runs_and_prints(capsys):
    """`telerehab sweep qube-single master_controller.arii.kp 4 8 16`: a row per gain, a
    stiffer loop tracks closer."""
    assert cli.main(["sweep", "qube-single", "master_controller.arii.kp", "4", "8", "16",
                     "--duration", "2", "--no-progress", "--jobs", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["master_controller.arii.kp", "stable"]
    rows = [ln.split() for ln in lines[1:4]]
    assert [r[:2] for r in rows] == [["4", "yes"], ["8", "yes"], ["16", "yes"]]
    xi = [float(r[2]) for r in rows]
    assert xi[0] > xi[1] > xi[2]
    assert lines[4] == "stable at every value tried (4 to 16)"


def test_a_per_joint_gain_takes_the_swept_value_on_every_joint():
    """A NODE.PARAM that holds a list gets the scalar in each entry (2 joints on the exo)."""
    assert list_widths(load("exo-single"), ["master_controller.arii.kp", "reference.duration"]) \
        == {"master_controller.arii.kp": 2}
    assert list_widths(load("qube-single"), ["master_controller.arii.kp"]) \
        == {"master_controller.arii.kp": 1}


def test_exo_single_two_parameter_grid_prints_the_map_table(capsys):
    assert cli.main(["sweep", "exo-single", "master_controller.arii.kp", "2", "--by",
                     "master_controller.arii.lam", "1", "4", "--duration", "2",
                     "--no-progress", "--jobs", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| master_controller.arii.kp ↓ master_controller.arii.lam → | 1 | 4 |"
    assert lines[2].startswith("| 2 | yes ")


def test_channel_shortcuts_on_a_single_system_are_one_line():
    with pytest.raises(Exception, match="node 'channel' is not part of scenario 'qube-single'"):
        run_sweep("qube-single", "delay", [0.1], [], progress=False, jobs=1)


def test_strategy_on_a_single_system_is_refused(capsys):
    assert cli.main(["sweep", "qube-single", "master_controller.arii.kp", "4",
                     "--strategy", "htr"]) == 2      # refused: cli.EXIT_CODES
    assert "'qube-single' is a single system" in capsys.readouterr().err


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory):
    """A 2 x 2 bilateral sweep written with --out and its own --map."""
    out = tmp_path_factory.mktemp("sweep")
    argv = ["sweep", "qube-tele", "delay", "0.05", "0.1", "--by", "jitter", "0", "0.02",
            "--jobs", "2", "--no-progress", "--out", str(out), "--map", str(out / "own.png")]
    for s in SHORT_TELE:
        argv += ["--set", s]
    return out, argv


def test_out_writes_every_run_as_json_lines_csv_and_the_table(grid_sweep, capsys):
    """One record per run with metrics.json's fields, the grid values and the verdict; the CSV
    holds the same numbers; sweep.txt is the printed table."""
    out, argv = grid_sweep
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    records = [json.loads(line) for line in (out / "sweep.jsonl").read_text().splitlines()]
    assert [r["grid"] for r in records] == [{"delay": d, "jitter": j}
                                           for d in (0.05, 0.1) for j in (0.0, 0.02)]
    for r in records:
        assert {"scenario", "case", "controller", "strategy", "mode", "seed", "duration_s",
                "joints", "engine", "stable", "reason"} <= set(r)
        assert (r["scenario"], r["strategy"], r["engine"], r["duration_s"]) == \
            ("qube-tele", "htr", "inprocess", 3.0)
        assert [tuple(j) for j in r["joints"]] == [JOINT_FIELDS]
        assert isinstance(r["stable"], bool) and isinstance(r["reason"], str)
    table = (out / "sweep.txt").read_text()
    assert table.rstrip("\n") in printed
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["delay"]) for r in rows] == [0.05, 0.05, 0.1, 0.1]
    assert [float(r["joint1.xi_max_deg"]) for r in rows] == \
        [r["joints"][0]["xi_max_deg"] for r in records]


def test_map_from_the_file_is_pixel_equal_to_the_sweeps_own(grid_sweep, capsys):
    """`telerehab map DIR/sweep.jsonl` draws the sweep's PNG again, pixel for pixel."""
    out, argv = grid_sweep
    if not (out / "sweep.jsonl").exists():
        assert cli.main(argv) == 0
    assert cli.main(["map", str(out / "sweep.jsonl"), "--out", str(out / "again.png")]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == f"map: {out / 'again.png'}"
    own, again = imread(out / "own.png"), imread(out / "again.png")
    assert own.shape == again.shape and np.array_equal(own, again)
    # an option changes the picture: the same file on another colour scale
    assert cli.main(["map", str(out), "--out", str(out / "magma.png"), "--cmap", "magma",
                     "--vmin", "0", "--vmax", "5"]) == 0
    assert not np.array_equal(own, imread(out / "magma.png"))


def test_rows_read_back_equal_the_rows_written(tmp_path):
    """read_sweep gives the rows the sweep had (same values to the bit), so the table too."""
    rows = run_sweep("qube-single", "master_controller.arii.kp", [4.0],
                     ["/**.duration:=1.0"], jobs=1, progress=False,
                     by=("master_controller.arii.ki", [0.1, 0.2]))
    table = format_grid("master_controller.arii.kp", "master_controller.arii.ki", rows)
    write_sweep(tmp_path, rows, table)
    axes, back = read_sweep(tmp_path / "sweep.jsonl")
    assert axes == ["master_controller.arii.kp", "master_controller.arii.ki"]
    assert [(r.value, r.by, r.stable, r.xi_max_deg) for r in back] == \
        [(r.value, r.by, r.stable, r.xi_max_deg) for r in rows]
    assert format_grid(*axes, back) == table


@pytest.mark.parametrize("text, match", [
    ('{"grid": {"a": 1}, "joints": []}\nnot json\n', r"sweep.jsonl:1: not a sweep record"),
    ('{"grid": {"a": 1}, "joints": [], "stable": true, "reason": ""}\n{"grid": {"b": 1}, '
     '"joints": [], "stable": true, "reason": ""}\n', r"sweep.jsonl:2: grid \['b'\]"),
    ("", "no sweep records"),
])
def test_a_broken_sweep_file_names_file_and_line(tmp_path, text, match):
    (tmp_path / "sweep.jsonl").write_text(text)
    with pytest.raises(SweepFileError, match=match):
        read_sweep(tmp_path)


def test_map_options_and_files_are_checked(tmp_path, capsys):
    """A one-parameter file, an unknown colour scale, inverted bounds: one line, exit 2."""
    rows = run_sweep("qube-single", "master_controller.arii.kp", [4.0],
                     ["/**.duration:=1.0"], jobs=1, progress=False)
    write_sweep(tmp_path / "one", rows, "table")
    assert cli.main(["map", str(tmp_path / "one")]) == 2
    assert "a map needs a two-parameter sweep" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown colour scale 'rainbowish'"):
        draw_map("a", "b", rows, tmp_path / "x.png", cmap="rainbowish")
    with pytest.raises(ValueError, match="the lower must be below the upper"):
        draw_map("a", "b", rows, tmp_path / "x.png", vmin=2.0, vmax=1.0)


@pytest.mark.parametrize("argv, line", [
    (["sweep", "qube-tele", "delay", "0.5", "--jobs", "0"], "argument --jobs: must be >= 1, got 0"),
    (["reproduce", "--jobs", "0"], "argument --jobs: must be >= 1, got 0"),
    (["site", "master", "qube-tele", "--peer-timeout", "0"],
     "argument --peer-timeout: must be > 0 s, got 0"),
    (["site", "master", "qube-tele", "--loss-timeout", "-1"],
     "argument --loss-timeout: must be > 0 s, got -1"),
])
def test_counts_and_timeouts_that_must_be_positive_are_one_line(capsys, argv, line):
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args(argv)
    err = capsys.readouterr().err
    assert done.value.code == 2 and line in err and len(err.strip().splitlines()) == 1
