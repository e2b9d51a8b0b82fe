"""Worst case inside the box, as systune's robust mode does it: search the interior for the plant that fails, add it, re-tune.

After a design passes every scenario of the set, :func:`worst_inside` looks for the plant of the
continuous uncertainty box (:class:`tuner.design.interior.Box`) that minimises its spec margin: a
Nelder-Mead search in the unit cube of the box's continuous coordinates (coefficient factors and
actuator time constant; model and delay held at the start's), from the :data:`CORNER_STARTS` worst
corners and the :data:`RANDOM_STARTS` worst of :data:`RANDOM_PROBES` seeded random plants. The margin
is the smallest relative spec margin of the plain metrics (:func:`tuner.judge.verdict.margins`; a
response that never settles ranks by its final error). :func:`tune_robustly` adds a failing plant to
the scenario set and re-tunes, until the search finds none or :data:`MAX_ROUNDS` plants were added
(the cap is then said in the gain file).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from plant.rig import Rig
from plant.uncertainty import Scenario
from tuner.design.axis import Design, design
from tuner.design.interior import Box, Law, Points, box, judge_points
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

RANDOM_PROBES = 64
"""Seeded random interior plants screened for the random starts."""

EVALUATIONS = 60
"""Nelder-Mead evaluations (one simulated step response each) per local search."""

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
    """The plant of ``bx`` where ``law`` has the smallest spec margin, by local searches (module docstring)."""
    started = time.perf_counter()
    corners = _corners(bx)
    probes = bx.sample(RANDOM_PROBES, SEARCH_SEED)
    mc = _margin(judge_points(law, bx, corners, req, sample_time), req)
    mp = _margin(judge_points(law, bx, probes, req, sample_time), req)
    evaluations = len(corners) + len(probes)
    starts = [corners.take([int(i)]) for i in np.argsort(mc, kind="stable")[:CORNER_STARTS]]
    starts += [probes.take([int(i)]) for i in np.argsort(mp, kind="stable")[:RANDOM_STARTS]]
    best_x, best_m, best_at = None, np.inf, starts[0]
    for start in starts:

        def cost(x: NDArray[np.float64], s: Points = start) -> float:
            p = Points(s.model, s.delay, np.clip(x, 0.0, 1.0)[None, :])
            return float(_margin(judge_points(law, bx, p, req, sample_time), req)[0])

        x0 = start.x[0]
        simplex = np.vstack([x0] + [np.clip(x0 + np.where(x0 > 0.5, -0.15, 0.15) * np.eye(bx.dim)[i], 0, 1)
                                    for i in range(bx.dim)])  # fmt: skip
        res = scipy.optimize.minimize(cost, x0, method="Nelder-Mead",
                                      options={"maxfev": EVALUATIONS, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4})  # fmt: skip
        evaluations += int(res.nfev)
        if res.fun < best_m:
            best_x, best_m, best_at = np.clip(res.x, 0.0, 1.0), float(res.fun), start
    assert best_x is not None
    found = Points(best_at.model, best_at.delay, best_x[None, :])
    metrics = judge_points(law, bx, found, req, sample_time)
    mar = margins(metrics, req)[0]
    return WorstCase(
        float(_margin(metrics, req)[0]), METRICS[int(np.argmin(np.nan_to_num(mar, nan=-np.inf)))], bx.scenario(found, 0),
        bool(passes(metrics, req)[0]), dict(zip(METRICS, (float(v) for v in metrics[0]), strict=True)),
        evaluations + 1, time.perf_counter() - started,
    )  # fmt: skip


def tune_robustly(
    rig: Rig, spec: Spec, axis: str, controller: str, *, seed: int = 0, nominal_only: bool = False,
    progress: Callable[[str], None] | None = None, rounds: int = MAX_ROUNDS,
) -> Design:  # fmt: skip
    """:func:`tuner.design.axis.design`, then the interior worst-case search and re-tunes (module docstring).

    The design's ``parameters["worst_case_search"]`` records the plants added, the worst margin found
    inside, and whether the cap bound. With ``nominal_only`` the search saw one plant, so nothing is
    added (the interior is still checked, :func:`tuner.design.claim.claimed`).
    """
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    req = spec.requirements(axis)
    bx = box(rig, axis, spec.robustness)
    added: list[Scenario] = []
    history: list[dict[str, Any]] = []
    while True:
        d = design(rig, spec, axis, controller, seed=seed, nominal_only=nominal_only, progress=progress, extra=added)
        if nominal_only or not d.assessment.passed:
            note = "not run: the search saw the nominal model only (--nominal)" if nominal_only else (
                "not run: the design fails on the scenario set already")  # fmt: skip
            block: dict[str, Any] = {"run": False, "note": note, "added": [s.label for s in added], "rounds": history}
            break
        say(f"{axis} {controller}: searching the interior of the box for its worst plant")
        found = worst_inside(d.servo, bx, req, rig.sample_time)
        history.append({"margin": found.margin, "requirement": found.requirement, "plant": found.plant.label,
                        "passed": found.passed, "evaluations": found.evaluations, "seconds": round(found.seconds, 3)})  # fmt: skip
        if found.passed or len(added) >= rounds:
            capped = not found.passed
            block = {
                "run": True, "added": [s.label for s in added], "plants_added": len(added),
                "worst_margin_inside": found.margin, "binding": {"requirement": found.requirement, "plant": found.plant.label},
                "cap": rounds, "cap_bound": capped, "rounds": history,
                "method": f"Nelder-Mead ({EVALUATIONS} evaluations each) in the box's continuous coordinates from the "
                          f"{CORNER_STARTS} worst corners and the {RANDOM_STARTS} worst of {RANDOM_PROBES} random plants "
                          f"(seed {SEARCH_SEED}); a failing plant joins the scenario set and the design is re-tuned",
            }  # fmt: skip
            if capped:
                say(f"{axis} {controller}: still fails inside after {rounds} added plants (the cap): {found.plant.label}")
            break
        say(f"{axis} {controller}: fails inside ({found.requirement}, margin {found.margin:.3f}) on {found.plant.label}; "
            "adding it and re-tuning")  # fmt: skip
        added.append(found.plant)
    parameters = {**d.parameters, "worst_case_search": block}
    import dataclasses

    return dataclasses.replace(d, parameters=parameters, wall_time=time.perf_counter() - started)
