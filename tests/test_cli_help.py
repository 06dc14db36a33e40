"""Every list of controllers the CLI shows comes from the one table,
``seat_control.controllers.CONTROLLER_INFO``: each option's help names every controller of
the table it accepts, and no other; the validators accept exactly those names.

The quick tests format the help in-process (argparse, no child process); the ``slow`` one
runs the real ``seatstack ... --help`` commands.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from seat_control.controllers import CONTROLLER_INFO, CONTROLLERS

REPO = Path(__file__).resolve().parents[1]
SEATSTACK = [sys.executable, "-m", "seatstack.cli"]
#: (command, option, names of the table it does not take)
OPTIONS = (
    ("run", "--controller", ()),
    ("study", "--controller", ("passive",)),      # the study drives passive beside it
    ("study", "--compare", ()),
    ("study", "--controllers", ()),
    ("bench", "--controller", ()),
)
#: the options whose help also describes each controller
DESCRIBED = (("run", "--controller"), ("study", "--controller"))
_NAME = r"[a-z][a-z0-9-]*"


def _expected(exclude) -> tuple[str, ...]:
    return tuple(n for n in CONTROLLER_INFO if n not in exclude)


def _flat(text: str) -> str:
    """Help text with its line wrapping undone (whitespace runs -> one space)."""
    return re.sub(r"\s+", " ", text)


def _listed(help_text: str, option: str) -> tuple[str, ...]:
    """The names after "one of" in ``option``'s entry of a command's help."""
    flat = _flat(help_text)
    entry = re.search(rf"(?:^| ){re.escape(option)} [A-Z]+ (.*?)(?: --[a-z]|$)", flat)
    assert entry, f"{option} is not in the help:\n{help_text}"
    m = re.search(rf"one of ({_NAME}(?:, {_NAME})*)", entry.group(1))
    assert m, f"{option}'s help lists no controllers: {entry.group(1)!r}"
    return tuple(m.group(1).split(", "))


def _help_in_process(command: str, capsys, monkeypatch) -> str:
    from seatstack.cli import build_parser
    monkeypatch.setenv("COLUMNS", "2000")   # one line per option: no wrap inside a name
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([command, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_the_table_is_the_controllers():
    assert CONTROLLERS == tuple(CONTROLLER_INFO)
    assert all(isinstance(d, str) and d and "\n" not in d for d in CONTROLLER_INFO.values())


@pytest.mark.parametrize("command,option,exclude", OPTIONS)
def test_help_lists_every_controller_of_the_table_and_no_other(command, option, exclude,
                                                               capsys, monkeypatch):
    text = _help_in_process(command, capsys, monkeypatch)
    assert _listed(text, option) == _expected(exclude)


@pytest.mark.parametrize("command,option", DESCRIBED)
def test_help_describes_each_controller_from_the_table(command, option, capsys, monkeypatch):
    flat = _flat(_help_in_process(command, capsys, monkeypatch))
    exclude = dict(((c, o), e) for c, o, e in OPTIONS)[(command, option)]
    for name in _expected(exclude):
        assert f"{name}: {_flat(CONTROLLER_INFO[name])}" in flat, name
    for name in exclude:
        assert f"{name}: {_flat(CONTROLLER_INFO[name])}" not in flat, name


def test_help_follows_a_change_of_the_table(capsys, monkeypatch):
    # the help is built from the table when it is shown, not from a copy
    import seat_control.controllers as ctl
    monkeypatch.setitem(ctl.CONTROLLER_INFO, "hinf", "an H-infinity design")
    text = _help_in_process("run", capsys, monkeypatch)
    assert _listed(text, "--controller")[-1] == "hinf"
    assert "hinf: an H-infinity design" in _flat(text)


def test_validators_accept_exactly_the_listed_names():
    from seat_study.errors import StudyError
    from seatstack.launch.graph import RunOptions, build_params
    from seat_study.compare import parse_controllers
    from seat_study.montecarlo_job import parse_mc_controllers
    everything = ",".join(CONTROLLERS)
    assert parse_controllers(everything) == CONTROLLERS
    assert parse_mc_controllers(everything) == CONTROLLERS
    for name in CONTROLLERS:       # the node graph: the controller node's parameter
        params = build_params(RunOptions(controller=name))
        assert params["lqr_controller"]["ros__parameters"]["controller"] == name
    with pytest.raises(StudyError, match="unknown controller 'hinf'"):
        parse_controllers("lqr,hinf")
    with pytest.raises(ValueError, match=r"--controller must be one of " + ", ".join(
            map(re.escape, CONTROLLERS)) + ", got 'hinf'"):
        build_params(RunOptions(controller="hinf"))


def test_study_refuses_passive_as_its_active_controller():
    from seat_study.errors import StudyError
    from seat_study.runner import StudyConfig, run_study
    active = ", ".join(_expected(("passive",)))
    with pytest.raises(StudyError, match=f"--controller must be one of {active}, got "
                       "'passive'"):
        run_study(StudyConfig(controller="passive"))


def test_shipped_params_file_comment_lists_the_table():
    cfg = REPO / "ros2_ws" / "src" / "seatstack" / "seatstack" / "config" / "seatstack.yaml"
    line = next(ln for ln in cfg.read_text().splitlines()
                if ln.strip().startswith("controller:"))
    assert tuple(n.strip() for n in line.split("#", 1)[1].split("|")) == CONTROLLERS


@pytest.mark.slow
def test_real_help_commands_list_the_table():
    env = dict(os.environ, COLUMNS="2000")
    for command in sorted({c for c, _o, _e in OPTIONS}):
        p = subprocess.run([*SEATSTACK, command, "--help"], capture_output=True, text=True,
                           timeout=120, env=env)
        assert p.returncode == 0, p.stderr
        for c, option, exclude in OPTIONS:
            if c == command:
                assert _listed(p.stdout, option) == _expected(exclude), (command, option)


@pytest.mark.slow
def test_building_the_parser_does_not_import_the_control_kernels():
    # the table's module imports numba (~0.5 s): only a command that shows its help or
    # drives pays for it
    code = ("import sys; from seatstack.cli import build_parser; build_parser(); "
            "print('seat_control.controllers' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "False"
