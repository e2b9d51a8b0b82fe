"""The `tune` command line: the composition root. Bad input is one line on stderr and exit code 2."""

from __future__ import annotations

import os
import sys

# quadtune's linear algebra is on 3x3 to 10x10 matrices: OpenBLAS worker threads only add overhead
# (10-70x on small expm/solve calls on a busy 2-core machine). Set before numpy loads; a user's
# own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer

from plant.errors import InputError
from tuner.commands import deploy, design, evaluate, excite, identify, sweep, virtual_rig

__all__ = ["app", "main"]

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False, help=__doc__)


@app.callback()
def _root() -> None:
    """quadtune: tune, sweep, deploy and identify 3-DoF quadcopter attitude controllers."""


app.command("deploy")(deploy.command)
app.command("design")(design.command)
app.command("evaluate")(evaluate.command)
app.command("excite")(excite.command)
app.command("identify")(identify.command)
app.command("sweep")(sweep.command)
app.command("virtual-rig")(virtual_rig.command)


def main() -> None:
    """Entry point of the ``tune`` console script."""
    try:
        app()
    except InputError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        sys.exit(2)
