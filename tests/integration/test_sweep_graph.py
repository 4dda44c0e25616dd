"""`telerehab sweep --graph`: each point as a node graph gives the in-process row."""
from __future__ import annotations

import pytest

from telerehab_launch.sweep import format_grid, format_sweep, run_sweep

SHORT_TELE = ["/**.duration:=2.0", "/**.bilateral_start:=[1.0]", "reference.oscillation_end:=1.0",
              "master_controller.adaptation_end:=1.0", "slave_controller.adaptation_end:=1.0"]


def _both(tmp_path, domain_id, scenario, param, values, sets, by=None):
    common = dict(jobs=1, progress=False, by=by)
    inproc = run_sweep(scenario, param, values, sets, **common)
    graph = run_sweep(scenario, param, values, sets, engine="graph", runs_dir=tmp_path / "runs",
                      base_domain=domain_id, **common)
    return inproc, graph


def test_graph_row_of_a_single_system_gain_equals_the_in_process_row(tmp_path, domain_id):
    """qube-single over a gain: the same printed table, the same records but the engine."""
    inproc, graph = _both(tmp_path, domain_id, "qube-single", "master_controller.arii.kp",
                          [4.0, 16.0], ["/**.duration:=2.0"])
    assert [r.record["engine"] for r in graph] == ["graph", "graph"]
    assert (tmp_path / "runs" / "001" / "metrics.json").is_file()
    assert format_sweep("kp", graph) == format_sweep("kp", inproc)
    assert [r.xi_max_deg for r in graph] == [r.xi_max_deg for r in inproc]
    strip = [{k: v for k, v in r.record.items() if k != "engine"} for r in inproc]
    assert [{k: v for k, v in r.record.items() if k != "engine"} for r in graph] == strip


def test_graph_row_of_a_bilateral_grid_point_equals_the_in_process_row(tmp_path, domain_id):
    """qube-tele, one point of a delay x jitter grid: the same Markdown cell."""
    inproc, graph = _both(tmp_path, domain_id, "qube-tele", "delay", [0.1], SHORT_TELE,
                          by=("jitter", [0.02]))
    for metric in ("xi_max", "tp_rmse"):
        assert format_grid("delay", "jitter", graph, metric) == \
            format_grid("delay", "jitter", inproc, metric)
    assert (graph[0].stable, graph[0].reason) == (inproc[0].stable, inproc[0].reason)


def test_a_graph_sweep_needs_a_runs_folder():
    with pytest.raises(ValueError, match="needs a folder"):
        run_sweep("qube-single", "master_controller.arii.kp", [4.0], [], engine="graph",
                  progress=False)
