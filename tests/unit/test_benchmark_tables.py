"""The Markdown tables of scripts/benchmark.py: a stopped run keeps the table's columns."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def bench(script_module):
    return script_module("benchmark")


def test_table_rows_and_stopped_runs(bench, capsys):
    rows = [{"scenario": "qube-tele", "layout": "--compose site", "steps_per_s": 812.4,
             "fraction_of_ceiling": 0.4312, "messages_per_sample": 9.04,
             "deliveries_per_sample": 13.0, "cpu_us_per_sample": {}},
            {"scenario": "exo-tele", "layout": "--compose all", "stopped": "host guard"}]
    bench._table(["scenario", "layout", "steps/s", "fraction", "msgs", "deliveries", "CPU"],
                 rows, lambda r: f"{r['steps_per_s']:.0f} | {r['fraction_of_ceiling']:.2f}")
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["| scenario | layout | steps/s | fraction | msgs | deliveries | CPU |",
                     "|---|---|---|---|---|---|---|",
                     "| qube-tele | --compose site | 812 | 0.43 |",
                     "| exo-tele | --compose all | stopped: host guard | | | | |"]
    assert all(line.count("|") == 8 for line in (lines[0], lines[1], lines[3]))


def test_lockstep_cells_without_message_counts(bench):
    """An in-process row has no message counts: its three cells stay empty, and it is 1x
    itself."""
    cells = bench._lockstep_cells({"steps_per_s": 2250.0, "fraction_of_ceiling": 1.2})
    assert cells.count("|") == 5 and cells.startswith("2250 | 1.20 | ") and cells.endswith("| 1")


def test_lockstep_cells_of_a_graph_row(bench):
    """A graph row: its node processes' CPU against the in-process time, the launcher not
    counted."""
    row = {"steps_per_s": 900.0, "fraction_of_ceiling": 0.4, "messages_per_sample": 8.0,
           "deliveries_per_sample": 14.0,
           "cpu_us_per_sample": {"launcher": 40.0, "master_site": 500.0, "slave_site": 300.0}}
    assert bench.nodes_cpu_us(row) == 800.0
    row["x_in_process"] = bench.nodes_cpu_us(row) / 400.0
    cells = bench._lockstep_cells(row)
    assert cells.count("|") == 5 and cells.endswith("| 2.00")


def test_realtime_cells_fill_every_column_and_show_the_answered_fraction(bench):
    row = {"real_time_factor": 0.99, "lateness_p50_ms": 0.2, "lateness_p99_ms": 1.3,
           "lateness_max_ms": 9.0, "late_ticks": 10, "ticks": 1000, "slipped_samples": 0,
           "watchdog_trips": 0, "joints": [{"xi_max_deg": 2.4}],
           "answered": {"master": 0.52, "slave": 1.0}, "cpu_us_per_sample": {"master_site": 900},
           "command_lag_0": 0.5, "command_lag_1": 0.25, "command_lag_2_plus": 0.25}
    cells = bench._realtime_cells(row).split(" | ")
    assert len(cells) == 11 - 2                   # the columns after scenario and layout
    assert "0.52 / 1.00" in cells and "0.50 / 0.25 / 0.25" in cells
    assert cells[-1] == "master_site 900"
