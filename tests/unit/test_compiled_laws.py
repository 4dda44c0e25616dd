"""The laws' one source in both forms (telerehab_common.compiled): the in-process engine's
traces with the laws compiled by numba and interpreted are equal bit for bit, on both
testbeds, both controllers, single and bilateral; without numba the laws run interpreted
and a run says so in one line."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

# (scenario, controller, strategy, case): as the reproduce table's jobs
JOBS = [("qube-single", "arii", None, None), ("qube-single", "rbfnn", None, None),
        ("exo-single", "arii", None, None), ("exo-single", "rbfnn", None, None),
        ("qube-tele", "arii", "direct", None), ("qube-tele", "rbfnn", "htr", 3),
        ("exo-tele", "arii", "htr", None), ("exo-tele", "rbfnn", "scaled", None)]

TRACES = """
import json, sys
import numpy as np
from telerehab_common import compiled
from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.reproduce import Job, job_scenario
from telerehab_launch.simulate import simulate_single
jobs, out = json.loads(sys.argv[1]), sys.argv[2]
traces = {}
for scenario, controller, strategy, case in jobs:
    job = Job(scenario, controller, strategy, case)
    sc = job_scenario(job, quick=True)
    sc.set("/**", "duration", 1.5)
    run = simulate_bilateral if job.bilateral else simulate_single
    traces[job.name] = run(sc, record=True)["trace"]
np.savez(out, **traces)
print(compiled.status())
"""


def _traces(mode: str, path: Path) -> tuple[dict, str]:
    env = {**os.environ, "TELEREHAB_LAWS": mode}
    res = subprocess.run([sys.executable, "-c", TRACES, json.dumps(JOBS), str(path)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    with np.load(path) as data:
        return {k: data[k] for k in data.files}, res.stdout.strip().splitlines()[-1]


def test_compiled_and_interpreted_laws_give_the_same_traces_bit_for_bit(tmp_path):
    compiled, said_c = _traces("compiled", tmp_path / "c.npz")
    interpreted, said_i = _traces("interpreted", tmp_path / "i.npz")
    assert said_c.startswith("the laws run compiled (numba")
    assert said_i == "the laws run interpreted (TELEREHAB_LAWS=interpreted)"
    assert sorted(compiled) == sorted(interpreted) and len(compiled) == len(JOBS)
    for name, trace in compiled.items():
        assert trace.shape[0] == 1500, name
        assert np.all(np.isfinite(trace)), name
        np.testing.assert_array_equal(trace, interpreted[name], err_msg=name)


def test_without_numba_the_laws_run_interpreted_and_a_run_says_so_once():
    code = ("import sys\nsys.modules['numba'] = None\n"
            "from telerehab_launch.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    env = {k: v for k, v in os.environ.items() if k != "TELEREHAB_LAWS"}
    res = subprocess.run([sys.executable, "-c", code, "sweep", "qube-single",
                          "master_controller.arii.kp", "8", "--duration", "0.5", "--jobs", "1",
                          "--no-progress"],
                         capture_output=True, text=True, timeout=600, env=env,
                         cwd=Path(os.environ.get("TMPDIR", "/tmp")))
    assert res.returncode == 0, res.stderr[-2000:]
    lines = [x for x in res.stderr.splitlines() if "the laws run interpreted" in x]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("telerehab: the laws run interpreted: numba is not importable")


def test_an_unknown_form_of_the_laws_is_refused_in_one_line():
    res = subprocess.run([sys.executable, "-c", "import telerehab_common.compiled"],
                         env={**os.environ, "TELEREHAB_LAWS": "fast"}, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode != 0
    assert res.stderr.strip() == ("telerehab: error: TELEREHAB_LAWS='fast': choose from "
                                  "compiled, interpreted")
