"""Every command's `--help` as rendered: units in brackets on screen, conventional metavars, defaults, 80 columns."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import typer
from typer.core import TyperArgument, TyperOption
from typer.testing import CliRunner

from tuner.cli import app

ROOT = typer.main.get_command(app)
COMMANDS = sorted(ROOT.commands)  # type: ignore[attr-defined]
TYPE_NAMES = re.compile(r"<(?:bool|str|int|float|path|file|text|list\[[^\]]*\]|[A-Za-z]+\|[A-Za-z|]+)>", re.IGNORECASE)


def _help(*args: str, columns: int = 80) -> str:
    done = CliRunner().invoke(app, [*args, "--help"], prog_name="tune", env={"COLUMNS": str(columns), "NO_COLOR": "1"})
    assert done.exit_code == 0, done.output
    return done.output


def _flat(text: str) -> str:
    """The help with its line wrapping undone (a wrapped ``[rad, rad/s]`` is still on screen; rich also breaks a line
    after a word's hyphen, ``spin-`` / ``reversed``)."""
    return re.sub(r"(\w)- (\w)", r"\1-\2", " ".join(text.split()))


def _params(name: str) -> list[TyperOption | TyperArgument]:
    return [p for p in ROOT.commands[name].params if isinstance(p, TyperOption | TyperArgument)]  # type: ignore[attr-defined]


def test_the_tool_describes_itself_in_the_users_words() -> None:
    text = _flat(_help())
    assert "composition root" not in text
    assert "quadtune" in text and all(name in text for name in COMMANDS)


@pytest.mark.parametrize("name", COMMANDS)
def test_every_bracketed_unit_of_the_source_help_is_on_screen(name: str) -> None:
    # rich markup took "[s]", "[samples]", "[rad, rad/s]" for tags and dropped them from the help.
    command = ROOT.commands[name]  # type: ignore[attr-defined]
    sources = [command.help or "", *(p.help or "" for p in _params(name))]
    brackets = [b for text in sources for b in re.findall(r"\[[^\[\]]+\]", text)]
    screen = _flat(_help(name))
    for text in sources:
        assert _flat(text.split("\f")[0]) in screen
    for b in brackets:
        assert _flat(b) in screen, b


@pytest.mark.parametrize("name", COMMANDS)
def test_metavars_are_conventional(name: str) -> None:
    text = _help(name)
    assert not TYPE_NAMES.search(text), TYPE_NAMES.search(text)
    screen = _flat(text)
    for p in _params(name):
        if isinstance(p, TyperOption) and p.is_flag:
            # the flag (and its --no- twin), then its help on the same line or, when the names are long, the next
            shown = rf"(^|\s){re.escape(p.opts[0])}(, --[\w-]+)?( {{2,}}\S|$)"
            assert re.search(shown, text, re.MULTILINE), f"{p.opts[0]} shows a metavar"
        elif isinstance(p, TyperOption):
            assert re.search(rf"{re.escape(p.opts[0])} [A-Z][A-Z_@]*\b", screen), f"{p.opts[0]} has no upper-case metavar"
    usage = next(line for line in text.splitlines() if line.startswith("Usage:"))
    # "Usage: tune NAME [OPTIONS]", then each argument in capitals, in brackets when it may be left out
    assert re.fullmatch(rf"Usage: tune {re.escape(name)} \[OPTIONS\]( \[?[A-Z_]+\]?(\.\.\.)?)*", usage.strip()), usage
    for p in _params(name):
        if isinstance(p, TyperArgument):
            assert p.nargs == 1 or "GAIN_FILE..." in screen or f"{(p.name or '').upper()}..." in screen


@pytest.mark.parametrize("name", COMMANDS)
def test_every_default_is_shown(name: str) -> None:
    screen = _flat(_help(name))
    for p in _params(name):
        if isinstance(p, TyperOption) and not p.is_flag and p.default is not None and not callable(p.default):
            assert f"[default: {p.default}]" in screen, p.opts[0]


@pytest.mark.parametrize("name", ["", *COMMANDS])
def test_help_fits_80_columns_and_is_plain_text(name: str) -> None:
    text = _help(*([name] if name else []))
    assert max(len(line) for line in text.splitlines()) <= 80
    assert not re.search(r"[\u2500-\u257f\x1b]", text)  # no box drawing, no escape codes


def test_at_200_columns_every_summary_is_whole_on_one_line() -> None:
    """`COLUMNS=200 tune --help` in a fresh process, as a user runs it: one line a command, each summary a whole
    sentence (click cut every summary at 45 characters with "...", whatever the width: issue 23)."""
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
    run = subprocess.run([sys.executable, "-m", "tuner", "--help"], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    listed = run.stdout.split("Commands:\n", 1)[1].rstrip("\n").splitlines()
    assert [line.split()[0] for line in listed] == COMMANDS  # no continuation line: each summary fits on its own
    for line in listed:
        summary = line.split(maxsplit=1)[1]
        assert summary.endswith(".") and not summary.endswith("...") and len(summary) > 45, line
        assert "composition root" not in summary and not summary.lower().startswith(("print", "tune every")), line


def test_at_80_columns_a_summary_wraps_whole_instead_of_being_cut() -> None:
    listed = _help().split("Commands:\n", 1)[1]
    assert "..." not in listed
    entries = re.split(r"\n(?=  \S)", "\n" + listed.strip("\n"))[1:]  # a command's line and its continuation lines
    assert [e.split()[0] for e in entries] == COMMANDS
    for entry in entries:
        summary = " ".join(entry.split()[1:])
        assert summary.endswith(".") and len(summary) > 45, summary


def test_the_controller_help_says_truthfully_which_families_each_axis_takes() -> None:
    """Each axis's list in `tune design --help` is exactly the families the design accepts on it (issue 23: the help said
    yaw takes only pi while --axis yaw --controller lqr works)."""
    from plant.errors import InputError
    from plant.rig import load_rig
    from runtime.laws import CONTROLLERS
    from tuner.design.families import family
    from tuner.design.job import DEFAULT_CONTROLLERS
    from tuner.design.mpc_design import check_axis
    from tuner.design.robust_ff_design import check_axis as check_robust_ff_axis

    rig = load_rig("paper")

    def accepted(axis: str, controller: str) -> bool:
        try:
            if controller == "mpc":
                check_axis(axis)
            elif controller == "robust-ff":
                check_robust_ff_axis(axis)
            else:
                family(controller, axis, rig)
        except InputError:
            return False
        return True

    screen = _flat(_help("design"))
    text = screen.split("--controller CONTROLLER", 1)[1]
    for axes, axis in (("Pitch and roll take", "pitch"), ("Pitch and roll take", "roll"), ("yaw takes", "yaw")):
        listed = re.search(re.escape(axes) + r" ([\w, -]+) \(all: ([\w, -]+?)[;)]", text)
        assert listed, (axes, text[:400])
        takes = {c.strip() for c in listed.group(1).split(",")}
        assert takes == {c for c in CONTROLLERS if accepted(axis, c)}, axis
        assert {c.strip() for c in listed.group(2).split(",")} == set(DEFAULT_CONTROLLERS[axis]), axis
