"""Nothing lost, nothing mixed, nothing silently ignored (issue 23): real lockstep runs on
their own domains."""
from __future__ import annotations

import json

from harness import telerehab

QUIET = ("--quiet", "--no-progress", "--no-plot")


def test_a_second_run_into_the_same_folder_changes_nothing(tmp_path, domain_id):
    """The issue's reproduction: a recorded run, then a --no-record one with another seed
    into the same --out: refused with one line (exit 2), the first run's files intact;
    --force replaces the folder whole (its bag too)."""
    out = tmp_path / "R"
    first = telerehab("run", "qube-single", "--duration", "0.5", "--out", str(out),
                      "--domain-id", str(domain_id), *QUIET)
    assert first.returncode == 0, first.stderr[-2000:]
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = telerehab("run", "qube-single", "--duration", "0.5", "--no-record", "--seed", "7",
                      "--out", str(out), "--domain-id", str(domain_id), *QUIET)
    assert again.returncode == 2
    assert again.stderr.strip().splitlines() == [
        f"telerehab: error: {out} holds an earlier output (bag, logs, metrics.json, "
        "params.yaml); a run folder is never written twice: choose another --out, or "
        "--force to replace it whole"]
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    forced = telerehab("run", "qube-single", "--duration", "0.5", "--no-record", "--seed", "7",
                       "--out", str(out), "--force", "--domain-id", str(domain_id), *QUIET)
    assert forced.returncode == 0, forced.stderr[-2000:]
    assert json.loads((out / "metrics.json").read_text())["seed"] == 7
    assert not (out / "bag").exists()       # nothing of the first run is left beside it
    assert forced.stderr.count("--force: replacing") == 1
