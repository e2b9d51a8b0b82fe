"""The Pareto front of one family on one axis: N designs from the fastest that passes to the most robust.

Construction (`tune design --front N`):

1. the two ends, each a full search: the most robust design (:class:`tuner.design.goal.Goal` ``robust``) and
   the fastest passing one (``fast``);
2. N - 2 interior points, from the fast end up: the most robust design under the hard settling goal ``T_i``,
   for ``T_i`` evenly spaced between the two ends' worst-case settling times, each a search at
   :data:`INTERIOR_EFFORT` of the full budget, warm-started (:data:`WARM_STARTED`) from the fast end (which
   meets every ``T_i``) and from the previous point (which met a slightly tighter one);
3. the front is what is left after dropping what is not on it: failing designs, and designs *dominated* by
   another (one at least as fast with at least as large a spec margin, one of the two strictly). What is
   left is monotone, faster never more robust; the dropped count is reported (:attr:`Front.dropped`).

If the family has no passing design, its front is its most robust (failing) design alone, said so.
If the most robust design is also the fastest passing one found (on the paper rig the LQR families: their
worst-case settling binds their spec margin), the front is that one point.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from plant.rig import Rig
from tuner.design.axis import Design, design
from tuner.design.claim import claimed
from tuner.design.goal import Goal, goal_for
from tuner.design.parallel import Submit, inline
from tuner.design.problem import Problem
from tuner.design.promise import default_design
from tuner.design.recommend import disk_margin, settling
from tuner.judge.spec import Spec

__all__ = [
    "FRONT_COLUMNS", "FRONT_SIZES", "INTERIOR_EFFORT", "Front", "check_front_size", "command_noise", "front_csv",
    "front_file", "non_dominated", "trace_front",
]  # fmt: skip

FRONT_SIZES = (2, 50)
"""Accepted ``--front`` sizes: at least the two ends; at most 50, about an hour of searching for one family on a busy
2-core machine, and more points than a plot of settling against margin can show apart."""

WARM_STARTED = frozenset({"pid", "pi", "lqr", "lqr-ff", "2dof"})
"""Families whose interior points are warm-started from the fast end and the previous point. Measured on the paper
rig's pitch, 10 points: 2-DOF kept 6 on the front warm-started, 2 without; the MPC kept 2 warm-started, 4 without
(its interior search, 16 candidates and 12 Nelder-Mead steps in six dimensions, stays by the fast end's corner)."""

INTERIOR_EFFORT = 0.25
"""Search budget of an interior point as a fraction of a full design's (Sobol candidates, kept, Nelder-Mead evaluations)."""


@dataclass(frozen=True)
class Front:
    """The front of one family on one axis, fastest first, and what was dropped from the N designs searched."""

    axis: str
    controller: str
    points: list[Design]  #: on the front, fastest first (worst-case settling ascending, spec margin ascending)
    searched: int  #: designs searched
    dropped: dict[str, int]  #: {"failing": k, "dominated": m}; ``len(points) + k + m == searched``
    wall_time: float = 0.0  #: [s] of the searches (0 for a mirrored front)

    def note(self) -> str:
        """One sentence on what the front holds."""
        kept = len(self.points)
        parts = [f"{n} {why}" for why, n in self.dropped.items() if n]
        text = f"{self.axis} {self.controller}: {kept} of {self.searched} designs on the front"
        text += f" ({', '.join(parts)} dropped)" if parts else ""
        text += f", searched in {self.wall_time:.0f} s" if self.wall_time else " (reused)"
        if not self.points[0].assessment.passed:
            text += "; none of them passes: the front is the most robust failing one"
        elif kept == 1:
            text += "; the most robust design is also the fastest passing one found"
        return text


def check_front_size(n: int) -> None:
    """Refuse (InputError) a front size outside :data:`FRONT_SIZES`."""
    from plant.errors import InputError

    lo, hi = FRONT_SIZES
    if not lo <= n <= hi:
        raise InputError("option", "--front", n, f"a number of designs per front from {lo} to {hi}")


def non_dominated(designs: list[Design]) -> list[Design]:
    """The passing designs no other dominates (:mod:`module docstring <tuner.design.front>`), fastest first."""
    passing = sorted((d for d in designs if d.assessment.passed), key=lambda d: (settling(d), -d.assessment.margin))
    out: list[Design] = []
    for d in passing:
        if not out or d.assessment.margin > out[-1].assessment.margin:
            out.append(d)
    return out


def trace_front(
    rig: Rig, spec: Spec, axis: str, controller: str, n: int, *, seed: int = 0, nominal_only: bool = False,
    progress: Callable[[str], None] | None = None, effort: float = 1.0, submit: Submit = inline,
    problem: Problem | None = None,
) -> Front:  # fmt: skip
    """Search ``n`` designs of ``controller`` on ``axis`` and keep the front (module docstring).

    ``effort`` scales every search's budget (:func:`tuner.design.axis.design`); the interior points get
    :data:`INTERIOR_EFFORT` of it. The searches and claims go through ``submit`` (:mod:`tuner.design.parallel`: at once
    in this process by default); the front is the same either way.
    """
    check_front_size(n)
    started = time.perf_counter()
    run: dict[str, Any] = dict(seed=seed, nominal_only=nominal_only, progress=progress, problem=problem)
    # the end the family's search aims for without a goal is the default run's own design (the same for the same seed),
    # so that the front judges the design `tune design` writes without --front
    default = goal_for(controller, None).kind
    ends = [
        submit(default_design, rig, spec, axis, controller, effort=effort, **run) if g == default else
        submit(design, rig, spec, axis, controller, goal=Goal(g), effort=effort, **run) for g in ("robust", "fast")
    ]  # fmt: skip
    robust, fast = (f.result() for f in ends)
    searched = [fast, robust]
    if fast.assessment.passed and robust.assessment.passed and settling(fast) < settling(robust):
        interior = [Goal("settling", float(t)) for t in np.linspace(settling(fast), settling(robust), n)[1:-1]]
        budget = effort * INTERIOR_EFFORT
        if controller in WARM_STARTED:  # the fast end meets every goal, the last point a slightly tighter one
            for goal in interior:
                warm = [d.theta for d in (fast, searched[-1]) if d.theta is not None]
                searched.append(submit(design, rig, spec, axis, controller, goal=goal, effort=budget, warm=warm, **run).result())
        else:  # independent of each other: searched at once where submit has workers
            pending = [submit(design, rig, spec, axis, controller, goal=goal, effort=budget, **run) for goal in interior]
            searched += [f.result() for f in pending]
    # beyond the scenarios: interior plants and command noise
    claims = [None if d.assessment.claims else submit(claimed, d, rig, spec, problem) for d in searched]  # the default
    searched = [d if c is None else c.result() for d, c in zip(searched, claims, strict=True)]  # end comes claimed
    points = non_dominated(searched)
    failing = sum(not d.assessment.passed for d in searched)
    if not points:  # the most robust failing design stands for the family: kept, so not counted as dropped
        points = [max(searched, key=lambda d: d.assessment.margin)]
        failing -= 1
    dominated = len(searched) - failing - len(points) if points[0].assessment.passed else 0
    points = [dataclasses.replace(d, goal={**(d.goal or {}), "front_index": i + 1}) for i, d in enumerate(points)]
    dropped = {"failing": failing, "dominated": dominated}
    return Front(axis, controller, points, len(searched), dropped, time.perf_counter() - started)


FRONT_COLUMNS = (
    "axis", "family", "index", "worst_settling_s", "worst_overshoot_pct", "spec_margin", "disk_margin", "command_noise_pwm",
    "peak_u_pwm", "file",
)  # fmt: skip
"""front.csv's columns: settling [s] and overshoot [%] worst over the set, spec margin (relative), disk margin
(:func:`tuner.design.recommend.disk_margin`), command noise [PWM rms] (:func:`command_noise`), peak |u| [PWM]
worst over the set, and the gain file relative to the csv."""


def command_noise(design: Design) -> float:
    """The law's command noise [PWM rms] from the IMU's noise, worst over its scenarios (:mod:`tuner.design.claim`);
    NaN: not judged (a design that has not been through the claim)."""
    claims = design.assessment.claims or {}
    return float(claims["command_noise"]["worst"]) if "command_noise" in claims else math.nan


def front_file(d: Design) -> str:
    """The gain file of a front point, relative to the output directory: ``front/<axis>-<family>/NN.json``."""
    return f"front/{d.axis}-{d.controller}/{(d.goal or {})['front_index']:02d}.json"


def front_csv(fronts: list[Front]) -> str:
    """front.csv's text: one row per front point (:data:`FRONT_COLUMNS`), each family fastest first."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FRONT_COLUMNS)
    for f in fronts:
        for d in f.points:
            a = d.assessment
            w.writerow([
                d.axis, d.controller, (d.goal or {})["front_index"], f"{settling(d):.6g}", f"{a.worst['overshoot']:.6g}",
                f"{a.margin:.6g}", f"{disk_margin(d):.6g}", f"{command_noise(d):.6g}", f"{a.worst['peak_u']:.6g}",
                front_file(d),
            ])  # fmt: skip
    return buf.getvalue()
