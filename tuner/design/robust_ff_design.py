"""Designing the robust-ff law of one axis for `tune design`: a feedback against the margin floors, then the worst-case LP.

Two stages, in that order, because the loop's robustness is the feedback's alone and the step's speed the
feedforward's (:mod:`runtime.robust_ff`):

1. **Feedback.** Scrambled-Sobol candidates of the MPC family's weights and observer noise
   (:data:`tuner.design.mpc_search.BOUNDS` without the horizon, the measurement noise the IMU's) are judged
   on every scenario, all at once, on what the feedback alone decides: the spec's stability-margin floors
   (:mod:`tuner.judge.margins`, the judge's implementation), the recommendation rule's disk-margin floor
   (:data:`tuner.design.recommend.DISK_MARGIN_FLOOR`), the command noise (:mod:`tuner.judge.command_noise`)
   and the torque step (:mod:`tuner.judge.disturbance`), each with the margin :data:`FLOOR_MARGIN` to spare.
   Of those that meet them all, the :data:`LP_CANDIDATES` with the highest worst-case crossover frequency
   (the fastest correction of a model error) go on.
2. **Feedforward.** For each, the worst-case linear program of :mod:`tuner.design.robust_ff_lp` finds the
   smallest settling index that every scenario meets with the margin :data:`tuner.design.robust_ff_lp.MARGIN`
   on every bound; the candidate with the smallest wins (ties: the larger margin).

The goals of `tune design` (:mod:`tuner.design.goal`): ``fast`` (this family's default) is the above;
``settling`` (a target T) takes the settling index ``max(k*, T/Ts)`` and the program's largest margin there;
``robust`` takes the table's last sample as the settling index, with the program's largest margin.
The chosen law is then assessed by the judge (:func:`tuner.judge.assess.assess_on`, the twin of
:mod:`tuner.judge.robust_ff_twin`) like every family's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from plant.errors import InputError
from plant.rig import Rig
from plant.uncertainty import Scenario, scenarios
from runtime.mpc_model import MpcMatrices, MpcModel, MpcTuning, build
from runtime.robust_ff import RobustFfGains
from tuner.design.goal import Goal, goal_for
from tuner.design.margin_goal import FLOORS, stacked
from tuner.design.mpc_search import BOUNDS, Q_Y, SIGMA_Y, SIGMA_YDOT
from tuner.design.problem import Problem
from tuner.design.recommend import DISK_MARGIN_FLOOR
from tuner.design.robust_ff_lp import LENGTH, FeedforwardLp, _Program, linear_maps, worst_case_feedforward
from tuner.design.sobol import scrambled_sobol
from tuner.design.tuned import Design
from tuner.gainfile_robust_ff import robust_ff_record
from tuner.judge.assess import assess_on
from tuner.judge.command_noise import command_noise
from tuner.judge.disturbance import input_per_torque, reject
from tuner.judge.evaluator import scenario_batch
from tuner.judge.linear_law import mpc_linear_law
from tuner.judge.margins import Plants, closed_poles, margins_of
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.spec import Requirements, Spec
from tuner.sweep.imu_noise import Noise, noise_of

__all__ = ["CANDIDATES", "FLOOR_MARGIN", "LP_CANDIDATES", "check_axis", "design_robust_ff", "feedback_of"]

FloatArray = NDArray[np.float64]

CANDIDATES = 128
"""Scrambled-Sobol feedback candidates (stage 1); each costs its margins on every scenario (about 10 ms)."""

LP_CANDIDATES = 3
"""Nelder-Mead starts of stage 1 (the best screened feedbacks); their results go to the worst-case program (stage 2)
fastest first (by crossover frequency), the next only if the first gets no table."""

FLOOR_MARGIN = 0.12
"""Relative margin every feedback floor keeps (the rule's 10 % spec margin, plus 2 % for the interior plants)."""

SLOWEST_POLE = 0.985
"""Largest closed-loop pole modulus [per sample] a feedback may have on any scenario: a time constant of 0.66 s, so
that the offset a model error leaves (the disturbance estimate's slow mode) is gone, to a thousandth, before the
steady-state error's window of the 5 s horizon."""

POLISH_EVALUATIONS = 50
"""Nelder-Mead evaluations of the feedback score from each of the best screened feedbacks."""

POLISH_SCENARIOS = 1000
"""Scenarios the Nelder-Mead polish judges (those closest to binding at its start; its result is re-judged on all):
all of them, since a polish on the 12 closest to binding ended, on the paper's pitch, where another scenario fails."""

FEEDBACK_BOUNDS = np.delete(BOUNDS, 3, axis=0)
"""log10 q_v/q_y, log10 r_u, log10 r_du, log10 sigma_u, log10 sigma_d: the MPC search's box without its horizon."""

NOT_CERTIFIED = (
    "no quadratic-stability certificate: the law has an observer and a feedforward table, which "
    "tuner.judge.certificate does not cover; its robustness is the judged verdict on every scenario"
)


def check_axis(axis: str) -> None:
    """Refuse an axis the family does not cover (InputError): the yaw rate's observer law is not supported."""
    if axis == "yaw":
        raise InputError(
            "option", "--controller", "robust-ff",
            "pitch or roll for robust-ff (its feedback is the MPC family's, not supported on the yaw rate: use pi)",
        )  # fmt: skip


def feedback_of(theta: FloatArray) -> MpcTuning:
    """The feedback tuning of one parameter row (:data:`FEEDBACK_BOUNDS`' order); the horizon is unused (1)."""
    qv, ru, rdu, su, sd = (float(v) for v in theta)
    return MpcTuning(q_y=Q_Y, q_v=Q_Y * 10**qv, r_u=10**ru, r_du=10**rdu, horizon=1,
                     sigma_y=SIGMA_Y, sigma_ydot=SIGMA_YDOT, sigma_u=10**su, sigma_d=10**sd)  # fmt: skip


def _floors(req: Requirements) -> dict[str, float]:
    """Each margin floor the feedback must meet: the spec's, and the rule's disk margin where it is higher."""
    out = {n: float(getattr(req, n)) for n in FLOORS if getattr(req, n) > 0}
    out["disk_margin"] = max(out.get("disk_margin", 0.0), DISK_MARGIN_FLOOR)
    return out


def _feedback_score(
    built: Sequence[MpcMatrices | None], plants: Plants, floors: dict[str, float]
) -> tuple[FloatArray, FloatArray]:
    """Scores (C,) of built feedbacks and, per scenario, how close each is to binding (C, S; lower binds first).

    The score is the worst crossover [rad/s] if every floor holds with :data:`FLOOR_MARGIN` and the slowest
    closed-loop pole is within :data:`SLOWEST_POLE` on every scenario, else below -100 by the worst relative
    shortfall (a search that has not met the floors yet is led toward them)."""
    ok = [i for i, m in enumerate(built) if m is not None]
    score = np.full(len(built), -1e3)
    binding = np.zeros((len(built), len(plants.delay)))
    if not ok:
        return score, binding
    laws = stacked([m for m in (mpc_linear_law(b) for b in built if b is not None)])
    lm = margins_of(laws, plants)
    rho = np.abs(closed_poles(laws, plants)).max(axis=-1)
    rel = [(lm.value(name) - f * (1.0 + FLOOR_MARGIN)) / f for name, f in floors.items()]
    rel.append((SLOWEST_POLE - rho) / (1.0 - SLOWEST_POLE))
    per_scenario = np.min(np.stack(rel), axis=0)  # (C, S)
    worst = per_scenario.min(axis=1)
    cross = np.nan_to_num(lm.phase_freq, nan=0.0)
    feasible = (worst >= 0.0) & lm.stable.all(axis=1)
    score[ok] = np.where(feasible, cross.min(axis=1), -100.0 + np.maximum(worst, -50.0))
    binding[ok] = np.minimum(per_scenario, 0.0) + cross / max(float(cross.max()), 1e-9) * 1e-3 + per_scenario * 1e-3
    return score, binding


def _screen(
    model: MpcModel, cases: Sequence[Scenario], req: Requirements, u_max: float, ts: float, n: int, seed: int,
    per_torque: float, warm: Sequence[FloatArray] = (), noise: Noise | None = None,
) -> list[tuple[FloatArray, MpcMatrices, float]]:  # fmt: skip
    """Stage 1: the feedbacks meeting every floor, as (theta, matrices, crossover [rad/s]), fastest first.

    Scrambled Sobol on :data:`FEEDBACK_BOUNDS` judged on every scenario, then Nelder-Mead
    (:data:`POLISH_EVALUATIONS`) from each of the :data:`LP_CANDIDATES` best on :func:`_feedback_score`, on the
    :data:`POLISH_SCENARIOS` scenarios closest to binding for that start; each result is re-judged on every
    scenario, and the command noise and the torque step are judged last.
    """
    lo, hi = FEEDBACK_BOUNDS[:, 0], FEEDBACK_BOUNDS[:, 1]
    theta = np.vstack([lo + (hi - lo) * scrambled_sobol(len(FEEDBACK_BOUNDS), n, seed), *(np.atleast_2d(w) for w in warm)])
    plants = Plants.of(scenario_batch(list(cases), ts))
    floors = _floors(req)

    def built(rows: FloatArray) -> list[MpcMatrices | None]:
        out: list[MpcMatrices | None] = []
        for row in rows:
            try:
                out.append(build(model, feedback_of(np.clip(row, lo, hi)), u_max, ts))
            except InputError:
                out.append(None)
        return out

    first, binding = _feedback_score(built(theta), plants, floors)
    polished: list[tuple[FloatArray, float]] = []
    for i in np.argsort(-first, kind="stable")[:LP_CANDIDATES]:
        closest = np.argsort(binding[i], kind="stable")[:POLISH_SCENARIOS]
        subset = plants if len(cases) <= POLISH_SCENARIOS else plants.take(closest)
        res = scipy.optimize.minimize(
            lambda x, sub=subset: -float(_feedback_score(built(x[None, :]), sub, floors)[0][0]), theta[i],
            method="Nelder-Mead",
            options={"maxfev": POLISH_EVALUATIONS, "xatol": 1e-3, "fatol": 1e-3,
                     "initial_simplex": np.vstack([theta[i]] + [theta[i] + e * 0.05 * (hi - lo) for e in np.eye(lo.size)])},
        )  # fmt: skip
        row = np.clip(res.x, lo, hi) if -res.fun >= first[i] else theta[i]
        polished.append((row, float(_feedback_score(built(row[None, :]), plants, floors)[0][0])))
    discrete = [c.discrete(ts) for c in cases]
    out = []
    for row, score in sorted(polished, key=lambda p: -p[1]):
        m = built(row[None, :])[0]
        if score < 0.0 or m is None:
            continue
        noise_limit = req.command_noise * (1.0 - FLOOR_MARGIN)
        if math.isfinite(noise_limit) and command_noise(m, discrete, cases[0].axis != "yaw", noise).max() > noise_limit:
            continue
        if req.disturbance_torque > 0 and not _rejects(m, cases, req, ts, per_torque):
            continue
        out.append((row, m, score))
    return out


def _rejects(m: MpcMatrices, cases: Sequence[Scenario], req: Requirements, ts: float, per_torque: float) -> bool:
    """Whether the torque step of the spec is rejected within its limits with :data:`FLOOR_MARGIN` to spare."""
    from runtime.mpc import MpcGains

    band = math.radians(req.disturbance_band_deg) if req.disturbance_band_deg > 0 else req.settling_band * req.step
    resp = reject(MpcGains(m.model, m.tuning, m.u_max), list(cases), ts, req.disturbance_torque, per_torque, band,
                  req.horizon)  # fmt: skip
    keep = 1.0 - FLOOR_MARGIN
    peak_ok = np.degrees(resp.peak).max() <= req.disturbance_peak_deg * keep if math.isfinite(req.disturbance_peak_deg) else True
    rec_ok = resp.recovery.max() < req.disturbance_recovery * keep if math.isfinite(req.disturbance_recovery) else True
    return bool(peak_ok and rec_ok)


def _feedforward(m: MpcMatrices, batch: Any, req: Requirements, u_max: float, aim: Goal, ts: float) -> FeedforwardLp | None:
    """Stage 2 for one feedback, for the goal ``aim`` (module docstring)."""
    maps = linear_maps(m, batch, req, LENGTH)
    fast = worst_case_feedforward(m, batch, req, u_max, maps=maps)
    if fast is None or aim.kind == "fast":
        return fast
    k = LENGTH if aim.kind == "robust" else max(fast.settling_index, min(LENGTH, math.floor(aim.target / ts + 1e-9)))
    program = _Program(maps, m, req, u_max)
    got = program.solve(k)
    if got is None:
        return fast
    return FeedforwardLp(got[0], k, got[1], fast.solves + program.solves, program.rows)


def design_robust_ff(
    rig: Rig, spec: Spec, axis: str, *, seed: int = 0, nominal_only: bool = False, progress: Callable[[str], None] | None = None,
    goal: Goal | None = None, effort: float = 1.0, warm: Sequence[np.ndarray] = (), extra: Sequence[Scenario] = (),
    problem: Problem | None = None,
) -> Design:  # fmt: skip
    """Tune the robust-ff law of ``axis`` (pitch or roll) of ``rig`` against ``spec`` over its uncertainty set (and ``extra``).

    ``goal``: module docstring; ``effort`` scales the feedback screen (:data:`CANDIDATES`); ``warm`` (earlier designs'
    feedback rows) join the screen's candidates; ``problem``: the job's scenario sets, built once
    (:class:`tuner.design.problem.Problem`; None: built here).
    """
    check_axis(axis)
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    req = spec.requirements(axis)
    ts = rig.sample_time
    cases = (problem.scenarios(axis) if problem is not None else scenarios(rig, axis, spec.robustness)) + list(extra)
    searched = cases[:1] if nominal_only else cases
    model = prediction_model(rig, axis)
    aim = goal_for("robust-ff", goal)
    n = max(16, round(CANDIDATES * effort))
    say(f"{axis} robust-ff: screening {n} feedbacks against the margin floors, command noise and the torque step")
    per_torque = input_per_torque(rig, axis)
    rows = [np.asarray(w, dtype=np.float64) for w in warm if len(w) == len(FEEDBACK_BOUNDS)]
    pool = _screen(model, searched, req, rig.u_max, ts, n, seed, per_torque, rows, noise_of(rig))
    stages: list[dict[str, Any]] = [{"stage": "feedback screen (margins, noise, torque step)", "kept": len(pool),
                                     "seconds": round(time.perf_counter() - started, 3)}]  # fmt: skip
    if not pool:  # nothing meets the floors: the most robust of the box, judged and reported failing as it is
        theta = np.mean(FEEDBACK_BOUNDS, axis=1)
        pool = [(theta, build(model, feedback_of(theta), rig.u_max, ts), math.nan)]
    say(f"{axis} robust-ff: the worst-case feedforward LP on {len(searched)} scenarios for {len(pool)} feedbacks")
    batch = scenario_batch(list(searched), ts)
    results = []
    lps = 0
    for row, m, _ in pool:
        lp = _feedforward(m, batch, req, rig.u_max, aim, ts)
        if lp is not None:
            results.append((row, m, lp))
            lps += lp.solves
            break
    if results:
        row, m, lp = min(results, key=lambda r: (r[2].settling_index, -r[2].margin))
        table = lp.table
    else:  # no table keeps the margin: the model inverse of the reference's final value, judged as it is
        row, m, _ = pool[0]
        lp = None
        table = np.full(LENGTH, m.inv_gain)
    stages.append({"stage": "worst-case feedforward LP (HiGHS)", "passed": lp is not None,
                   "linear_programs": lps, "seconds": round(time.perf_counter() - started, 3)})  # fmt: skip
    law = RobustFfGains(model, feedback_of(row), rig.u_max, tuple(float(v) for v in table))
    assessment = assess_on(law, cases, req, ts, trajectories=True, rig=rig)
    searched_on = f"{len(searched)} scenarios" + (" (the nominal model only: --nominal)" if nominal_only else "")
    lp_note = "no table kept the margin: the model inverse"
    if lp is not None:
        lp_note = (f"settling index k* = {lp.settling_index} samples with a margin tau = {lp.margin:.3f} on every bound "
                   f"({lp.rows} rows in the last program)")  # fmt: skip
    method = (
        f"{n} scrambled-Sobol feedbacks (seed {seed}) of the MPC family's LQR weights and observer process noise, kept "
        f"if they meet the margin floors ({', '.join(f'{k} >= {v:g}' for k, v in _floors(req).items())}), the command "
        f"noise and the torque step with {FLOOR_MARGIN:.0%} to spare on {searched_on}; the {len(pool)} fastest by "
        f"crossover frequency each given the worst-case feedforward table of {LENGTH} samples by a linear program over "
        f"every scenario (tuner.design.robust_ff_lp; {lp_note}); objective: {aim.describe()}"
    )
    parameters = {"certificate_note": NOT_CERTIFIED,
                  "feedforward_lp": None if lp is None else {"settling_index": lp.settling_index, "margin": lp.margin,
                                                             "linear_programs": lps, "rows": lp.rows}}  # fmt: skip
    certificate = {"holds": False, "rho": None, "decay_rate": None, "vertices": len(cases), "max_vertex_radius": None,
                   "solver": None, "covers": NOT_CERTIFIED}  # fmt: skip
    del m
    return Design(
        axis, "robust-ff", robust_ff_record(law), parameters, law, assessment, certificate, method, stages,
        len(results) * (LENGTH + 1) * len(searched) + len(cases), time.perf_counter() - started, seed, cases,
        theta=np.asarray(row, dtype=np.float64),
    )  # fmt: skip
