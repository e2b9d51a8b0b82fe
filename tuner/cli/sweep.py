"""`tune sweep`: Monte Carlo robustness sweep of gain files: yield, worst cases, margin, CSV and plots."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from tuner.cli.common import (
    GAIN_FILES_HELP,
    RigOption,
    SpecOption,
    check_output_directory,
    console,
    expand_gain_paths,
    note_inherited,
    warn_edited,
    warn_other_rig,
)


def command(
    gain_files: Annotated[list[Path], typer.Argument(metavar="GAIN_FILE", help=GAIN_FILES_HELP)],
    samples: Annotated[int, typer.Option("--samples", help="Scenarios drawn (the same for every file).")] = 10_000,
    spread: Annotated[
        str,
        typer.Option(
            "--spread", help="Relative spread of every factor (0.2 is ±20 %), or 'auto' to find each file's robustness margin."
        ),
    ] = "0.2",
    distribution: Annotated[
        str, typer.Option("--distribution", help="uniform on 1 ± spread, or normal (σ = spread/2, truncated at ±spread).")
    ] = "uniform",
    seed: Annotated[int, typer.Option("--seed", help="Random seed: the same seed draws the same scenarios on every engine.")] = 0,
    nonlinear: Annotated[
        bool, typer.Option("--nonlinear", help="Fly the nonlinear 3-DoF rig simulator instead of the linear axis model.")
    ] = False,
    noise: Annotated[
        bool, typer.Option("--noise", help="Add IMU noise, seen through the complementary filter (Eq. 1-2).")
    ] = False,
    coupled: Annotated[
        bool,
        typer.Option(
            "--coupled",
            help="With --nonlinear: fly every axis that has a gain file closed-loop and stepped at once "
            "(each file with the first file given for each other axis).",
        ),
    ] = False,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Output directory: samples.csv, summary.json, PNGs, written as one set: replaced whole "
            "once the new set is complete, so an interrupted sweep leaves it as it was.",
        ),
    ] = Path("sweep"),
    samples_csv: Annotated[
        bool | None,
        typer.Option(
            "--samples-csv/--no-samples-csv",
            help="Write samples.csv (one row per scenario and file), or not. Default: write it if it stays under "
            "1 GB (estimated up front); a larger one is refused until one of the two is given.",
        ),
    ] = None,
    workers: Annotated[int, typer.Option("--workers", help="Local worker processes (1: this process, using every core).")] = 1,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="dask.distributed scheduler address, e.g. tcp://host:8786.")
    ] = None,
    threshold: Annotated[
        float | None,
        typer.Option(
            "--threshold",
            help="Yield each file must keep, default 0.99: a file below it fails (exit 1); with --spread auto, "
            "the yield the robustness margin keeps.",
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace a previous set in --out (once the new one is complete); sweep a spec step beyond the rig's "
            "envelope (warned).",
        ),
    ] = False,
    rig: RigOption = "paper",
    spec: SpecOption = None,
) -> None:
    """Sweep gain files over scenarios drawn around the rig's nominal models: yield, per-requirement yield, worst cases.

    A file fails the sweep when its yield (the share of scenarios that meet
    every requirement: the step's and, on the linear path, the spec's
    stability-margin floors and command noise) is below --threshold, 0.99
    by default; the failures are counted by the requirement that binds in
    each. Exit 0 when no file fails, 1 when one does (as tune design), 2 on
    bad input.
    """
    from plant.rig import load_rig
    from tuner.gainfile import load_gain_file
    from tuner.judge.safe_steps import check_steps
    from tuner.judge.spec import load_spec
    from tuner.sweep.report import summary_table
    from tuner.sweep.run import DEFAULT_THRESHOLD, SweepOptions, parse_spread, run_sweep

    the_spread = parse_spread(spread)
    options = SweepOptions(
        samples, the_spread, distribution, seed, nonlinear, noise, DEFAULT_THRESHOLD if threshold is None else threshold,
        workers, scheduler, force, coupled=coupled, samples_csv=samples_csv,
    )  # fmt: skip
    paths = expand_gain_paths(gain_files)
    check_output_directory(out)
    the_rig = load_rig(rig)
    loaded = [load_gain_file(p) for p in paths]  # a file that does not load is the one line, with no warning before it
    for path, gain_file in zip(paths, loaded, strict=True):
        warn_other_rig(path, gain_file, the_rig)
        warn_edited(path, gain_file)
    the_spec = load_spec(spec)
    note_inherited(the_spec)
    for warning in check_steps(the_spec, the_rig, (gf.axis for gf in loaded), force=force):  # a step in degrees
        print(f"tune: warning (--force): {warning}", file=sys.stderr)
    result = run_sweep(paths, out, rig, spec, options)
    console.print(summary_table(result.summary))
    console.print(f"wrote {len(result.written)} files to {out}/ ({result.engine})")
    threshold_text = f"{result.summary['threshold'] * 100:g} %"
    for name in result.failing:
        console.print(f"{name}: yield below the {threshold_text} threshold: fails the sweep", style="bold red", markup=False)
    if result.failing:
        raise typer.Exit(1)
