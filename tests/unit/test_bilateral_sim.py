"""In-process bilateral loop: the thesis' orderings of the three torque-synthesis
strategies (SPEC section 6) on compressed timelines of qube-tele and exo-tele (adaptation
8 s, steps from 10 s, bilateral from 20 s (exo wrist: 36 s)), noise on, 0.1 s each way.
The full 150 s runs are in docs/results.md."""
from __future__ import annotations

import pytest

from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load


def compressed(name: str, strategy: str):
    sc = load(name)
    exo = name.startswith("exo")
    sets = [("/**", "duration", 60.0 if exo else 45.0),
            ("/**", "bilateral_start", [20.0, 36.0] if exo else [20.0]),
            ("reference", "oscillation_end", 8.0),
            ("reference", "step_start", [10.0, 30.0] if exo else [10.0]),
            ("reference", "step_interval", [2.0, 2.0] if exo else [2.0]),
            ("reference", "step_ramp", [1.5, 1.5] if exo else [1.5]),
            ("master_controller", "adaptation_end", 8.0),
            ("slave_controller", "adaptation_end", 8.0),
            ("synthesis", "strategy", strategy)]
    for node, param, value in sets:
        sc.set(node, param, value)
    return sc


@pytest.fixture(scope="module")
def qube():
    return {s: simulate_bilateral(compressed("qube-tele", s)) for s in ("direct", "scaled", "htr")}


@pytest.fixture(scope="module")
def exo():
    return {s: simulate_bilateral(compressed("exo-tele", s)) for s in ("direct", "htr")}


def test_no_faults_and_tracking_unchanged_by_the_strategy(qube, exo):
    for runs in (qube, exo):
        for r in runs.values():
            assert not r["fault_master"] and not r["fault_slave"]
        for j in range(len(next(iter(runs.values()))["joints"])):
            xi = [r["joints"][j]["xi_max_deg"] for r in runs.values()]
            assert max(xi) < 1.5 * min(xi)


def test_qube_telepresence_orderings(qube):
    d, s, h = (qube[k]["joints"][0] for k in ("direct", "scaled", "htr"))
    assert 0.5 < d["tp_max_nm"] < 1.5 and 0.5 < s["tp_max_nm"] < 1.5
    assert s["tp_rmse_nm"] > d["tp_rmse_nm"] > h["tp_rmse_nm"]
    assert h["tp_rmse_nm"] < 0.05


def test_exo_telepresence_orderings(exo):
    for j, (lo, hi) in enumerate([(0.5, 1.5), (0.3, 0.9)]):     # joint 2 around 0.6 Nm
        d, h = exo["direct"]["joints"][j], exo["htr"]["joints"][j]
        assert lo < d["tp_max_nm"] < hi
        assert d["tp_rmse_nm"] > h["tp_rmse_nm"] and h["tp_rmse_nm"] < 0.05


def test_htr_region_f_lags_region_e(qube, exo):
    for runs in (qube, exo):
        for d, h in zip(runs["direct"]["joints"], runs["htr"]["joints"]):
            assert h["region_f_start_s"] > h["region_e_start_s"] + 1.0     # torque build-up
            assert d["region_f_start_s"] < d["region_e_start_s"] + 1.0     # E and F overlap
