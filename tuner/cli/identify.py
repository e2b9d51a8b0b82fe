"""`tune identify`: identify an axis model from a run log, cross-validate it, write it and its uncertainty into a rig file."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import RigOption, console


def command(
    log: Annotated[Path, typer.Argument(help="Run log (CSV) of an excitation (tune excite, then tune deploy --profile).")],
    axis: Annotated[str, typer.Option(help="pitch, roll or yaw.")],
    order: Annotated[int | None, typer.Option(help="2 (angle, Eq. 15) or 1 (yaw rate, Eq. 20); default by axis.")] = None,
    input_column: Annotated[str | None, typer.Option("--input", help="Command column [PWM]; default u_<axis>.")] = None,
    output_column: Annotated[str | None, typer.Option("--output", help="Output column [rad, rad/s]; default the axis's.")] = None,
    validate: Annotated[Path | None, typer.Option(help="A second run log to cross-validate on.")] = None,
    closed_loop: Annotated[
        Path | None,
        typer.Option(
            "--closed-loop",
            metavar="GAIN_FILE",
            help="The log ran under this gain file's law (tune deploy GAIN_FILE --profile ...): identify in closed loop "
            "(instrumental variables from the reference and excitation; an open-loop-unstable axis too).",
        ),
    ] = None,
    rig: RigOption = "paper",
    write: Annotated[Path | None, typer.Option(help="Write a rig file (TOML) with the model and its uncertainty.")] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            help="PNG of measured and predicted output; default <log>-<axis>-fit.png (tune's own plot of it is replaced)."
        ),
    ] = None,
    delay: Annotated[int | None, typer.Option(help="Input delay [samples]; default the rig's computational delay.")] = None,
    k_sigma: Annotated[float, typer.Option(help="Standard deviations each side of the estimate in the uncertainty range.")] = 3.0,
    min_spread: Annotated[
        float, typer.Option(help="Smallest relative half-range of each coefficient in the uncertainty range (0.05: ±5 %).")
    ] = 0.05,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace the rig file, or a PNG that is not this command's own fit plot of this log (each written "
            "whole, then renamed into place); accept a log beyond the safety envelope or a model 10x off the base "
            "rig's (warned).",
        ),
    ] = False,
) -> None:
    """Print fits, poles and parameters ± std; write the PNG and, with --write, the rig file."""
    import functools
    import math

    from rich.table import Table

    from plant.errors import InputError
    from plant.rig import load_rig
    from tuner.identify.identification import identify_logs, model_text
    from tuner.identify.identified_rig import identified_rig_text
    from tuner.identify.plausibility import doubts
    from tuner.identify.plot import plot_identification, written_for
    from tuner.judge.spec import load_spec
    from tuner.outputs import FileOutput

    say = functools.partial(console.print, markup=False)  # rig-file tables are [bracketed], not markup
    the_rig = load_rig(rig)
    if write is not None and order is not None and order != (1 if axis == "yaw" else 2):
        raise InputError(
            "option", "--order", order, f"{1 if axis == 'yaw' else 2} for {axis}, the order rig files hold (Eq. 15, 20)"
        )
    if write is not None and delay is not None and delay != the_rig.delay:
        # the written rig keeps one computational delay for every axis, and the tuner simulates with it
        raise InputError(
            "option", "--delay", delay, f"the rig's computational delay ({the_rig.delay} samples) to write a rig file, "
            "or no --write (a fit with another delay is for comparison only)",
        )  # fmt: skip
    if plot is not None and plot.suffix.lower() != ".png":
        raise InputError("option", "--plot", str(plot), "a .png file name (the fit is written as PNG)")
    # the arguments and the logs first: an existing output is only worth reporting once they are right
    ident = identify_logs(log, axis, the_rig, order=order, input_column=input_column, output_column=output_column,
                          validate=validate, delay=delay, k_sigma=k_sigma, min_spread=min_spread,
                          closed_loop=closed_loop)  # fmt: skip
    if write is not None:
        identified_rig_text(ident, str(write))  # the log's sample time and the written rig file checked before any output
    for problem in doubts(ident):  # a unit slip (a log in degrees) or another rig: refused before any output
        if not force:
            raise problem
        print(f"tune: warning (--force): {problem}", file=sys.stderr)
    png = plot or log.with_name(f"{log.stem}-{axis}-fit.png")
    # each file is written whole, beside its target, and renamed into place (tuner.outputs); the fit plot this
    # command wrote earlier for the same log is its own output, not the user's: replaced freely
    rig_out = None if write is None else FileOutput(write, force=force)
    png_out = FileOutput(png, force=force or (png.is_file() and written_for(png, log, axis)))
    m, est = ident.model, ident.estimation
    act = the_rig.actuator(axis)
    drive = "torque [N m]" if axis == "yaw" else "thrust F [N]"
    say(
        f"{axis} from {log}: {est.record.t.size} samples at {m.sample_time:g} s; {est.record.input_column} [PWM] through "
        f"the actuator {act.gain:g}/({act.tau:g} s + 1) of rig {the_rig.name!r} into {drive}; output {est.record.output_column}; "
        f"delay {m.delay} sample(s)"
    )
    if closed_loop is not None:
        say(f"closed loop under {closed_loop}: instrumental variables from its reference and excitation; "
            "fits are of the noise-free closed loop")  # fmt: skip
    say(f"model: {model_text(axis, m)}")
    poles = ", ".join(f"{p.real:.4g}{p.imag:+.4g}i" if p.imag else f"{p.real:.4g}" for p in m.poles)
    if m.order == 2 and m.den[2] > 0.0:
        wn = math.sqrt(m.den[2])
        say(f"poles: {poles} [1/s]; wn {wn:.4g} rad/s, zeta {m.den[1] / (2 * wn):.3g}")
    elif m.order == 1 and m.den[1] > 0.0:
        say(f"pole: {poles} [1/s]; time constant {1 / m.den[1]:.4g} s")
    else:
        say(f"poles: {poles} [1/s]")
    table = Table(box=None, padding=(0, 1, 0, 0), header_style="bold underline")  # no box lines: a log or a pipe reads it
    for head in ("parameter", "value", "std", f"±{k_sigma:g} std"):
        table.add_column(head, justify="left" if head == "parameter" else "right")
    unresolved = []  # parameters whose ±k std interval includes 0: a relative spread of thousands of % says nothing
    for name, value, std in zip(m.parameter_names, m.parameters, m.std, strict=True):
        if k_sigma * std >= abs(value):
            unresolved.append(name)
            spread = "> 100 %"
        else:
            spread = f"{100 * k_sigma * std / abs(value):.2f} %"
        table.add_row(name, f"{value:.5g}", f"{std:.3g}", spread)
    console.print(table)
    say("std: the spread of each estimate, allowing for coloured (not white) output noise")
    if unresolved:
        say(f"{', '.join(unresolved)}: not distinguishable from 0 (±{k_sigma:g} std includes 0)")
    fits = f"fit (MATLAB compare): estimation {est.fit:.1f} % ({log.name})"
    if ident.validation is not None:
        fits += f", validation {ident.validation.fit:.1f} % ({Path(ident.validation.record.source).name})"
    say(fits)
    if write is not None and rig_out is not None:
        rig_out.write_text(identified_rig_text(ident, str(write)))
        spreads = ", ".join(f"{k} ±{100 * v:.2f} %" for k, v in ident.spreads.items())
        floor = f" (±{k_sigma:g} std, at least ±{100 * min_spread:g} %)"
        say(f"wrote {write}: [models.{axis}] identified, [uncertainty.{axis}] {spreads}{floor}")
        paper = 100 * load_spec(None).robustness.gain
        say(f"tune design judges each coefficient on the wider of this and the spec's range (the paper spec's ±{paper:g} %)")
    with png_out.staged() as partial:
        plot_identification(ident, partial)
    say(f"wrote {png}")
