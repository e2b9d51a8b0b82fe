"""`tune export`: a gain file as python-control StateSpace objects, a MATLAB .mat file, JSON matrices or a C header."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import RigOption, SpecOption, console


def command(
    gain_file: Annotated[Path, typer.Argument(metavar="GAIN_FILE", help="A gain file (JSON) written by tune design.")],
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            help="control (a Python file building python-control StateSpace objects: controller, closed_loop, loop), "
            "mat (MATLAB, the same as structs), json (the same matrices) or c (a C99 header of the gains for the firmware).",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(help="File to write (default: the gain file's name with -control.py, .mat, -ss.json or .h, here)."),
    ] = None,
    rig: RigOption = "paper",
    spec: SpecOption = None,
    scenario: Annotated[
        str,
        typer.Option(help="Scenario of the closed loop and the loop at the input: an index (0: nominal) or a label."),
    ] = "0",
    force: Annotated[bool, typer.Option("--force", help="Replace a file at --out.")] = False,
) -> None:
    """Export a gain file's law and sampled loop to python-control, MATLAB (.mat), JSON or a C header (docs/api.md).

    The controller, the sampled closed loop from r to [y, u] (PID, PI and
    both LQR laws) and the loop broken at the actuator input on one scenario,
    linear, discrete at the rig's sample time, without the clamp. Exit 2 on
    bad input or a file in the way (without --force).
    """
    from plant.errors import InputError
    from tuner import api
    from tuner.export import FORMATS, default_path

    if fmt not in FORMATS:
        raise InputError("option", "--format", fmt, ", ".join(FORMATS))
    target = out if out is not None else default_path(gain_file, fmt)
    case: int | str = int(scenario) if scenario.isdigit() else scenario
    try:
        written = api.export(gain_file, target, fmt, rig=rig, spec=spec, scenario=case, force=force)
    except InputError as exc:
        if exc.field != "scenario":
            raise
        raise InputError("option", "--scenario", exc.value, exc.expected) from None
    console.print(f"{gain_file}: {fmt} export written to {written}", markup=False, soft_wrap=True)
