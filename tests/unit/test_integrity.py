"""Nothing lost, nothing mixed, nothing silently ignored (issue 23): the pure parts."""
from __future__ import annotations

import time

import pytest

from telerehab_launch import cli
from telerehab_launch.launcher.errors import RunInputError
from telerehab_launch.launcher.plan import claim_output
from telerehab_launch.reproduce import check_job, jobs_for
from telerehab_launch.sweep import run_sweep
from telerehab_common.spec import ParamError


# -- a run folder is never written twice ----------------------------------------------
def test_an_out_folder_with_earlier_output_is_refused_and_left_as_it_was(tmp_path):
    """--out naming a folder that holds anything is refused, its content untouched."""
    out = tmp_path / "R"
    (out / "logs").mkdir(parents=True)
    (out / "metrics.json").write_text('{"seed": 1}')
    with pytest.raises(RunInputError, match="never written twice.*--force"):
        claim_output(out, tmp_path / "default")
    assert (out / "metrics.json").read_text() == '{"seed": 1}'


def test_force_replaces_a_run_folder_whole(tmp_path):
    """--force removes every earlier file of a run folder, so nothing of it is mixed in."""
    out = tmp_path / "R"
    (out / "bag").mkdir(parents=True)
    (out / "bag" / "bag.mcap").write_bytes(b"old")
    (out / "metrics.json").write_text("{}")
    assert claim_output(out, tmp_path / "default", force=True) == out
    assert sorted(p.name for p in out.iterdir()) == ["logs"]


def test_force_does_not_remove_a_folder_that_is_not_a_run(tmp_path):
    """--force on a folder holding files no run writes is refused, naming one."""
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    with pytest.raises(RunInputError, match="thesis.tex, which no run writes"):
        claim_output(out, tmp_path / "default", force=True)
    assert (out / "thesis.tex").read_text() == "mine"


def test_an_empty_out_folder_is_taken(tmp_path):
    """An existing empty folder holds nothing to lose."""
    (tmp_path / "R").mkdir()
    assert claim_output(tmp_path / "R", tmp_path / "d") == tmp_path / "R"


def test_the_default_folder_name_stays_unique(tmp_path):
    """Two runs in the same second get two folders."""
    default = tmp_path / "runs" / "qube-single-arii-lockstep-20261220-062400"
    a = claim_output(None, default)
    b = claim_output(None, default)
    assert a == default and b == default.with_name(default.name + "-2")
    assert (b / "logs").is_dir()


# -- one parameter check for every command ----------------------------------------------
RUN_LINE = "master_controller: unknown parameter 'nosuch' (known: "


@pytest.mark.parametrize("argv", [
    ["run", "qube-tele", "--set", "master_controller.nosuch:=1", "--duration", "1"],
    ["sweep", "qube-tele", "master_controller.nosuch", "0.5", "--duration", "1"],
    ["sweep", "qube-tele", "delay", "0.5", "--set", "master_controller.nosuch:=1"],
    ["site", "master", "qube-tele", "--set", "master_controller.nosuch:=1"],
])
def test_every_command_refuses_an_unknown_parameter_with_the_line_of_run(argv, capsys):
    """run, sweep (PARAM and --set) and site give the same one line and exit code 2."""
    assert cli.main(argv + ["--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("telerehab: error: " + RUN_LINE), err


def test_sweep_refuses_a_misspelt_channel_parameter_before_any_run():
    """channel.m2s.meen is not swept as repeated baselines."""
    with pytest.raises(ParamError, match="channel: unknown parameter 'm2s.meen'"):
        run_sweep("qube-tele", "channel.m2s.meen", [0.5], [], progress=False)


def test_reproduce_checks_its_rows_as_run_does():
    """reproduce's rows pass the graph's check; an unknown override is refused."""
    job = jobs_for(True)[0]
    check_job(job, True)
    with pytest.raises(ParamError, match="unknown parameter 'nosuch'"):
        check_job(job, True, [("master_controller", "nosuch", 1.0)])


# -- the recorder keeps only its own run --------------------------------------------------
def _cdr(msg) -> bytes:
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def _state(ns: int) -> bytes:
    from sensor_msgs.msg import JointState
    msg = JointState(name=["q"], position=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return _cdr(msg)


def _start(run_id: str, ns: int = 0) -> bytes:
    from std_msgs.msg import Header
    msg = Header(frame_id=run_id)
    msg.stamp.sec, msg.stamp.nanosec = divmod(ns, 1_000_000_000)
    return _cdr(msg)


def test_cdr_stamp_and_header_read_the_serialized_fields():
    """The stamp and frame_id come out of the raw bytes the recorder writes."""
    from telerehab_eval.recorder_core import cdr_header, cdr_stamp
    assert cdr_stamp(_state(3_000_000_007)) == 3_000_000_007
    assert cdr_header(_start("run-abc", 5)) == (5, "run-abc")
    assert cdr_stamp(b"\x00\x01") is None and cdr_header(b"junk") is None


def test_another_runs_start_and_samples_are_not_written_and_are_named():
    """Two lockstep runs on one domain: the second run's start and its samples (stamps
    from 0 again, behind the first run's) are left out, counted and named."""
    from telerehab_eval.recorder_core import RunFilter
    warned = []
    f = RunFilter("run-a", warned.append)
    js = "/master/joint_states"
    assert f.keep("/telerehab/start", _start("run-a"))
    assert all(f.keep(js, _state(k * 1_000_000)) for k in range(1, 1500))
    assert not f.keep("/telerehab/start", _start("run-b"))
    assert [f.keep(js, _state(k * 1_000_000)) for k in (1, 1500, 2, 1501)] == \
        [False, True, False, True]
    assert f.keep("/eval/score", b"\x00\x01\x00\x00" + bytes(8))   # not a sample stream
    assert len(warned) == 1 and "another run" in warned[0]
    assert f.report() == ("not recorded 3 messages of another publisher of run 'run-b' "
                          "(2 on /master/joint_states, 1 on /telerehab/start)")


def test_channel_outputs_with_a_repeated_stamp_are_written():
    """In realtime the channel publishes per delivery: two deliveries within one receiver
    sample carry the same stamp, and both are the run's own (the plants' streams still
    refuse a repeated stamp)."""
    from telerehab_msgs.msg import JointTorque
    from telerehab_eval.recorder_core import STAMPED_STREAMS, RunFilter

    def refl(ns: int) -> bytes:
        msg = JointTorque(role="reflected", name=["q"], torque=[0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return _cdr(msg)
    f = RunFilter("run-a")
    assert f.keep("/telerehab/start", _start("run-a"))
    assert all(f.keep("/master/tau_refl", refl(ns)) for ns in (1_000_000, 1_000_000, 2_000_000))
    assert f.keep("/master/joint_states", _state(1_000_000))
    assert not f.keep("/master/joint_states", _state(1_000_000))
    assert {"/master/tau_refl", "/slave/reference", "/slave/feedback_torque"}.isdisjoint(
        STAMPED_STREAMS) and "/slave/joint_states" in STAMPED_STREAMS
    assert f.report() == ("not recorded 1 messages of another publisher "
                          "(1 on /master/joint_states)")


def test_a_score_of_another_run_is_not_written():
    """A bag replayed onto a live run carries that run's final score: the evaluator names
    its run in the score's frame_id, and a score of another run id is left out (one
    without a run id, from older bags, is kept)."""
    from telerehab_msgs.msg import Score
    from telerehab_eval.recorder_core import RunFilter

    def score(run_id: str) -> bytes:
        msg = Score(final=True, duration_s=1.0)
        msg.header.frame_id = run_id
        return _cdr(msg)
    f = RunFilter("run-a")
    assert f.keep("/telerehab/start", _start("run-a"))
    assert f.keep("/eval/score", score("run-a")) and f.keep("/eval/score", score(""))
    assert not f.keep("/eval/score", score("run-b"))
    assert f.report() == ("not recorded 1 messages of another publisher "
                          "(1 on /eval/score)")


def test_samples_of_a_run_already_on_the_domain_are_not_taken_for_the_own():
    """A latched start of another run arrives first: its samples are not written until
    the own run starts; the own run's samples are."""
    from telerehab_eval.recorder_core import RunFilter
    f = RunFilter("run-b")
    js = "/master/joint_states"
    assert not f.keep("/telerehab/start", _start("run-a"))
    assert not f.keep(js, _state(6_000_000_000))
    assert f.keep("/telerehab/start", _start("run-b"))
    assert f.keep(js, _state(1_000_000)) and f.keep(js, _state(2_000_000))
    assert f.report().startswith("not recorded 2 messages of another publisher of run 'run-a'")


def test_a_recorder_without_run_id_takes_the_first_run():
    """A slave site's recorder (no run id yet) keeps the first start, refuses another."""
    from telerehab_eval.recorder_core import RunFilter
    f = RunFilter("")
    assert f.keep("/telerehab/start", _start("run-x")) and f.keep("/telerehab/start", _start("run-x"))
    assert not f.keep("/telerehab/start", _start("run-y"))
    assert f.report() == ("not recorded 1 messages of another publisher of run 'run-y' "
                          "(1 on /telerehab/start)")


def test_the_progress_clock_ignores_another_runs_clock():
    """Another run's /clock far ahead (or behind) does not move the own run's progress."""
    from telerehab_launch.launcher.monitor import ClockFollower
    c = ClockFollower(max_rtf=20.0)
    assert not c.update(1.0, 0.0)            # before the own start
    c.start(0.0, wall=100.0)
    assert c.update(0.001, 100.0)
    assert not c.update(6.0, 100.01)          # 6 s of sim time in 10 ms: another run's
    assert c.update(0.5, 100.1) and not c.update(0.2, 100.2)
    assert c.t == 0.5


# -- score takes only the bag's own parameters ----------------------------------------------
class _Score:
    def __init__(self, scenario="qube-tele", duration_s=3.0, final=True):
        self.scenario, self.duration_s, self.final = scenario, duration_s, final


@pytest.mark.parametrize("given, score, message", [
    ({"scenario": "qube-single"}, _Score(), "scenario 'qube-single', the bag's is 'qube-tele'"),
    ({"joint_names": ["elbow", "wrist"]}, None, "joints ['elbow', 'wrist'], the bag's ['q']"),
    ({"duration": 2.0}, _Score(), "duration 2 s, the bag's run 3 s"),
])
def test_score_refuses_parameters_of_another_run(given, score, message, tmp_path):
    """Another scenario, other joints or another duration than the bag's: one line."""
    from telerehab_eval.bag import BagError
    from telerehab_eval.offline import check_match
    with pytest.raises(BagError, match="the parameters are not this bag's run: "
                       + message.replace("[", r"\[").replace("]", r"\]")):
        check_match(tmp_path, given, ["q"], score, 0.001)


def test_score_takes_the_bags_own_parameters_and_a_killed_runs():
    """The matching parameters pass; a killed run (no final score) is not held to a
    duration it did not reach."""
    from telerehab_eval.offline import check_match
    check_match("b", {"scenario": "qube-tele", "joint_names": ["q"], "duration": 3.0},
                ["q"], _Score(), 0.001)
    check_match("b", {"duration": 150.0}, ["q"], _Score(duration_s=2.0, final=False), 0.001)


def test_the_run_folder_of_a_bag_and_of_its_mcap_file(tmp_path):
    """DIR/bag and DIR/bag/bag.mcap both have their parameters in DIR."""
    from telerehab_eval.offline import run_folder
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("x")
    (tmp_path / "bag" / "bag.mcap").write_bytes(b"")
    (tmp_path / "lone.mcap").write_bytes(b"")
    assert run_folder(tmp_path / "bag") == tmp_path
    assert run_folder(tmp_path / "bag" / "bag.mcap") == tmp_path
    assert run_folder(tmp_path / "lone.mcap") == tmp_path
    # issue #33 item 15: a killed run's bag has no metadata.yaml; DIR/params.yaml is its
    (tmp_path / "bag" / "metadata.yaml").unlink()
    (tmp_path / "params.yaml").write_text("x")
    assert run_folder(tmp_path / "bag" / "bag.mcap") == tmp_path


# -- the channel's maximum ------------------------------------------------------------------
@pytest.mark.parametrize("param, values, by, message", [
    ("delay", [1.0, 5.0], None, "delay 5: channel.m2s: a delay mean 5 s is beyond the "
     "channel's maximum 2 s \\(channel.m2s.maximum\\), which clips it"),
    ("jitter", [0.0], ("delay", [1.0, 2.5]), "jitter 0, delay 2.5: channel.m2s: a delay "
     "mean 2.5 s is beyond the channel's maximum 2 s"),
])
def test_a_sweep_value_past_the_channels_maximum_is_refused_before_any_run(param, values, by,
                                                                           message):
    """A row labelled 5 s would have run at the 2 s the channel clips to."""
    with pytest.raises(ValueError, match=message):
        run_sweep("qube-tele", param, values, [], progress=False, by=by)


def test_a_raised_maximum_lets_the_value_through():
    """The bound is the channel's parameter: raised, the value is honoured."""
    from telerehab_launch.sweep import beyond_maximum
    channel = {f"{d}.{k}": v for d in ("m2s", "s2m")
               for k, v in (("kind", "constant"), ("mean", 5.0), ("jitter", 0.0),
                            ("maximum", 6.0))}
    assert beyond_maximum(channel) is None
    assert "s2m" in beyond_maximum(dict(channel, **{"s2m.maximum": 4.0}))


def test_clipped_delays_are_a_warning_of_the_result():
    """A graph run whose channel clipped its delays says so under its table."""
    from telerehab_launch.launcher.report import clip_warnings
    assert clip_warnings({"master_to_slave": {"received": 10, "clipped": 10},
                          "slave_to_master": {"received": 10, "clipped": 0}}) == [
        "channel master_to_slave: 10 of 10 delays clipped to its maximum (every sample): "
        "the run did not have the delay it was given"]


# -- signals ----------------------------------------------------------------------------
def test_a_second_signal_does_not_cut_the_stop_short():
    """The first SIGINT/SIGTERM raises where the command is; one during the stop is noted."""
    import signal
    signals = cli._Signals()
    with pytest.raises(KeyboardInterrupt):
        signals(signal.SIGTERM, None)
    signals(signal.SIGINT, None)          # no raise
    assert signals.first == signal.SIGTERM


def test_sigterm_in_a_command_is_its_one_line_and_143(monkeypatch, capsys):
    """A SIGTERM anywhere in a subcommand ends it with one line and 128 + 15."""
    import os
    import signal

    def scenarios(args):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("not interrupted")
    monkeypatch.setattr(cli, "_cmd_scenarios", scenarios)
    assert cli.main(["scenarios"]) == 143
    assert capsys.readouterr().err == "telerehab: error: interrupted (SIGTERM)\n"
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL    # handlers restored


# -- one prefix, one exit-code convention ---------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["run", "no-such-scenario"],
    ["run", "qube-single", "--set", "master_plant.period:=-1"],
    ["run", "qube-single", "--set", "nobody.x:=1"],
    ["site", "master", "no-such-scenario"],
    ["sweep", "no-such-scenario", "delay", "0.1"],
    ["sweep", "qube-tele", "speed", "1"],
    ["score", "no/such/bag"],
    ["repair", "no/such/bag"],
    ["plot", "no/such/bag"],
    ["replay", "no/such/bag"],
    ["run", "qube-single", "--duration", "0"],
    ["nosuch"],
])
def test_every_refusal_is_one_line_with_one_prefix_and_exit_2(argv, capsys, tmp_path,
                                                              monkeypatch):
    """Bad input to any subcommand: 'telerehab: error: ...', one line, exit code 2
    (cli.EXIT_CODES, README "Exit codes")."""
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(argv + (["--no-progress"] if argv[0] == "sweep" else []))
    except SystemExit as done:        # argparse's own refusals
        code = done.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("telerehab: error: "), (code, err)
    assert cli.EXIT_CODES[2].startswith("refused")


# -- a run that will not fit ------------------------------------------------------------------
def test_a_day_long_run_is_refused_before_it_starts_naming_time_and_disk(tmp_path, capsys):
    """The issue's `run qube-tele --duration 86400`: wall time and bag size said before
    anything starts, exit 2, no folder created; --force is the way to start it."""
    out = tmp_path / "long"
    assert cli.main(["run", "qube-tele", "--duration", "86400", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("telerehab: error: this run would take about ")
    assert "days of wall time" in err[0] and err[0].endswith("; --force to start it anyway")
    assert not out.exists()


def test_the_estimate_follows_the_measured_rates():
    """Lockstep from the measured steps/s, realtime at the wall clock; the bag per sample."""
    from telerehab_launch.launcher.estimate import estimate, size_refusal
    wall, size = estimate(True, "qube", "lockstep", "one", 86400.0, 0.001, True)
    assert wall == pytest.approx(86_400_000 / 591.0) and size == 86_400_000 * 1890
    assert estimate(False, "exo", "realtime", "site", 600.0, 0.001, False) == (600.0, 0)
    assert size_refusal(600.0, 10**6, 10**9) is None
    assert size_refusal(600.0, 2 * 10**9, 10**9) == \
        "this run would take a bag of about 2.0 GB with 1.0 GB free"


def test_the_estimate_takes_compression_layout_and_split_into_account():
    """Issue #34: zstd chunks shrink the estimated bag by the ratio measured for the testbed
    and layout (the site layout's relays compress better); a split adds each further
    piece's summary and counts the files by wall time or size, whichever ends a piece
    first (an hour in 10-minute files is 7: the recorder's receive times span the start and
    the end too, a little more than the run; measured: docs/results.md "Third pass: the
    hour"); the printed line names wall time, bag, files and free disk; a bag that fits only
    compressed is not refused when compressed."""
    from telerehab_launch.launcher.estimate import (PIECE_BYTES, ZSTD_RATIO, estimate,
                                                    estimate_bag, size_refusal)
    wall, raw = estimate(True, "exo", "realtime", "site", 3600.0, 0.002, True)
    rec = {"compression": "none", "max_bag_duration": 0.0, "max_bag_size": 0}
    args = dict(bilateral=True, testbed="exo", free_bytes=2 * 10**9)
    plain = estimate_bag(wall, raw, layout="site", recorder=rec, **args)
    assert (plain.wall_s, plain.bag_bytes, plain.files) == (3600.0, raw, 1)
    site = estimate_bag(wall, raw, layout="site", recorder=dict(rec, compression="zstd"), **args)
    one = estimate_bag(wall, raw, layout="one", recorder=dict(rec, compression="zstd"), **args)
    assert site.bag_bytes == int(raw * ZSTD_RATIO[(True, "exo")][0]) < one.bag_bytes < raw
    split = estimate_bag(wall, raw, layout="site", recorder=dict(rec, max_bag_duration=600.0),
                         **args)
    assert split.files == 7 and split.bag_bytes == raw + 6 * PIECE_BYTES
    shorter = estimate_bag(wall - 1.0, raw, layout="site",
                           recorder=dict(rec, max_bag_duration=600.0), **args)
    assert shorter.files == 6
    by_size = estimate_bag(wall, raw, layout="site", recorder=dict(
        rec, max_bag_duration=3000.0, max_bag_size=10**9), **args)
    assert by_size.files == -(-raw // 10**9) > 2
    assert size_refusal(plain.wall_s, plain.bag_bytes, plain.free_bytes) is not None
    assert size_refusal(site.wall_s, site.bag_bytes, site.free_bytes) is None
    assert split.line() == (f"estimate: about 1.0 h of wall time, a bag of about "
                            f"{split.bag_bytes / 1e9:.1f} GB in 7 files, 2.0 GB free")
    assert "zstd chunks" in site.line()
    assert estimate_bag(wall, 0, layout="site", recorder=None, **args).line() == \
        "estimate: about 1.0 h of wall time, no bag"


def _long_row(_):
    import time
    time.sleep(600)      # a row that would outlive the command


def test_a_stopped_local_pool_leaves_no_worker():
    """Ctrl-C or SIGTERM in sweep/reproduce (a KeyboardInterrupt in the pool's block):
    the workers are stopped at once, not waited for, and none is left."""
    from telerehab_launch.pools import open_pool
    with pytest.raises(KeyboardInterrupt):
        with open_pool("local", 2) as pool:
            futures = [pool.executor.submit(_long_row, i) for i in range(2)]
            workers = list(pool.executor._processes.values())
            assert len(workers) == 2 and all(w.is_alive() for w in workers)
            raise KeyboardInterrupt
    assert not any(w.is_alive() for w in workers)
    assert all(f.done() for f in futures)


# -- every parameter typed before any node starts (issue #33 items 6-9) -------------------
def test_an_integer_given_for_a_double_is_written_as_the_double_it_means():
    """Item 6: `--set /**.duration:=2`, `kp:=[1]`: the spec took them, rcl typed them
    INTEGER and the nodes' DOUBLE declarations failed after the start. The file the nodes
    load now has 2.0 and [1.0] (what rcl types DOUBLE); an integer parameter stays one."""
    from telerehab_common.param_file import parse_params
    from telerehab_launch.registry import validate
    from telerehab_launch.scenario import load, parse_set
    sc = load("qube-tele")
    for text in ("/**.duration:=2", "master_controller.arii.kp:=[1]", "master_plant.seed:=3",
                 "therapist.joy_axes:=[1]"):
        sc.set(*parse_set(text))
    values = validate(sc)
    assert values["master_plant"]["duration"] == 2.0
    doc = parse_params(sc.to_yaml())
    assert doc["/**"]["ros__parameters"]["duration"] == 2.0
    assert isinstance(doc["/**"]["ros__parameters"]["duration"], float)
    kp = doc["master_controller"]["ros__parameters"]["arii"]["kp"]
    assert kp == [1.0] and isinstance(kp[0], float)
    seed = doc["master_plant"]["ros__parameters"]["seed"]
    assert seed == 3 and isinstance(seed, int)
    assert doc["therapist"]["ros__parameters"]["joy_axes"] == [1]


SHORT_RUN = ["run", "qube-tele", "--duration", "1", "--no-progress", "--no-record"]


@pytest.mark.parametrize("sets, line", [
    (["therapist.joy_axes:=[0.5]"], "therapist.joy_axes[0]: expected an integer, got 0.5 "
                                    "(an integer parameter: write it without a decimal point)"),
    (["therapist.sign:=[1.0]"], "therapist.sign[0]: expected an integer, got 1.0 (an integer "
                                "parameter: write it without a decimal point, 1)"),
    (["therapist.sign:=[0]"], "therapist.sign: expected +1 or -1 per joint, got [0]"),
    (["therapist.joy_topic:=not a topic"], "therapist.joy_topic: 'not a topic' is not an "
                                           "absolute topic name"),
    (["master_plant.seed:=one"], "master_plant.seed: expected an integer, got 'one'"),
    (["master_plant.seed:="], "master_plant.seed: expected an integer, got ''"),
])
def test_a_mistyped_parameter_is_refused_before_any_node_starts(sets, line, capsys, tmp_path):
    """Item 6-7: these started the nodes, then `node graph exited with code 2: ...
    InvalidParameterTypeException`, a node traceback, or a ValueError traceback (exit 1).
    Now one line naming the parameter, exit 2, and no run folder."""
    argv = SHORT_RUN + ["--out", str(tmp_path / "R")]
    for text in sets:
        argv += ["--set", text]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"telerehab: error: {line}"), err
    assert not (tmp_path / "R").exists()


def _scenario_file(tmp_path, edit) -> str:
    from telerehab_launch.scenario import available
    path = tmp_path / "mine.yaml"
    path.write_bytes(edit(available()["qube-single"].read_bytes()))
    return str(path)


@pytest.mark.parametrize("edit, line", [
    (lambda b: b.replace(b"    seed: ", b"    seed: 'one' #", 1),
     "master_plant.seed: expected an integer, got 'one'"),
    (lambda b: b.replace(b"    seed: ", b"    seed: 2\n    seed: ", 1), "is given twice"),
    (lambda b: b + "# r\xe9sum\xe9\n".encode("latin-1"), "not UTF-8 text (byte 0xe9"),
    (lambda b: b"\x89PNG\r\n\x1a\n\x00\xff" + b, "not UTF-8 text (byte 0x89"),
])
def test_a_bad_scenario_file_is_one_line_naming_it(edit, line, tmp_path, capsys):
    """Items 7-8: `seed: "one"` (ValueError traceback), a repeated key (ran with the last,
    exit 0), a Latin-1 or binary file (UnicodeDecodeError traceback)."""
    path = _scenario_file(tmp_path, edit)
    assert cli.main(["run", path, "--duration", "1", "--no-progress", "--no-record",
                     "--out", str(tmp_path / "R")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and line in err[0], err
    if "twice" in line:
        number = next(i for i, text in enumerate(open(path), 1) if "seed: 2" in text)
        assert f"{path}:{number + 1}: 'seed' is given twice in one section (lines {number} " \
               f"and {number + 1})" in err[0]
    assert not (tmp_path / "R").exists()


def test_score_with_a_binary_parameter_file_is_one_line(tmp_path, capsys):
    """Item 7: `score BAG --params FILE` of a binary file (UnicodeDecodeError traceback)."""
    params = tmp_path / "params.yaml"
    params.write_bytes(b"\x00\x01\xfe binary")
    assert cli.main(["score", str(tmp_path), "--params", str(params)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{params}: not a parameter file: not UTF-8 text" in err[0]


def test_a_sweep_over_a_seed_runs_with_integer_seeds(tmp_path, capsys):
    """Item 9: `--by master_plant.seed 1 2` was refused ("expected an integer"): sweep
    values are typed as the parameter is; 1.5 for a seed is refused before any run."""
    import json
    out = tmp_path / "S"
    assert cli.main(["sweep", "qube-single", "master_controller.arii.kp", "4", "--by",
                     "master_plant.seed", "1", "2", "--duration", "1", "--jobs", "1",
                     "--no-progress", "--out", str(out)]) == 0
    records = [json.loads(line) for line in (out / "sweep.jsonl").read_text().splitlines()]
    assert [r["grid"]["master_plant.seed"] for r in records] == [1, 2]
    assert [r["seed"] for r in records] == [1, 2]
    capsys.readouterr()
    assert cli.main(["sweep", "qube-single", "master_plant.seed", "1.5", "--duration", "1",
                     "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == \
        "telerehab: error: master_plant.seed is an integer parameter: 1.5 is not an integer"


# -- messages that name the real cause (issue #33 item 17) ---------------------------------
@pytest.mark.parametrize("argv, line", [
    (["sweep", "qube-single", "delay", "0.1"],
     "sweep parameter 'delay' sets channel.m2s.mean: node 'channel' is not part of scenario "
     "'qube-single'"),
    (["sweep", "qube-tele", "delay", "0.1", "0.2", "--set", "channel.s2m.kind:=trace"],
     "channel.s2m: delay law 'trace' needs trace_file"),
    (["sweep", "qube-tele", "delay", "0.05", "0.2", "--set", "channel.m2s.kind:=uniform",
      "--set", "channel.m2s.jitter:=0.15"],
     "delay 0.05: channel.m2s: uniform half_width 0.15 > mean 0.05"),
])
def test_a_sweep_refusal_names_its_real_cause(argv, line, capsys):
    """A channel shortcut on a single system was blamed on a `--set` nobody gave, a bad
    --set on the swept value; a point the --set makes impossible still names the point."""
    assert cli.main(argv + ["--duration", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"telerehab: error: {line}"), err


def test_samples_neither_scored_nor_unusable_are_counted_and_said():
    """Issue #33 item 16: metrics.json said unscored_samples 0 where the evaluator logged
    4797 of 5000 samples scored; the 203 are missing_samples, and the table says so."""
    from telerehab_launch.launcher.report import format_table, missing_samples
    joints = [{"name": "joint1", "samples": 4797, "xi_max_deg": 1.0, "xi_rmse_deg": 0.5,
               "q_imp_max_deg": 2.0, "q_imp_min_deg": -2.0, "tp_max_nm": None}]
    assert missing_samples(5000, joints, 0) == 203
    assert missing_samples(5000, joints, 203) == 0 and missing_samples(5000, [], 0) == 5000
    m = {"scenario": "qube-single", "controller": "arii", "strategy": "none",
         "mode": "realtime", "seed": 1, "duration_s": 5.0, "joints": joints,
         "missing_samples": 203, "run": {"samples_expected": 5000}}
    assert "warning: 203 of 5000 samples were never scored nor counted unusable" in \
        format_table(m)


def test_the_realtime_progress_shows_the_plants_own_real_time_factor(capsys):
    """Issue #33 item 13: in realtime the progress line's RTF (the launcher's sim time, a
    diagnostics period old, over its wall time since the start message) read 1.55-1.80 or
    0.65 where the plant's own figure was 1.00; it is the plant's figure now."""
    from types import SimpleNamespace as NS

    from telerehab_launch.launcher.monitor import Monitor, Progress
    monitor = NS(plant="master_plant", sim_time=0.0, started_wall=time.monotonic() - 5.0,
                 mode="realtime", last_progress=0.0, plant_stats=None, rtf=None)
    values = {"sim_time_s": "3.0", "real_time_factor": "1.0004", "samples": "3000"}
    msg = NS(status=[NS(name="master_plant",
                        values=[NS(key=k, value=v) for k, v in values.items()])])
    Monitor._on_diag(monitor, msg)
    assert monitor.sim_time == 3.0 and monitor.rtf == 1.0004
    progress = Progress(10.0, enabled=True)
    progress.update(monitor.sim_time, 5.0, monitor.rtf)       # 3 s over 5 s would be 0.60
    assert capsys.readouterr().err.strip() == "progress: 3.0/10.0 s simulated, RTF 1.00"
