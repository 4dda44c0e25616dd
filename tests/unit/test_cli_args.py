"""Argument errors of the telerehab command: one line with argparse's prefix, exit code 2,
before anything is started. No DDS."""
from __future__ import annotations

import argparse
import os

import pytest

from telerehab_launch import cli, cli_bags


def _refused(capsys, argv) -> str:
    """The one stderr line of ``telerehab ARGV`` refused by the parser (exit code 2)."""
    with pytest.raises(SystemExit) as done:
        cli.build_parser().parse_args(argv)
    assert done.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, line", [
    (["run", "qube-single", "--domain-id", "300"],
     "telerehab: error: run: argument --domain-id: 300 is out of range 0-232"),
    (["run", "qube-single", "--domain-id", "-1"],
     "telerehab: error: run: argument --domain-id: -1 is out of range 0-232"),
    (["run", "qube-tele", "--case", "9"],
     "telerehab: error: run: argument --case: 9 is out of range 1-5"),
    (["run", "qube-tele", "--case", "0"],
     "telerehab: error: run: argument --case: 0 is out of range 1-5"),
    (["run", "qube-single", "--rt-priority", "100"],
     "telerehab: error: run: argument --rt-priority: 100 is out of range 0-99"),
    (["site", "master", "qube-tele", "--domain-id", "233"],
     "telerehab: error: site: argument --domain-id: 233 is out of range 0-232"),
    (["site", "slave", "qube-tele", "--case", "6"],
     "telerehab: error: site: argument --case: 6 is out of range 1-5"),
    (["site", "master", "qube-tele", "--rt-priority", "-5"],
     "telerehab: error: site: argument --rt-priority: -5 is out of range 0-99"),
    (["replay", "bag", "--domain-id", "1000"],
     "telerehab: error: replay: argument --domain-id: 1000 is out of range 0-232"),
    (["view", "--port", "65536"],
     "telerehab: error: view: argument --port: 65536 is out of range 0-65535"),
    (["view", "--domain-id", "233"],
     "telerehab: error: view: argument --domain-id: 233 is out of range 0-232"),
    (["run", "qube-single", "--domain-id", "seven"],
     "telerehab: error: run: argument --domain-id: invalid int value: 'seven'"),
    (["run", "qube-tele", "--case", "1.5"],
     "telerehab: error: run: argument --case: invalid int value: '1.5'"),
])
def test_out_of_range_integer_is_one_short_line(capsys, argv, line):
    assert _refused(capsys, argv) == line


@pytest.mark.parametrize("argv, line", [
    (["run", "qube-single", "--duration", "0"],
     "telerehab: error: run: argument --duration: must be > 0 s, got 0"),
    (["run", "qube-single", "--duration", "-2.5"],
     "telerehab: error: run: argument --duration: must be > 0 s, got -2.5"),
    (["run", "qube-single", "--duration", "nan"],
     "telerehab: error: run: argument --duration: must be a finite number of seconds, got nan"),
    (["run", "qube-single", "--duration", "two"],
     "telerehab: error: run: argument --duration: invalid float value: 'two'"),
    (["site", "master", "qube-tele", "--duration", "0"],
     "telerehab: error: site: argument --duration: must be > 0 s, got 0"),
    (["sweep", "qube-tele", "delay", "0.1", "--duration", "0"],
     "telerehab: error: sweep: argument --duration: must be > 0 s, got 0"),
])
def test_non_positive_duration_is_refused(capsys, argv, line):
    assert _refused(capsys, argv) == line


def test_duration_0_starts_nothing(capsys, monkeypatch):
    """`telerehab run qube-single --duration 0` ends in the parser: no run is prepared."""
    def started(opts):
        raise AssertionError("run_scenario was called")
    from telerehab_launch.launcher import run
    monkeypatch.setattr(run, "run_scenario", started)   # (cli imports it when it runs)
    with pytest.raises(SystemExit) as done:
        cli.main(["run", "qube-single", "--duration", "0"])
    assert done.value.code == 2
    assert capsys.readouterr().err.strip() == \
        "telerehab: error: run: argument --duration: must be > 0 s, got 0"


def test_values_in_range_are_taken():
    args = cli.build_parser().parse_args(
        ["run", "qube-tele", "--domain-id", "232", "--case", "5", "--rt-priority", "0",
         "--duration", "1e-3"])
    assert (args.domain_id, args.case, args.rt_priority, args.duration) == (232, 5, 0, 0.001)
    args = cli.build_parser().parse_args(
        ["run", "qube-tele", "--domain-id", "0", "--case", "1", "--rt-priority", "99"])
    assert (args.domain_id, args.case, args.rt_priority, args.duration) == (0, 1, 99, None)


def test_view_defaults_and_its_node_parameters(monkeypatch):
    """``telerehab view`` serves 127.0.0.1:8765 by default; its options become the view
    node's parameters, on the domain given."""
    args = cli.build_parser().parse_args(["view"])
    assert (args.port, args.host, args.topics, args.domain_id) == (8765, "127.0.0.1", None, None)
    seen = []
    monkeypatch.setattr("telerehab_eval.view_node.serve",
                        lambda args, signals=None: seen.append(args) or 0)
    monkeypatch.setenv("ROS_DOMAIN_ID", "3")
    cli.main(["view", "--port", "0", "--host", "0.0.0.0", "--domain-id", "17",
              "--topics", "/master/joint_states", "/channel/stats"])
    assert seen == [["telerehab view", "--ros-args", "-p", "port:=0", "-p", "host:=0.0.0.0",
                     "-p", "topics:=[/master/joint_states,/channel/stats]"]]
    assert os.environ["ROS_DOMAIN_ID"] == "17"


def _actions(parser: argparse.ArgumentParser):
    for action in parser._actions:
        yield parser.prog, action
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _actions(sub)


def test_no_option_lists_a_range_of_choices():
    """A ``choices=range(...)`` option prints every allowed value when refused."""
    ranges = [f"{prog} {'/'.join(a.option_strings) or a.dest}" for prog, a in
              _actions(cli.build_parser()) if isinstance(a.choices, range)]
    assert ranges == []


@pytest.mark.parametrize("command", ["repair", "plot", "replay"])
def test_a_bag_error_is_one_line_and_exit_2(capsys, tmp_path, command):
    """The bag subcommands turn a BagError into their one-line error and exit code 2."""
    missing = tmp_path / "missing"
    assert cli.main([command, str(missing), *(["--no-progress"] * (command == "replay"))]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.splitlines() == [f"telerehab: error: {missing}: no such bag"]


def test_bag_errors_passes_other_results_and_errors_through():
    """bag_errors keeps a command's own exit code and lets other exceptions through."""
    assert cli_bags.bag_errors(lambda args: 130)(None) == 130
    with pytest.raises(KeyError):
        cli_bags.bag_errors(lambda args: {}["x"])(None)


def test_the_readme_lists_every_flag_of_every_command():
    """Issue #33 item 19: run --quiet/--no-progress/--no-plot, sweep --xi-bound/--lockup,
    map --title, replay --no-progress ... were in --help but not in the README."""
    import argparse
    import re
    from pathlib import Path

    from telerehab_launch.cli import build_parser
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    sub = next(a for a in build_parser()._actions
               if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {flag}" for name, parser in sub.choices.items()
               for action in parser._actions for flag in action.option_strings
               if flag.startswith("--") and flag != "--help"
               and not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", readme)]
    assert missing == []


def test_the_parser_takes_only_the_layout_of_the_launcher():
    """Building the command's parser (every subcommand does: score, map, sweep ...) imports
    the launcher package's layout module alone, not the run's machinery (issue #32)."""
    import subprocess
    import sys
    code = ("import sys; from telerehab_launch import cli; cli.build_parser(); "
            "print(' '.join(sorted(m for m in sys.modules "
            "if m.startswith('telerehab_launch.launcher'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["telerehab_launch.launcher", "telerehab_launch.launcher.layout"]
