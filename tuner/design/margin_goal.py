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
- **How.** On a log grid of :data:`GRID` frequencies to the Nyquist frequency, for every (candidate,
  scenario) pair at once: the plants' responses once per batch, each candidate's law once, crossings
  interpolated between grid points (the judge refines them by bisection), every candidate's closed-loop
  eigenvalues for stability (an unstable loop has every margin 0, as in the judge). :data:`GUARD` covers
  the interpolation's error: the search asks each floor with that much relative margin to spare.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tuner.design.goal import Goal
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.linear_law import LinearLaw
from tuner.judge.spec import Requirements

__all__ = ["FLOORS", "GRID", "GUARD", "MARGINS_NOTE", "MarginTerm", "grid_margins", "margin_term", "servo_laws", "stacked"]

FloatArray = NDArray[np.float64]

FLOORS = ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
"""The margin floors of a spec (:class:`tuner.judge.spec.Requirements`) the search sees; 0 is no floor."""

GRID = 800
"""Grid frequencies, log-spaced from :data:`W_MIN` to pi/Ts: a step of 1.6 % at 100 Hz."""

W_MIN = 1e-3
"""Lowest grid frequency [rad/s], as the judge's (:data:`tuner.judge.margins.W_MIN`)."""

GUARD = 0.01
"""Relative margin the search keeps on every floor: the grid's interpolated crossings and peaks against the judge's
refined ones differ by under 0.2 % of the larger of the value and the floor on the paper rig's LQRs (a test); 1 %
keeps a design the search finds at a floor above it in the verdict."""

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


def _plant_response(batch: ScenarioBatch, w: FloatArray) -> NDArray[np.complex128]:
    """``z^-D [Py, Pd]`` of every scenario at ``w`` (W,) [rad/s]: (S, W, 2)."""
    z = np.exp(1j * w * batch.sample_time)
    x = np.linalg.solve(z[None, :, None, None] * np.eye(3) - batch.phi[:, None], batch.gamma[:, None, :, None] + 0j)[..., 0]
    cm = np.stack((batch.cy, batch.cd), axis=1)  # (S, 2, 3)
    p = np.einsum("sij,swj->swi", cm, x)
    return np.asarray(p * z[None, :, None] ** (-batch.delay[:, None, None]))


def _controller_response(law: LinearLaw, z: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``K(z)`` of stacked laws: (C, W, 2)."""
    a, b, c, d = law
    nc = a.shape[1]
    xc = np.linalg.solve(
        z[None, :, None, None] * np.eye(nc) - a[:, None], np.broadcast_to(b[:, None] + 0j, (a.shape[0], z.size, nc, 2))
    )
    return np.asarray(np.einsum("ci,cwij->cwj", c, xc) + d[:, None, :])


def _stable(law: LinearLaw, batch: ScenarioBatch, idx: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether each (candidate, scenario) unsaturated closed loop is stable: (C, S') for the scenarios ``idx``.

    The state and loop are :meth:`tuner.judge.margins._Loop.closed_loop`'s: plant (3), delay line, the law's state.
    """
    a, b, c, d = law
    cands, nc = a.shape[0], a.shape[1]
    out = np.empty((cands, idx.size), dtype=bool)
    for j, i in enumerate(idx):
        dl = int(batch.delay[i])
        m = max(dl, 0)
        npl = 3 + m
        ap = np.zeros((npl, npl))
        bp = np.zeros(npl)
        ap[:3, :3] = batch.phi[i]
        if dl == 0:
            bp[:3] = batch.gamma[i]
        else:
            ap[:3, 3 + dl - 1] = batch.gamma[i]
            bp[3] = 1.0
            for k in range(1, m):
                ap[3 + k, 3 + k - 1] = 1.0
        cp = np.zeros((2, npl))
        cp[0, :3], cp[1, :3] = batch.cy[i], batch.cd[i]
        urow = np.concatenate((d @ cp, c), axis=1)  # (C, npl + nc)
        acl = np.zeros((cands, npl + nc, npl + nc))
        acl[:, :npl, :npl] = ap
        acl[:, :npl] += bp[None, :, None] * urow[:, None, :]
        acl[:, npl:, :npl] = b @ cp
        acl[:, npl:, npl:] = a
        out[:, j] = np.abs(np.linalg.eigvals(acl)).max(axis=1) < 1.0
    return out


def grid_margins(law: LinearLaw, plant: NDArray[np.complex128], w: FloatArray, sample_time: float) -> dict[str, FloatArray]:
    """Margins (C, S) of stacked laws on plants' responses ``plant`` (S, W, 2) at ``w`` (W,) [rad/s], the last pi/Ts.

    Names and definitions as :data:`tuner.judge.margins.MARGINS` (``gain_margin_db`` the smaller direction),
    crossings interpolated linearly in log frequency between grid points; stability is not checked here.
    """
    z = np.exp(1j * w * sample_time)
    k = _controller_response(law, z)  # (C, W, 2)
    lg = -np.einsum("cwj,swj->csw", k, plant)
    lg[..., -1] = lg[..., -1].real  # L(-1) is real
    lw = np.log(w)
    lo, hi = lg[..., :-1], lg[..., 1:]
    inf = np.inf
    with np.errstate(divide="ignore", invalid="ignore"):
        lm = np.log(np.abs(lg))
        cross = np.sign(lm[..., :-1]) * np.sign(lm[..., 1:]) < 0
        t = np.where(cross, lm[..., :-1] / (lm[..., :-1] - lm[..., 1:]), 0.0)
        wc = np.exp(lw[:-1] + t * np.diff(lw))
        pm = np.remainder(np.angle(lo + t * (hi - lo), deg=True), 360.0) - 180.0
        phase = np.where(cross, pm, inf).min(axis=-1)
        delay = np.where(cross, np.radians(np.remainder(pm, 360.0)) / wc * 1e3, inf).min(axis=-1)
        im, re = lg.imag, lg.real
        pc = (np.sign(im[..., :-1]) * np.sign(im[..., 1:]) < 0) & ((re[..., :-1] < 0) | (re[..., 1:] < 0))
        tp = np.where(pc, im[..., :-1] / (im[..., :-1] - im[..., 1:]), 0.0)
        r = re[..., :-1] + tp * (re[..., 1:] - re[..., :-1])
        pc &= r < 0
        nyquist = re[..., -1:]
        gm = np.concatenate(
            (np.where(pc, -20.0 * np.log10(np.abs(r)), np.nan), np.where(nyquist < 0, -20.0 * np.log10(np.abs(nyquist)), np.nan)),
            axis=-1,
        )
        upper = np.where(gm > 0, gm, inf).min(axis=-1)
        lower = np.where(gm < 0, -gm, inf).min(axis=-1)
        disk = 1.0 / np.abs(1.0 / (1.0 + lg) - 0.5).max(axis=-1)
    return {"gain_margin_db": np.minimum(upper, lower), "phase_margin_deg": phase, "delay_margin_ms": delay, "disk_margin": disk}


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
    _w: FloatArray = field(init=False, repr=False)
    _plant: NDArray[np.complex128] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._w = np.geomspace(W_MIN, math.pi / self.batch.sample_time, GRID)
        self._plant = _plant_response(self.batch, self._w)

    def floors(self) -> dict[str, float]:
        """The active floors by name."""
        return {n: float(getattr(self.req, n)) for n in FLOORS if getattr(self.req, n) > 0}

    def relative(self, law: LinearLaw, idx: NDArray[np.int64]) -> FloatArray:
        """Relative margins (C, S', F) of stacked laws on the scenarios ``idx``: ``(value - floor) / floor``; -1 unstable."""
        self.evaluations += law.a.shape[0] * idx.size
        values = grid_margins(law, self._plant[idx], self._w, self.batch.sample_time)
        stable = _stable(law, self.batch, idx)
        cols = [np.where(stable, (values[n] - f) / f, -1.0) for n, f in self.floors().items()]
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
        settle = np.nan_to_num(metrics[..., 1], nan=1e6, posinf=1e6).max(axis=1)
        nudge = 1e-3 * np.minimum(settle / self.req.settling_time, 10.0)
        short = term < 0.0
        if self.goal.kind == "fast" and self.mpc:  # feasible: -settle (> -10); else below -10 by the worst margin
            return np.where(short, np.where(score > -10.0, -10.0 + term - 1e-3 * np.minimum(settle, 1e3), score + term), score)
        if self.goal.kind == "fast":  # feasible: in (1, 2]; else at most 0 by the worst margin
            return np.where(short, np.minimum(np.where(score > 1.0, 0.0, score), term), score)
        robust = np.minimum(score, term - nudge)
        if self.goal.kind == "settling":
            met = settle <= self.goal.target
            return np.asarray(np.where(met, robust, score + np.minimum(term, 0.0)), dtype=np.float64)
        return np.asarray(robust, dtype=np.float64)


def margin_term(req: Requirements, batch: ScenarioBatch, goal: Goal, *, mpc: bool = False) -> MarginTerm | None:
    """The margin term of a search on ``batch`` for ``goal``, or None when ``req`` asks for no margin floor."""
    if not any(getattr(req, n) > 0 for n in FLOORS):
        return None
    return MarginTerm(req, batch, goal, mpc=mpc)
