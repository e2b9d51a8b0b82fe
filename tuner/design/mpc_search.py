"""The MPC's robust tuning core: weights, horizon and observer noise, speed first, on the uncertainty set.

Parameters (a unit cube, log-scaled): ``q_v/q_y``, ``r_u``, ``r_du``, the horizon N, and the
observer's process noise ``sigma_u``, ``sigma_d``; ``q_y`` is fixed at :data:`Q_Y` (only the weights'
ratios shape the law). The observer's measurement noise is not searched: it is the IMU's, through the
complementary filter (:data:`SIGMA_Y`, :data:`SIGMA_YDOT`), so the observer cannot buy speed by
trusting the sensors more than they deserve (the issue's warning).

Objective, speed first: a candidate that meets every requirement on every scenario, with the
overshoot and steady-state-error limits tightened to :data:`OVERSHOOT_FLOOR` of the spec's (20 % margin:
8 % for the paper's 10 %), scores ``-worst settling time`` (the search's guarded settling,
:data:`tuner.design.search.SEARCH_BAND`); any other scores below -10 by its worst relative margin
(:func:`tuner.judge.verdict.margins`), so a failing search still ranks by how far it misses.
Search: scrambled Sobol screening on a subset of the scenarios, the best re-judged on all of them,
then Nelder-Mead on the full set from the best; the choice is re-checked with OSQP itself
(:func:`osqp_check`), exactly as :class:`runtime.mpc.MpcLaw` runs it, on every scenario. With the spec's
stability-margin floors, every candidate's unconstrained law is also judged on them
(:mod:`tuner.design.margin_goal`), and the screen keeps, of :data:`MARGIN_POOL` times its candidates, those
that meet them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from plant.errors import InputError
from plant.models import DiscretePlant
from plant.uncertainty import Scenario
from runtime.mpc import JUDGE_SETTINGS, MpcLaw
from runtime.mpc_model import MpcMatrices, MpcModel, MpcTuning, build
from tuner.design.goal import Goal
from tuner.design.margin_goal import MarginTerm, margin_term, stacked
from tuner.design.search import SEARCH_BAND
from tuner.design.sobol import scrambled_sobol
from tuner.judge.command_noise import command_noise
from tuner.judge.evaluator import ScenarioBatch, scenario_batch
from tuner.judge.linear_law import mpc_linear_law
from tuner.judge.metrics import step_metrics
from tuner.judge.mpc_twin import evaluate_mpc
from tuner.judge.spec import Requirements
from tuner.judge.verdict import margins, passes
from tuner.sweep.imu_noise import Noise

__all__ = [
    "BOUNDS",
    "OVERSHOOT_FLOOR",
    "Q_Y",
    "SIGMA_Y",
    "SIGMA_YDOT",
    "MpcChoice",
    "MpcJudge",
    "osqp_check",
    "search",
    "tuning_of",
]

Q_Y = 1e4
"""Weight on (y - r)^2 [PWM^2/rad^2]: 1 rad of error costs as much as 100 PWM of (u - u_s)^2 at r_u = 1."""

SIGMA_Y = 2e-3
"""Observer's measurement noise on y [rad]: the sweep's accelerometer noise (0.2 m/s^2, 0.02 rad of angle)
through the complementary filter (t_c = 0.5 s at 100 Hz: x sqrt((1 - a)/(1 + a)) = 0.1)."""

SIGMA_YDOT = 5e-3
"""Observer's measurement noise on ydot [rad/s]: the sweep's gyro noise (:func:`tuner.sweep.noise.default_noise`)."""

OVERSHOOT_FLOOR = 0.8
"""The search's overshoot and steady-state-error limits as a fraction of the spec's: a 20 % margin (8 % for a 10 %
overshoot limit, 0.4 % for 0.5 %). The steady-state error has the floor too: a slow disturbance estimate leaves
an offset that decays past the horizon's end, and a design on that edge failed its OSQP re-check."""

BOUNDS = np.array([
    [-4.0, 0.0],   # log10 q_v / q_y  [s^2]
    [-4.0, 0.0],   # log10 r_u
    [-4.0, 0.0],   # log10 r_du
    [15.0, 45.0],  # horizon N [samples], rounded
    [-1.0, 1.5],   # log10 sigma_u [PWM]
    [-2.0, 1.0],   # log10 sigma_d [PWM]
])  # fmt: skip
"""Search box of the six parameters (module docstring)."""


def tuning_of(theta: NDArray[np.float64]) -> MpcTuning:
    """The tuning of one parameter row (:data:`BOUNDS`' order)."""
    qv, ru, rdu, n, su, sd = (float(v) for v in theta)
    return MpcTuning(
        q_y=Q_Y, q_v=Q_Y * 10**qv, r_u=10**ru, r_du=10**rdu, horizon=round(n),
        sigma_y=SIGMA_Y, sigma_ydot=SIGMA_YDOT, sigma_u=10**su, sigma_d=10**sd,
    )  # fmt: skip


MARGIN_POOL = 4
"""With margin floors, the screen draws this many times its candidates and keeps those that meet the floors
(:meth:`tuner.design.margin_goal.MarginTerm.feasible_first`): the fastest of the box mostly miss them."""


@dataclass
class MpcJudge:
    """Scores parameter rows (module docstring) on a scenario batch through the batched twin, counting step responses."""

    model: MpcModel
    batch: ScenarioBatch
    req: Requirements
    u_max: float
    simulations: int = 0
    objective: Callable[[NDArray[np.float64], Requirements], NDArray[np.float64]] | None = None  #: None: :func:`speed_score`
    noise_plants: Sequence[DiscretePlant] = ()  #: the batch's plants, for the command-noise requirement (a quarter on a subset)
    margins: MarginTerm | None = None  #: the spec's margin floors (tuner.design.margin_goal), judged on every call
    noise: Noise | None = None  #: the rig's IMU for the command noise (tuner.sweep.imu_noise.noise_of); None: defaults

    def built(self, theta: NDArray[np.float64]) -> MpcMatrices | None:
        """The law of one row, or None if its weights have no Riccati or Kalman solution."""
        try:
            return build(self.model, tuning_of(theta), self.u_max, self.batch.sample_time)
        except InputError:
            return None

    def __call__(self, theta: NDArray[np.float64], batch: ScenarioBatch | None = None) -> NDArray[np.float64]:
        b = batch or self.batch
        laws = [self.built(row) for row in theta]
        ok = [i for i, m in enumerate(laws) if m is not None]
        built = [m for m in laws if m is not None]
        out = np.full(theta.shape[0], -1e9)
        if ok:
            ev = evaluate_mpc(built, b, self.req.step, self.req.horizon,
                              self.req.settling_band, guard=SEARCH_BAND)  # fmt: skip
            if self.objective is not None:  # robust or a settling target: the claim judges the command noise
                out[ok] = self.objective(ev.metrics, self.req)
            else:
                noise = None
                if self.noise_plants and math.isfinite(self.req.command_noise):
                    plants = self.noise_plants if batch is None else self.noise_plants[::4]  # the screen's subset: a quarter
                    noise = np.array([command_noise(m, plants, True, self.noise).max() for m in built])
                out[ok] = speed_score(ev.metrics, self.req, noise)
            self.simulations += len(ok) * len(b)
            if self.margins is not None:  # every candidate: its twin simulation costs far more than its margins
                linear = stacked([mpc_linear_law(m) for m in built])
                out[ok] = self.margins.combine(out[ok], self.margins(linear, out[ok]), ev.metrics)
        return out


def _tightened(req: Requirements) -> Requirements:
    return dataclasses.replace(
        req, overshoot=req.overshoot * OVERSHOOT_FLOOR, steady_state_error=req.steady_state_error * OVERSHOOT_FLOOR
    )


def speed_score(metrics: NDArray[np.float64], req: Requirements, noise: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Scores (C,) of metrics (C, S, 5): ``-worst settling [s]`` if every tightened requirement holds, else below -10.

    ``noise``: each candidate's worst command noise [PWM RMS] (:mod:`tuner.judge.command_noise`), held to the same
    floor of ``req.command_noise``; ``inf`` (an unstable loop) fails.
    """
    tight = _tightened(req)
    ok = passes(metrics, tight).all(axis=1)
    m = margins(metrics, tight)
    worst = np.where(np.isfinite(m), m, -10.0).min(axis=(1, 2))
    if noise is not None:
        limit = req.command_noise * OVERSHOOT_FLOOR
        ok &= noise <= limit
        worst = np.minimum(worst, np.where(np.isfinite(noise), (limit - noise) / limit, -10.0))
    settle = np.nan_to_num(metrics[..., 1], nan=1e3, posinf=1e3).max(axis=1)
    return np.asarray(np.where(ok, -settle, -10.0 + np.minimum(worst, 0.0) - 1e-3 * np.minimum(settle, 1e3)), dtype=np.float64)


@dataclass(frozen=True)
class MpcChoice:
    """The search's result: the tuning, its twin metrics (S, 5) on every scenario and the search's cost."""

    tuning: MpcTuning
    theta: NDArray[np.float64]
    metrics: NDArray[np.float64]
    passed: bool  #: every spec requirement (not the tightened ones) on every scenario
    simulations: int


def search(
    model: MpcModel, scenarios: Sequence[Scenario], req: Requirements, u_max: float, sample_time: float,
    *, n: int = 128, keep: int = 6, polish_evaluations: int = 80, seed: int = 0,
    objective: Callable[[NDArray[np.float64], Requirements], NDArray[np.float64]] | None = None,
    warm: Sequence[NDArray[np.float64]] = (), goal: Goal | None = None, noise: Noise | None = None,
) -> MpcChoice:  # fmt: skip
    """Speed-first MPC design on ``scenarios`` (the nominal first); ``sample_time`` the loop's Ts [s].

    ``objective`` replaces the speed-first score (:mod:`tuner.design.goal`: robust, or a settling target);
    ``warm`` are parameter rows of earlier designs, ranked with the screened ones (a front's neighbours); ``goal``
    the search's (None: speed first), for the spec's margin floors (:mod:`tuner.design.margin_goal`); ``noise`` the rig's
    IMU for the command-noise requirement (None: :func:`tuner.sweep.imu_noise.default_noise`).
    """
    batch = scenario_batch(scenarios, sample_time)
    subset = scenario_batch(list(scenarios)[::4], sample_time)
    judge = MpcJudge(model, batch, req, u_max, objective=objective, noise_plants=[s.discrete(sample_time) for s in scenarios],
                     margins=margin_term(req, batch, goal or Goal("fast"), mpc=True), noise=noise)  # fmt: skip
    lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
    drawn = n * (MARGIN_POOL if judge.margins is not None else 1)
    theta = lo + (hi - lo) * scrambled_sobol(len(BOUNDS), drawn, seed)
    if judge.margins is not None:  # the margin floors pre-screen a larger pool: the twin simulates the n that meet them
        pooled = [judge.built(row) for row in theta]
        ok = np.array([i for i, m in enumerate(pooled) if m is not None], dtype=np.int64)
        laws = stacked([mpc_linear_law(m) for m in pooled if m is not None])
        theta = theta[ok[judge.margins.feasible_first(laws, n)]]
    coarse = judge(theta, subset)
    top = theta[np.argsort(-coarse, kind="stable")[:keep]]
    fine = judge(top)
    if warm:
        top, fine = np.vstack([np.array(warm, dtype=float), top]), np.concatenate([judge(np.array(warm, dtype=float)), fine])
    best = top[int(np.argmax(fine))]

    def cost(x: NDArray[np.float64]) -> float:
        return -float(judge(np.clip(x, lo, hi)[None, :])[0])

    def nelder_mead(start: NDArray[np.float64], start_score: float) -> tuple[NDArray[np.float64], float]:
        res = scipy.optimize.minimize(cost, start, method="Nelder-Mead", options={
            "maxfev": polish_evaluations, "xatol": 1e-3, "fatol": 1e-4,
            "initial_simplex": np.vstack([start] + [start + e * 0.1 * (hi - lo) for e in np.eye(start.size)]),
        })  # fmt: skip
        return (np.clip(res.x, lo, hi), -float(res.fun)) if -res.fun >= start_score else (start, start_score)

    chosen, _ = nelder_mead(best, float(fine.max()))
    for _ in range(2):  # a scenario outside the margin term's subset binds lower: it joins, and the search polishes again
        last = judge.built(chosen)
        if judge.margins is None or last is None or not judge.margins.widen(stacked([mpc_linear_law(last)])):
            break
        chosen, _ = nelder_mead(chosen, float(judge(chosen[None, :])[0]))
    law = judge.built(chosen)
    assert law is not None  # it scored, so it built
    ev = evaluate_mpc([law], batch, req.step, req.horizon, req.settling_band)
    return MpcChoice(tuning_of(chosen), chosen, ev.metrics[0], bool(passes(ev.metrics[0], req).all()), judge.simulations)


def osqp_check(
    model: MpcModel,
    tuning: MpcTuning,
    scenarios: Sequence[Scenario],
    req: Requirements,
    u_max: float,
    sample_time: float,
    settings: dict[str, float | int | bool] | None = None,
) -> tuple[NDArray[np.float64], dict[str, int], NDArray[np.float64]]:
    """The law on OSQP itself, as the runtime runs it, on every scenario: ``(metrics (S, 5), fallback counts, solve µs)``.

    Each scenario is the sampled loop of the evaluator (ZOH plant with its actuator lag and delay,
    from rest, a step of ``req.step`` at t = 0) driven by :meth:`runtime.mpc.MpcLaw.step`. ``settings``
    overrides the runtime's OSQP settings (None: :data:`runtime.mpc.JUDGE_SETTINGS`, the runtime's without its
    wall-clock time limit, so that the verdict does not depend on the machine's load).
    """
    law = MpcLaw(model, tuning, u_max, sample_time, settings=dict(JUDGE_SETTINGS if settings is None else settings))
    n = round(req.horizon / sample_time) + 1
    t = np.arange(n) * sample_time
    out = np.empty((len(scenarios), 5))
    solve_us: list[float] = []
    for i, sc in enumerate(scenarios):
        d = sc.discrete(sample_time)
        law.reset()
        x = np.zeros(d.phi.shape[0])
        ys = np.empty(n)
        us = np.empty(n)
        for k in range(n):
            ys[k] = float(d.cy @ x)
            us[k] = law.step(ys[k], float(d.cd @ x), req.step).u
            if law.last.status != "interior":
                solve_us.append(law.last.solve_us)
            acting = us[k - d.delay] if k >= d.delay else 0.0
            x = d.phi @ x + d.gamma * acting
        out[i] = list(step_metrics(t, ys, us, req.step, req.settling_band).as_dict().values())
    return out, dict(law.counters), np.array(solve_us if solve_us else [math.nan])
