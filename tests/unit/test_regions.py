"""Per-region tracking scores (Tables 5.1/5.6/5.11): boundaries, a synthetic signal with
known errors per region, and the live evaluator equal to the offline score of its bag."""
from __future__ import annotations

import math

import numpy as np
import pytest

from telerehab_common.core import Host
from telerehab_common.spec import ParamError, resolve
from telerehab_eval.config import EVAL_PARAMS
from telerehab_eval.evaluator_core import EvaluatorCore
from telerehab_eval.metrics import BAD, RegionScore, TelepresenceScore
from telerehab_eval.offline import score_bag
from telerehab_eval.regions import REGION_PARAMS, format_regions, region_starts
from test_bag import EPOCH_NS, NAMES, PARAMS, Run, write_bag

THESIS = {"oscillation_end": 48.0, "step_start": [60.0, 120.0], "step_count": [4.0, 1.0],
          "step_interval": [8.5, 8.5], "step_ramp": [4.0, 4.0]}


def test_region_starts_of_the_thesis_timeline():
    """Joint 2 as Table 5.6 (B 48, C 120-124); joint 1 C ends with its last ramp."""
    assert region_starts(THESIS, 2) == [(48.0, 60.0, 89.5), (48.0, 120.0, 124.0)]
    # a 1-joint run without the parameters: the defaults' first joint (Table 5.1)
    defaults = {s.name: s.default for s in REGION_PARAMS}
    assert region_starts(defaults, 1) == [(48.0, 60.0, 89.5)]
    with pytest.raises(ParamError, match="step_start"):
        region_starts({**THESIS, "step_start": [60.0, 120.0, 1.0]}, 2)


def test_known_errors_per_region():
    """xi~ of 1 deg in A, 3 deg in C (one sample 4 deg), 0 elsewhere, on a 1 kHz grid."""
    period, duration = 0.001, 150.0
    starts = region_starts(THESIS, 2)
    score = RegionScore(NAMES, starts)
    err = {"A": math.radians(1.0), "B": 0.0, "C": math.radians(3.0), "D": 0.0}
    peak_k = int(70.0 / period)
    for k in range(int(round(duration / period))):
        t = k * period
        xi = []
        for b, c, d in starts:
            region = "A" if t < b else "B" if t < c else "C" if t < d else "D"
            x = err[region] * (1 if k % 2 else -1)
            if region == "C" and k == peak_k:
                x = math.radians(4.0)
            xi.append(x)
        score.update(t, xi)
    got = score.result()
    assert list(got[0]) == ["A", "B", "C", "D"]       # no E/F without telepresence
    for j, (b, c, d) in enumerate(starts):
        r = got[j]
        assert r["A"]["xi_max_deg"] == pytest.approx(1.0)
        assert r["A"]["xi_rmse_deg"] == pytest.approx(1.0)
        assert r["B"]["xi_max_deg"] == 0.0 and r["D"]["xi_rmse_deg"] == 0.0
        n_c = round((d - c) / period)
        assert r["C"]["samples"] == n_c
        peak = 4.0 if c <= 70.0 < d else 3.0
        assert r["C"]["xi_max_deg"] == pytest.approx(peak)
        rms = math.sqrt(((n_c - 1) * 9.0 + peak**2) / n_c) if peak == 4.0 else 3.0
        assert r["C"]["xi_rmse_deg"] == pytest.approx(rms)
        assert (r["A"]["start_s"], r["A"]["end_s"], r["D"]["end_s"]) == (0.0, b, None)
        assert sum(r[x]["samples"] for x in "ABCD") == int(duration / period)


def test_regions_e_and_f_follow_the_telepresence_score():
    tp = TelepresenceScore(["j"], [1.0], threshold_rad=0.1)
    score = RegionScore(["j"], [(0.5, 0.6, 0.7)], tp)
    for k in range(300):
        t = k * 0.01
        q_imp = [0.0 if t < 2.0 else 0.5]            # moves at 2 s: F starts there
        tp.update(t, q_imp, [0.2], [-0.1])
        score.update(t, [math.radians(2.0) if t >= 2.0 else math.radians(0.5)])
    r = score.result()[0]
    assert r["E"]["samples"] == 200 and r["F"]["samples"] == 100
    assert r["E"]["xi_max_deg"] == pytest.approx(2.0)
    assert r["F"]["xi_rmse_deg"] == pytest.approx(2.0)
    assert r["F"]["start_s"] == pytest.approx(2.0)
    assert r["F"]["tp_max_nm"] == pytest.approx(0.1)
    assert "xi_max" in format_regions({"j": r}) and "\nj " in format_regions({"j": r})


TIMING = {"oscillation_end": 0.3, "step_start": [0.5, 0.6], "step_count": [2.0, 1.0],
          "step_interval": [0.1, 0.1], "step_ramp": [0.05, 0.1]}


def _live(run: Run, params: dict) -> dict:
    """EvaluatorCore fed the bag's parts as the evaluator node gets them (an unusable part
    as BAD, the controller states one sample late, one never)."""
    core = EvaluatorCore(resolve(EVAL_PARAMS, params, "evaluator"), Host.collecting(lambda: 0))
    core.start(EPOCH_NS)
    for k, ns in enumerate(run.stamps):
        if core.done:           # the node publishes its final score here
            break
        q = BAD if not np.all(np.isfinite(run.q[k])) else run.q[k]
        core.part(ns, "q", q)
        core.part(ns, "tau_p", run.tau_p[k])
        core.part(ns, "tau_refl", BAD if k in run.bad_refl else run.tau_refl[k])
        if k > 0 and k - 1 not in run.no_ctrl:
            core.part(run.stamps[k - 1], "q_imp", (run.q_imp[k - 1], False))
    return core


def test_live_regions_equal_the_offline_score_of_the_bag(tmp_path):
    run = Run()
    params = {**PARAMS, **TIMING}
    bag = write_bag(tmp_path / "bag", run.records())
    got = score_bag(bag, params)
    core = _live(run, params)
    keys = ("xi_max_deg", "xi_rmse_deg", "tp_max_nm", "tp_rmse_nm", "samples")
    assert [[j[k] for k in keys] for j in core.joints()] == [[j[k] for k in keys]
                                                            for j in got["joints"]]
    assert core.regions() == got["regions"]
    r = got["regions"]["elbow"]
    assert list(r) == list("ABCDEF") and all(r[x]["samples"] > 0 for x in "ABCDEF")
    assert r["C"]["start_s"] == 0.5 and r["C"]["end_s"] == pytest.approx(0.65)
    # the regions are not all alike: the test could tell them apart
    assert len({r[x]["xi_max_deg"] for x in "ABCD"}) == 4


def test_the_launcher_gives_the_evaluator_the_references_timing():
    """`telerehab run`: the evaluator's region parameters are the reference's (a --set on
    the reference included), written without YAML aliases (rcl refuses them)."""
    from telerehab_launch.launcher.plan import RunOptions, prepare
    sc, values = prepare(RunOptions(scenario="exo-tele", sets=[
        "reference.step_start:=[10.0, 30.0]"]))
    assert values["evaluator"]["step_start"] == [10.0, 30.0]
    assert values["evaluator"]["step_count"] == values["reference"]["step_count"]
    assert "*id" not in sc.to_yaml() and "&id" not in sc.to_yaml()
