"""The worst-case feedforward of the robust-ff family: a linear program over the table, for every scenario at once.

With the feedback fixed (the observer-based LQR of :mod:`runtime.robust_ff`), each scenario's sampled
closed loop is linear in the feedforward table ``f = [f_0 .. f_{N-1}]`` [PWM/rad] while nothing
clamps, so the step response of size r on scenario s is affine in it::

    y_s = r (y0_s + Y_s f),    u_s = r (u0_s + U_s f)          (samples k = 0 .. n - 1)

``y0_s``, ``u0_s`` are the responses to the table f = 0 (the command then holds ``f_ss = 1/G`` from
sample N on) and column j of ``Y_s``, ``U_s`` the response to ``f = e_j`` minus them; all come from the
judge's own twin (:func:`tuner.judge.robust_ff_twin.evaluate_robust_ff`) with the clamp off, so the
program sees the loop the judge simulates, sample for sample.

The program, for a settling index ``k*`` (decision variables, objective, constraints, in that order)::

    variables  f (N), tau                                   (tau: the relative margin kept on every bound)
    maximise   tau,   0 <= tau <= 1
    subject to, on every scenario s and sample k:
      band       |y_s[k] - r| <= (1 - tau) b r        for k >= k*     (b: the settling band)
      overshoot   y_s[k] - r  <= (1 - tau) o r      for k < k*        (o: the overshoot limit; 0 on the nominal,
                                                                        whose response is the reference itself)
      effort     |u_s[k]|     <= (1 - tau - c) u_max                   (the ±u_max box, on the demand; c the
                                                                        reserve for the interior, EFFORT_RESERVE)
      offset     |mean of y_s over the last 0.5 s - r| <= (1 - tau) e r   (e: the steady-state-error limit)
      rest       the nominal reference model is at rest at r from sample N + D on:
                 sum_j Phi^{N-1-j} Gamma f_j = x_s (3 equalities)

so every vertex settles by sample ``k*`` with a margin tau on each bound. The design's ``k*`` is the
smallest with ``tau >= tau_min`` (:data:`MARGIN`), found by bisection; the table is that program's
solution. The rows are generated lazily: the program starts with the samples up to
:data:`FIRST_ROWS` and adds every (scenario, sample) that the full response violates, until none
does (the tail of a settled response rarely binds), so the table meets every row of all
``n`` samples. It is solved, as its dual (:func:`_maximise_tau`), by HiGHS's dual simplex through
SciPy (:data:`METHOD`), suited to its few columns and many rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from runtime.mpc_model import MpcMatrices
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.metrics import FINAL_WINDOW
from tuner.judge.robust_ff_twin import evaluate_robust_ff, pack
from tuner.judge.spec import Requirements

__all__ = [
    "ADDED_ROWS", "FIRST_ROWS", "LENGTH", "MARGIN", "ROW_STRIDE", "FeedforwardLp", "LinearMaps", "linear_maps",
    "worst_case_feedforward",
]  # fmt: skip

FloatArray = NDArray[np.float64]

LENGTH = 61
"""Feedforward table length N [samples]: 0.6 s at 100 Hz, about twice the worst-case settling it reaches, so the
table ends after the settling index and the reference model comes to rest (the issue's 61)."""

MARGIN = 0.12
"""Smallest relative margin tau_min the program keeps on every bound on every vertex: the recommendation rule's
10 % (tuner.design.recommend.SPEC_MARGIN_FLOOR) plus 2 % for the interior plants, which lie between the vertices
but whose responses are not convex combinations of theirs."""

METHOD = "highs-ds"
"""How the program is solved: HiGHS's dual simplex, through :func:`scipy.optimize.linprog` (61 columns, thousands of
rows: faster here than its interior-point method and than Clarabel, measured on the paper's pitch). The rows are built
as matrices here, not through cvxpy, whose canonicalisation added about a fifth to each solve (issue 25); a test
solves the same program with cvxpy and finds the same margin and table."""

VIOLATION = 1e-7
"""A row is violated when its bound is exceeded by more than this (relative to the bound's scale: band, box)."""

LOWEST_INDEX = 12
"""The bisection's lowest settling index [samples]: 0.12 s, below the 0.155 s a bang-bang command takes to reach the
band on the paper's slowest vertex (no law settles sooner; the bracket only saves programs)."""

EFFORT_RESERVE = 0.12
"""Share of the box kept beyond the margin on the effort rows: the vertices' peak command at most
``(1 - tau - 0.12) u_max`` (38 PWM of 50 at tau = 0.12). The interior plants' peak command exceeds the vertices':
on the paper's pitch by 11 % with no reserve (47.4 against 42.8 PWM) and by 14 % with a reserve of 0.08 (45.4 against
39.9 PWM, at an actuator lag of 0.086 s inside the box's 0.05-0.15 s), which left the design 5 % and then 9.2 % of spec
margin inside the box, below the recommendation rule's 10 %."""

FIRST_ROWS = 1.5
"""The first program's samples, as a multiple of the table's length (module docstring: rows generated lazily)."""

ROW_STRIDE = 4
"""The first program's rows are every fourth sample up to :data:`FIRST_ROWS` table lengths."""

ADDED_ROWS = 8
"""Samples per scenario added to the program in a round: the most violated of those not yet in it."""


@dataclass(frozen=True)
class LinearMaps:
    """The affine maps of module docstring, per unit reference: ``y0`` (S, n), ``Y`` (S, n, N), ``u0``, ``U`` likewise."""

    y0: FloatArray
    Y: FloatArray
    u0: FloatArray
    U: FloatArray
    t: FloatArray  #: (n,) [s]


def linear_maps(m: MpcMatrices, batch: ScenarioBatch, req: Requirements, length: int = LENGTH) -> LinearMaps:
    """The step responses to ``f = 0`` and to each ``e_j``, from the twin with the clamp off, per unit reference."""
    tables = [np.zeros(length)] + [np.eye(length)[j] for j in range(length)]
    b = pack([m] * (length + 1), tables, u_max=math.inf)
    ev = evaluate_robust_ff(b, batch, req.step, req.horizon, req.settling_band, trajectories=True)
    assert ev.y is not None and ev.u is not None
    y, u = ev.y / req.step, ev.u / req.step
    return LinearMaps(y[0], np.moveaxis(y[1:] - y[0], 0, -1), u[0], np.moveaxis(u[1:] - u[0], 0, -1), ev.t)


@dataclass(frozen=True)
class FeedforwardLp:
    """The program's result: the table, its settling index, its margin tau, and what it cost."""

    table: FloatArray  #: (N,) [PWM/rad]
    settling_index: int  #: k*
    margin: float  #: tau at k*
    solves: int  #: linear programs solved
    rows: int  #: constraint rows of the last program


def _rest(m: MpcMatrices, length: int) -> tuple[FloatArray, FloatArray]:
    """``(A, b)`` of the rest equalities: ``sum_j Phi^{N-1-j} Gamma f_j = x_s``."""
    cols = np.empty((3, length))
    v = m.model.gamma.copy()
    for j in range(length - 1, -1, -1):
        cols[:, j] = v
        v = m.model.phi @ v
    return cols, m.xs_unit


def _maximise_tau(a_ub: FloatArray, b_ub: FloatArray, a_eq: FloatArray, b_eq: FloatArray) -> FloatArray | None:
    """``x = (g, tau)`` maximising tau subject to ``a_ub x <= b_ub``, ``a_eq x = b_eq``, ``-1 <= g <= 1`` (the feedforward
    alone within the box: keeps the first, sparse programs tame), ``0 <= tau <= 1``; None if infeasible.

    Solved as its dual (:data:`METHOD`): ``min h y + b_eq w`` subject to ``G^T y + a_eq^T w = e_tau``, ``y >= 0``, with
    ``G = [a_ub; I; -I]`` and ``h = [b_ub; upper; -lower]`` (the bounds as rows). The program has 62 columns and
    thousands of rows; its dual has 62 rows, whose simplex takes half the iterations and 0.6 of the time (0.59 s against
    0.96 s on the paper pitch's last program of 12,623 rows). The primal solution is the dual's equality multipliers
    (their sensitivities, ``eqlin.marginals``); a test finds it equal to cvxpy's solution of the primal.
    """
    n = a_ub.shape[1]
    upper = np.ones(n)
    lower = np.concatenate((-np.ones(n - 1), [0.0]))
    g = np.vstack((a_ub, np.eye(n), -np.eye(n)))
    h = np.concatenate((b_ub, upper, -lower))
    target = np.zeros(n)
    target[-1] = 1.0  # the primal maximises tau: minimises -e_tau . x
    bounds = [(0.0, None)] * g.shape[0] + [(None, None)] * a_eq.shape[0]
    dual = scipy.optimize.linprog(np.concatenate((h, b_eq)), A_eq=np.hstack((g.T, a_eq.T)), b_eq=target, bounds=bounds,
                                  method=METHOD)  # fmt: skip
    if dual.status != 0 or dual.eqlin is None:
        return None  # unbounded dual: an infeasible program
    return np.asarray(dual.eqlin.marginals, dtype=np.float64)


class _Program:
    """The program of one feedback on one scenario set, re-solved for each settling index with its rows grown."""

    def __init__(self, maps: LinearMaps, m: MpcMatrices, req: Requirements, u_max: float) -> None:
        self.maps = maps
        self.req = req
        self.u_max = u_max
        self.rest = _rest(m, maps.Y.shape[2])
        n = maps.t.shape[0]
        self.final = maps.t >= maps.t[-1] - FINAL_WINDOW  # the steady-state error's window (tuner.judge.metrics)
        self.final[: n - int(self.final.sum())] = False
        self.solves = 0
        self.rows = 0
        length = maps.Y.shape[2]
        self.active = np.zeros(maps.y0.shape, dtype=bool)  #: the (scenario, sample) rows, grown over every solve
        self.active[:, : min(n, round(FIRST_ROWS * length)) : ROW_STRIDE] = True

    def _residuals(self, f: FloatArray, k_star: int, tau: float) -> FloatArray:
        """Each (scenario, sample)'s worst bound violation (S, n) of table ``f`` at margin ``tau`` (> 0: violated)."""
        mp, req = self.maps, self.req
        e = mp.y0 + mp.Y @ f - 1.0
        u = (mp.u0 + mp.U @ f) * req.step
        s = 1.0 - tau
        over = e - s * req.overshoot / 100.0
        over[0] = e[0]  # the nominal scenario, whose response is the reference: no overshoot at all
        band = np.where(np.arange(e.shape[1]) >= k_star, np.abs(e) - s * req.settling_band, -np.inf)
        effort = np.abs(u) / self.u_max - (s - EFFORT_RESERVE)
        return np.asarray(np.maximum(np.maximum(over, band), effort), dtype=np.float64)

    def solve(self, k_star: int, need: float = 0.0) -> tuple[FloatArray, float] | None:
        """The table maximising tau at settling index ``k_star``, or None if no table keeps ``tau >= need``.

        More rows only lower tau, so the rows stop growing as soon as a program's tau is below ``need``.

        The variable is the table in units of the box, ``g = f r / u_max``, so that the program's coefficients are
        of order one. The rows start on every :data:`ROW_STRIDE`-th sample up to :data:`FIRST_ROWS` table lengths
        (and at ``k_star``) and grow by each scenario's :data:`ADDED_ROWS` most violated samples until none is; they
        are kept for the program's next settling index.
        """
        mp, req = self.maps, self.req
        n_s, n = mp.y0.shape
        length = mp.Y.shape[2]
        scale = self.u_max / req.step  # f = scale g
        active = self.active  # the rows found binding at one settling index mostly bind at the next
        active[:, min(k_star, n - 1)] = True
        mean_y = mp.Y[:, self.final].mean(axis=1) * scale
        mean_0 = mp.y0[:, self.final].mean(axis=1) - 1.0
        rest_a, rest_b = self.rest[0] * scale, self.rest[1]
        while True:
            s_idx, k_idx = np.nonzero(active)
            ya, y0 = mp.Y[s_idx, k_idx] * scale, mp.y0[s_idx, k_idx] - 1.0
            ua, u0 = mp.U[s_idx, k_idx], mp.u0[s_idx, k_idx] * req.step / self.u_max
            late = k_idx >= k_star
            # after k*, the band's upper row holds every scenario, the nominal too (a ceiling of r there as well cost
            # 0.376 -> 0.414 s of worst-case settling on the paper's pitch: docs/decisions.md)
            early = ~late | (req.overshoot / 100.0 < req.settling_band)
            ceiling = np.where(s_idx[early] == 0, 0.0, req.overshoot / 100.0)  # the nominal (the reference) never overshoots
            sse, band, room = req.steady_state_error / 100.0, req.settling_band, 1.0 - EFFORT_RESERVE
            # each row  a @ g + c tau <= b  (slack = 1 - tau moved to the left), in the order of the docstring
            blocks = [
                (ya[early], ceiling, ceiling - y0[early]),
                (ua, np.ones(ua.shape[0]), room - u0),
                (-ua, np.ones(ua.shape[0]), room + u0),
                (mean_y, np.full(n_s, sse), sse - mean_0),
                (-mean_y, np.full(n_s, sse), sse + mean_0),
                (ya[late], np.full(int(late.sum()), band), band - y0[late]),
                (-ya[late], np.full(int(late.sum()), band), band + y0[late]),
            ]
            a_ub = np.vstack([np.column_stack((a, c)) for a, c, _ in blocks])
            b_ub = np.concatenate([b for _, _, b in blocks])
            a_eq = np.column_stack((rest_a, np.zeros(rest_a.shape[0])))
            x = _maximise_tau(a_ub, b_ub, a_eq, rest_b)
            self.solves += 1
            self.rows = int(a_ub.shape[0] + a_eq.shape[0])
            if x is None:
                return None
            table, margin = x[:length] * scale, float(x[length])
            if margin < need:
                return None
            residual = np.where(active, -np.inf, self._residuals(table, k_star, margin))
            violated = residual > VIOLATION
            if not violated.any():
                return table, margin
            worst = np.argsort(-residual, axis=1)[:, :ADDED_ROWS]
            rows = np.arange(n_s)[:, None]
            active[rows, worst] |= violated[rows, worst]


def worst_case_feedforward(
    m: MpcMatrices, batch: ScenarioBatch, req: Requirements, u_max: float, *, length: int = LENGTH, margin: float = MARGIN,
    maps: LinearMaps | None = None,
) -> FeedforwardLp | None:  # fmt: skip
    """The table of the smallest settling index whose program keeps ``margin`` on every bound (module docstring).

    None when even the table's last sample cannot be the settling index with that margin (the feedback is too weak
    or the box too small for this scenario set).
    """
    mp = linear_maps(m, batch, req, length) if maps is None else maps
    program = _Program(mp, m, req, u_max)
    hi = length
    best = program.solve(hi, margin)
    if best is None:
        return None
    lo = LOWEST_INDEX - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        got = program.solve(mid, margin)
        if got is not None:
            hi, best = mid, got
        else:
            lo = mid
    return FeedforwardLp(best[0], hi, best[1], program.solves, program.rows)
