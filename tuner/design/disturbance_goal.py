"""Disturbance-aware search (issue 19): the spec's torque-step requirements as one more relative-margin term of a score.

The verdict judges the push (:mod:`tuner.judge.disturbance`: peak deviation and recovery time after a step torque at
the plant input) on every scenario; a search that did not see it returned a design whose verdict was bound by it far
below its own score (the paper's yaw PI: searched to a spec margin of +81 %, judged +53.8 %, bound by the push's peak,
where a design of the same run's front judged +62.1 % and settled sooner). So every candidate a search judges on its
full batch (as :mod:`tuner.design.margin_goal`'s floors are) is also pushed, by the verdict's own compiled kernel
(:func:`tuner.judge.disturbance.reject_batch`), and the worst relative margin of the peak and the recovery over the
scenarios is folded into its score as one more requirement (:func:`tuner.design.margin_goal.fold`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plant.uncertainty import Scenario
from tuner.design.goal import Goal
from tuner.design.margin_goal import fold
from tuner.judge.disturbance import disturbance_gamma, reject_batch
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.spec import Requirements

__all__ = ["DISTURBANCE_NOTE", "DisturbanceTerm", "disturbance_term"]

DISTURBANCE_NOTE = (
    ", and the spec's torque step (tuner.design.disturbance_goal: its peak and recovery on every scenario) as one more"
)
"""What a design's ``method`` adds when its search saw the push."""

FloatArray = NDArray[np.float64]


@dataclass
class DisturbanceTerm:
    """The spec's torque step on a scenario batch, as one relative-margin term of a search's score (module docstring)."""

    req: Requirements
    batch: ScenarioBatch
    goal: Goal
    gd: FloatArray  #: (S, 3) the push's ZOH input vectors (:func:`tuner.judge.disturbance.disturbance_gamma`)
    dist: FloatArray  #: (S,) its size in plant-input units
    band: float  #: recovery band [rad] (yaw [rad/s])
    evaluations: int = 0  #: (candidate, scenario) pushes simulated

    def __call__(self, rows: FloatArray) -> FloatArray:
        """Each canonical row's (C, 6) worst relative margin of the push's peak and recovery over the batch: (C,)."""
        out = reject_batch(rows, self.batch, self.gd, self.dist, self.req.horizon, self.band)  # (C, S, 3)
        self.evaluations += out.shape[0] * out.shape[1]
        worst = np.full(rows.shape[0], np.inf)
        peak_limit, rec_limit = self.req.disturbance_peak_deg, self.req.disturbance_recovery
        if math.isfinite(peak_limit):
            peak = np.nan_to_num(np.degrees(out[..., 0]), nan=np.inf).max(axis=1)
            worst = np.minimum(worst, (peak_limit - peak) / peak_limit)
        if math.isfinite(rec_limit):
            rec = np.nan_to_num(out[..., 1], nan=np.inf).max(axis=1)
            worst = np.minimum(worst, (rec_limit - np.minimum(rec, 1e6)) / rec_limit)
        return np.asarray(np.maximum(worst, -10.0), dtype=np.float64)

    def combine(self, score: FloatArray, term: FloatArray, metrics: FloatArray) -> FloatArray:
        """The scores (C,) with ``term`` folded in as one more requirement (:func:`tuner.design.margin_goal.fold`)."""
        return fold(self.goal, self.req, score, term, metrics)


def disturbance_term(req: Requirements, cases: Sequence[Scenario], batch: ScenarioBatch, goal: Goal) -> DisturbanceTerm | None:
    """The push term of a search on ``cases`` (packed as ``batch``), or None when the spec asks for no push or limit."""
    if req.disturbance_torque <= 0 or not (math.isfinite(req.disturbance_peak_deg) or math.isfinite(req.disturbance_recovery)):
        return None
    per_torque = cases[0].torque_input
    if per_torque is None:
        return None
    gd = np.array([disturbance_gamma(c, batch.sample_time, batch.phi[i]) for i, c in enumerate(cases)])
    band = math.radians(req.disturbance_band_deg) if req.disturbance_band_deg > 0 else req.settling_band * req.step
    return DisturbanceTerm(req, batch, goal, gd, np.full(len(cases), req.disturbance_torque * per_torque), band)
