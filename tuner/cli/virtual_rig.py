"""`tune virtual-rig`: a simulated rig on a pseudo-terminal, for `tune deploy --port` without hardware."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import RigOption
from tuner.outputs import note


def command(
    rig: RigOption = "paper",
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds (default: run until Ctrl-C).")] = None,
    fault: Annotated[
        list[str] | None,
        typer.Option(help="Inject KIND@SECONDS after arming: corrupt, drop, stall, disconnect, nan, push or nostatus; "
                     "or build the rig wrong: spin-reversed (every motor spins the other way), imu-rotated (the IMU turned 180° "
                     "about z: pitch and roll read reversed). Repeatable."),
    ] = None,
    noise: Annotated[bool, typer.Option("--noise", help="IMU noise (an MPU-6050's).")] = False,
    watchdog: Annotated[
        float, typer.Option(help="The rig's command timeout in s (the protocol's 50 ms: 0.05); above 1 s refused as a unit slip.")
    ] = 0.05,
    idle: Annotated[float, typer.Option(help="The rig's idle command in PWM, declared in HELLO (the protocol's 10).")] = 10.0,
    protocol_version: Annotated[
        int, typer.Option(help="The protocol version it speaks: 2; 1 ignores HELLO; another is declared in HELLO as it is.")
    ] = 2,
    attitude: Annotated[bool, typer.Option("--attitude", help="Also send the true attitude as the rig's estimate.")] = False,
    realtime: Annotated[
        bool, typer.Option("--realtime/--no-realtime", help="Real-time scheduling where permitted (one below deploy's).")
    ] = True,
    report: Annotated[
        Path | None,
        typer.Option(help="On exit, write what the rig did as JSON: its longest hold-ups (s), peak yaw rate (rad/s) and tilt "
                     "while armed (rad), its state, fault and motor outputs (for scripts and tests judging a run)."),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Take a --watchdog above 1 s (refused as a unit slip) as given.")
    ] = False,
) -> None:
    """Print the pseudo-terminal's path on the first line of stdout, then play the rig until stopped; writes no file
    but the ``--report`` asked for.

    Ctrl-C (or SIGTERM) stops it with one line on stderr and exit code 130 (143), as every command.
    """
    import contextlib
    import json
    import math

    from plant.errors import InputError
    from plant.rig import load_rig
    from plant.simulator import MPU6050_NOISE
    from runtime.realtime import PRIORITY, raised_priority
    from runtime.virtual_rig import MISBUILT, VirtualRig, parse_injection
    from tuner.unit_slip import WATCHDOG_MAX, check_seconds

    injections = []
    misbuilt = {text for text in fault or [] if text in MISBUILT}
    for text in fault or []:
        if text in misbuilt:
            continue
        try:
            injections.append(parse_injection(text))
        except ValueError as exc:
            raise InputError("option", "--fault", text, str(exc).split(": expected ", 1)[1]) from None
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError("option", "--duration", duration, "a positive number of seconds (or no --duration: until Ctrl-C)")
    if not (math.isfinite(watchdog) and watchdog > 0):
        raise InputError("option", "--watchdog", watchdog, "a positive number of seconds")
    check_seconds("--watchdog", watchdog, 0.0, WATCHDOG_MAX, force=force, what="the rig's command timeout")
    if not (math.isfinite(idle) and 0.0 <= idle <= 180.0):
        raise InputError("option", "--idle", idle, "an idle command in 0..180 PWM")
    if not 0 <= protocol_version <= 255:
        raise InputError("option", "--protocol-version", protocol_version, "a version number 0..255 (a HELLO byte)")
    vr = VirtualRig(load_rig(rig), noise=MPU6050_NOISE if noise else None, watchdog=watchdog, idle=idle,
                    injections=tuple(injections), send_attitude=attitude, version=protocol_version,
                    spin_reversed="spin-reversed" in misbuilt, imu_rotated="imu-rotated" in misbuilt)  # fmt: skip
    try:  # from the moment the path is printed, Ctrl-C is the way to stop it
        print(vr.path, flush=True)
        with contextlib.ExitStack() as stack:
            if realtime:  # a rig keeps its own clock: its process must not wait for a core behind the PC's work
                got = stack.enter_context(raised_priority(PRIORITY - 1))
                typer.echo(f"note: the virtual rig runs with {got}", err=True)
            vr.run(duration)
    except KeyboardInterrupt:
        vr.close()
        note(f"the virtual rig on {vr.path} stopped")
        raise  # tuner.cli.main prints the line and exits 130, as every command does on Ctrl-C
    finally:
        if report is not None:
            report.write_text(json.dumps(vr.record()) + "\n")
