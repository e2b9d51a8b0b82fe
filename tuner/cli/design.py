"""`tune design`: tune PID/PI, LQR and LQR-FF designs robustly and write validated gain files."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from tuner.cli.common import RigOption, SpecOption, check_output_directory, console, note_inherited, progress_console

if TYPE_CHECKING:
    from tuner.design.tuned import Design
    from tuner.judge.spec import Spec


def command(
    rig: RigOption = "paper",
    spec: SpecOption = None,
    axis: Annotated[str, typer.Option(help="pitch, roll, yaw or all.")] = "all",
    controller: Annotated[
        str,
        typer.Option(
            help="pid, pi, lqr, lqr-ff, 2dof, mpc, robust-ff or all. Pitch and roll take pid, pi, lqr, lqr-ff, 2dof, mpc, "
            "robust-ff (all: pid, lqr, lqr-ff, 2dof, mpc, robust-ff); yaw takes pi, lqr, lqr-ff, 2dof (all: pi; no pid, "
            "whose derivative a rate loop does not measure, and no mpc or robust-ff yet)."
        ),
    ] = "all",
    out: Annotated[
        Path,
        typer.Option(
            help="Directory for gain files, summary.md, plots and recommended.txt, written as one set: "
            "replaced whole once the new set is complete, so an interrupted run leaves it as it was."
        ),
    ] = Path("gains"),
    seed: Annotated[int, typer.Option(help="Seed of the global search: same seed, same gains.")] = 0,
    nominal: Annotated[
        bool, typer.Option("--nominal", help="Search on the nominal model only, as the paper did; judged on the uncertainty set.")
    ] = False,
    settling: Annotated[
        float | None,
        typer.Option(
            "--settling",
            help="Hard goal: worst-case settling time <= this many s on the whole set; the most robust design meeting it "
            "(else the fastest passing one, said so, exit 1). Refused below the minimum-time bound of the step, and "
            "beyond the spec's horizon (5 s on the paper's pitch: a unit slip) unless --force.",
        ),
    ] = None,
    objective: Annotated[
        str | None,
        typer.Option(
            help="robust (largest worst-case spec margin), fast (smallest worst-case settling with margin floors) or "
            "balanced (a settling target half-way between the family's fast and robust designs). Default: robust for "
            "pid/pi/lqr/lqr-ff, fast for 2dof/mpc."
        ),
    ] = None,
    front: Annotated[
        int | None,
        typer.Option(
            help="Trace each family's front of this many designs (2..50), fastest passing to most robust: "
            "front/<axis>-<family>/NN.json, front.csv, front-<axis>.png."
        ),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Replace a previous set in --out (once the new one is complete); design on a spec step beyond the rig's "
            "envelope (warned); take a --settling beyond the horizon, refused as a unit slip (600 meant as ms), as given.",
        ),
    ] = False,
    jobs: Annotated[
        int | None,
        typer.Option(help="Processes to run the searches on (default: one per CPU); the results are the same on any number."),
    ] = None,
    verbose: Annotated[
        bool,
        typer.Option("--verbose", help="Also each design's nominal row, what binds and where, its stability margins and "
                     "push response, and the uncertainty set each axis was judged on (summary.md has them all)."),
    ] = False,
) -> None:
    """Tune every asked axis and controller; exit 0 only if every axis has a passing design (and every --settling or
    --objective goal is met), 1 otherwise."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.text import Text

    from plant.rig import AXES, load_rig
    from plant.uncertainty import judged_spreads
    from tuner.design.families import family
    from tuner.design.job import controllers_for, run_design_job, uncertainty_note
    from tuner.design.knob import check_settling
    from tuner.design.mpc_design import check_axis
    from tuner.design.recommend_text import headline, met_by, verdict
    from tuner.gains_text import gains_text
    from tuner.judge.report import Row, rich_table
    from tuner.judge.safe_steps import check_steps
    from tuner.judge.spec import load_spec

    check_options(axis, controller, seed, objective, front, settling)
    if jobs is not None and jobs < 1:
        from plant.errors import InputError

        raise InputError("option", "--jobs", jobs, "a number of processes >= 1")
    check_output_directory(out)
    the_rig = load_rig(rig)
    the_spec = load_spec(spec)
    note_inherited(the_spec)
    axes = AXES if axis == "all" else (axis,)
    if settling is not None:
        check_settling(settling, the_rig, the_spec, axes, force=force)
    plan = [(a, c) for a in axes for c in controllers_for(a, controller)]
    for a, c in plan:
        the_spec.requirements(a)
        if c == "mpc":
            check_axis(a)
        elif c == "robust-ff":
            from tuner.design.robust_ff_design import check_axis as check_robust_ff_axis

            check_robust_ff_axis(a)
        else:
            family(c, a, the_rig)
    for warning in check_steps(the_spec, the_rig, axes, force=force):  # a step in degrees, before minutes of work
        print(f"tune: warning (--force): {warning}", file=sys.stderr)
    heartbeat = None if console.is_terminal else _Heartbeat(len(plan), the_spec)  # `tune design > log`: a line a design
    progress = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                        TimeElapsedColumn(), console=progress_console, transient=True,
                        disable=not progress_console.is_terminal)  # fmt: skip
    with heartbeat or contextlib.nullcontext(), progress as bar:
        task = bar.add_task("tuning", total=len(plan))
        job = run_design_job(
            the_rig, the_spec, plan, out, seed=seed, nominal_only=nominal, force=force,
            progress=lambda msg: bar.update(task, description=msg), advance=lambda: bar.advance(task),
            settling_target=settling, objective=objective, front=front, jobs=jobs,
            done=None if heartbeat is None else heartbeat.done,
        )  # fmt: skip
    rows = [Row(p.name, d.axis, d.controller, d.assessment, gains_text(d.gains, d.parameters), the_spec.requirements(d.axis))
            for p, d in zip(job.gain_files, job.designs, strict=True)]  # fmt: skip
    title = f"rig {the_rig.name}, spec {the_spec.source}: designs written to {out}/ in {job.wall_time:.1f} s"
    console.print(rich_table(rows, title, verbose=verbose))
    for a in job.recommended:  # the set, so an identified rig file's narrower range is seen not to replace the spec's
        if verbose or any(s.identified is not None for s in judged_spreads(the_rig, a, the_spec.robustness)):
            console.print(uncertainty_note(the_rig, the_spec, a), markup=False)
    for a, r in job.recommendations.items():
        d = r.chosen
        status = headline(r)
        if nominal and not d.assessment.passed and d.assessment.nominal_pass:
            status += " (it passes the nominal model it was tuned on, not the uncertainty set)"
        console.print(Text(f"{a}: ").append(status, style="green" if d.assessment.passed else "bold red"))
        judged = [p for f in job.fronts if f.axis == a for p in f.points] or [x for x in job.designs if x.axis == a]
        for line in verdict(r, judged, the_spec.requirements(a)):
            console.print(f"  {line}", markup=False, highlight=False)
    for f in job.fronts:
        console.print(f.note(), markup=False)
    missed = [d for d in job.designs if d.goal and d.goal.get("met") is False]
    for d in job.designs:  # a goal missed, or met by another search's design than the asked one (the promise kept)
        if d.goal and (d.goal.get("met") is False or "note" in d.goal):
            console.print(f"{d.axis}-{d.controller}.json: {d.goal.get('note', 'goal not met')}", markup=False, soft_wrap=True)
            if d.goal.get("met") is False and "settling_target" in d.goal:
                console.print(f"  {met_by(d, job.designs, float(d.goal['settling_target']))}", markup=False, soft_wrap=True)
    console.print(f"summary: {job.summary}; plots: {', '.join(str(p) for p in job.plots)}")
    if not verbose:
        console.print("(--verbose: what binds each design and where, its margins and push response, the uncertainty set)")
    if not job.all_pass or missed:
        raise typer.Exit(1)


HEARTBEAT = 60.0
"""Seconds between the "still tuning" lines of a piped `tune design` while no design is done (a roll design reused from
pitch is done with it, so on a loaded machine the first lines can come minutes apart)."""


class _Heartbeat:
    """What `tune design` prints when stdout is not a terminal (no progress bar there): a line at the start, a line as
    each design is done (``done 3/13 (95 s): pitch lqr-ff passes (searched in 28.1 s)``), and every
    :data:`HEARTBEAT` s without one, ``still tuning after 120 s: 2 of 13 done``, so a slow run is told from a hung one."""

    def __init__(self, total: int, spec: Spec) -> None:
        self.total, self.spec, self.count = total, spec, 0
        self.started, self.last = time.perf_counter(), time.perf_counter()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._tick, daemon=True)

    def __enter__(self) -> _Heartbeat:
        console.print(f"tune design: {self.total} design{'s' if self.total > 1 else ''} to tune; a line as each is done")
        self.thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop.set()
        self.thread.join()

    def _tick(self) -> None:
        while not self.stop.wait(1.0):
            if time.perf_counter() - self.last >= HEARTBEAT:
                self.last = time.perf_counter()
                console.print(f"still tuning after {self.last - self.started:.0f} s: {self.count} of {self.total} done",
                              markup=False, highlight=False)  # fmt: skip

    def done(self, d: Design) -> None:
        """Say that ``d`` is done (called by the design job as each design is claimed)."""
        from tuner.judge.failing import failures, requirement_name

        self.count += 1
        self.last = time.perf_counter()
        if d.assessment.passed:
            verdict = "passes"
        else:
            found = failures(d.assessment, self.spec.requirements(d.axis))
            verdict = f"FAILS ({', '.join(dict.fromkeys(requirement_name(f.requirement) for f in found))})"
        took = f"reuses {d.reused_from}'s search" if d.reused_from else f"searched in {d.wall_time:.1f} s"
        console.print(f"done {self.count}/{self.total} ({self.last - self.started:.0f} s): {d.axis} {d.controller} "
                      f"{verdict} ({took})", markup=False, highlight=False)  # fmt: skip


def check_options(
    axis: str, controller: str, seed: int, objective: str | None, front: int | None, settling: float | None
) -> None:
    """The checks of `tune design`'s options that need no rig or spec (``tune serve`` runs them before it queues a job)."""
    from plant.errors import InputError
    from plant.rig import AXES
    from runtime.laws import CONTROLLERS
    from tuner.design.front import check_front_size
    from tuner.design.goal import OBJECTIVES

    if axis not in (*AXES, "all"):
        raise InputError("option", "--axis", axis, "pitch, roll, yaw or all")
    if controller not in (*CONTROLLERS, "all"):
        raise InputError("option", "--controller", controller, "pid, pi, lqr, lqr-ff, 2dof, mpc, robust-ff or all")
    if seed < 0:
        raise InputError("option", "--seed", seed, "an integer >= 0 (the seed of the search's scrambled Sobol points)")
    if objective is not None and objective not in OBJECTIVES:
        raise InputError("option", "--objective", objective, "robust, balanced or fast")
    if front is not None:
        check_front_size(front)
    if settling is not None:
        from tuner.design.goal import check_target

        check_target(settling, axis, 0.0)  # positive and finite; the bound that needs the rig is checked with it
    asked = [(flag, v) for flag, v in (("--settling", settling), ("--objective", objective), ("--front", front)) if v is not None]
    if len(asked) > 1:
        raise InputError("option", asked[1][0], asked[1][1], f"one of --settling, --objective, --front (not with {asked[0][0]})")
