"""An exact solver of the MPC's condensed box QP, compiled with numba: the batched twin's stand-in for OSQP.

``minimise 1/2 v' H v + g' v  subject to  lo <= v_i <= hi`` (H positive definite, n <= N).

First the unconstrained minimiser ``-H^-1 g`` (``hinv`` precomputed): on most steps it lies in the
box and is the solution. Otherwise a primal active-set method (Nocedal & Wright, Algorithm 16.3) on
the box, started from the unconstrained minimiser clipped to the box: solve the equality-constrained
problem on the free variables (Cholesky of H_FF), step to the nearest blocking bound if the full
step leaves the box, else release the bound whose multiplier has the wrong sign; stop when every
multiplier has the sign of its bound. The result is the exact minimiser to rounding (no tolerance
on the objective, only a sign test on the multipliers at ``1e-12`` of their scale).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_ITERATIONS", "box_qp"]

MAX_ITERATIONS = 500
"""Active-set iterations before the solver gives up (it returns -1 then; never seen on the MPC's QPs)."""


@numba.njit(cache=True)
def _solve_free(
    h: NDArray[np.float64], rhs: NDArray[np.float64], free: NDArray[np.int64], nf: int,
    chol: NDArray[np.float64], out: NDArray[np.float64],
) -> None:  # fmt: skip
    """``H_FF out = rhs`` on the first ``nf`` entries (indices ``free``), by Cholesky into ``chol``."""
    for i in range(nf):
        for j in range(i + 1):
            s = h[free[i], free[j]]
            for k in range(j):
                s -= chol[i, k] * chol[j, k]
            if i == j:
                chol[i, i] = math.sqrt(s) if s > 0.0 else 1e-300
            else:
                chol[i, j] = s / chol[j, j]
    for i in range(nf):
        s = rhs[i]
        for k in range(i):
            s -= chol[i, k] * out[k]
        out[i] = s / chol[i, i]
    for i in range(nf - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, nf):
            s -= chol[k, i] * out[k]
        out[i] = s / chol[i, i]


@numba.njit(cache=True)
def box_qp(
    h: NDArray[np.float64], hinv: NDArray[np.float64], g: NDArray[np.float64], n: int, lo: float, hi: float,
    v: NDArray[np.float64],
) -> int:  # fmt: skip
    """Solve the box QP on the leading ``n`` entries into ``v``; returns the active-set iterations (0: interior, -1: gave up).

    h: (>= n, >= n) Hessian; hinv: its inverse's leading block (n, n); g: (>= n,) gradient; lo, hi: the bounds.
    """
    inside = True
    for i in range(n):
        s = 0.0
        for j in range(n):
            s -= hinv[i, j] * g[j]
        v[i] = s
        if s < lo or s > hi:
            inside = False
    if inside:
        return 0
    state = np.zeros(n, dtype=np.int64)  # 0 free, -1 at lo, +1 at hi
    for i in range(n):
        if v[i] <= lo:
            v[i] = lo
            state[i] = -1
        elif v[i] >= hi:
            v[i] = hi
            state[i] = 1
    free = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    target = np.empty(n)
    chol = np.empty((n, n))
    grad = np.empty(n)
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(g[i]), h[i, i] * max(abs(lo), abs(hi)))
    tol = 1e-12 * max(scale, 1e-300)
    for it in range(1, MAX_ITERATIONS + 1):
        nf = 0
        for i in range(n):
            if state[i] == 0:
                free[nf] = i
                nf += 1
        # equality-constrained minimiser on the free variables, the others at their bounds
        for a in range(nf):
            i = free[a]
            s = -g[i]
            for j in range(n):
                if state[j] != 0:
                    s -= h[i, j] * v[j]
            rhs[a] = s
        _solve_free(h, rhs, free, nf, chol, target)
        alpha = 1.0
        block = -1
        for a in range(nf):
            i = free[a]
            p = target[a] - v[i]
            if p < 0.0 and v[i] + p < lo:
                ratio = (lo - v[i]) / p
                if ratio < alpha:
                    alpha, block = ratio, i
            elif p > 0.0 and v[i] + p > hi:
                ratio = (hi - v[i]) / p
                if ratio < alpha:
                    alpha, block = ratio, i
        for a in range(nf):
            i = free[a]
            v[i] = v[i] + alpha * (target[a] - v[i]) if block >= 0 else target[a]
        if block >= 0:
            if v[block] - lo < hi - v[block]:
                v[block], state[block] = lo, -1
            else:
                v[block], state[block] = hi, 1
            continue
        # multipliers of the active bounds: the gradient must push against its bound
        for i in range(n):
            s = g[i]
            for j in range(n):
                s += h[i, j] * v[j]
            grad[i] = s
        worst = -1
        worst_value = tol
        for i in range(n):
            wrong = -grad[i] if state[i] == -1 else (grad[i] if state[i] == 1 else 0.0)
            if wrong > worst_value:
                worst, worst_value = i, wrong
        if worst < 0:
            return it
        state[worst] = 0
    return -1
