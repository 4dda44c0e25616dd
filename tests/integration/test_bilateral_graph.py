"""The whole bilateral graph (9 node processes on DDS) through the CLI: lockstep runs equal
the in-process loop to the last bit, and the case/strategy options reach the nodes."""
from __future__ import annotations

import json

import pytest

from harness import read_in_other_process, telerehab
from telerehab_launch.bilateral_sim import simulate_bilateral
from telerehab_launch.scenario import load, parse_set

# a short QUBE timeline: adaptation to 2 s, two steps from 3 s, bilateral from 4 s with a
# quicker therapist than the thesis' (K_t 1 instead of 0.2), so that an 8 s run has
# regions A-F and stays physically sane (no fault, xi~ within a few degrees; with K_t 3 and
# four steps in 1 s the master's q_d,imp left the software range at 5.7 s)
SHORT = ["/**.duration:=8.0", "/**.bilateral_start:=[4.0]", "reference.oscillation_end:=2.0",
         "reference.step_start:=[3.0]", "reference.step_count:=[2.0]",
         "reference.step_interval:=[1.0]", "reference.step_ramp:=[0.5]",
         "master_controller.adaptation_end:=2.0", "slave_controller.adaptation_end:=2.0",
         "therapist.gain:=[1.0]"]
KEYS = ("xi_max_deg", "xi_rmse_deg", "q_imp_max_deg", "tp_max_nm", "tp_rmse_nm",
        "region_f_start_s", "samples")


# the same on the exoskeleton: the wrist's step and region E come 1 s after the elbow's
SHORT_EXO = ["/**.duration:=8.0", "/**.bilateral_start:=[4.0, 5.0]",
             "reference.oscillation_end:=2.0", "reference.step_start:=[3.0, 4.0]",
             "reference.step_count:=[1.0, 1.0]", "reference.step_interval:=[1.0, 1.0]",
             "reference.step_ramp:=[0.5, 0.5]", "master_controller.adaptation_end:=2.0",
             "slave_controller.adaptation_end:=2.0", "therapist.gain:=[1.0, 1.0]"]

# channel laws the in-process loop must play as the channel node does (issue #11): a delay
# that is no whole number of periods (12.5 samples: released at stamp + T, so 13), the
# two directions unlike, a uniform jitter (samples overtaken and waiting, stamp_order),
# Gilbert-Elliott bursts of loss
NON_INTEGER = ["channel.m2s.mean:=0.0125", "channel.s2m.mean:=0.0125"]
ASYMMETRIC_JITTER = ["channel.m2s.mean:=0.0125", "channel.s2m.mean:=0.05",
                     "channel.m2s.kind:=uniform", "channel.m2s.jitter:=0.004",
                     "channel.s2m.kind:=uniform", "channel.s2m.jitter:=0.01"]
GE_LOSS = ["channel.m2s.loss:=gilbert_elliott", "channel.s2m.loss:=gilbert_elliott",
           "channel.m2s.p_good_to_bad:=0.02", "channel.s2m.p_good_to_bad:=0.02",
           "channel.m2s.loss_bad:=0.8", "channel.s2m.loss_bad:=0.8"]


def _run(tmp_path, domain_id, *args, sets=SHORT, scenario="qube-tele"):
    out = tmp_path / "run"
    cmd = ["run", scenario, *args, "--out", str(out), "--domain-id", str(domain_id),
           "--quiet", "--no-progress"]
    for s in sets:
        cmd += ["--set", s]
    res = telerehab(*cmd, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), out


def _in_process(strategy: str, sets=SHORT, scenario="qube-tele", full: bool = False):
    sc = load(scenario)
    for s in sets + [f"synthesis.strategy:={strategy}"]:
        sc.set(*parse_set(s))
    result = simulate_bilateral(sc)
    # an equivalence is worth only as much as the run it compares: physically sane
    assert not result["fault_master"] and not result["fault_slave"], result
    assert all(j["xi_max_deg"] < 10.0 for j in result["joints"]), result["joints"]
    return result if full else result["joints"]


def _same_digits(metrics: dict, ref: list, starts=(4.0, 5.0)):
    assert len(metrics["joints"]) == len(ref)
    for got, want, start in zip(metrics["joints"], ref, starts):
        assert got["samples"] == 8000
        assert {k: got[k] for k in KEYS} == {k: want[k] for k in KEYS}
        # the therapist's torque reached the master and moved it (region F was detected)
        assert got["region_f_start_s"] is not None and got["region_f_start_s"] > start


def test_lockstep_bilateral_graph_equals_in_process(tmp_path, domain_id):
    """Every node its own process (--compose none), the exoskeleton with HTR (the QUBE's
    digits in a graph: the site layout and the channel-law cases below, HTR among them;
    this layout on the QUBE took 72 s of the suite and tested nothing they do not)."""
    scenario, sets = "exo-tele", SHORT_EXO
    metrics, out = _run(tmp_path, domain_id, "--strategy", "htr", "--compose", "none", sets=sets,
                        scenario=scenario)
    assert metrics["strategy"] == "htr" and metrics["run"]["compose"] == "none"
    _same_digits(metrics, _in_process("htr", sets, scenario))
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    assert set(logs) >= {"channel", "synthesis", "therapist", "slave_plant", "slave_controller",
                         "recorder"}
    assert not any("Traceback" in text for text in logs.values())
    # the run was recorded; scoring the bag offline gives the live numbers exactly
    res = telerehab("score", str(out / "bag"), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["joints"] == metrics["joints"]
    # a process with rosbags alone decodes every message; metadata.yaml counts are the file's
    seen = read_in_other_process(out / "bag")
    assert seen["counts"] == seen["meta"]
    assert seen["counts"]["/master/joint_states"] == seen["counts"]["/slave/joint_states"] == 8000
    assert "telerehab_msgs/msg/ControllerState" in seen["types"].values()
    # and the run drew its figures (telerehab_eval.plots; their content: tests/unit/test_plots.py)
    assert sorted(p.name for p in (out / "plots").glob("*.png")) == [
        "estimates.png", "impedance_error.png", "positions.png", "telepresence.png",
        "torques.png"]


@pytest.mark.parametrize("scenario, strategy, channel", [
    ("qube-tele", "htr", NON_INTEGER),
    ("qube-tele", "direct", ASYMMETRIC_JITTER),
    ("qube-tele", "scaled", GE_LOSS),
    ("exo-tele", "scaled", NON_INTEGER),
    ("exo-tele", "direct", ASYMMETRIC_JITTER + GE_LOSS),
], ids=["qube-htr-12.5-samples", "qube-direct-asymmetric-jitter", "qube-scaled-ge-loss",
        "exo-scaled-12.5-samples", "exo-direct-jitter-ge-loss"])
def test_channel_laws_graph_equals_in_process(tmp_path, domain_id, scenario, strategy, channel):
    """The in-process loop runs the channel node's own streams, so the graph and the loop
    agree to the last bit on every channel law, not only on a whole number of samples of
    constant delay (before: round(T / dt) samples in the loop, 12 where the graph took 13)."""
    sets = (SHORT if scenario == "qube-tele" else SHORT_EXO) + channel
    metrics, out = _run(tmp_path, domain_id, "--strategy", strategy, "--compose", "one",
                        sets=sets, scenario=scenario)
    ref = _in_process(strategy, sets, scenario, full=True)
    _same_digits(metrics, ref["joints"])
    # the channel node's final line per stream counts what the loop's streams counted
    logs = "".join(p.read_text() for p in (out / "logs").glob("*.log"))
    for prefix, st in ref["channel"].items():
        line = (f"{prefix} finished: received {st['received']}, delivered {st['delivered']}, "
                f"lost {st['dropped_loss']}, late {st['dropped_late']}")
        assert line in logs, (line, logs[-2000:])
        if "channel.m2s.loss:=gilbert_elliott" in channel:
            assert st["dropped_loss"] > 0                # the loss law did act


def test_case_and_strategy_options(tmp_path, domain_id):
    bad = telerehab("run", "qube-single", "--strategy", "htr", "--duration", "1")
    assert bad.returncode == 2 and "not bilateral" in bad.stderr      # refused (README)
    bad = telerehab("run", "qube-tele", "--case", "4", "--set", "no_such_node.x:=1")
    assert bad.returncode == 2 and "no_such_node" in bad.stderr
    # case 4 triples the delays: the params the nodes got say so
    metrics, out = _run(tmp_path, domain_id, "--case", "4", "--duration", "1", sets=[])
    params = (out / "params.yaml").read_text()
    assert "mean: 0.3" in params and metrics["case"] == 4


def test_site_layout_equals_in_process(tmp_path, domain_id):
    """--compose site: one process per site (telerehab_launch.container), every node still
    its own ROS node on DDS; the digits are the in-process loop's and the bag is whole."""
    metrics, out = _run(tmp_path, domain_id, "--strategy", "direct", "--compose", "site")
    assert metrics["run"]["compose"] == "site"
    ref = _in_process("direct")
    assert [{k: j[k] for k in KEYS} for j in metrics["joints"]] == [
        {k: j[k] for k in KEYS} for j in ref]
    assert metrics["joints"][0]["tp_max_nm"] > 0.1          # alpha = 1: the therapist is felt
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    assert set(logs) == {"master_site", "slave_site", "recorder"}   # (the recorder alone:
    # the sites' record relays feed it, docs/design.md "The record relay")
    # each node logs under its own name in the shared process
    assert "[therapist]" in logs["slave_site"] and "[master_plant]" in logs["master_site"]
    assert not any("Traceback" in text for text in logs.values())
    assert set(metrics["run"]["cpu_us_per_sample"]) == {"launcher", "master_site", "slave_site",
                                                         "recorder"}
    seen = read_in_other_process(out / "bag")
    assert seen["counts"] == seen["meta"]
    assert seen["counts"]["/master/joint_states"] == seen["counts"]["/slave/joint_states"] == 8000


def test_tdpa_channel_graph_equals_in_process(tmp_path, domain_id):
    """passivity: tdpa in the channel node (issue #13): a lockstep graph gives the in-process
    loop's digits, with jitter and loss too (each sample carries its sender port's energy
    up to that sample, whichever site ran ahead), and the controllers did act."""
    sets = SHORT + ["channel.passivity:=tdpa"] + ASYMMETRIC_JITTER + GE_LOSS
    metrics, _ = _run(tmp_path, domain_id, "--strategy", "direct", "--compose", "one",
                      sets=sets)
    ref = _in_process("direct", sets, full=True)
    _same_digits(metrics, ref["joints"])
    assert ref["passivity"]["s2m"]["scaled"] > 0 and ref["passivity"]["m2s"]["scaled"] > 0
