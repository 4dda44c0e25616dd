"""In-process bilateral loop (groundwork of issue #3): the thesis' orderings of the three
torque-synthesis strategies on a compressed QUBE timeline (adaptation 8 s, bilateral from
20 s, 45 s in all), noise on, 0.1 s delay each way."""
from __future__ import annotations

import pytest

from telerehab_launch.bilateral_sim import BilateralConfig, simulate_bilateral
from telerehab_launch.scenario import load


def _compressed():
    sc = load("qube-single")
    for node, name, value in [
        ("/**", "duration", 45.0),
        ("master_controller", "adaptation_end", 8.0),
        ("reference", "oscillation_end", 8.0),
        ("reference", "step_start", [10.0]),
        ("reference", "step_interval", [2.0]),
        ("reference", "step_ramp", [1.5]),
    ]:
        sc.set(node, name, value)
    return sc


@pytest.fixture(scope="module")
def runs():
    return {s: simulate_bilateral(_compressed(), BilateralConfig(strategy=s, bilateral_start=[20.0]))
            for s in ("direct", "scaled", "htr")}


def test_no_faults_and_tracking_unchanged(runs):
    for r in runs.values():
        assert not r["fault_master"] and not r["fault_slave"]
    xi = [r["joints"][0]["xi_max_deg"] for r in runs.values()]
    assert max(xi) < 1.5 * min(xi)


def test_telepresence_orderings(runs):
    d, s, h = (runs[k]["joints"][0] for k in ("direct", "scaled", "htr"))
    assert 0.5 < d["tp_max_nm"] < 1.5 and 0.5 < s["tp_max_nm"] < 1.5
    assert s["tp_rmse_nm"] > d["tp_rmse_nm"] > h["tp_rmse_nm"]
    assert h["tp_rmse_nm"] < 0.1


def test_htr_region_f_lags_region_e(runs):
    d, h = runs["direct"]["joints"][0], runs["htr"]["joints"][0]
    assert h["region_f_start_s"] > h["region_e_start_s"] + 1.0     # torque build-up
    assert d["region_f_start_s"] < d["region_e_start_s"] + 1.0     # direct: E and F overlap
