"""The certificate's Lyapunov LMIs handed to Clarabel directly, without cvxpy's compilation.

The same problem as :class:`tuner.judge.certificate._LyapunovLMI` builds with cvxpy: at a given rho, with
``c = (1 - rho^2) / Ts`` and ``F_i = (A_i - I) / Ts`` (delta form),

    maximise t  subject to  I - P ⪰ 0,  P - t I ⪰ 0,  -sym(c P + F_i^T P + P F_i + Ts F_i^T P F_i) - t I ⪰ 0  for every i,

over symmetric P and t. Every constraint is linear in ``x = (svec P, t)``, so each block is a fixed matrix
(one column per basis element of the symmetric matrices) plus ``c`` times another, built once with numpy; a solve
at a new rho is one sparse matrix and one Clarabel call. cvxpy spent 1.5-2 s compiling the 66-vertex pitch problem
on the loaded 2-core machine before its first solve (issue 11 part 7); this builds it in about 0.1 s. The
a-posteriori numpy check of the certificate decides, as before, whether a P proves anything.

Cones are Clarabel's ``PSDTriangleConeT``: the upper triangle, column by column, off-diagonal entries scaled by √2,
so that the inner product of two such vectors is the trace inner product of the matrices.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import clarabel
import numpy as np
import scipy.sparse
from numpy.typing import NDArray

__all__ = ["DirectLMI"]

FloatArray = NDArray[np.float64]

SOLVED = ("Solved", "AlmostSolved")
"""Clarabel statuses whose point is taken to the numpy check (an inaccurate one too: the check decides)."""


def _triangle(n: int) -> list[tuple[int, int]]:
    return [(i, j) for j in range(n) for i in range(j + 1)]


def _svec(m: FloatArray, index: Sequence[tuple[int, int]]) -> FloatArray:
    return np.array([m[i, j] if i == j else math.sqrt(2.0) * m[i, j] for i, j in index])


class DirectLMI:
    """The LMIs of the certificate at any rho, as Clarabel's conic form ``A x + s = b, s in K`` (module docstring).

    ``solve(rho)`` returns a P that passes ``verified(p, mats, rho)``, or None when no strict solution was found;
    it raises :class:`RuntimeError` when Clarabel ends without a usable point (the caller then asks cvxpy).
    """

    solver = "CLARABEL (direct)"

    def __init__(self, mats: Sequence[FloatArray], sample_time: float, verified: Callable[..., bool]) -> None:
        n = mats[0].shape[0]
        index = _triangle(n)
        eye = np.eye(n)
        basis = []
        for i, j in index:
            e = np.zeros((n, n))
            e[i, j] = e[j, i] = 1.0
            basis.append(e)
        of_p = np.column_stack([_svec(e, index) for e in basis])  # svec(P) = of_p @ p
        unit = _svec(eye, index)
        nv = len(index)
        none = np.zeros((nv, nv + 1))
        # s = b - A x for each cone: I - P; P - t I; per vertex -(sym(F^T P + P F + Ts F^T P F) + c P) - t I
        fixed = [np.hstack([of_p, np.zeros((nv, 1))]), np.hstack([-of_p, unit[:, None]])]
        by_c = [none, none]
        rhs = [unit, np.zeros(nv)]
        for a in mats:
            f = (a - eye) / sample_time
            cols = []
            for e in basis:
                d = f.T @ e + e @ f + sample_time * (f.T @ e @ f)
                cols.append(_svec(0.5 * (d + d.T), index))
            fixed.append(np.hstack([np.column_stack(cols), unit[:, None]]))
            by_c.append(np.hstack([of_p, np.zeros((nv, 1))]))
            rhs.append(np.zeros(nv))
        self.mats = mats
        self.sample_time = sample_time
        self._verified = verified
        self._basis = basis
        self._fixed = np.vstack(fixed)
        self._by_c = np.vstack(by_c)
        self._b = np.concatenate(rhs)
        self._cones = [clarabel.PSDTriangleConeT(n) for _ in rhs]
        self._q = np.zeros(nv + 1)
        self._q[-1] = -1.0  # minimise -t
        self._p = scipy.sparse.csc_matrix((nv + 1, nv + 1))
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False

    def solve(self, rho: float) -> FloatArray | None:
        """A P (in the matrices' coordinates) proving ``rho``, None if none was found (module docstring)."""
        c = (1.0 - rho * rho) / self.sample_time
        a = scipy.sparse.csc_matrix(self._fixed + c * self._by_c)
        result = clarabel.DefaultSolver(self._p, self._q, a, self._b, self._cones, self._settings).solve()
        if str(result.status) not in SOLVED:
            raise RuntimeError(f"Clarabel ended with {result.status}")
        x = np.asarray(result.x, dtype=float)
        if not x[-1] > 0.0:
            return None  # P = 0 is always feasible with margin 0: no strict solution exists
        p = sum((xi * e for xi, e in zip(x[:-1], self._basis, strict=True)), np.zeros_like(self._basis[0]))
        p = 0.5 * (p + p.T)
        return p if self._verified(p, self.mats, rho) else None
