"""One unit of work: draw a chunk of scenarios and score every design on them (linear, noisy or nonlinear).

This is the function an engine ships to a worker. It keeps no trajectories: a chunk returns its
drawn parameters and the five step metrics of each (design, scenario) pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuner.judge.evaluator import Evaluation, ScenarioBatch, evaluate
from tuner.judge.feedforward import constant_profile
from tuner.sweep.plan import Design, Plan
from tuner.sweep.sampling import Draws, Space, draw, draw_at
from tuner.sweep.zoh import scenario_batch

__all__ = ["ChunkResult", "responses", "score", "simulate_chunk"]


@dataclass(frozen=True)
class ChunkResult:
    """Scenarios ``start .. stop - 1``: per design, the drawn parameters (n, 7) and the metrics (n, 5), and where the
    chunk judged them, its robustness requirements' values and relative margins (n, k) each
    (:meth:`tuner.sweep.robustness.RobustJudge.judge_batch`; None: the tally judges them itself)."""

    start: int
    stop: int
    params: tuple[NDArray[np.float64], ...]
    metrics: tuple[NDArray[np.float64], ...]
    robust: tuple[tuple[NDArray[np.float64], NDArray[np.float64]] | None, ...] | None = None


def _groups(designs: tuple[Design, ...]) -> dict[Space, list[int]]:
    """Designs that share a space share the draws and one batched evaluation."""
    groups: dict[Space, list[int]] = {}
    for i, d in enumerate(designs):
        groups.setdefault(d.space, []).append(i)
    return groups


def score(
    plan: Plan, members: list[Design], draws: Draws, *, trajectories: bool = False, batch: ScenarioBatch | None = None
) -> Evaluation:
    """The designs (all of one axis) on the draws: metrics (C, n, 5), and y, u (C, n, N) when ``trajectories``.

    The draws carry their spread already; the members' space gives the nominal model they scale. ``batch``: the
    draws discretised already (the linear path's, :func:`tuner.sweep.zoh.scenario_batch`), if the caller has it.
    """
    space = members[0].space
    req = members[0].requirements
    gains = np.stack([d.gains for d in members])
    if plan.nonlinear is not None:
        from tuner.sweep.nonlinear import simulate_nonlinear

        return simulate_nonlinear(plan, members, draws, trajectories=trajectories)
    if plan.noise is not None:
        if any(d.mpc is not None or d.robust is not None for d in members):
            return _mixed(plan, members, draws, trajectories)
        from tuner.sweep.noise import evaluate_noisy

        return evaluate_noisy(gains, draws, space, plan, req, trajectories=trajectories, profiles=profiles_of(members))
    if any(d.mpc is not None or d.robust is not None for d in members):
        return _mixed(plan, members, draws, trajectories)
    batch = batch if batch is not None else scenario_batch(draws, space, plan.sample_time)
    return evaluate(
        gains, batch, draws.step, req.horizon, req.settling_band, trajectories=trajectories, profiles=profiles_of(members)
    )


def _mixed(plan: Plan, members: list[Design], draws: Draws, trajectories: bool) -> Evaluation:
    """A linear path (noisy or not) with MPC members, merged in order.

    Without noise the MPC members go through their batched twin, with noise through
    :func:`tuner.sweep.mpc_law.evaluate_mpc_noisy`; the others through the evaluator or its noisy kernel.
    """
    from tuner.judge.mpc_twin import evaluate_mpc

    req = members[0].requirements
    space = members[0].space
    batch: ScenarioBatch | None = None if plan.noise is not None else scenario_batch(draws, space, plan.sample_time)
    parts: list[tuple[list[int], Evaluation]] = []
    mpc = [i for i, d in enumerate(members) if d.mpc is not None or d.robust is not None]
    for i in mpc:
        robust = members[i].robust
        if robust is not None:  # the robust-ff law's twin (the run refuses it on the noisy path)
            from tuner.judge.robust_ff_twin import evaluate_robust_ff, packed

            assert batch is not None
            parts.append(([i], evaluate_robust_ff(packed([robust], plan.sample_time), batch, draws.step, req.horizon,
                                                  req.settling_band, trajectories=trajectories)))  # fmt: skip
            continue  # one at a time: candidates of one twin call share a prediction delay
        law = members[i].mpc
        assert law is not None
        if batch is None:
            from tuner.sweep.mpc_law import evaluate_mpc_noisy

            ev: Evaluation = evaluate_mpc_noisy(law, draws, space, plan, req, trajectories=trajectories)
        else:
            ev = evaluate_mpc([law.matrices(plan.sample_time)], batch, draws.step, req.horizon, req.settling_band,
                              trajectories=trajectories)  # fmt: skip
        parts.append(([i], ev))
    rest = [i for i in range(len(members)) if i not in mpc]
    if rest:
        others = [members[i] for i in rest]
        gains = np.stack([d.gains for d in others])
        if batch is None:
            from tuner.sweep.noise import evaluate_noisy

            ev = evaluate_noisy(gains, draws, space, plan, req, trajectories=trajectories, profiles=profiles_of(others))
        else:
            ev = evaluate(gains, batch, draws.step, req.horizon, req.settling_band, trajectories=trajectories,
                          profiles=profiles_of(others))  # fmt: skip
        parts.append((rest, ev))
    order = np.argsort([i for idx, _ in parts for i in idx], kind="stable")
    metrics = np.concatenate([ev.metrics for _, ev in parts])[order]
    y = u = None
    if trajectories:
        y = np.concatenate([ev.y for _, ev in parts if ev.y is not None])[order]
        u = np.concatenate([ev.u for _, ev in parts if ev.u is not None])[order]
    return Evaluation(metrics, parts[0][1].t, y, u)


def profiles_of(members: list[Design]) -> NDArray[np.float64] | None:
    """The members' reference profiles (C, N, 3) for the evaluator, or None if none has one."""
    if all(d.profile is None for d in members):
        return None
    n = next(d.profile for d in members if d.profile is not None).shape[0]
    return np.stack([d.profile if d.profile is not None else constant_profile(n)[0] for d in members])


def simulate_chunk(plan: Plan, start: int, stop: int) -> ChunkResult:
    """Draw scenarios ``start .. stop - 1`` and score every design of ``plan`` on them.

    On the linear path the scenarios are discretised once for the step's simulation and for the robustness
    requirements (:mod:`tuner.sweep.robustness`), which are judged here, in the worker, too.
    """
    from tuner.sweep.robustness import robust_judge

    n = len(plan.designs)
    params: list[NDArray[np.float64]] = [np.empty(0)] * n
    metrics: list[NDArray[np.float64]] = [np.empty(0)] * n
    robust: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = [None] * n
    for space, idx in _groups(plan.designs).items():
        draws = draw(space, plan.seed, start, stop)
        members = [plan.designs[i] for i in idx]
        batch = None
        if plan.nonlinear is None and plan.noise is None and all(d.mpc is None for d in members):
            batch = scenario_batch(draws, space, plan.sample_time)
        m = score(plan, members, draws, batch=batch).metrics
        table = draws.table()
        for c, i in enumerate(idx):
            params[i] = table
            metrics[i] = m[c]
            judge = robust_judge(plan.designs[i], plan) if batch is not None else None
            if judge is not None and judge.tables is not None and batch is not None:
                robust[i] = judge.judge_batch(batch)
    return ChunkResult(start, stop, tuple(params), tuple(metrics), tuple(robust))


def responses(
    plan: Plan, design: int, indices: list[int]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], Draws]:
    """Re-simulate scenarios ``indices`` of one design with trajectories: t (N,), y (k, N), u (k, N) demand, and their draws.

    The scenarios are drawn again from the seed, so nothing is kept from the sweep itself.
    """
    d = plan.designs[design]
    draws = draw_at(d.space, plan.seed, np.asarray(indices, dtype=np.int64))
    ev = score(plan, [d], draws, trajectories=True)
    assert ev.y is not None and ev.u is not None
    return ev.t, ev.y[0], ev.u[0], draws
