"""Options and helpers shared by the `tune` subcommands."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from plant.errors import InputError

__all__ = ["RigOption", "SpecOption", "console", "expand_gain_paths"]

console = Console(width=None if sys.stdout.isatty() else 220)  # piped output: wide tables, not truncated cells

RigOption = Annotated[str, typer.Option("--rig", help="Embedded rig name (paper) or path to a rig file (TOML).")]
SpecOption = Annotated[Path | None, typer.Option("--spec", help="Spec file (TOML); default: the paper's requirements.")]


def expand_gain_paths(paths: list[Path]) -> list[Path]:
    """Files as given, directories expanded to their ``*.json`` files, in name order."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise InputError(str(p), "(directory)", str(p), "a directory containing gain files (*.json)")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(str(p), "(file)", str(p), "an existing gain file or directory")
    return out
