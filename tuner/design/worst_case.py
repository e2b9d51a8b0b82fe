"""Worst case inside the box, as systune's robust mode does it: search the interior for the plant that fails, add it, re-tune.

After a design passes every scenario of the set, :func:`worst_inside` looks for the plant of the
continuous uncertainty box (:class:`tuner.design.interior.Box`) that minimises its spec margin: local
compass searches in the unit cube of the box's continuous coordinates (coefficient factors and
actuator time constant; model and delay held at the start's), from the :data:`CORNER_STARTS` worst
corners and the :data:`RANDOM_STARTS` worst of :data:`RANDOM_PROBES` seeded random plants. A compass
(pattern) search polls ``x ± step e_i`` for every coordinate, moves to the worst poll if it is worse
than ``x``, else halves the step; all searches poll together, one batch of the evaluator per round.
Nelder-Mead, tried first, needs one evaluator call per plant: 430 calls took 10 s on the loaded
2-core machine, where one batched call of 1,000 plants takes 20 ms. The margin
is the smallest relative spec margin of the plain metrics (:func:`tuner.judge.verdict.margins`; a
response that never settles ranks by its final error). :func:`tune_robustly` adds a failing plant to
the scenario set and re-tunes, until the search finds none or :data:`MAX_ROUNDS` plants were added
(the cap is then said in the gain file).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.rig import Rig
from plant.uncertainty import Scenario
from tuner.design.axis import Design, design
from tuner.design.interior import Box, Law, Points, box, judge_points
from tuner.design.problem import Problem
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Requirements, Spec
from tuner.judge.verdict import margins, passes

__all__ = ["CORNER_STARTS", "MAX_ROUNDS", "RANDOM_STARTS", "WorstCase", "tune_robustly", "worst_inside"]

MAX_ROUNDS = 3
"""Interior plants added (and re-tunes) at most per design; a design still failing inside after them says the cap bound."""

CORNER_STARTS = 3
"""Local searches started from the worst corners of the box."""

RANDOM_STARTS = 2
"""Local searches started from the worst of :data:`RANDOM_PROBES` random interior plants."""

RANDOM_PROBES = 256
"""Seeded random interior plants screened for the random starts."""

INITIAL_STEP = 0.25
"""First poll step of each compass search, in the unit cube (a quarter of each coordinate's range)."""

MIN_STEP = 1.0 / 128
"""A compass search stops when its step is below this (under 1 % of each coordinate's range)."""

MAX_POLLS = 40
"""Poll rounds at most (each one batch of 2 x dim plants per active search)."""

SEARCH_SEED = 11
"""Seed of the random probes (fixed: the search is deterministic)."""


@dataclass(frozen=True)
class WorstCase:
    """The plant of the box with the smallest margin the search found."""

    margin: float  #: smallest relative spec margin found
    requirement: str  #: the requirement that binds there
    plant: Scenario  #: that plant
    passed: bool  #: whether the design meets every requirement on it
    metrics: dict[str, float]
    evaluations: int  #: step responses simulated
    seconds: float


def _margin(metrics: NDArray[np.float64], req: Requirements) -> NDArray[np.float64]:
    """Smallest margin per row of (n, 5) metrics; never settling ranks below -1 by its final error, NaN is -1e6."""
    m = margins(metrics, req)
    never = np.isinf(m)
    m = np.where(never, -1.0 - np.minimum(metrics[:, 3:4], 1e3) / 100.0, m)
    return np.asarray(np.where(np.isnan(m), -1e6, m).min(axis=1), dtype=np.float64)


def _corners(bx: Box) -> Points:
    rows = [
        (m, d, [(c >> i) & 1 for i in range(bx.dim)])
        for m in range(len(bx.models)) for d in bx.delays for c in range(2**bx.dim)
    ]  # fmt: skip
    return Points(np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows], dtype=np.int64),
                  np.array([r[2] for r in rows], dtype=np.float64))  # fmt: skip


def worst_inside(law: Law, bx: Box, req: Requirements, sample_time: float) -> WorstCase:
    """The plant of ``bx`` where ``law`` has the smallest spec margin, by batched compass searches (module docstring)."""
    started = time.perf_counter()
    judge = judge_points(law, bx, req, sample_time)
    corners = _corners(bx)
    probes = bx.sample(RANDOM_PROBES, SEARCH_SEED)
    first = Points(np.concatenate((corners.model, probes.model)), np.concatenate((corners.delay, probes.delay)),
                   np.vstack((corners.x, probes.x)))  # fmt: skip
    m0 = _margin(judge(first), req)
    evaluations = len(first)
    rank_c = np.argsort(m0[: len(corners)], kind="stable")[:CORNER_STARTS]
    rank_p = len(corners) + np.argsort(m0[len(corners) :], kind="stable")[:RANDOM_STARTS]
    cur = first.take(np.concatenate((rank_c, rank_p)))
    f = m0[np.concatenate((rank_c, rank_p))].copy()
    k, dim = len(cur), bx.dim
    step = np.full(k, INITIAL_STEP)
    directions = np.vstack((np.eye(dim), -np.eye(dim)))
    for _ in range(MAX_POLLS):
        active = np.flatnonzero(step >= MIN_STEP)
        if active.size == 0:
            break
        # every active search polls x ± step e_i at once: one batch for all of them
        x = np.clip(cur.x[active, None, :] + step[active, None, None] * directions[None], 0.0, 1.0).reshape(-1, dim)
        rows = np.repeat(active, len(directions))
        fp = _margin(judge(Points(cur.model[rows], cur.delay[rows], x)), req).reshape(active.size, len(directions))
        evaluations += x.shape[0]
        best = np.argmin(fp, axis=1)
        for j, i in enumerate(active):
            if fp[j, best[j]] < f[i] - 1e-9:
                cur.x[i] = x[j * len(directions) + best[j]]
                f[i] = fp[j, best[j]]
            else:
                step[i] /= 2.0
    found = cur.take([int(np.argmin(f))])
    metrics = judge(found)
    mar = margins(metrics, req)[0]
    return WorstCase(
        float(_margin(metrics, req)[0]), METRICS[int(np.argmin(np.nan_to_num(mar, nan=-np.inf)))], bx.scenario(found, 0),
        bool(passes(metrics, req)[0]), dict(zip(METRICS, (float(v) for v in metrics[0]), strict=True)),
        evaluations + 1, time.perf_counter() - started,
    )  # fmt: skip


def tune_robustly(
    rig: Rig, spec: Spec, axis: str, controller: str, *, seed: int = 0, nominal_only: bool = False,
    progress: Callable[[str], None] | None = None, rounds: int = MAX_ROUNDS, effort: float = 1.0,
    problem: Problem | None = None,
) -> Design:  # fmt: skip
    """:func:`tuner.design.axis.design`, then the interior worst-case search and re-tunes (module docstring).

    The design's ``parameters["worst_case_search"]`` records the plants added, the worst margin found
    inside, and whether the cap bound. With ``nominal_only`` the search saw one plant, so nothing is
    added (the interior is still checked, :func:`tuner.design.claim.claimed`). ``effort`` scales each search's budget
    (:func:`tuner.design.axis.design`).
    """
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    req = spec.requirements(axis)
    bx = problem.box(axis) if problem is not None else box(rig, axis, spec.robustness)
    added: list[Scenario] = []
    history: list[dict[str, Any]] = []
    while True:
        d = design(rig, spec, axis, controller, seed=seed, nominal_only=nominal_only, progress=progress, extra=added,
                   effort=effort, problem=problem)  # fmt: skip
        if nominal_only or not d.assessment.passed:
            if nominal_only:
                note = "not run: the search saw the nominal model only (--nominal)"
            elif added:
                note = (f"stopped: re-tuned with {len(added)} interior plant(s) added, the design fails on the enlarged "
                        "scenario set (its verdict says where)")  # fmt: skip
            else:
                note = "not run: the design fails on the scenario set already"
            block: dict[str, Any] = {"run": False, "note": note, "added": [s.label for s in added], "rounds": history}
            break
        say(f"{axis} {controller}: searching the interior of the box for its worst plant")
        found = worst_inside(d.servo, bx, req, rig.sample_time)
        history.append({
            "margin": found.margin, "requirement": found.requirement, "plant": found.plant.label, "passed": found.passed,
            "evaluations": found.evaluations, "seconds": round(found.seconds, 3),
        })  # fmt: skip
        if found.passed or len(added) >= rounds:
            capped = not found.passed
            block = {
                "run": True, "added": [s.label for s in added], "plants_added": len(added),
                "worst_margin_inside": found.margin, "binding": {"requirement": found.requirement, "plant": found.plant.label},
                "cap": rounds, "cap_bound": capped, "rounds": history,
                "method": "compass searches (poll x ± step on each coordinate, halve the step when no poll is worse; "
                          f"from step {INITIAL_STEP:g} to {MIN_STEP:g} of the range) in the box's continuous coordinates "
                          f"from the {CORNER_STARTS} worst corners and the {RANDOM_STARTS} worst of {RANDOM_PROBES} "
                          f"random plants (seed {SEARCH_SEED}); a failing plant joins the set and the design is re-tuned",
            }  # fmt: skip
            if capped:
                say(f"{axis} {controller}: still fails inside after {rounds} added plants (the cap): {found.plant.label}")
            break
        say(f"{axis} {controller}: fails inside ({found.requirement}, margin {found.margin:.3f}) on {found.plant.label}; "
            "adding it and re-tuning")  # fmt: skip
        added.append(found.plant)
    parameters = {**d.parameters, "worst_case_search": block}
    searched = sum(int(r["evaluations"]) for r in history)  # step responses the interior searches simulated
    return dataclasses.replace(
        d, parameters=parameters, simulations=d.simulations + searched, wall_time=time.perf_counter() - started
    )
