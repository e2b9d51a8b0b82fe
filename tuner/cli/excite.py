"""`tune excite`: write an open-loop excitation profile (PRBS, chirp, multistep) that `tune deploy --profile` plays."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import RigOption, console

MAX_DURATION = 3600.0
"""Longest excitation [s] `tune excite` writes; the signal is generated sample by sample (360,000 at 100 Hz)."""


def command(
    axis: Annotated[str, typer.Option(help="pitch, roll or yaw.")],
    signal: Annotated[str, typer.Option(help="prbs, chirp or multistep.")] = "prbs",
    amplitude: Annotated[
        float | None, typer.Option(help="Level [PWM around hover]; default 2 (pitch, roll), 10 (yaw), less if the rig needs it.")
    ] = None,
    duration: Annotated[float, typer.Option(help="Length of the excitation [s], after 1 s at rest; at most 3600.")] = 60.0,
    hold: Annotated[float | None, typer.Option(help="PRBS clock period or shortest multistep hold [s].")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the PRBS or multistep.")] = 0,
    rig: RigOption = "paper",
    out: Annotated[Path | None, typer.Option(help="Profile file (CSV); default excite-<axis>-<signal>.csv.")] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace an existing profile file (written whole, then renamed into place).")
    ] = False,
) -> None:
    """Write the profile and say what the rig's nominal model predicts it will do."""
    import functools
    import math

    from plant.errors import InputError
    from plant.rig import load_rig
    from runtime.profile import write_profile
    from tuner.identify.excitation_profile import refuse_unstable, rig_excitation
    from tuner.outputs import FileOutput

    check_options(seed, duration, axis=axis, signal=signal, amplitude=amplitude)
    path = out or Path(f"excite-{axis}-{signal}.csv")
    if path.is_dir():
        raise InputError(str(path), "(file)", str(path), "a profile file to write, not a directory")
    the_rig = load_rig(rig)
    refuse_unstable(the_rig, axis)
    output = FileOutput(path, force=force)
    profile, peak = rig_excitation(the_rig, axis, signal, amplitude=amplitude, duration=duration, hold=hold, seed=seed)
    level = max(abs(v) for v in profile.excitations[axis])
    with output.staged() as partial:  # the old profile goes only when the new one is complete
        write_profile(partial, profile)
    say = functools.partial(console.print, markup=False)
    say(f"wrote {path}: {signal} on {axis}, up to {level:g} PWM, {duration:g} s after 1 s at rest ({len(profile.times)} rows)")
    assert peak is not None  # an open-loop unstable axis was refused above
    unit = "deg/s" if axis == "yaw" else "deg"
    say(f"the nominal model predicts a peak |{axis}| of {math.degrees(peak):.1f} {unit}; play it with tune deploy --profile")


def check_options(
    seed: int, duration: float, *, axis: str = "pitch", signal: str = "prbs", amplitude: float | None = None
) -> None:
    """The checks of `tune excite`'s options that need no rig (``tune serve`` runs them before it queues a job)."""
    import math

    from plant.errors import InputError
    from plant.rig import AXES
    from tuner.identify.excitation_profile import SIGNALS

    if axis not in AXES:  # before any path is built from it (the default output name holds it)
        raise InputError("option", "--axis", axis, "one of " + ", ".join(AXES))
    if signal not in SIGNALS:
        raise InputError("option", "--signal", signal, "one of " + ", ".join(SIGNALS))
    if amplitude is not None and not (math.isfinite(amplitude) and amplitude > 0):
        raise InputError("option", "--amplitude", amplitude, "a level > 0 [PWM around hover]")
    if seed < 0:
        raise InputError("option", "--seed", seed, "an integer >= 0")
    if not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise InputError(
            "option", "--duration", duration,
            f"a length in (0, {MAX_DURATION:g}] s (generated at the loop rate; an hour is far more than identification needs)",
        )  # fmt: skip
