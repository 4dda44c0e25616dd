"""Sweeps on single systems, sweeps as data (JSON Lines, CSV, table) and `telerehab map`."""
from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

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


# -- the one output rule, rows as they finish (issue #33 items 3-5, 14) -------------------
KP = ["sweep", "qube-single", "master_controller.arii.kp"]


def _sweep(out, *values, extra=()):
    return cli.main([*KP, *values, "--duration", "1", "--jobs", "1", "--no-progress",
                     "--out", str(out), *extra])


def test_a_sweep_into_an_earlier_sweeps_folder_is_refused_without_force(tmp_path, capsys):
    """Item 3: the same --out with fewer values went from 3 rows to 1, exit 0."""
    out = tmp_path / "D"
    assert _sweep(out, "4", "8", "16") == 0
    before = (out / "sweep.jsonl").read_text()
    capsys.readouterr()
    assert _sweep(out, "4") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"telerehab: error: {out} holds an earlier output (sweep.csv, sweep.jsonl, "
                   "sweep.txt); a sweep folder is never written twice: choose another --out, "
                   "or --force to replace it whole"]
    assert (out / "sweep.jsonl").read_text() == before
    assert _sweep(out, "4", extra=["--force"]) == 0
    assert len((out / "sweep.jsonl").read_text().splitlines()) == 1


@pytest.mark.parametrize("held", ["notes.txt", "file"])
def test_a_sweep_out_holding_others_files_or_naming_a_file_is_refused(tmp_path, capsys, held):
    """Items 3-4: beside someone's notes.txt, or into a file: refused before any run (the
    file case ran the whole sweep, then a FileExistsError traceback, exit 1)."""
    if held == "file":
        out = tmp_path / "D"
        out.write_text("mine")
        line = f"--out {out} is a file, not a folder"
    else:
        out = tmp_path / "D"
        out.mkdir()
        (out / held).write_text("mine")
        line = f"{out} holds notes.txt, which no sweep writes"
    assert _sweep(out, "4", extra=["--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and line in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["D"]
    assert (out if held == "file" else out / held).read_text() == "mine"


def test_an_unwritable_out_is_refused_before_any_run(tmp_path, capsys, monkeypatch):
    """Item 4, a read-only folder (as root every folder is writable, so the check is what
    is tested here): refused before any run, one line."""
    from telerehab_launch import outdir
    monkeypatch.setattr(outdir.os, "access", lambda path, mode: False)
    ran = []
    monkeypatch.setattr("telerehab_launch.sweep.open_pool", lambda *a, **k: ran.append(a))
    assert _sweep(tmp_path / "D", "4") == 2
    assert "cannot write into output folder" in capsys.readouterr().err and not ran


SWEEP_8 = [sys.executable, "-m", "telerehab_launch.cli", *KP, *(str(v) for v in range(1, 9)),
           "--duration", "3", "--jobs", "1", "--no-progress", "--out"]


def test_an_interrupted_sweep_keeps_its_rows_marked_partial_and_resumes(tmp_path):
    """Item 5: Ctrl-C after 2 of 8 rows left no folder. Now the finished rows are in
    DIR/sweep.jsonl, marked partial (exit 130, one line saying so); --resume runs only the
    missing points, and the result equals an uninterrupted sweep's, row for row."""
    out = tmp_path / "D"
    proc = subprocess.Popen([*SWEEP_8, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    rows = out / "sweep.jsonl"
    while proc.poll() is None and (not rows.exists() or len(rows.read_text().splitlines()) < 2):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    kept = [json.loads(line) for line in rows.read_text().splitlines()]
    assert 2 <= len(kept) < 8 and all(r["partial"] is True for r in kept)
    assert f"{len(kept)} of 8 rows kept in {rows}, marked partial" in err
    assert "Traceback" not in err
    assert not (out / "sweep.txt").exists()
    resumed = subprocess.run([*SWEEP_8, str(out), "--resume"], capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"0/{8 - len(kept)}" not in resumed.stderr
    whole = subprocess.run([*SWEEP_8, str(tmp_path / "whole")], capture_output=True,
                           text=True, timeout=300)
    assert whole.returncode == 0
    assert rows.read_text() == (tmp_path / "whole" / "sweep.jsonl").read_text()
    assert (out / "sweep.txt").read_text() == (tmp_path / "whole" / "sweep.txt").read_text()
    again = subprocess.run([*SWEEP_8, str(out), "--resume"], capture_output=True, text=True,
                           timeout=60)
    assert again.returncode == 2 and "finished; nothing to resume" in again.stderr


def test_resume_refuses_rows_of_another_sweep(tmp_path, capsys):
    """A partial row of another point (here another --duration) is not taken for this one."""
    from telerehab_launch.sweep_data import sweep_log
    rows = run_sweep("qube-single", "master_controller.arii.kp", [4.0], ["/**.duration:=1.0"],
                     jobs=1, progress=False)
    (tmp_path / "D").mkdir()
    sweep_log(tmp_path / "D").add(rows[0].record)
    assert cli.main([*KP, "4", "--duration", "2", "--no-progress", "--out",
                     str(tmp_path / "D"), "--resume"]) == 2
    assert "the earlier row master_controller.arii.kp 4 is not a point of this sweep" in \
        capsys.readouterr().err


def test_map_out_is_a_png_file_and_a_missing_metric_is_refused(grid_sweep, tmp_path, capsys):
    """Item 14: --out DIR/ wrote DIR.png beside the folder, --out name wrote name.png and
    printed name; tp_rmse of a single-system sweep drew an empty map on a 0-1 scale; a
    binary file gave a codec error naming no file."""
    out, argv = grid_sweep
    if not (out / "sweep.jsonl").exists():
        assert cli.main(argv) == 0
    capsys.readouterr()
    folder = tmp_path / "maps"
    folder.mkdir()
    assert cli.main(["map", str(out), "--out", f"{folder}/"]) == 2
    assert f"{folder}/ is a folder; name the map's PNG file" in capsys.readouterr().err
    assert cli.main(["map", str(out), "--out", str(tmp_path / "name")]) == 2
    assert "a map is a PNG file; name it name.png" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]
    single = run_sweep("qube-single", "master_controller.arii.kp", [4.0], ["/**.duration:=1.0"],
                       jobs=1, progress=False, by=("master_controller.arii.ki", [0.1]))
    write_sweep(tmp_path / "single", single, "table")
    assert cli.main(["map", str(tmp_path / "single"), "--metric", "tp_rmse"]) == 2
    assert "no run of this sweep has TP_RMSE" in capsys.readouterr().err
    assert not (tmp_path / "single" / "sweep.png").exists()
    (tmp_path / "binary.jsonl").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    assert cli.main(["map", str(tmp_path / "binary.jsonl")]) == 2
    assert f"{tmp_path / 'binary.jsonl'}: not a sweep file (not UTF-8" in capsys.readouterr().err
