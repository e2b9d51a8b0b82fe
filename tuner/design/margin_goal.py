"""Margin-aware search (issue 11): the spec's stability-margin floors as relative-margin terms of a search's score.

The final verdict judges the gain margin (the smaller of up and down), phase, delay and disk margins of
the sampled loop broken at the actuator input on every scenario (:mod:`tuner.judge.margins`,
:mod:`tuner.judge.robust_verdict`), each floor ``f`` as the relative margin ``(value - f) / f``. A search
that sees only the step drives the bandwidth to the edge of the worst vertex and fails them there. So
every candidate a search judges on its full scenario batch (the kept candidates after screening, every
Nelder-Mead evaluation; not the thousands of the coarse screen) also gets the same relative margins,
worst over the scenarios that bind, folded into its score as one more requirement (:meth:`MarginTerm.combine`).

- **Which scenarios.** The margins' worst scenarios are few and nearly the same for every candidate
  (largest gain, slowest actuator, one more sample of delay). At its first call the term judges the few
  best candidates (by the step score) on every scenario and keeps, per floor, each one's
  :data:`PER_FLOOR` worst (:meth:`MarginTerm.select`); after the search, :meth:`MarginTerm.widen` judges
  the chosen design on every scenario and adds any scenario outside the subset that binds lower, and the
  search polishes again. The final verdict is the judge's, on every scenario.
- **How.** By the judge's own implementation (:func:`tuner.judge.margins.margins_of`, the kernel of
  :mod:`tuner.judge.loop_frequency`: its grid, crossings refined on the exact response) for every
  (candidate, scenario) pair at once, stability included (an unstable loop has every margin 0). The term's
  margins are the verdict's, to rounding; :data:`GUARD` is kept as a margin to spare on every floor.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tuner.design.goal import Goal
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.linear_law import LinearLaw
from tuner.judge.margins import Plants, margins_of
from tuner.judge.robust_verdict import NOMINAL_FLOORS
from tuner.judge.spec import Requirements

__all__ = ["FLOORS", "GUARD", "MARGINS_NOTE", "MarginTerm", "fold", "margin_term", "servo_laws", "stacked"]

FloatArray = NDArray[np.float64]

FLOORS = ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin", *NOMINAL_FLOORS)
"""The margin floors of a spec (:class:`tuner.judge.spec.Requirements`) the search sees; 0 is no floor. The nominal
ones (:data:`tuner.judge.robust_verdict.NOMINAL_FLOORS`) on the batch's first scenario only, the nominal one."""

GUARD = 0.01
"""Relative margin the search keeps on every floor. It covered the interpolation error of the search's own grid
(under 0.2 %) when the search had one; its margins are now the judge's, and 1 % is kept so that the designs the
searches return do not move with that change (docs/decisions.md, "Issue 11: one margins implementation")."""

MARGINS_NOTE = (
    ", with the spec's stability-margin floors as one more requirement (tuner.design.margin_goal: gain, phase, delay and "
    "disk margins of the sampled loop on the scenarios where they bind, re-checked on every scenario)"
)
"""What a design's ``method`` adds when its search saw the margin floors."""

PROBES = 4
"""Candidates (the best by the step score at the term's first call) judged on every scenario to choose its subset."""

PER_FLOOR = 2
"""Worst scenarios per floor and probe kept in the subset."""


def servo_laws(rows: FloatArray, sample_time: float) -> LinearLaw:
    """The linear laws (:func:`tuner.judge.linear_law.servo_linear_law`) of canonical rows (C, 6), stacked on axis 0."""
    ts = sample_time
    ky, ki, kd, tf = rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]
    a = tf / (tf + ts)
    kit, kdd = ki * ts, (1.0 - a) * kd
    c = rows.shape[0]
    am = np.zeros((c, 2, 2))
    am[:, 0, 0], am[:, 1, 1] = 1.0, a
    bm = np.zeros((c, 2, 2))
    bm[:, 0, 0], bm[:, 1, 1] = -kit, -kdd
    return LinearLaw(am, bm, np.stack((np.ones(c), a), axis=1), np.stack((-(ky + kit), -kdd), axis=1))


def stacked(laws: Sequence[LinearLaw]) -> LinearLaw:
    """Linear laws of one shape (an MPC's for one prediction model) stacked on axis 0."""
    return LinearLaw(*(np.stack([law[i] for law in laws]) for i in range(4)))


@dataclass
class MarginTerm:
    """The spec's margin floors on a scenario batch, as one relative-margin term of a search's score (module docstring).

    ``goal`` is the search's (:class:`tuner.design.goal.Goal`), ``mpc`` whether its fast score is the MPC's
    (:func:`tuner.design.mpc_search.speed_score`), which :meth:`combine` needs to fold the term in.
    """

    req: Requirements
    batch: ScenarioBatch
    goal: Goal
    mpc: bool = False
    subset: NDArray[np.int64] | None = None  #: the scenarios judged (indices into ``batch``); chosen at the first call
    evaluations: int = 0  #: (candidate, scenario) margin evaluations
    _plants: Plants = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._plants = Plants.of(self.batch)

    def floors(self) -> dict[str, float]:
        """The active floors by name."""
        return {n: float(getattr(self.req, n)) for n in FLOORS if getattr(self.req, n) > 0}

    def relative(self, law: LinearLaw, idx: NDArray[np.int64]) -> FloatArray:
        """Relative margins (C, S', F) of stacked laws on the scenarios ``idx``: ``(value - floor) / floor``; -1 unstable."""
        self.evaluations += law.a.shape[0] * idx.size
        m = margins_of(law, self._plants.take(idx))
        nominal = idx == 0
        cols = [
            np.where(nominal if n in NOMINAL_FLOORS else True, np.where(m.stable, (m.value(NOMINAL_FLOORS.get(n, n)) - f) / f,
                                                                         -1.0), np.inf)
            for n, f in self.floors().items()
        ]  # fmt: skip
        return np.stack(cols, axis=-1)

    def select(self, law: LinearLaw, step_score: FloatArray) -> None:
        """Choose the subset: per floor, the :data:`PER_FLOOR` worst scenarios of each of the best :data:`PROBES` laws."""
        best = np.argsort(-step_score, kind="stable")[:PROBES]
        rel = self.relative(LinearLaw(*(x[best] for x in law)), np.arange(len(self.batch)))  # (P, S, F)
        worst = np.argsort(rel, axis=1, kind="stable")[:, :PER_FLOOR, :]
        self.subset = np.unique(worst)

    def __call__(self, law: LinearLaw, step_score: FloatArray) -> FloatArray:
        """Each law's worst relative margin over the subset's scenarios and the floors, less :data:`GUARD`: (C,)."""
        if self.subset is None:
            self.select(law, step_score)
        assert self.subset is not None
        return np.asarray(self.relative(law, self.subset).min(axis=(1, 2)) - GUARD)

    def widen(self, law: LinearLaw) -> bool:
        """Judge one law (stacked, C = 1) on every scenario; add to the subset any outside it that binds lower.

        True if the subset grew (the search should then polish again).
        """
        assert self.subset is not None
        rel = self.relative(law, np.arange(len(self.batch)))[0]  # (S, F)
        inside = rel[self.subset].min()
        worse = np.setdiff1d(np.nonzero(rel.min(axis=1) < inside - 1e-9)[0], self.subset)
        if worse.size == 0:
            return False
        self.subset = np.union1d(self.subset, worse[np.argsort(rel[worse].min(axis=1))][: PER_FLOOR * rel.shape[1]])
        return True

    def feasible_first(self, law: LinearLaw, n: int) -> NDArray[np.int64]:
        """Indices of ``n`` of the stacked laws for a screen: those meeting every floor (term >= 0) in their order, then
        the others by their term, best first (a pre-screen on the margins alone, before the step's simulations)."""
        term = self(law, -np.arange(law.a.shape[0], dtype=float))  # no step score yet: the first laws probe the subset
        short = np.flatnonzero(term < 0.0)
        order = np.concatenate((np.flatnonzero(term >= 0.0), short[np.argsort(-term[short], kind="stable")]))
        return np.asarray(order[:n], dtype=np.int64)

    def combine(self, score: FloatArray, term: FloatArray, metrics: FloatArray) -> FloatArray:
        """The search's scores (C,) with the margin ``term`` (C,) folded in as one more requirement.

        ``metrics`` (C, S, 5) are those the scores came from. Robust (max-min margin, then a 1e-3 nudge toward
        fast settling): ``min(margin, term)`` less the nudge. A settling target met: the same; missed (scores below
        -1): lowered by a negative term. Fast: a design that misses the term scores below every feasible one, by it.
        """
        return fold(self.goal, self.req, score, term, metrics, mpc=self.mpc)


def fold(
    goal: Goal, req: Requirements, score: FloatArray, term: FloatArray, metrics: FloatArray, *, mpc: bool = False
) -> FloatArray:
    """A search's scores (C,) with a relative-margin ``term`` (C,) folded in as one more requirement, by ``goal``.

    ``metrics`` (C, S, 5) are those the scores came from. Robust (max-min margin, then a 1e-3 nudge toward fast
    settling): ``min(margin, term)`` less the nudge. A settling target met: the same; missed (scores below -1):
    lowered by a negative term. Fast: a design that misses the term scores below every feasible one, by it
    (``mpc``: on the MPC's fast scale, :func:`tuner.design.mpc_search.speed_score`).
    """
    settle = np.nan_to_num(metrics[..., 1], nan=1e6, posinf=1e6).max(axis=1)
    nudge = 1e-3 * np.minimum(settle / req.settling_time, 10.0)
    short = term < 0.0
    if goal.kind == "fast" and mpc:  # feasible: -settle (> -10); else below -10 by the worst margin
        return np.where(short, np.where(score > -10.0, -10.0 + term - 1e-3 * np.minimum(settle, 1e3), score + term), score)
    if goal.kind == "fast":  # feasible: in (1, 2]; else at most 0 by the worst margin
        return np.where(short, np.minimum(np.where(score > 1.0, 0.0, score), term), score)
    robust = np.minimum(score, term - nudge)
    if goal.kind == "settling":
        met = settle <= goal.target
        return np.asarray(np.where(met, robust, score + np.minimum(term, 0.0)), dtype=np.float64)
    return np.asarray(robust, dtype=np.float64)


def margin_term(req: Requirements, batch: ScenarioBatch, goal: Goal, *, mpc: bool = False) -> MarginTerm | None:
    """The margin term of a search on ``batch`` for ``goal``, or None when ``req`` asks for no margin floor."""
    if not any(getattr(req, n) > 0 for n in FLOORS):
        return None
    return MarginTerm(req, batch, goal, mpc=mpc)
