"""Options and helpers shared by the `tune` subcommands."""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console, ConsoleDimensions
from rich.segment import Segment

from plant.errors import InputError

if TYPE_CHECKING:
    from plant.rig import Rig
    from tuner.gainfile import GainFile
    from tuner.judge.spec import Spec

__all__ = [
    "GAIN_FILES_HELP",
    "RigOption",
    "SpecOption",
    "check_output_directory",
    "console",
    "expand_gain_paths",
    "note_inherited",
    "progress_console",
    "warn_edited",
    "warn_other_rig",
]

UNWRAPPED = 100_000
"""The width of standard output when it is not a terminal [characters]: in effect none (no line is that long)."""

_TRAILING = re.compile(r"[ \t]+$", re.MULTILINE)


class _Stdout(Console):
    """Standard output. On a terminal: as wide as COLUMNS says, else the terminal. Not on a terminal (a pipe, a file):
    no line ends in spaces (a table's padding), no colour, and nothing is wrapped (a scenario name is never split,
    ``grep`` finds every line whole) unless COLUMNS is in the environment (a shell keeps its own COLUMNS unexported,
    so ``tune design > log.txt`` is unwrapped; ``COLUMNS=80 tune ... | less`` asks for 80 columns and gets them)."""

    @property
    def size(self) -> ConsoleDimensions:
        size = super().size
        if self.is_terminal or os.environ.get("COLUMNS", "").isdigit():
            return size
        return ConsoleDimensions(UNWRAPPED, size.height)

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]

    def _render_buffer(self, buffer: Iterable[Segment]) -> str:
        text = super()._render_buffer(buffer)
        return text if self.is_terminal else _TRAILING.sub("", text)


console: Console = _Stdout()
"""Standard output (:class:`_Stdout`): wrapped to the terminal on one, unwrapped and without trailing spaces otherwise."""

progress_console = Console(stderr=True)
"""Where progress bars go: standard error, so that they never mix with a table or a file piped from stdout."""

RigOption = Annotated[str, typer.Option("--rig", help="Embedded rig name (paper) or path to a rig file (TOML).")]
SpecOption = Annotated[Path | None, typer.Option("--spec", help="Spec file (TOML); default: the paper's requirements.")]


def note_inherited(spec: Spec) -> None:
    """Say on standard error, in one line, which fields a partial spec file took from the paper spec (issue 23)."""
    from tuner.judge.spec import inherited_note

    note = inherited_note(spec)
    if note is not None:
        print(f"tune: note: {note}", file=sys.stderr)


GAIN_FILES_HELP = (
    "Gain files (JSON), directories of them, or a list of them (*.txt, such as tune design's recommended.txt: "
    "one file a line, relative to the list's own directory)."
)
"""What a GAIN_FILE argument may be (:func:`expand_gain_paths`), for the commands' help."""


def expand_gain_paths(paths: list[Path]) -> list[Path]:
    """The gain files ``paths`` name, in order.

    A file is taken as given; a directory stands for its ``*.json`` files, in name order; a list
    file (``*.txt``, such as the ``recommended.txt`` of `tune design`) for the files it names, one a
    line (blank lines and ``#`` comments skipped), each relative to the list's own directory unless
    absolute, so that ``tune sweep gains/recommended.txt`` works from anywhere and in a copy of
    ``gains/``.
    """
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise InputError(str(p), "(directory)", str(p), "a directory containing gain files (*.json)")
            out.extend(found)
        elif p.is_file() and p.suffix == ".txt":
            out.extend(_listed(p))
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(str(p), "(file)", str(p), "an existing gain file, directory or list of gain files (*.txt)")
    return out


def _listed(path: Path) -> list[Path]:
    """The gain files a list file names, resolved against its own directory."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(str(path), "(file)", str(path), f"a readable list of gain files, one a line ({exc})") from None
    out = []
    for number, line in enumerate(lines, start=1):
        name = line.strip()
        if not name or name.startswith("#"):
            continue
        listed = path.parent / name  # an absolute name stays absolute
        if not listed.is_file():
            raise InputError(
                str(path), f"line {number}", name, f"a gain file in or relative to the list's directory {path.parent}/"
            )
        out.append(listed)
    if not out:
        raise InputError(str(path), "(file)", "no gain file named", "a list naming at least one gain file, one a line")
    return out


def check_output_directory(path: Path) -> None:
    """An :class:`InputError` unless ``path`` is a directory or can be made one (no file in its way)."""
    in_the_way = next(p for p in (path, *path.absolute().parents) if p.exists())
    if not in_the_way.is_dir():
        raise InputError(str(path), "(directory)", str(in_the_way), "a directory for the outputs, or a path not yet there")
    if not os.access(in_the_way, os.W_OK | os.X_OK):
        raise InputError(str(path), "(directory)", str(in_the_way), "a directory tune may write in (permission denied)")


def warn_other_rig(path: Path, gain_file: GainFile, rig: Rig) -> None:
    """One warning line on stderr if ``gain_file`` was designed for another rig than ``rig`` (its rig.sha256 differs).

    Analysis may score a design on any rig; only `tune deploy` refuses the mismatch.
    """
    block = gain_file.extra.get("rig")
    made_for = block.get("sha256") if isinstance(block, dict) else None
    if made_for == rig.sha256:
        return
    scored_on = f"scored on rig {rig.name!r} ({rig.source}, sha256 {rig.sha256[:12]}...)"
    if made_for is None:
        print(f"tune: warning: {path}: records no rig.sha256 of the rig it was designed for, {scored_on}", file=sys.stderr)
    else:
        name = block.get("name") if isinstance(block, dict) else None
        print(f"tune: warning: {path}: designed for rig {name!r} (sha256 {str(made_for)[:12]}...), {scored_on}", file=sys.stderr)


def warn_edited(path: Path, gain_file: GainFile) -> None:
    """One warning line on stderr if ``gain_file``'s content differs from its digest (edited since it was judged).

    Said by the commands that judge a file afresh (`tune evaluate`, `tune sweep`): they never use its
    recorded prediction, so a file without a digest (unverified) needs no word here; `tune deploy`
    says that too, since it is the one that arms.
    """
    if gain_file.digest_status == "differs":
        print(f"tune: warning: {path}: its content differs from its digest (edited since it was judged): judged afresh",
              file=sys.stderr)  # fmt: skip
