"""`tune evaluate`: score gain files on a rig's nominal model and its uncertainty set."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import (
    GAIN_FILES_HELP,
    RigOption,
    SpecOption,
    console,
    expand_gain_paths,
    note_inherited,
    warn_edited,
    warn_other_rig,
)


def command(
    gain_files: Annotated[list[Path], typer.Argument(metavar="GAIN_FILE", help=GAIN_FILES_HELP)],
    rig: RigOption = "paper",
    spec: SpecOption = None,
) -> None:
    """Print a Table-3-style comparison: nominal and worst case over the uncertainty set (writes no file).

    The paper's own designs (tuner/examples/) on the paper rig are also
    shown beside the paper's Table 3, measured on the rig, with each
    metric the model predicts more than 4x off the rig's flagged.

    Every file is judged afresh, whatever its "predicted" block says; one
    edited since tune design judged it (its digest differs) is said so on
    stderr. A failing file's note names every requirement it fails, not
    only the one that binds. Exit 0 when every file meets the spec on every
    scenario of the set, 1 when one does not (as tune design), 2 on bad input.
    """
    from plant.errors import InputError
    from plant.rig import load_rig
    from tuner.gainfile import load_gain_file
    from tuner.judge.assess import assess
    from tuner.judge.paper_table import paper_table
    from tuner.judge.report import Row, rich_table
    from tuner.judge.safe_steps import check_steps
    from tuner.judge.spec import load_spec

    the_rig = load_rig(rig)
    the_spec = load_spec(spec)
    note_inherited(the_spec)
    rows, gains = [], []
    for path in expand_gain_paths(gain_files):
        gf = load_gain_file(path)
        if abs(gf.sample_time - the_rig.sample_time) > 1e-12:
            raise InputError(str(path), "sample_time", gf.sample_time, f"the rig's sample time {the_rig.sample_time} s")
        warn_other_rig(path, gf, the_rig)
        warn_edited(path, gf)
        a = assess(gf.servo(), the_rig, gf.axis, the_spec)
        rows.append(Row(path.name, gf.axis, gf.controller, a, requirements=the_spec.requirements(gf.axis)))
        gains.append(gf.gains)
    # a step beyond the rig's reach (degrees in a radian field) is said, not refused: evaluate neither writes nor moves
    for warning in check_steps(the_spec, the_rig, sorted({row.axis for row in rows}), force=True):
        print(f"tune: warning: {warning}", file=sys.stderr)
    console.print(rich_table(rows, f"rig {the_rig.name}, spec {the_spec.source}: sampled loop at {1 / the_rig.sample_time:g} Hz"))
    measured = paper_table(rows, gains) if the_rig.name == "paper" else None  # Table 3 was measured on the paper's rig
    if measured is not None:
        console.print(measured)
    if not all(row.assessment.passed for row in rows):
        raise typer.Exit(1)
