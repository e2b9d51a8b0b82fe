"""Designing the MPC of one axis for `tune design`: the speed-first search, the twin's assessment, and the OSQP re-check.

The search is :func:`tuner.design.mpc_search.search` on the axis's uncertainty set (the prediction
model is the rig's nominal model, :func:`tuner.judge.mpc_twin.prediction_model`, not searched).
The chosen law is assessed by the exact batched twin, as every later judge of its gain file does
(:func:`tuner.judge.assess.assess_on`), and before its gain file is written its claimed pass is
re-checked with OSQP itself, as :class:`runtime.mpc.MpcLaw` runs it, on every scenario
(:func:`tuner.design.mpc_search.osqp_check`, the runtime's settings without the wall-clock limit:
:data:`runtime.mpc.JUDGE_SETTINGS`). The file claims a pass only if both agree it passes.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from plant.errors import InputError
from plant.rig import Rig
from plant.uncertainty import Scenario, scenarios
from runtime.mpc import JUDGE_SETTINGS, MpcGains
from tuner.design.goal import Goal, Score, goal_for, settling_objective
from tuner.design.margin_goal import FLOORS, MARGINS_NOTE
from tuner.design.mpc_search import OVERSHOOT_FLOOR, osqp_check, search
from tuner.design.objective import score
from tuner.design.problem import Problem
from tuner.design.tuned import Design
from tuner.gainfile_mpc import mpc_record
from tuner.judge.assess import assess_on
from tuner.judge.metrics import METRICS
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.spec import Spec
from tuner.judge.verdict import passes
from tuner.sweep.imu_noise import noise_of

__all__ = ["CANDIDATES", "POLISH_EVALUATIONS", "check_axis", "design_mpc"]

CANDIDATES = 64
"""Scrambled-Sobol candidates of the first stage (judged on a quarter of the scenarios).

With :data:`POLISH_EVALUATIONS`, chosen so that the MPC fits in the default `tune design` job. Measured on the
paper rig's 66 pitch scenarios (seed 0, 2-core machine under load, CPU seconds of the search alone):
128 / 80 (the search's own defaults) 0.443 s worst settling in 35-37 s; 64 / 80 0.401 s in 24 s;
64 / 40 0.426 s in 16 s; 32 / 40 0.426 s in 12 s. Every one passes; 64 / 40 halves the cost for the same
class of result (Nelder-Mead's end point, not the screen's size, decides the last hundredths)."""

POLISH_EVALUATIONS = 40
"""Nelder-Mead evaluations on every scenario from the best screened candidate (see :data:`CANDIDATES`)."""

OBJECTIVE = (
    "speed first: min worst-case settling time among designs meeting every requirement on every scenario with worst "
    f"overshoot and steady-state error <= {OVERSHOOT_FLOOR:g} x their limits; otherwise max-min relative margin"
)

OBJECTIVE_ROBUST = (
    "max-min relative spec margin over requirements and scenarios (--objective robust), "
    "then min worst-case settling time (weight 1e-3)"
)

NOT_CERTIFIED = (
    "no quadratic-stability certificate: the constrained MPC is a piecewise-affine law with an observer, which "
    "tuner.judge.certificate does not cover; its robustness is the simulated verdict on every scenario"
)


def mpc_objective(goal: Goal) -> tuple[Score | None, str]:
    """The MPC search's score for ``goal`` (None: its own speed-first score) and its description."""
    if goal.kind == "robust":
        return score, OBJECTIVE_ROBUST
    if goal.kind == "settling":
        return settling_objective(goal.target, score), goal.describe()
    return None, OBJECTIVE


def _solve_stats(solve_us: np.ndarray) -> dict[str, float]:
    """p50, p99 and max of the QP solve times [us]; NaN (null in the file) when no tick needed the QP (a robust law
    whose box never binds), without numpy's all-NaN warning on the user's screen."""
    finite = solve_us[np.isfinite(solve_us)]
    if finite.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(finite, 50)), "p99": float(np.percentile(finite, 99)), "max": float(finite.max())}


def check_axis(axis: str) -> None:
    """Refuse an axis the MPC family does not cover (InputError): the yaw rate's MPC is not supported yet."""
    if axis == "yaw":
        raise InputError(
            "option",
            "--controller",
            "mpc",
            "pitch or roll for mpc (MPC on the yaw rate is not supported yet: use --axis pitch or roll)",
        )


def design_mpc(
    rig: Rig, spec: Spec, axis: str, *, seed: int = 0, nominal_only: bool = False, progress: Callable[[str], None] | None = None,
    goal: Goal | None = None, effort: float = 1.0, warm: Sequence[np.ndarray] = (), extra: Sequence[Scenario] = (),
    problem: Problem | None = None,
) -> Design:  # fmt: skip
    """Tune the MPC of ``axis`` (pitch or roll) of ``rig`` against ``spec`` over its uncertainty set (and ``extra``).

    ``goal`` (:mod:`tuner.design.goal`) replaces the speed-first objective: ``robust`` maximises the
    worst-case spec margin, ``settling`` does so under a hard settling target. ``effort`` scales the search's
    budget (:data:`CANDIDATES`, :data:`POLISH_EVALUATIONS`); ``warm`` are earlier designs' parameter rows.
    """
    check_axis(axis)
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    req = spec.requirements(axis)
    cases = (problem.scenarios(axis) if problem is not None else scenarios(rig, axis, spec.robustness)) + list(extra)
    searched = cases[:1] if nominal_only else cases
    model = prediction_model(rig, axis)
    say(f"{axis} mpc: Sobol screening and Nelder-Mead on the weights, horizon and observer noise")
    aim = goal_for("mpc", goal)
    score_fn, objective = mpc_objective(aim)
    candidates, evaluations = max(16, round(CANDIDATES * effort)), max(12, round(POLISH_EVALUATIONS * effort))
    choice = search(
        model, searched, req.capped(), rig.u_max, rig.sample_time, n=candidates, polish_evaluations=evaluations, seed=seed,
        objective=score_fn, warm=warm, goal=aim, noise=noise_of(rig),
    )  # fmt: skip
    stages: list[dict[str, Any]] = [{"stage": "sobol + nelder-mead (twin)", "passed": choice.passed,
                                     "seconds": time.perf_counter() - started}]  # fmt: skip
    law = MpcGains(model, choice.tuning, rig.u_max)
    assessment = assess_on(law, cases, req, rig.sample_time, trajectories=True, rig=rig)
    say(f"{axis} mpc: re-checking on OSQP itself, every scenario")
    metrics, fallbacks, solve_us = osqp_check(model, choice.tuning, cases, req, rig.u_max, rig.sample_time)
    osqp_pass = bool(passes(metrics, req).all())
    twin = assessment.evaluation.metrics[0]
    gap = np.abs(metrics - twin)  # nan where both are inf; inf stays inf (nan_to_num would write the largest float)
    check: dict[str, Any] = {
        "pass": osqp_pass,
        "settings": {k: v for k, v in JUDGE_SETTINGS.items() if k != "verbose"},
        "worst": dict(zip(METRICS, (float(v) for v in metrics.max(axis=0)), strict=True)),
        "largest_difference_from_the_twin": dict(
            zip(METRICS, (float(v) for v in np.where(np.isnan(gap), np.inf, gap).max(axis=0)), strict=True)
        ),
        "fallbacks": fallbacks,
        "solve_us": _solve_stats(solve_us),
        "scenarios": len(cases),
    }  # fmt: skip
    stages.append({"stage": "assess (twin) and OSQP re-check", "passed": osqp_pass, "seconds": time.perf_counter() - started})
    if assessment.passed and not osqp_pass:
        assessment = dataclasses.replace(assessment, passed=False)  # claim only what OSQP confirms
    searched_on = f"{len(searched)} scenarios" + (" (the nominal model only: --nominal)" if nominal_only else "")
    method = (
        f"{candidates} scrambled-Sobol candidates (seed {seed}) of the MPC weights, horizon and observer process noise "
        f"screened on a quarter of {searched_on}, the best 6 re-judged on all, then Nelder-Mead ({evaluations} "
        "evaluations), all on the exact batched twin (tuner.judge.mpc_twin); the prediction model is the rig's nominal "
        "model and the measurement noise the IMU's, not searched; re-checked on OSQP itself before writing"
        f"; objective: {objective}" + (MARGINS_NOTE if any(getattr(req, n) > 0 for n in FLOORS) else "")
    )
    gains = mpc_record(law)
    parameters = {"osqp_check": check, "certificate_note": NOT_CERTIFIED}
    certificate = {"holds": False, "rho": None, "decay_rate": None, "vertices": len(cases), "max_vertex_radius": None,
                   "solver": None, "covers": NOT_CERTIFIED}  # fmt: skip
    return Design(
        axis, "mpc", gains, parameters, law, assessment, certificate, method, stages,
        choice.simulations + 2 * len(cases), time.perf_counter() - started, seed, cases, theta=choice.theta,
    )  # fmt: skip
