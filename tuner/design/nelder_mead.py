"""Nelder-Mead from several starts at once, each step of every start judged in one batched call: scipy's, point for point.

A design's polish runs Nelder-Mead from the best screened candidates (:func:`tuner.design.search.polish`), each
evaluation one call of the batched evaluator on one candidate: thousands of calls of a few hundred microseconds to a
few milliseconds, most of it the call's own overhead (packing, numba's dispatch, the margins' and the push's set-up)
rather than the candidate's simulation. :func:`minimize` runs the starts in lockstep instead: each start is
``scipy.optimize.minimize(method="Nelder-Mead")``'s algorithm (scipy 1.17, without bounds, not adaptive: reflection
1, expansion 2, contraction 1/2, shrink 1/2) written as a generator that yields the points it needs and receives
their costs, and the points all the starts need next (a reflection each, then the expansions or contractions those
reflections call for, a shrink's N points together) are judged in one call. Where the cost of a point does not
depend on which other points share its call (the evaluator judges each candidate on its own), every start visits the
same points, makes the same moves, stops at the same evaluation (``maxfev``, the same ``xatol``/``fatol`` test) and
returns the same point as scipy's, bit for bit (tests/tuner/design/test_nelder_mead.py checks it against scipy).
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["minimize"]

FloatArray = NDArray[np.float64]
Run = Generator[FloatArray, FloatArray, tuple[FloatArray, float]]

RHO, CHI, PSI, SIGMA = 1.0, 2.0, 0.5, 0.5
"""Reflection, expansion, contraction and shrink coefficients (scipy's, not adaptive)."""


def minimize(
    cost: Callable[[FloatArray], FloatArray], simplices: Sequence[FloatArray], max_evaluations: int, xatol: float,
    fatol: float,
) -> list[tuple[FloatArray, float]]:  # fmt: skip
    """Minimise ``cost`` (points (K, N) -> costs (K,)) from each initial simplex (N+1, N): [(x, cost)] per simplex.

    Each run stops as scipy's Nelder-Mead with ``maxfev=max_evaluations``, ``xatol``, ``fatol`` and that
    ``initial_simplex`` does, and returns its ``res.x`` and ``res.fun``.
    """
    runs = [_run(np.array(s, dtype=float), max_evaluations, xatol, fatol) for s in simplices]
    results: list[tuple[FloatArray, float] | None] = [None] * len(runs)
    pending = {i: next(r) for i, r in enumerate(runs)}
    while pending:
        keys = list(pending)
        values = np.asarray(cost(np.vstack([pending[i] for i in keys])), dtype=float)
        at = 0
        for i in keys:
            n = pending[i].shape[0]
            try:
                pending[i] = runs[i].send(values[at : at + n])
            except StopIteration as done:
                results[i] = done.value
                del pending[i]
            at += n
    return [r for r in results if r is not None]


def _run(sim: FloatArray, maxfun: int, xatol: float, fatol: float) -> Run:
    """One Nelder-Mead run (scipy.optimize._optimize._minimize_neldermead), yielding the points (k, N) it evaluates."""
    n = sim.shape[1]
    fsim = np.full((n + 1,), np.inf, dtype=float)
    k = min(n + 1, maxfun)  # scipy stops evaluating at maxfun, leaving the rest inf
    fsim[:k] = yield sim[:k].copy()
    fcalls = k
    ind = np.argsort(fsim)
    sim, fsim = np.take(sim, ind, 0), np.take(fsim, ind, 0)
    ind = np.argsort(fsim)
    fsim, sim = np.take(fsim, ind, 0), np.take(sim, ind, 0)
    while fcalls < maxfun:
        if np.max(np.ravel(np.abs(sim[1:] - sim[0]))) <= xatol and np.max(np.abs(fsim[0] - fsim[1:])) <= fatol:
            break
        xbar = np.add.reduce(sim[:-1], 0) / n
        xr = (1 + RHO) * xbar - RHO * sim[-1]
        fxr = float((yield xr[None, :])[0])
        fcalls += 1
        if fxr < fsim[0]:
            xe = (1 + RHO * CHI) * xbar - RHO * CHI * sim[-1]
            if fcalls < maxfun:  # else scipy's maxfun check stops the step (its _MaxFuncCallError), the simplex kept
                fxe = float((yield xe[None, :])[0])
                fcalls += 1
                if fxe < fxr:
                    sim[-1], fsim[-1] = xe, fxe
                else:
                    sim[-1], fsim[-1] = xr, fxr
        elif fxr < fsim[-2]:
            sim[-1], fsim[-1] = xr, fxr
        else:
            doshrink = False
            inner = fxr >= fsim[-1]
            xc = (1 - PSI) * xbar + PSI * sim[-1] if inner else (1 + PSI * RHO) * xbar - PSI * RHO * sim[-1]
            if fcalls < maxfun:
                fxc = float((yield xc[None, :])[0])
                fcalls += 1
                if (fxc < fsim[-1]) if inner else (fxc <= fxr):
                    sim[-1], fsim[-1] = xc, fxc
                else:
                    doshrink = True
            if doshrink:
                m = min(n, maxfun - fcalls)  # the points scipy's loop evaluates before maxfun stops it
                shrunk = sim[0] + SIGMA * (sim[1:] - sim[0])
                upto = min(m + 1, n)  # scipy moves the point whose evaluation maxfun refuses, and keeps its old cost
                sim[1 : 1 + upto] = shrunk[:upto]
                if m > 0:
                    fsim[1 : 1 + m] = yield sim[1 : 1 + m].copy()
                fcalls += m
        ind = np.argsort(fsim)
        sim, fsim = np.take(sim, ind, 0), np.take(fsim, ind, 0)
    return sim[0], float(np.min(fsim))
