"""`tune deploy`: validate gain files, run the 100 Hz loop on the simulator or a serial rig, and judge each step."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import GAIN_FILES_HELP, RigOption, console, expand_gain_paths


def _notify(kind: str, line: str) -> None:
    """Validation news before the rig arms: a digest note, or a check that --force overrode (loudly).

    Each is one line whatever the width (soft wrap), so that a log or a grep keeps it whole.
    """
    if kind == "warning":
        text = f"WARNING (--force): running a gain file that failed validation: {line}"
        console.print(text, style="bold red", markup=False, soft_wrap=True)
    else:
        console.print(f"note: {line}", markup=False, soft_wrap=True)


def command(
    gain_files: Annotated[
        list[Path] | None,
        typer.Argument(
            metavar="GAIN_FILE", help=GAIN_FILES_HELP[:-1] + "; one per axis per run. None: an open-loop --profile."
        ),
    ] = None,
    sim: Annotated[bool, typer.Option("--sim", help="Run on the nonlinear simulator (lock-step, no hardware).")] = False,
    port: Annotated[str | None, typer.Option(help="Serial port or pyserial URL of the rig (or of `tune virtual-rig`).")] = None,
    rig: RigOption = "paper",
    profile: Annotated[str, typer.Option(help="'steps' (multistep in pitch, roll, yaw) or a profile file (CSV).")] = "steps",
    duration: Annotated[
        float | None, typer.Option(help="Cut or extend the profile to this many seconds (at most 3600 s, one hour).")
    ] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            help="Run log (CSV); default runs/deploy-<UTC time>.csv. Written as <log>.partial during the run, "
            "renamed to <log> when it ends or stops safely; a killed process leaves <log>.partial."
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Run despite a failed validation, a failed fresh judgement included (a loud warning).")
    ] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing --log file.")] = False,
    noise: Annotated[bool, typer.Option("--noise", help="IMU noise on the simulator (an MPU-6050's).")] = False,
    baud: Annotated[int, typer.Option(help="Serial line speed in baud.")] = 115200,
    realtime: Annotated[
        bool,
        typer.Option("--realtime/--no-realtime", help="On --port: real-time scheduling where permitted; each tick warmed up."),
    ] = True,
    skip_spin_check: Annotated[
        bool,
        typer.Option("--skip-spin-check", help="Fly no doublet per axis before the run to check the motors turn the rig "
                     "the model's way (for a user who knows they do); the runaway check stays on."),
    ] = False,
    silence: Annotated[
        float, typer.Option(help="Safe stop when no sensor sample arrives for this long, in s (0 < s <= 1).")
    ] = 0.05,
) -> None:
    """Deploy gain files and print each step's measured metrics beside the prediction; exit 1 on a fault or disagreement.

    Before anything is armed, every gain file is judged afresh on the rig's
    uncertainty set against the spec it records, by tune design's judge.
    A file that fails it (edited by hand, an axis changed; a file that
    claims nothing, such as the paper's examples, stands on it alone) or
    says "pass": false is refused: exit 2, naming the requirement. A file
    edited since it was judged (its digest differs) or without a digest
    is said so, and judged afresh all the same. Before the motors spin it
    says how long the run takes and whether the spin check is flown, and
    after it the check's outcome. A step whose demand reached the clamp is
    marked SATURATED. Exit 0: the profile ran and every compared step
    agrees with the prediction; 1: a fault, or a step that disagrees (the
    summary counts them); 2: bad input or a refused file.
    """
    from plant.errors import InputError
    from plant.rig import load_rig
    from runtime.safety import SafetyLimits
    from tuner.deploy.session import deploy, session_table, summary_lines

    if sim == (port is not None):
        raise InputError("option", "--sim/--port", port, "exactly one of --sim or --port PORT")
    the_rig = load_rig(rig)
    # SIGTERM reaches the loop as a KeyboardInterrupt, as Ctrl-C does (tuner.cli.main), and stops the rig safely
    result = deploy(expand_gain_paths(gain_files or []), the_rig, port=port, profile=profile, duration=duration,
                    log=log, force=force, overwrite=overwrite, noise=noise, baudrate=baud,
                    limits=SafetyLimits(silence=silence), notify=_notify, realtime=realtime,
                    spin_check=not skip_spin_check)  # fmt: skip
    target = "simulator" if sim else port
    faulted = False
    for k, session in enumerate(result.sessions, start=1):
        files = ", ".join(f"{a}: {Path(f).name}" for a, f in session.files.items())
        console.print(session_table(session, f"run {k} on {target} ({files}): measured (predicted nominal)"))
        for line in summary_lines(session.summary, real_time=not sim):
            console.print(line, style="bold red" if line.startswith("FAULT") else None)
        faulted = faulted or bool(session.summary.faults) or bool(session.disagreeing)
    if result.interrupted:
        raise KeyboardInterrupt  # tuner.cli.main says what was kept and exits 130 (143 for SIGTERM)
    if faulted:
        raise typer.Exit(1)
