"""The `tune` command line: the composition root. Bad input is one line on stderr and exit code 2."""

from __future__ import annotations

import sys

import typer

from plant.errors import InputError
from tuner.commands import design, evaluate, sweep

__all__ = ["app", "main"]

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, help=__doc__)


@app.callback()
def _root() -> None:
    """quadtune: tune, sweep, deploy and identify 3-DoF quadcopter attitude controllers."""


app.command("design")(design.command)
app.command("evaluate")(evaluate.command)
app.command("sweep")(sweep.command)


def main() -> None:
    """Entry point of the ``tune`` console script."""
    try:
        app()
    except InputError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        sys.exit(2)
