"""Range sweep (section 7.3): parameter shortcuts, the stability rule, the CLI table."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from telerehab_launch.sweep import _classify, format_sweep, sweep_sets, SweepRow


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
    assert bad.returncode == 1 and "unknown sweep parameter" in bad.stderr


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
