"""The conventions every ``sip`` command follows, checked through the CLI in-process, without starting ROS.

A bad option is one line on stderr, ``sip <cmd>: error: ...`` naming it, exit
status 2, nothing on stdout and nothing written: durations >= 0, rates > 0,
known stabilizers under the one flag ``--stabilizer``, SI quantities whose
suffixes are of the right kind, plausible initial states, files that must
exist, bags and work directories that must not. ``--help`` tells each
command's own defaults. (``sip launch`` and ``sip demo`` are also checked as
subprocesses in ``test_launch_options.py``.)
"""

from __future__ import annotations

import math
import os

import pytest

from msg_adapters.network import ENV_DEFAULTS
from sip_control.cli import main


@pytest.fixture
def cli(capsys, monkeypatch, tmp_path):
    """``cli(*argv) -> (status, stdout, stderr)``, run in an empty working directory, the environment restored."""
    for k in ENV_DEFAULTS:  # main() applies the graph's environment defaults to this process
        if k in os.environ:
            monkeypatch.setenv(k, os.environ[k])
        else:
            monkeypatch.delenv(k, raising=False)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)

    def run(*argv: str) -> tuple[int, str, str]:
        try:
            code = main(list(argv))
        except SystemExit as e:
            code = e.code
        out, err = capsys.readouterr()
        return code, out, err

    run.cwd = work
    return run


def refused(cli, argv: list[str], named: str) -> str:
    """Run, check the refusal's form, return its line."""
    code, out, err = cli(*argv)
    lines = err.strip().splitlines()
    assert code == 2, (argv, code, err)
    head = " ".join(["sip", argv[0], *([argv[1]] if argv[0] in ("param", "topic", "node", "service") else [])])
    assert len(lines) == 1 and lines[0].startswith(f"{head}: error: "), err
    assert named in lines[0], err
    assert "Traceback" not in err and out == ""
    assert list(cli.cwd.iterdir()) == []  # nothing written
    return lines[0]


@pytest.mark.parametrize("argv", [
    ["simulate", "--duration", "-1"],
    ["simulate", "--duration", "0"],
    ["emulate", "--duration", "-1"],
    ["emulate", "--hold", "-2"],
    ["emulate", "--delay", "-1ms"],
    ["emulate", "--rt-priority", "100"],
    ["soak", "--duration", "0"],
    ["soak", "--interval", "-3"],
    ["bench-bridge", "--duration", "0"],
    ["bench-bridge", "--warmup", "-1"],
    ["bench-loop", "--duration", "nan"],
    ["topic", "hz", "/sip/joint_states", "--duration", "-1"],
    ["node", "list", "--timeout", "0"],
    ["param", "get", "/stabilizer", "R", "--timeout", "-1"],
    ["watch", "--timeout", "inf"],
    ["faults", "--timeout", "0"],
], ids=" ".join)
def test_durations_must_be_nonnegative_and_finite(cli, argv):
    flag = next(a for a in argv if a.startswith("--"))
    refused(cli, argv, flag)


@pytest.mark.parametrize("argv", [
    ["simulate", "--rate", "0"],
    ["simulate", "--dt", "-0.001"],
    ["faults", "--rate", "0"],
    ["soak", "--rate", "-500"],
    ["bench-loop", "--rates", "500", "0"],
    ["bench-bridge", "--rate", "5"],
], ids=" ".join)
def test_rates_must_be_positive(cli, argv):
    refused(cli, argv, next(a for a in argv if a.startswith("--")))


@pytest.mark.parametrize("command", ["simulate", "linearize", "launch", "demo", "bench-loop"])
def test_one_stabilizer_flag_with_known_choices(cli, command):
    line = refused(cli, [command, "--stabilizer", "magic"], "--stabilizer")
    assert "lqr" in line and "power_series" in line  # the choices are told
    for old in ("--method", "--controller"):
        refused(cli, [command, old, "lqr"], f"unrecognized arguments: {old}")


@pytest.mark.parametrize("command", ["simulate", "linearize", "launch", "demo", "bench-loop"])
def test_the_stabilizer_default_is_lqr_and_the_help_says_so(cli, command):
    code, out, _ = cli(command, "--help")
    assert code == 0
    text = " ".join(out.split())
    assert "--stabilizer {lqr,power_series," in text and "(default lqr" in text


@pytest.mark.parametrize("argv,named", [
    (["simulate", "--initial-state", "0", "5mm", "0", "0"], "mm is a unit of length, not of angle"),
    (["simulate", "--initial-state", "0", "1e6", "0", "0"], "|alpha|"),
    (["simulate", "--initial-state", "0", "nan", "0", "0"], "not finite"),
    (["simulate", "--initial-state", "0.3", "0", "0", "0", "--track", "0.2"], "beyond the track"),
    (["simulate", "--x0", "0", "10", "0", "0"], "unrecognized arguments: --x0"),
    (["launch", "--initial-state", "0", "10deg", "0", "5m/s/s"], "not a known unit"),
    (["emulate", "--alpha0", "180mm"], "mm is a unit of length"),
    (["emulate", "--alpha0", "7"], "--alpha0"),
    (["emulate", "--x0", "500mm"], "--x0"),
    (["soak", "--amplitude", "2mm"], "--amplitude"),
    (["soak", "--load", "-1"], "--load"),
    (["soak", "--load", "65"], "--load"),
    (["soak", "--load", "1.5"], "--load"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_quantities_and_initial_states_are_checked(cli, argv, named):
    refused(cli, argv, named)


def test_files_that_must_exist(cli, tmp_path):
    refused(cli, ["simulate", "--params", str(tmp_path / "no.yaml")], "config")
    refused(cli, ["emulate", "--params", str(tmp_path / "no.yaml")], "--params")
    refused(cli, ["emulate", "--record", str(tmp_path / "no" / "run.npz")], "--record")
    refused(cli, ["bench-loop", "--params", str(tmp_path / "no.yaml")], "--params")
    refused(cli, ["analyze", str(tmp_path / "no_bag")], "no such file")
    refused(cli, ["param", "load", "/stabilizer", str(tmp_path / "no.yaml")], "No such file")
    refused(cli, ["simulate", "--out", str(tmp_path / "no" / "run.npz")], "--out")


def test_paths_that_must_not_exist_are_left_alone(cli, tmp_path):
    for argv, taken in ((["soak", "--workdir", str(tmp_path / "w")], tmp_path / "w" / "bag"),
                        (["faults", "--only", "kills", "--workdir", str(tmp_path / "f")], tmp_path / "f" / "kills")):
        taken.mkdir(parents=True)
        (taken / "keep.txt").write_text("x")
        refused(cli, argv, "exists already")
        assert [p.name for p in taken.iterdir()] == ["keep.txt"] and (taken / "keep.txt").read_text() == "x"
    plain = tmp_path / "plain"
    plain.write_text("x")
    refused(cli, ["emulate", "--port-link", str(plain)], "--port-link")
    assert plain.read_text() == "x"


def test_demo_help_tells_the_demo_s_defaults_not_launch_s(cli):
    _, demo, _ = cli("demo", "--help")
    _, launch, _ = cli("launch", "--help")
    demo, launch = " ".join(demo.split()), " ".join(launch.split())
    assert "(default 0 180deg 0 0)" in demo and "(default 20)" in demo
    assert "(default 0 10deg 0 0)" in launch and "(default 0: until Ctrl-C)" in launch


def test_emulate_reads_si_and_suffixes(cli):
    from sip_control.cli import build_parser

    parse = build_parser("emulate").parse_args
    assert parse(["emulate"]).alpha0 == pytest.approx(math.pi)  # hanging
    a = parse(["emulate", "--alpha0", "180deg", "--x0", "-20mm", "--delay", "2ms"])
    assert (a.alpha0, a.x0, a.delay) == pytest.approx((math.pi, -0.02, 0.002))
    assert parse(["emulate", "--alpha0", "0.05"]).alpha0 == 0.05  # a plain number is rad


def test_one_params_flag(cli):
    for command in ("simulate", "linearize", "emulate", "launch", "demo", "bench-loop"):
        _, out, _ = cli(command, "--help")
        assert "--params FILE" in out and "--config" not in out, command


def test_a_reader_that_goes_away_leaves_no_traceback():
    """``sip linearize | head -0``: the closed pipe ends the command quietly, with the shell's status of SIGPIPE."""
    import subprocess
    import sys
    from pathlib import Path

    p = subprocess.Popen([sys.executable, "-m", "sip_control.cli", "linearize"], cwd=Path(__file__).parents[1],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()  # the reader is gone before the first line
    err = p.stderr.read()
    assert p.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


def test_a_broken_pipe_other_than_stdout_is_the_command_s_error(monkeypatch, capsys):
    """Only a stdout whose reader has gone ends a command quietly: a BrokenPipeError of any other pipe is raised,
    and stdout is left as it was."""
    import sys

    from sip_control import cli as cli_module

    def broken(_args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(cli_module, "build_parser", lambda only=None: _parser_running(broken))
    before = os.fstat(sys.__stdout__.fileno())
    with pytest.raises(BrokenPipeError):
        main(["linearize"])
    after = os.fstat(sys.__stdout__.fileno())
    assert (before.st_dev, before.st_ino) == (after.st_dev, after.st_ino)


def _parser_running(run):
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("cmd")
    p.set_defaults(_run=run)
    return p
