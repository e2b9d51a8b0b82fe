"""`tune autotune`: hold, excite in closed loop, identify, design, verify; write the rig file, gain files and a report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import RigOption, console


def command(
    axis: Annotated[str, typer.Option(help="pitch, roll or yaw.")],
    out: Annotated[
        Path | None,
        typer.Option(help="Output directory: rig.toml, hold/, gains/, the two run logs, report.md; default autotune-<axis>."),
    ] = None,
    sim: Annotated[bool, typer.Option("--sim", help="Run on the nonlinear simulator of the rig file (lock-step).")] = False,
    port: Annotated[str | None, typer.Option(help="Serial port or pyserial URL of the rig (or of `tune virtual-rig`).")] = None,
    i_am_at_the_rig: Annotated[
        bool,
        typer.Option("--i-am-at-the-rig", help="On --port: you are at the rig and can stop it (it flies five stages)."),
    ] = False,
    rig: RigOption = "paper",
    spec: Annotated[Path | None, typer.Option(help="Spec file (default: the paper's requirements).")] = None,
    controller: Annotated[
        str | None, typer.Option(help="Family of the holding and the final design; default lqr-ff (pitch, roll), pi (yaw).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the excitation and of the design searches.")] = 0,
    effort: Annotated[float, typer.Option(help="Budget of each design search, relative to tune design's (0 < e <= 1).")] = 1.0,
    noise: Annotated[bool, typer.Option("--noise/--no-noise", help="IMU noise on the simulator (an MPU-6050's).")] = True,
    baud: Annotated[int, typer.Option(help="Serial line speed in baud.")] = 115200,
    realtime: Annotated[
        bool, typer.Option("--realtime/--no-realtime", help="On --port: real-time scheduling where permitted, as tune deploy.")
    ] = True,
    silence: Annotated[
        float, typer.Option(help="Safe stop when no sensor sample arrives for this long, in s (0 < s <= 1).")
    ] = 0.05,
    force: Annotated[bool, typer.Option("--force", help="Replace an earlier tune autotune set in --out.")] = False,
    hold: Annotated[
        list[Path] | None,
        typer.Option(
            metavar="GAIN_FILE",
            help="Fly this holding design instead of designing one (one per axis held; "
            "judged afresh on the rig before it flies). Repeatable.",
        ),
    ] = None,
) -> None:
    """Tune one axis from the rig file's model to verified gains, in closed loop; exit 1 if a stage fails.

    Stages: hold (a design on the rig file's model, judged before it flies),
    excite (a reference PRBS under it), identify (closed-loop instrumental
    variables), design (on the identified model and its range), verify (the
    spec's steps, measured against predicted). A stage that fails stops the
    rig safely (motors to idle, then off), says which and why, and leaves
    --out as it was. Over --port it runs only with --i-am-at-the-rig.
    """
    from plant.errors import InputError
    from plant.rig import load_rig
    from runtime.safety import SafetyLimits
    from tuner.autotune import StageFailed, run_autotune
    from tuner.cli.deploy import _notify
    from tuner.judge.spec import load_spec

    check_options(axis, effort, seed, controller)
    if sim == (port is not None):
        raise InputError("option", "--sim/--port", port, "exactly one of --sim or --port PORT")
    if port is not None and not i_am_at_the_rig:
        raise InputError("option", "--port", port, "--i-am-at-the-rig with it: autotune flies a real rig through five "
                         "stages on its own; someone must be at the rig to stop it")  # fmt: skip
    target = out or Path(f"autotune-{axis}")
    the_rig, the_spec = load_rig(rig), load_spec(spec)

    def say(line: str) -> None:
        console.print(line, markup=False, soft_wrap=True)

    try:
        result = run_autotune(axis, the_rig, target, port=port, spec=the_spec, controller=controller, force=force, noise=noise,
                              seed=seed, effort=effort, baudrate=baud, limits=SafetyLimits(silence=silence),
                              realtime=realtime, progress=say, notify=_notify, hold_files=hold or [])  # fmt: skip
    except StageFailed as exc:
        console.print(f"FAILED at stage {exc.stage}: {exc.reason}; nothing was written to {target}", style="bold red",
                      markup=False, soft_wrap=True)  # fmt: skip
        raise typer.Exit(1) from None
    say(f"wrote {target}: rig.toml, hold/, gains/ ({result.design.name}), excite.csv, verify.csv, identify.png, report.md")


def check_options(axis: str, effort: float, seed: int, controller: str | None) -> None:
    """The checks of `tune autotune`'s options that need no rig (``tune serve`` runs them before it queues a job)."""
    import math

    from plant.errors import InputError
    from plant.rig import AXES
    from tuner.design.job import controllers_for

    if axis not in AXES:
        raise InputError("option", "--axis", axis, "one of " + ", ".join(AXES))
    if not (math.isfinite(effort) and 0.0 < effort <= 1.0):
        raise InputError("option", "--effort", effort, "a budget 0 < e <= 1 of tune design's")
    if seed < 0:
        raise InputError("option", "--seed", seed, "an integer >= 0")
    if controller is not None and controller not in controllers_for(axis, "all"):
        raise InputError("option", "--controller", controller, f"one of {', '.join(controllers_for(axis, 'all'))} for {axis}")
