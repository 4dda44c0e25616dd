"""Range sweep (section 7.3): parameter shortcuts, the stability rule, the CLI table."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from telerehab_launch.sweep import (Axis, GE_P_BAD_TO_GOOD, SweepRow, _classify, format_grid,
                                    format_sweep, ge_p_good_to_bad, grid_points, point_sets,
                                    sweep_sets)


def _result(**kw):
    r = {"fault_master": "", "fault_slave": "", "saturated_s": [0.0, 0.0],
         "joints": [{"name": "joint1", "xi_max_deg": 2.0}]}
    r.update(kw)
    return r


def test_shortcuts_set_every_joint():
    assert sweep_sets("delay", 0.3, 1) == ["channel.m2s.mean:=0.3", "channel.s2m.mean:=0.3"]
    assert sweep_sets("psi", 0.02, 2) == ["synthesis.psi:=[0.02, 0.02]"]
    assert sweep_sets("frequency", 1.5, 2) == ["reference.frequency:=[1.5, 1.5]"]
    assert sweep_sets("therapist.gain", 0.5, 1) == ["therapist.gain:=0.5"]
    assert sweep_sets("jitter", 0.004, 1) == [
        "channel.m2s.kind:=uniform", "channel.m2s.jitter:=0.004",
        "channel.s2m.kind:=uniform", "channel.s2m.jitter:=0.004"]
    assert sweep_sets("loss", 0.1, 2) == [
        "channel.m2s.loss:=bernoulli", "channel.m2s.loss_rate:=0.1",
        "channel.s2m.loss:=bernoulli", "channel.s2m.loss_rate:=0.1"]
    with pytest.raises(ValueError, match="unknown sweep parameter"):
        sweep_sets("speed", 1.0, 1)


@pytest.mark.parametrize("rate", [0.0, 0.05, 0.2, 0.5, 0.8])
def test_ge_loss_is_the_stationary_loss_rate_of_a_pure_gilbert_channel(rate):
    """ge_loss r: p_good_to_bad chosen so that the GE chain loses r of the samples."""
    from telerehab_channel.laws.loss import GilbertElliottLoss
    import numpy as np
    lines = sweep_sets("ge_loss", rate, 1)
    for d in ("m2s", "s2m"):
        assert f"channel.{d}.loss:=gilbert_elliott" in lines
        assert f"channel.{d}.loss_good:=0.0" in lines and f"channel.{d}.loss_bad:=1.0" in lines
        assert f"channel.{d}.p_bad_to_good:={GE_P_BAD_TO_GOOD!r}" in lines
    p_gb = float(next(ln for ln in lines if ln.startswith("channel.m2s.p_good_to_bad")).split(":=")[1])
    model = GilbertElliottLoss(p_gb, GE_P_BAD_TO_GOOD, 0.0, 1.0, np.random.default_rng(0))
    assert model.stationary_loss_rate == pytest.approx(rate, abs=1e-12)
    assert model.mean_burst_length == pytest.approx(1 / GE_P_BAD_TO_GOOD) or rate == 0.0


@pytest.mark.parametrize("rate, match", [(0.9, "above 0.8"), (1.0, r"in \[0, 1\)"),
                                         (-0.1, r"in \[0, 1\)")])
def test_ge_loss_out_of_reach_is_refused(rate, match):
    with pytest.raises(ValueError, match=match):
        ge_p_good_to_bad(rate)


def test_grid_is_row_major_and_each_point_sets_both_axes():
    axes = [Axis("delay", [0.5, 1.0]), Axis("jitter", [0, 0.1, 0.2])]
    points = grid_points(axes)
    assert points == [(0.5, 0.0), (0.5, 0.1), (0.5, 0.2), (1.0, 0.0), (1.0, 0.1), (1.0, 0.2)]
    assert point_sets(axes, (1.0, 0.1), 1) == [
        "channel.m2s.mean:=1.0", "channel.s2m.mean:=1.0",
        "channel.m2s.kind:=uniform", "channel.m2s.jitter:=0.1",
        "channel.s2m.kind:=uniform", "channel.s2m.jitter:=0.1"]
    assert grid_points([Axis("psi", [0.01, 0.04])]) == [(0.01,), (0.04,)]


@pytest.mark.parametrize("first, second", [("loss", "ge_loss"), ("delay", "channel.m2s.mean"),
                                           ("jitter", "jitter")])
def test_two_axes_on_one_parameter_are_refused(first, second):
    axes = [Axis(first, [0.1]), Axis(second, [0.2])]
    with pytest.raises(ValueError, match="both set channel.m2s"):
        point_sets(axes, (0.1, 0.2), 1)


def test_an_axis_needs_values():
    with pytest.raises(ValueError, match="no values"):
        Axis("delay", [])


@pytest.mark.parametrize("result, stable, reason", [
    (_result(), True, ""),
    (_result(fault_slave="joint 1 left the software range"), False, "slave fault"),
    (_result(joints=[{"name": "joint1", "xi_max_deg": 12.0}]), False, "xi_max 12.0"),
    (_result(joints=[{"name": "joint1", "xi_max_deg": math.nan}]), False, "xi_max nan"),
    (_result(saturated_s=[0.0, 1.5]), False, "slave command saturated for 1.5 s"),
    (_result(fault_plant="plant fault at t = 3.000 s: joint 1 past its hard stop"), False,
     "plant fault at t = 3.000 s"),
])
def test_stability_rule(result, stable, reason):
    ok, why = _classify(result, xi_bound_deg=10.0, lockup_s=1.0)
    assert ok is stable and reason in why


def test_table_says_where_stability_ends():
    rows = [SweepRow(v, v < 0.6, "" if v < 0.6 else "master fault", [2.0], [0.05], [0.01], [106.0])
            for v in (0.1, 0.5, 0.7)]
    text = format_sweep("delay", rows)
    assert "stable for delay in [0.1, 0.5]; unstable at 0.7" in text
    assert text.splitlines()[3].split()[1] == "NO"


def _map_rows():
    fault = "master fault: joint 1 at 100.0 deg left the software range [-10.0, 100.0] deg"
    rows = []
    for d in (0.5, 1.0, 2.0):
        for j in (0.0, 0.2):
            bad = d == 2.0
            rows.append(SweepRow(d, not bad, fault if bad else "", [150.0 if bad else 2.0 + j],
                                 [0.05], [0.01 + d / 100], [110.0], by=j))
    rows[3] = SweepRow(1.0, False, "slave command saturated for 1.5 s", [3.0], [0.2], [0.1],
                       [None], by=0.2)
    return rows


def test_map_table_has_a_row_per_value_and_numbered_reasons():
    text = format_grid("delay", "jitter", _map_rows())
    lines = text.splitlines()
    assert lines[0] == "| delay ↓ jitter → | 0 | 0.2 |"
    assert lines[1] == "|---|---|---|"
    assert lines[2] == "| 0.5 | yes 2.00 | yes 2.20 |"
    assert lines[3] == "| 1 | yes 2.00 | NO [1] |"
    assert lines[4] == "| 2 | NO [2] | NO [2] |"
    assert "Stable in 3 of 6 runs." in text
    assert "- [1] slave command saturated for 1.5 s" in lines
    assert "- [2] master fault: joint 1 at 100.0 deg left the software range" in text
    tp = format_grid("delay", "jitter", _map_rows(), metric="tp_rmse").splitlines()
    assert tp[2] == "| 0.5 | yes 0.015 | yes 0.015 |"


@pytest.mark.parametrize("argv, line", [
    (["--by", "jitter"], "argument --by: expected PARAM and at least one VALUE"),
    (["--by", "jitter", "0.1", "wide"], "argument --by: invalid float value: 'wide'"),
    (["--pool", "ray"], "argument --pool: invalid choice: 'ray'"),
    (["--metric", "tp"], "argument --metric: invalid choice: 'tp'"),
])
def test_sweep_options_are_checked_by_the_parser(capsys, argv, line):
    from telerehab_launch import cli
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args(["sweep", "qube-tele", "delay", "0.5"] + argv)
    assert done.value.code == 2
    assert line in capsys.readouterr().err


def test_sweep_and_reproduce_take_a_second_axis_and_a_pool():
    from telerehab_launch import cli
    args = cli.build_parser().parse_args(
        ["sweep", "qube-tele", "delay", "0.5", "1", "--by", "ge_loss", "0", "0.1",
         "--map", "m.png", "--scheduler", "tcp://127.0.0.1:8786"])
    assert (args.values, args.by, args.map) == ([0.5, 1.0], ("ge_loss", [0.0, 0.1]), "m.png")
    assert (args.pool, args.scheduler, args.metric) == ("local", "tcp://127.0.0.1:8786", "xi_max")
    args = cli.build_parser().parse_args(["reproduce", "--pool", "dask", "--jobs", "2"])
    assert (args.pool, args.scheduler, args.jobs) == ("dask", None, 2)


def test_map_without_a_second_axis_is_refused(capsys):
    from telerehab_launch import cli
    assert cli.main(["sweep", "qube-tele", "delay", "0.5", "--map", "m.png"]) == 2
    assert "--map draws a two-parameter sweep" in capsys.readouterr().err


def test_cli_sweep_runs_and_prints_the_table():
    short = ["/**.duration:=3.0", "/**.bilateral_start:=[1.0]", "reference.oscillation_end:=1.0",
             "master_controller.adaptation_end:=1.0", "slave_controller.adaptation_end:=1.0"]
    cmd = [str(Path(sys.prefix) / "bin" / "telerehab"), "sweep", "qube-tele", "delay", "0.05", "0.1",
           "--jobs", "2", "--no-progress"]
    for s in short:
        cmd += ["--set", s]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.splitlines()
    assert lines[0].split()[:2] == ["delay", "stable"]
    assert [ln.split()[0] for ln in lines[1:3]] == ["0.05", "0.1"]
    bad = subprocess.run(cmd[:3] + ["speed", "1.0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown sweep parameter" in bad.stderr


def test_cli_map_prints_the_grid_and_draws_the_png(tmp_path):
    """``--by`` and ``--map``: the Markdown grid on stdout, the PNG where it was asked."""
    cmd = [str(Path(sys.prefix) / "bin" / "telerehab"), "sweep", "qube-tele", "delay", "0.05",
           "--by", "jitter", "0", "0.02", "--map", str(tmp_path / "map.png"), "--jobs", "2",
           "--no-progress", "--metric", "tp_rmse"]
    for s in ["/**.duration:=3.0", "/**.bilateral_start:=[1.0]", "reference.oscillation_end:=1.0",
              "master_controller.adaptation_end:=1.0", "slave_controller.adaptation_end:=1.0"]:
        cmd += ["--set", s]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.splitlines()
    assert lines[0] == "| delay ↓ jitter → | 0 | 0.02 |"
    assert lines[2].startswith("| 0.05 | yes ")
    assert "TP_RMSE [Nm] per joint" in res.stdout
    assert lines[-1] == f"map: {tmp_path / 'map.png'}"
    assert (tmp_path / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_default_therapist_keeps_the_range_of_section_7_3():
    """Section 7.3 on the compressed qube-tele timeline (RBFNN-I, HTR, default K_t): stable at
    1.1 s each way and at psi 0.001 and 0.04, unstable at 2.0 s each way. The integral
    therapist overshoots by about K_t times the loop delay (docs/assumptions.md): with
    K_t = 0.5 the 1.1 s row faults, so this fails if the gain or the delay handling drifts."""
    from telerehab_launch.reproduce import compress
    from telerehab_launch.sweep import run_sweep
    base = [f"{n}.{p}:={v!r}" for n, p, v in compress(exo=False, bilateral=True)]
    base += [f"{n}.controller:='rbfnn'" for n in ("master_controller", "slave_controller")]
    base += ["synthesis.strategy:='htr'"]
    delay = run_sweep("qube-tele", "delay", [1.1, 2.0], base, progress=False)
    psi = run_sweep("qube-tele", "psi", [0.001, 0.04], base, progress=False)
    assert [r.stable for r in delay] == [True, False], format_sweep("delay", delay)
    assert "left the software range" in delay[1].reason
    assert all(r.stable for r in psi), format_sweep("psi", psi)
    # lower psi, lower fidelity (the thesis: TP 0.4 / 0.1 Nm at 0.001), still bounded
    assert psi[0].tp_rmse_nm[0] > psi[1].tp_rmse_nm[0]


def test_a_point_the_channel_refuses_stops_the_sweep_before_any_run():
    """A jitter wider than the delay gives negative delays: refused up front, with the point."""
    from telerehab_launch.sweep import run_sweep
    with pytest.raises(ValueError, match=r"delay 0.1, jitter 0.2: .*gives negative delays"):
        run_sweep("qube-tele", "delay", [0.5, 0.1], ["/**.duration:=3.0"], progress=False,
                  by=("jitter", [0.0, 0.2]))
