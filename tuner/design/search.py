"""The global and local search stages: Sobol screening through the batched evaluator, then derivative-free polish.

Screening draws ``n`` scrambled-Sobol points (seeded) in the family's unit cube, evaluates them all
on a subset of the scenarios (every fourth, the nominal first), and re-evaluates the best ``keep``
on the full uncertainty set. The polish is Nelder-Mead in the unit cube on the exact judge, from several starts in
lockstep (:mod:`tuner.design.nelder_mead`: each step of every start in one batched call)
(:func:`tuner.design.objective.score` of the sampled-loop simulation of every scenario); for the LQR
families this is the refinement through the Riccati map.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuner.design import nelder_mead
from tuner.design.disturbance_goal import DisturbanceTerm
from tuner.design.families import Family
from tuner.design.margin_goal import MarginTerm, servo_laws
from tuner.design.objective import OVERSHOOT_FLOOR, score
from tuner.design.sobol import scrambled_sobol
from tuner.judge.evaluator import ScenarioBatch, evaluate
from tuner.judge.loop_stability import command_noise_batch
from tuner.judge.spec import Requirements
from tuner.sweep.imu_noise import Noise, default_noise

__all__ = ["SEARCH_BAND", "Judge", "polish", "polish_all", "screen"]

SEARCH_BAND = 0.9
"""The guard of the search's settling time: turning points after settling must stay within this fraction of the band.

Settling time is discontinuous where the response's peak touches the band edge: a peak at 4.99 %
settles at the first entry into ±5 %, one at 5.01 % a whole oscillation later. Left to itself the
optimiser parks the peak on that edge, where the vertex scenarios pass but a plant a fraction of a
per cent away from a vertex does not. The search judges settling by
:func:`tuner.judge.metrics.guarded_settling`: the approach on the spec's band, but a response whose
peak or trough after settling lies beyond ±4.5 % (for ±5 %) settles only when it is inside ±4.5 %
for good. That keeps the peaks of the chosen design clear of the edge without charging the
approach for the narrower band; gain files and tables report the plain settling time.
"""


@dataclass
class Judge:
    """Scores parameter rows of one family on a scenario batch, counting simulated step responses."""

    family: Family
    batch: ScenarioBatch
    req: Requirements
    simulations: int = 0
    objective: Callable[[NDArray[np.float64], Requirements], NDArray[np.float64]] = score
    stability: float | None = None  #: speed-first only: the filter's t_c [s] for the stability and command-noise check
    margins: MarginTerm | None = None  #: the spec's margin floors, judged on the full batch only (tuner.design.margin_goal)
    disturbance: DisturbanceTerm | None = None  #: the spec's torque step, on the full batch only (disturbance_goal)
    noise: Noise | None = None  #: the rig's IMU for the command-noise check (tuner.sweep.imu_noise.noise_of); None: defaults

    def __call__(self, theta: NDArray[np.float64], batch: ScenarioBatch | None = None) -> NDArray[np.float64]:
        b = batch or self.batch
        rows = self.family.servo_rows(theta)
        ok = np.all(np.isfinite(rows), axis=1)
        out = np.full(rows.shape[0], -1e9)
        if ok.any():
            n = round(self.req.horizon / b.sample_time) + 1
            prof = self.family.profiles(np.atleast_2d(theta)[ok], n)
            ev = evaluate(rows[ok], b, self.req.step, self.req.horizon, self.req.settling_band, guard=SEARCH_BAND, profiles=prof)
            out[ok] = self.objective(ev.metrics, self.req)
            self.simulations += int(ok.sum()) * len(b)
            if self.margins is not None and b is self.batch:  # the candidates kept after screening, every polish step
                laws = servo_laws(rows[ok], b.sample_time)
                out[ok] = self.margins.combine(out[ok], self.margins(laws, out[ok]), ev.metrics)
            if self.disturbance is not None and b is self.batch:
                out[ok] = self.disturbance.combine(out[ok], self.disturbance(rows[ok]), ev.metrics)
        if self.stability is not None:
            # A speed-first score above 1 meets every requirement; it must also be a stable loop with the filter in it
            # (a finite horizon hides a slowly growing oscillation) whose command noise is within the floor of its
            # limit (tuner.judge.command_noise), else it ranks below every feasible one by how far it misses.
            feasible = np.flatnonzero(out > 1.0)
            if feasible.size:
                nz = self.noise or default_noise()
                var = ((nz.imu.accel / nz.gravity) ** 2, nz.imu.gyro**2)
                rms = command_noise_batch(rows[feasible], b, var, self.stability, angle=self.family.axis != "yaw").max(axis=1)
                limit = self.req.command_noise * (1.0 - OVERSHOOT_FLOOR)  # inf: stability alone
                miss = np.where(np.isfinite(rms), (rms - limit) / limit if np.isfinite(limit) else -1.0, 1.0)
                out[feasible] = np.where(miss <= 0.0, out[feasible], -np.minimum(miss, 1.0) - 1e-6)
        return out


def screen(judge: Judge, subset: ScenarioBatch, n: int, keep: int, seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Global stage: the best ``keep`` of ``n`` Sobol candidates, as (theta (keep, dim), score (keep,)) best first."""
    theta = judge.family.from_unit(scrambled_sobol(judge.family.dim, n, seed))  # scipy's qmc.Sobol points
    coarse = judge(theta, subset)
    top = np.argsort(-coarse, kind="stable")[:keep]
    fine = judge(theta[top])
    order = np.argsort(-fine, kind="stable")
    return theta[top][order], fine[order]


def polish(judge: Judge, theta0: NDArray[np.float64], max_evaluations: int) -> tuple[NDArray[np.float64], float]:
    """Local stage: Nelder-Mead on the exact judge from ``theta0``, inside the family's bounds."""
    return polish_all(judge, theta0[None, :], max_evaluations)[0]


def polish_all(judge: Judge, starts: NDArray[np.float64], max_evaluations: int) -> list[tuple[NDArray[np.float64], float]]:
    """:func:`polish` from each row of ``starts``, the starts in lockstep (:func:`tuner.design.nelder_mead.minimize`):
    each step's points of every start judged in one call of the judge, the same result as one start after the other."""
    fam = judge.family

    def cost(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return -judge(fam.from_unit(np.clip(x, 0.0, 1.0)))

    simplices = [_simplex(np.clip(fam.to_unit(t), 0.0, 1.0), 0.05) for t in np.atleast_2d(starts)]
    runs = nelder_mead.minimize(cost, simplices, max_evaluations, xatol=1e-4, fatol=1e-5)
    return [(fam.from_unit(np.clip(x, 0.0, 1.0)), -fun) for x, fun in runs]


def _simplex(x0: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    pts = [x0]
    for i in range(x0.shape[0]):
        p = x0.copy()
        p[i] = p[i] + step if p[i] + step <= 1.0 else p[i] - step
        pts.append(p)
    return np.array(pts)
