"""Designing one controller for one axis: global screening, local refinement, exact judgement, certificate.

The stages, in order (each judged exactly on the sampled loop of every scenario):

1. screening: scrambled-Sobol candidates in the family's bounds through the batched evaluator
   (:func:`tuner.design.search.screen`);
2. refinement: Nelder-Mead on the exact judge (:func:`tuner.design.search.polish`) from the best screened
   candidates: on the PID/PI gains, through the Riccati map for Q/R (and Q/R/kff together); with
   :data:`ENVELOPE` set, the CasADi/IPOPT envelope problem of :mod:`tuner.design.envelope` first proposes
   PID/PI gains and the feedforward gain (off by default: the polish finds as good a design, faster);
3. the best candidate by :data:`tuner.design.objective.OBJECTIVE` is assessed on every scenario and, where
   a certificate applies, checked for quadratic stability over the vertex polytope.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.rig import Rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from tuner.design.disturbance_goal import DISTURBANCE_NOTE, disturbance_term
from tuner.design.families import Family, family
from tuner.design.goal import Goal, Score, goal_for, settling_objective
from tuner.design.margin_goal import MARGINS_NOTE, margin_term, servo_laws
from tuner.design.objective import OBJECTIVE, SPEED_OBJECTIVE, score, speed_score
from tuner.design.problem import Problem
from tuner.design.search import Judge, polish, polish_all, screen
from tuner.design.tuned import Design
from tuner.judge.assess import assess_on
from tuner.judge.certificate import certify
from tuner.judge.evaluator import scenario_batch
from tuner.judge.spec import Spec
from tuner.sweep.imu_noise import noise_of

__all__ = ["Design", "design"]

SCREEN_CANDIDATES = 8192
SCREEN_KEEP = 256
POLISH_EVALUATIONS = 250
IPOPT_STARTS = 3
POLISH_STARTS = {"pid": 8, "pi": 8}
"""Nelder-Mead starts (the best screened candidates) per family; 2 for the others (their polish costs a Riccati
solve or a feedforward profile per evaluation, and more starts found nothing better: docs/benchmarks.md)."""
ENVELOPE = False
"""Whether PID/PI and LQR-FF run the IPOPT envelope refinement (:mod:`tuner.design.envelope`) before the polish.

Off since issue 11 part 7: with the evaluator's single-call cost down to ~0.5 ms, Nelder-Mead from the 8 best
screened PID/PI candidates reaches a design at least as good as IPOPT's three starts did (pitch PID: spec
margin 0.051 against 0.045, worst settling 1.899 s against 1.910 s; yaw PI and pitch LQR-FF the same design),
in a fraction of the time (IPOPT was 12-17 s of a 16-20 s PID design under load): docs/benchmarks.md."""


def _free_parameters(fam: Family) -> tuple[list[tuple[int, ...]], list[int]] | None:
    """Which canonical entries IPOPT moves, and which entries of theta they are."""
    if fam.controller == "pid":
        return [(0, 1), (2,), (3,), (4,)], [0, 1, 2, 3]
    if fam.controller == "pi":
        return [(0, 1), (2,)], [0, 1]
    if fam.controller == "lqr-ff":
        return [(0,)], [fam.dim - 1]
    return None


def design(
    rig: Rig,
    spec: Spec,
    axis: str,
    controller: str,
    *,
    seed: int = 0,
    nominal_only: bool = False,
    progress: Callable[[str], None] | None = None,
    goal: Goal | None = None,
    effort: float = 1.0,
    warm: Sequence[NDArray[np.float64]] = (),
    extra: Sequence[Scenario] = (),
    problem: Problem | None = None,
) -> Design:
    """Tune ``controller`` on ``axis`` of ``rig`` against ``spec`` over its uncertainty set.

    With ``nominal_only`` the search sees the nominal model only (as the paper tuned); the design
    is still assessed and certified on the whole uncertainty set, so that its verdict says how it
    fares there and never claims more than was checked. ``goal`` is what the search aims for
    (:mod:`tuner.design.goal`; None: the family's default, as before issue 11). ``effort`` scales the
    search's budget (Sobol candidates, candidates kept, Nelder-Mead evaluations, IPOPT starts), e.g. 0.25 for
    a front's interior points. ``extra`` scenarios (interior plants the worst-case search found,
    :mod:`tuner.design.worst_case`) join the set after its vertices. ``problem`` is the job's scenario sets, built
    once (:class:`tuner.design.problem.Problem`; None: built here from ``rig`` and ``spec``).
    """
    if controller == "robust-ff":
        from tuner.design.robust_ff_design import design_robust_ff

        return design_robust_ff(
            rig, spec, axis, seed=seed, nominal_only=nominal_only, progress=progress, goal=goal, effort=effort, warm=warm,
            extra=extra, problem=problem,
        )  # fmt: skip
    if controller == "mpc":
        from tuner.design.mpc_design import design_mpc

        return design_mpc(
            rig, spec, axis, seed=seed, nominal_only=nominal_only, progress=progress, goal=goal, effort=effort, warm=warm,
            extra=extra, problem=problem,
        )  # fmt: skip
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    req = spec.requirements(axis)
    fam = family(controller, axis, rig)
    cases = (problem.scenarios(axis) if problem is not None else scenarios(rig, axis, spec.robustness)) + list(extra)
    searched = cases[:1] if nominal_only else cases  # the nominal scenario is the first
    full = scenario_batch(searched, rig.sample_time)
    subset = scenario_batch(searched[::4], rig.sample_time)
    speed_first = controller == "2dof"
    aim = goal_for(controller, goal)
    score_fn, objective = servo_objective(aim)
    # the 2-DOF's speed-first search also asks for a stable loop with the filter, within the command-noise floor
    # (its scale: a speed-first score above 1 meets every requirement; the other goals leave it to the claim)
    noise = noise_of(rig)  # the rig's [imu] figures and filter constant, as the claim's command noise (tuner.design.claim)
    stability = noise.time_constant if speed_first and aim.kind == "fast" else None
    aimed = req.capped()  # the search aims below the recommendation rule's caps where the axis states no limit
    judge = Judge(fam, full, aimed, objective=score_fn, stability=stability, margins=margin_term(aimed, full, aim),
                  disturbance=disturbance_term(aimed, searched, full, aim), noise=noise)  # fmt: skip
    envelope_req = dataclasses.replace(aimed, settling_time=min(req.settling_time, aim.target))  # IPOPT's bands
    stages: list[dict[str, Any]] = []
    candidates, keep = max(64, round(SCREEN_CANDIDATES * effort)), max(8, round(SCREEN_KEEP * effort))
    evaluations = max(20, round(POLISH_EVALUATIONS * effort))

    say(f"{axis} {controller}: screening {candidates} candidates")
    top, top_scores = screen(judge, subset, candidates, keep, seed)
    if warm:
        top, top_scores = _ranked(judge, top, top_scores, np.array(warm, dtype=float))
    best, best_score = top[0], float(top_scores[0])
    stages.append({"stage": "screen", "score": best_score, "seconds": time.perf_counter() - started})

    free = _free_parameters(fam) if ENVELOPE else None
    if free is None:
        riccati = "on the gains" if controller in POLISH_STARTS else "through the Riccati map"
        where = "on T and the feedback gains" if speed_first else riccati
        say(f"{axis} {controller}: Nelder-Mead {where}")
        for cand, sc in polish_all(judge, top[: POLISH_STARTS.get(controller, 2)], evaluations):  # the starts in lockstep
            if sc > best_score:
                best, best_score = cand, sc
        stages.append({"stage": f"nelder-mead ({where})", "score": best_score, "seconds": time.perf_counter() - started})
    else:
        if controller == "lqr-ff":
            say(f"{axis} {controller}: Nelder-Mead on Q, R, kff")
            cand, sc = polish(judge, best, evaluations)
            if sc > best_score:
                best, best_score = cand, sc
            stages.append({"stage": "nelder-mead (Riccati map)", "score": best_score, "seconds": time.perf_counter() - started})
        say(f"{axis} {controller}: IPOPT envelope refinement")
        from tuner.design.envelope import refine  # casadi: only with ENVELOPE set (0.3 s of every command otherwise)

        cols, idx = free
        lo = [fam.lower[i] for i in idx]
        hi = [fam.upper[i] for i in idx]
        starts = [best] if controller == "lqr-ff" else list(top[: max(1, round(IPOPT_STARTS * min(effort, 1.0)))])
        proposals = []
        for start in starts:
            row, gamma, status = refine(
                fam.servo_rows(start)[0], cols, lo, hi, full, envelope_req, time_margin=max(0.05, min(best_score, 0.5))
            )
            proposal = start.copy()
            for j, i in enumerate(idx):
                proposal[i] = row[cols[j][0]]
            proposal = np.clip(proposal, fam.lower, fam.upper)
            sc = float(judge(proposal[None, :])[0])
            proposals.append((sc, proposal))
            stages.append(
                {
                    "stage": "ipopt envelope",
                    "score": sc,
                    "gamma": gamma,
                    "status": status,
                    "seconds": time.perf_counter() - started,
                }
            )
        proposals.sort(key=lambda p: -p[0])
        if proposals[0][0] > best_score:
            best_score, best = proposals[0]
        say(f"{axis} {controller}: Nelder-Mead polish on the exact judge")
        for start in (best, proposals[1][1] if len(proposals) > 1 else top[1]):
            cand, sc = polish(judge, start, evaluations)
            if sc > best_score:
                best, best_score = cand, sc
        stages.append({"stage": "nelder-mead polish", "score": best_score, "seconds": time.perf_counter() - started})
    best, best_score = _margins_covered(judge, best, best_score, evaluations, stages, started)

    gains, params = fam.gains(_as_array(best))
    servo = fam.law(_as_array(best))
    assessment = assess_on(servo, cases, req, rig.sample_time, trajectories=True, rig=rig)
    certificate = _certificate(servo, cases, rig.sample_time)
    stages.append({"stage": "assess and certify", "score": best_score, "seconds": time.perf_counter() - started})
    method = (
        f"{candidates} scrambled-Sobol candidates (seed {seed}) screened on {len(searched[::4])} of "
        f"{len(searched)} scenarios{' (the nominal model only: --nominal)' if nominal_only else ''}, "
        f"best {keep} re-judged on {'it' if nominal_only else 'all'}; then "
        + ("Nelder-Mead on T and the feedback gains (the feedforward model is the rig's nominal model, not searched)"
           if speed_first else f"Nelder-Mead on the gains from the best {POLISH_STARTS[controller]} screened candidates"
           if free is None and controller in POLISH_STARTS else
           "Nelder-Mead through the continuous Riccati map" if free is None else
           "IPOPT step-response envelope refinement (tuner.design.envelope) and Nelder-Mead polish on the exact judge")
        + f"; objective: {objective}" + (MARGINS_NOTE if judge.margins is not None else "")
        + (DISTURBANCE_NOTE if judge.disturbance is not None else "")
    )  # fmt: skip
    return Design(
        axis, controller, gains, params, servo, assessment, certificate, method, stages,
        judge.simulations + len(cases), time.perf_counter() - started, seed, cases, theta=_as_array(best),
    )  # fmt: skip


def servo_objective(goal: Goal) -> tuple[Score, str]:
    """The search score of ``goal`` for the PID/PI, LQR and 2-DOF families, and its description."""
    if goal.kind == "fast":
        return speed_score, SPEED_OBJECTIVE
    if goal.kind == "settling":
        return settling_objective(goal.target, score), goal.describe()
    return score, OBJECTIVE


def _margins_covered(
    judge: Judge, best: NDArray[np.float64], best_score: float, evaluations: int, stages: list[dict[str, Any]], started: float
) -> tuple[NDArray[np.float64], float]:
    """``best`` judged for margins on every scenario; where one outside the search's subset binds lower, it joins the
    subset and the design is polished again (at most twice; :meth:`tuner.design.margin_goal.MarginTerm.widen`)."""
    term = judge.margins
    for _ in range(2):
        if term is None or not term.widen(servo_laws(judge.family.servo_rows(best), judge.batch.sample_time)):
            break
        best_score = float(judge(best[None, :])[0])
        cand, sc = polish(judge, best, evaluations)
        if sc > best_score:
            best, best_score = cand, sc
        stages.append({"stage": "nelder-mead (margins on a widened subset)", "score": best_score,
                       "seconds": time.perf_counter() - started})  # fmt: skip
    return best, best_score


def _ranked(
    judge: Judge, top: NDArray[np.float64], scores: NDArray[np.float64], warm: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The screened candidates with the warm starts (judged on every scenario) among them, best first."""
    theta = np.vstack([warm, top])
    both = np.concatenate([judge(warm), scores])
    order = np.argsort(-both, kind="stable")
    return theta[order], both[order]


def _as_array(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(theta, dtype=float)


def _certificate(law: ServoGains | ModelFollowingGains, cases: list[Scenario], sample_time: float) -> dict[str, Any]:
    """Quadratic-stability certificate over the vertex polytope (:mod:`tuner.judge.certificate`).

    A 2-DOF law's certificate is its feedback loop's: the reference model is a fixed, stable,
    open-loop system feeding that loop (a cascade), so it adds no feedback to certify.
    """
    servo = law.feedback if isinstance(law, ModelFollowingGains) else law
    cert = certify(servo, [c.discrete(sample_time) for c in cases])
    result: dict[str, Any] = cert.as_dict()
    if isinstance(law, ModelFollowingGains) and cert.holds:
        result["covers"] = (
            "the feedback loop of the 2-DOF law (PID on the tracking error; the reference model and feedforward are a "
            "fixed stable open-loop system in cascade before it): " + result["covers"]
        )
    return result
