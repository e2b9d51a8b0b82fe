"""The interior of the uncertainty box: its continuous plants, seeded random draws of them, and the check a gain file claims.

The vertices of :func:`plant.uncertainty.scenarios` are the corners of a box: each model coefficient
(gain, damping, stiffness; yaw: gain, pole) on ``1 ± spread``, the actuator time constant between the
smallest and the largest of the set's (and the rig's nominal), and the discrete choices of model and
computational delay. A design can pass every corner and fail inside (issue 10: a 2-DOF variant passed
all 66 vertices and failed random interior plants with 13 % overshoot), so before a gain file claims a
pass :func:`interior_check` judges the design on :data:`INTERIOR_PLANTS` seeded random plants of the
box as well, through the same batched evaluator (an MPC through its exact compiled twin,
:func:`tuner.judge.mpc_twin.evaluate_mpc`, which agrees with OSQP to 1e-6).

A point of the box is ``(model, delay, x)`` with ``x`` in the unit cube, one coordinate per
coefficient and one for the actuator time constant: factor ``1 + spread (2 x - 1)``, time constant
``lo + x (hi - lo)`` [s]. Scenario batches are built in bulk by :func:`tuner.sweep.zoh.scenario_batch`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.models import TransferFunction
from plant.rig import Actuator, Rig
from plant.uncertainty import Robustness, Scenario, coefficient_names, robustness_for
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.judge.evaluator import ScenarioBatch, evaluate
from tuner.judge.metrics import METRICS
from tuner.judge.spec import Requirements
from tuner.judge.verdict import margins, passes
from tuner.sweep.sampling import Draws, Space
from tuner.sweep.zoh import scenario_batch

__all__ = ["INTERIOR_PLANTS", "INTERIOR_SEED", "Box", "InteriorCheck", "Points", "interior_check", "judge_points"]

INTERIOR_PLANTS = 1000
"""Random interior plants every claimed pass is checked on (issue 10: at least 1,000)."""

INTERIOR_SEED = 20261221
"""Seed of those plants: fixed, so that a gain file's interior check is the same on every machine and every run."""

Law = ServoGains | ModelFollowingGains | MpcGains | RobustFfGains


@dataclass(frozen=True)
class Points:
    """Points of a :class:`Box`: ``model`` index (n,), ``delay`` [samples] (n,), unit coordinates ``x`` (n, k + 1)."""

    model: NDArray[np.int64]
    delay: NDArray[np.int64]
    x: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.model.shape[0])

    def take(self, rows: NDArray[np.int64] | list[int]) -> Points:
        """Rows ``rows`` as points."""
        i = np.asarray(rows, dtype=np.int64)
        return Points(self.model[i], self.delay[i], self.x[i])


@dataclass(frozen=True)
class Box:
    """The continuous uncertainty box of one axis (module docstring)."""

    axis: str
    models: tuple[tuple[str, TransferFunction], ...]  #: the set's models the rig has, nominal model first
    coefficients: tuple[str, ...]  #: gain, damping, stiffness (yaw: gain, pole)
    spreads: tuple[float, ...]  #: judged relative half-range of each coefficient
    tau: tuple[float, float]  #: actuator time constant range [s]
    delays: tuple[int, ...]  #: computational delays [samples]
    actuator_gain: float  #: [N/PWM] (yaw [N m/PWM])

    @property
    def dim(self) -> int:
        """Continuous coordinates: the coefficients and the actuator time constant."""
        return len(self.coefficients) + 1

    def sample(self, n: int, seed: int) -> Points:
        """``n`` plants drawn uniformly (model, delay, every coordinate), reproducibly from ``seed``."""
        rng = np.random.default_rng(np.random.SeedSequence(seed))
        model = rng.integers(0, len(self.models), n)
        delay = np.asarray(self.delays, dtype=np.int64)[rng.integers(0, len(self.delays), n)]
        return Points(model.astype(np.int64), delay, rng.random((n, self.dim)))

    def factors(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Coefficient factors (n, k) and actuator time constants (n,) [s] of unit coordinates (n, k + 1)."""
        s = np.asarray(self.spreads)
        f = 1.0 + s[None, :] * (2.0 * x[:, :-1] - 1.0)
        lo, hi = self.tau
        return f, lo + x[:, -1] * (hi - lo)

    def batch(self, points: Points, sample_time: float) -> ScenarioBatch:
        """The points as one evaluator batch, in order (:func:`tuner.sweep.zoh.scenario_batch`, one model at a time)."""
        f, tau = self.factors(points.x)
        n = len(points)
        parts: list[tuple[NDArray[np.int64], ScenarioBatch]] = []
        for m, (name, tf) in enumerate(self.models):
            rows = np.flatnonzero(points.model == m)
            if rows.size == 0:
                continue
            gain, damping, stiffness = self._columns(f[rows])
            draws = Draws(rows.astype(np.int64), gain, damping, stiffness, np.ones(rows.size), tau[rows],
                          points.delay[rows], np.zeros(rows.size))  # fmt: skip
            space = Space(self.axis, name, tf, Actuator(self.actuator_gain, self.tau[0]), self.delays, 0.0, 0.0, "uniform")
            parts.append((rows, scenario_batch(draws, space, sample_time)))
        phi, gamma, cy, cd = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        delay = np.zeros(n, dtype=np.int64)
        for rows, b in parts:
            phi[rows], gamma[rows], cy[rows], cd[rows], delay[rows] = b.phi, b.gamma, b.cy, b.cd, b.delay
        return ScenarioBatch(phi, gamma, cy, cd, delay, sample_time)

    def _columns(self, f: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        if len(self.coefficients) == 2:  # gain, pole: the pole is the constant term, the sweep's stiffness column
            return f[:, 0], np.ones(f.shape[0]), f[:, 1]
        return f[:, 0], f[:, 1], f[:, 2]

    def scenario(self, points: Points, j: int) -> Scenario:
        """Point ``j`` as a :class:`plant.uncertainty.Scenario`, labelled with its coordinates."""
        f, tau = self.factors(points.x[j : j + 1])
        gain, damping, stiffness = (float(c[0]) for c in self._columns(f))
        name, tf = self.models[int(points.model[j])]
        plant = tf.scaled(gain, damping if tf.order == 2 else 1.0, stiffness)
        return Scenario(self.axis, name, plant, Actuator(self.actuator_gain, float(tau[0])), int(points.delay[j]),
                        f"interior {self.describe(points, j)}")  # fmt: skip

    def describe(self, points: Points, j: int) -> str:
        """Point ``j`` in words, e.g. ``identified gain x1.132 damping x0.917 stiffness x1.050 tau=0.1234s delay=1``."""
        f, tau = self.factors(points.x[j : j + 1])
        text = " ".join(f"{c} x{float(v):.3f}" for c, v in zip(self.coefficients, f[0], strict=True))
        return f"{self.models[int(points.model[j])][0]} {text} tau={float(tau[0]):.4f}s delay={int(points.delay[j])}"


def box(rig: Rig, axis: str, robustness: Robustness | None) -> Box:
    """The box whose corners are the vertices of :func:`plant.uncertainty.scenarios` (the same judged spreads).

    It is the spec's box: the actuator time constant spans the spec's ``actuator_tau`` and the delays are the spec's,
    also where the rig's nominal scenario (always judged) lies outside them."""
    rob = robustness_for(rig, axis, robustness)
    available = rig.axis_models(axis)
    nominal, _ = rig.nominal_model(axis)
    names = [nominal] + [m for m in rob.models if m != nominal]
    models = tuple((m, available[m]) for m in names if m in available)
    coefficients = coefficient_names(axis)
    act = rig.actuator(axis)
    taus = rob.actuator_tau
    delays = tuple(sorted(set(rob.delay)))
    return Box(axis, models, coefficients, tuple(float(getattr(rob, c)) for c in coefficients), (min(taus), max(taus)),
               delays, act.gain)  # fmt: skip


def judge_points(law: Law, bx: Box, req: Requirements, sample_time: float) -> Callable[[Points], NDArray[np.float64]]:
    """A function scoring plants of ``bx``: points -> metrics (n, 5) of ``law`` (the evaluator's; an MPC: its exact twin).

    The law is built once (an MPC's matrices take tens of ms), so the function can be called many times.
    """
    if isinstance(law, MpcGains):
        from tuner.judge.mpc_twin import evaluate_mpc

        built = law.matrices(sample_time)

        def mpc(points: Points) -> NDArray[np.float64]:
            batch = bx.batch(points, sample_time)
            ev = evaluate_mpc([built], batch, req.step, req.horizon, req.settling_band)
            return np.asarray(ev.metrics[0], dtype=np.float64)

        return mpc

    if isinstance(law, RobustFfGains):
        from tuner.judge.robust_ff_twin import evaluate_robust_ff, packed

        robust = packed([law], sample_time)

        def robust_ff(points: Points) -> NDArray[np.float64]:
            ev = evaluate_robust_ff(robust, bx.batch(points, sample_time), req.step, req.horizon, req.settling_band)
            return np.asarray(ev.metrics[0], dtype=np.float64)

        return robust_ff

    def servo(points: Points) -> NDArray[np.float64]:
        ev = evaluate([law], bx.batch(points, sample_time), req.step, req.horizon, req.settling_band)
        return np.asarray(ev.metrics[0], dtype=np.float64)

    return servo


@dataclass(frozen=True)
class InteriorCheck:
    """A design judged on random interior plants of its box: what a gain file's ``predicted.interior`` records."""

    plants: int
    seed: int
    passed: bool
    failures: int  #: plants that fail some requirement
    margin: float  #: the smallest relative spec margin over the plants and requirements
    binding: str  #: the requirement where it is smallest
    plant: str  #: the plant where it is smallest
    worst: dict[str, float]  #: worst value of each metric over the plants
    judged_by: str

    def as_dict(self) -> dict[str, Any]:
        """The gain file's block."""
        return {
            "plants": self.plants, "seed": self.seed, "pass": self.passed, "failures": self.failures,
            "margin": self.margin, "binding": {"requirement": self.binding, "plant": self.plant},
            "worst": self.worst, "judged_by": self.judged_by,
        }  # fmt: skip


def interior_check(
    law: Law, rig: Rig, axis: str, robustness: Robustness | None, req: Requirements,
    *, plants: int = INTERIOR_PLANTS, seed: int = INTERIOR_SEED, bx: Box | None = None,
) -> InteriorCheck:  # fmt: skip
    """Judge ``law`` on ``plants`` random plants of ``axis``'s box (seeded), every requirement of ``req``; ``bx`` the box
    if already built (:class:`tuner.design.problem.Problem`)."""
    bx = box(rig, axis, robustness) if bx is None else bx
    points = bx.sample(plants, seed)
    metrics = judge_points(law, bx, req, rig.sample_time)(points)
    mar = margins(metrics, req)
    j, r = np.unravel_index(int(np.argmin(np.nan_to_num(mar, nan=-np.inf))), mar.shape)
    ok = passes(metrics, req)
    judged_by = (
        "the MPC's exact compiled twin (tuner.judge.mpc_twin; it agrees with OSQP to 1e-6), not OSQP"
        if isinstance(law, MpcGains)
        else "the robust-ff law's compiled twin (tuner.judge.robust_ff_twin; it agrees with the runtime law to 1e-9)"
        if isinstance(law, RobustFfGains) else "the batched evaluator (tuner.judge.evaluator)"
    )  # fmt: skip
    return InteriorCheck(
        plants, seed, bool(ok.all()), int((~ok).sum()), float(mar[j, r]), METRICS[int(r)], bx.describe(points, int(j)),
        dict(zip(METRICS, (float(v) for v in np.where(np.isnan(metrics), np.inf, metrics).max(axis=0)), strict=True)), judged_by,
    )  # fmt: skip
