"""`telerehab reproduce --quick`: the in-process bilateral loop keeps the thesis' orderings
of the three torque-synthesis strategies (SPEC section 6) on compressed timelines of
qube-tele and exo-tele (adaptation 8 s, steps from 10 s, bilateral from 20 s (exo wrist:
36 s)), noise on, 0.1 s each way, and the report says so. The full 150 s runs are in
docs/results.md."""
from __future__ import annotations

import json

import pytest

from telerehab_launch.reproduce import (_FINAL_WINDOW_NS, CHECKS, Job, _final_states,
                                        _longest_first, evaluate, format_md, jobs_for,
                                        reproduce)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    doc = reproduce(out, quick=True, jobs=2, progress=False)
    return out, doc, {r["name"]: r for r in doc["rows"]}


def test_writes_json_and_markdown_with_every_row(quick):
    out, doc, rows = quick
    assert json.loads((out / "reproduce.json").read_text())["meta"] == doc["meta"]
    md = (out / "reproduce.md").read_text()
    for job in jobs_for(quick=True):
        assert job.name in rows and f"| {job.name} |" in md
    # run longest first, reported in the order of the thesis' tables
    assert [r["name"] for r in doc["rows"]] == [j.name for j in jobs_for(quick=True)]
    assert all(f"**{k}**" in md for k in CHECKS)


def test_no_faults_and_tracking_unchanged_by_the_strategy(quick):
    _, _, rows = quick
    for prefix, strategies in (("qube-tele-arii", ("direct", "scaled", "htr")),
                               ("exo-tele-rbfnn", ("direct", "htr"))):
        runs = [rows[f"{prefix}-{s}"] for s in strategies]
        assert all(r["checks"]["no fault"] for r in runs)
        for j in range(len(runs[0]["joints"])):
            xi = [r["joints"][j]["xi_max_deg"] for r in runs]
            assert max(xi) < 1.5 * min(xi)


def test_qube_telepresence_orderings(quick):
    _, _, rows = quick
    d, s, h = (rows[f"qube-tele-arii-{k}"]["joints"][0] for k in ("direct", "scaled", "htr"))
    assert 0.5 < d["tp_max_nm"] < 1.5 and 0.5 < s["tp_max_nm"] < 1.5
    assert s["tp_rmse_nm"] > d["tp_rmse_nm"] > h["tp_rmse_nm"]
    assert h["tp_rmse_nm"] < 0.05
    assert rows["qube-tele-arii-htr"]["checks"]["RMSE order"]


def test_exo_telepresence_orderings(quick):
    _, _, rows = quick
    for j, (lo, hi) in enumerate([(0.5, 1.5), (0.3, 0.9)]):     # joint 2 around 0.6 Nm
        d, h = rows["exo-tele-rbfnn-direct"]["joints"][j], rows["exo-tele-rbfnn-htr"]["joints"][j]
        assert lo < d["tp_max_nm"] < hi
        assert d["tp_rmse_nm"] > h["tp_rmse_nm"] and h["tp_rmse_nm"] < 0.05


def test_htr_region_f_lags_region_e(quick):
    _, _, rows = quick
    for prefix in ("qube-tele-arii", "exo-tele-rbfnn"):
        for d, h in zip(rows[f"{prefix}-direct"]["joints"], rows[f"{prefix}-htr"]["joints"]):
            lag_d = d["region_f_start_s"] - d["region_e_start_s"]
            lag_h = h["region_f_start_s"] - h["region_e_start_s"]
            assert lag_h > 1.0                 # HTR: the master waits for the torque build-up
            assert 0.0 <= lag_d < 0.25 * lag_h  # alpha = 1: it moves with the first torque


def _row(job, joints, fault=""):
    return {"job": job.__dict__, "name": job.name, "table": job.table(), "wall_s": 0.0,
            "fault": fault, "joints": joints}


def test_checks_fail_when_the_numbers_are_off():
    htr = Job("qube-tele", "arii", "htr")
    joint = {"name": "joint1", "xi_max_deg": 2.5, "xi_rmse_deg": 1.0, "region_e_start_s": 100.0}
    good = dict(joint, tp_max_nm=0.04, tp_rmse_nm=0.01, region_f_start_s=106.0)
    slow = dict(joint, tp_max_nm=0.20, tp_rmse_nm=0.01, region_f_start_s=99.0)
    rows = evaluate([_row(htr, [good]), _row(Job("qube-tele", "arii", "htr", 1), [slow], "velocity")])
    assert all(rows[0]["checks"].values())
    bad = rows[1]["checks"]
    assert not bad["no fault"] and not bad["HTR TP ≤ 0.05"] and not bad["F after E"]
    single = Job("exo-single", "arii")
    far = [{"name": "elbow", "xi_max_deg": 1.2, "xi_rmse_deg": 0.1, "q_imp_max_deg": 68.0},
           {"name": "wrist", "xi_max_deg": 0.1, "xi_rmse_deg": 0.0, "q_imp_max_deg": 40.0}]
    checks = evaluate([_row(single, far)])[0]["checks"]
    assert not checks["tracking"] and not checks["q_imp peak"]
    md = format_md(rows, {"quick": False, "engine": "inprocess", "jobs": 1, "runs": 2,
                          "wall_s": 1.0, "cpus": 2, "rows_passed": 1})
    assert "0.04 → 0.040" not in md and "0.0 → 0.040" in md and "velocity" in md


class _FakeBag:
    """What _final_states reads of a Bag: topics, end_ns, messages(topics, start_ns)."""

    def __init__(self, recorded):
        self.recorded = recorded            # [(topic, t_ns, msg)] in time order
        self.topics = {t for t, _, _ in recorded}
        self.end_ns = max(t for _, t, _ in recorded)
        self.reads = []

    def messages(self, topics, start_ns=None):
        self.reads.append((tuple(topics), start_ns))
        return [(t, ns, m) for t, ns, m in self.recorded
                if t in topics and (start_ns is None or ns >= start_ns)]


def test_final_states_are_the_last_recorded_and_read_from_the_end():
    from types import SimpleNamespace as S
    s = 1_000_000_000
    # the master faults at 3 s and keeps the fault (latched); the slave's last state is old
    rec = [("/master/controller_state", k * s // 10, S(k=k, fault=k >= 30)) for k in range(100)]
    slave = S(k=5, fault=False)
    rec.insert(5, ("/slave/controller_state", s // 2, slave))
    bag = _FakeBag(rec)
    last = _final_states(bag, ("/master/controller_state", "/slave/controller_state", "/x"))
    assert [m.k for m in last] == [99, 5] and last[0].fault and last[1] is slave
    assert bag.reads[0][1] == bag.end_ns - _FINAL_WINDOW_NS      # the window first
    assert bag.reads[1] == (("/slave/controller_state",), None)   # then the whole topic


def test_longest_runs_go_first():
    jobs = sorted(jobs_for(), key=_longest_first)
    kinds = [(j.bilateral, j.scenario.split("-")[0]) for j in jobs]
    assert kinds[0] == (True, "exo") and kinds[-1] == (False, "qube")
    assert kinds.index((True, "qube")) > kinds.index((True, "exo"))


# The one row whose checks do not hold on the quick timeline, and why: compress() steps the
# exoskeleton's wrist at 30 s (1.5 s ramp), 0.4 s after the elbow's HTR region F begins
# (30.38 s); the coupling of that fast step peaks the elbow's |tau_p + tau_refl| at 0.317 N m
# (t = 30.56 s), after 32 s it is <= 0.083 N m and from 36 s <= 0.037 N m. On the 150 s
# protocol (wrist step 6 s into the elbow's region F, slower steps) the row holds: TP_max
# 0.039 N m (docs/reproduce.md).
QUICK_EXCEPTION = ("exo-tele-rbfnn-htr", "HTR TP ≤ 0.05")


def test_every_quick_check_holds_but_the_pinned_one(quick):
    """reproduce --quick: every check of every row holds, except QUICK_EXCEPTION, which
    fails for its reason only (the elbow's TP_max at the wrist's step; RMSE and the wrist
    within the bound)."""
    _, doc, rows = quick
    failing = {(name, k) for name, r in rows.items() for k, ok in r["checks"].items() if not ok}
    assert failing == {QUICK_EXCEPTION}
    assert doc["meta"]["rows_passed"] == len(rows) - 1
    elbow, wrist = rows[QUICK_EXCEPTION[0]]["joints"]
    assert 0.2 < elbow["tp_max_nm"] < 0.5 and elbow["tp_rmse_nm"] <= 0.05
    assert wrist["tp_max_nm"] <= 0.05 and wrist["tp_rmse_nm"] <= 0.05


def test_case3_rise_is_two_sided():
    """Case 3's ξ̃_max rise over its HTR baseline against the thesis' (exo ARII elbow
    0.5 → 1.8°, wrist 0.1 → 0.3°): a flat row misses, a thesis-like one holds, and so
    does neither a rise far above the thesis' nor a row without its baseline."""
    from telerehab_launch.reproduce import case3_rise_ok
    assert case3_rise_ok(1.8, 0.5, 1.8, 0.5) and case3_rise_ok(1.2, 0.5, 1.8, 0.5)
    assert not case3_rise_ok(0.37, 0.35, 1.8, 0.5)          # today's exo ARII elbow
    assert not case3_rise_ok(3.0, 0.5, 1.8, 0.5)            # too sensitive
    assert not case3_rise_ok(None, 0.5, 1.8, 0.5)
    assert case3_rise_ok(0.4, 0.3, 0.4, 0.3)                # RBFNN-I: the thesis barely moves

    def joints(elbow, wrist):
        return [{"name": "elbow", "xi_max_deg": elbow, "xi_rmse_deg": 0.1},
                {"name": "wrist", "xi_max_deg": wrist, "xi_rmse_deg": 0.0}]
    base = _row(Job("exo-tele", "arii", "htr"), joints(0.35, 0.09))
    flat = _row(Job("exo-tele", "arii", "htr", 3), joints(0.37, 0.18))
    like = _row(Job("exo-tele", "arii", "htr", 3), joints(1.6, 0.3))
    other = _row(Job("exo-tele", "arii", "htr", 2), joints(0.37, 0.18))
    assert not evaluate([base, flat])[1]["checks"]["case 3 rise"]
    assert evaluate([base, like])[1]["checks"]["case 3 rise"]
    assert not evaluate([like])[0]["checks"]["case 3 rise"]          # no baseline: a miss
    assert "case 3 rise" not in evaluate([base, other])[1]["checks"]
    md = format_md(evaluate([base, flat]), {"quick": False, "engine": "inprocess", "jobs": 1,
                                            "runs": 2, "wall_s": 1.0, "cpus": 2,
                                            "rows_passed": 1})
    assert "case 3 rise ✗" in md and "**case 3 rise**" in md


# -- output folder and interruption (issue #33 items 3, 5) --------------------------------
@pytest.fixture
def fake_rows(monkeypatch):
    """reproduce with a run_job that returns at once, on a pool of one thread; the job
    ``interrupt_at`` waits until the rows before it are logged, then Ctrl-C comes (to the
    command's thread, as from the terminal). The checks are not this test's."""
    import os
    import signal
    import threading
    from concurrent.futures import ThreadPoolExecutor
    from contextlib import contextmanager
    from types import SimpleNamespace

    import telerehab_launch.reproduce as rp
    state = {"calls": [], "interrupt_at": None}
    logged = threading.Semaphore(0)

    class Log(rp.RowLog):
        def add(self, row):
            super().add(row)
            logged.release()

    def run_job(task):
        job = task[0]
        state["calls"].append(job.name)
        if len(state["calls"]) == state["interrupt_at"]:
            for _ in range(state["interrupt_at"] - 1):
                logged.acquire()
            os.kill(os.getpid(), signal.SIGINT)     # the command's thread is waiting
        return {"job": job.__dict__, "name": job.name, "table": job.table(), "value": 1.5}

    @contextmanager
    def one_thread(_kind, _jobs, _scheduler):
        pool = ThreadPoolExecutor(1)
        try:
            yield SimpleNamespace(executor=pool, workers=1, kind="local")
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    monkeypatch.setattr(rp, "run_job", run_job)
    monkeypatch.setattr(rp, "RowLog", Log)
    monkeypatch.setattr(rp, "open_pool", one_thread)
    monkeypatch.setattr(rp, "evaluate", lambda rows: [r.setdefault("checks", {}) for r in rows])
    monkeypatch.setattr(rp, "format_md", lambda rows, meta: "md")
    return state


def test_an_interrupted_reproduce_keeps_its_finished_rows_and_resumes(tmp_path, fake_rows):
    """Item 5: an interrupted reproduce --quick left an empty folder. Its finished rows are
    in reproduce.jsonl, marked partial; --resume runs only the others; the folder of a
    finished reproduce is refused without --force (item 3)."""
    out = tmp_path / "R"
    fake_rows["interrupt_at"] = 3
    with pytest.raises(KeyboardInterrupt):
        reproduce(out, quick=True, jobs=1, progress=False)
    kept = [json.loads(line) for line in (out / "reproduce.jsonl").read_text().splitlines()]
    assert len(kept) == 2 and all(r["partial"] is True for r in kept)
    assert not (out / "reproduce.json").exists()
    first = fake_rows["calls"][:2]
    fake_rows.update(calls=[], interrupt_at=None)
    doc = reproduce(out, quick=True, jobs=1, progress=False, resume=True)
    assert not set(first) & set(fake_rows["calls"])            # not run again
    assert [r["name"] for r in doc["rows"]] == [j.name for j in jobs_for(quick=True)]
    assert all("partial" not in r for r in doc["rows"])
    assert sorted(p.name for p in out.iterdir()) == ["reproduce.json", "reproduce.md"]
    with pytest.raises(ValueError, match="never written twice.*--force"):
        reproduce(out, quick=True, jobs=1, progress=False)
    with pytest.raises(ValueError, match="finished; nothing to resume"):
        (out / "reproduce.jsonl").write_text(json.dumps(doc["rows"][0]) + "\n")
        reproduce(out, quick=True, jobs=1, progress=False, resume=True)
    (out / "reproduce.jsonl").unlink()
    assert reproduce(out, quick=True, jobs=1, progress=False, force=True)["meta"]["runs"] == \
        len(jobs_for(quick=True))


def test_a_reproduce_out_beside_others_files_is_refused_before_any_run(tmp_path, fake_rows):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds notes.txt, which no reproduce writes"):
        reproduce(tmp_path, quick=True, jobs=1, progress=False, force=True)
    assert fake_rows["calls"] == [] and (tmp_path / "notes.txt").read_text() == "mine"
