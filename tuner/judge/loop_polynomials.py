"""The sampled loop as polynomials in z: the plant's transfer functions, Jury's stability test and Åström's variance.

The sweep judges every drawn scenario's loop (:mod:`tuner.sweep.robust_kernel`); built as state-space
matrices and solved by eigenvalues and Lyapunov sums that costs some 100 µs a scenario, as polynomials
a few. Everything here is compiled and works on one scenario at a time, on coefficient arrays in
**ascending** powers of z (``p[i]`` multiplies ``z^i``):

- :func:`plant_polynomials`: ``det(zI - Phi)`` and the numerators of ``Cy (zI - Phi)^-1 Gamma`` and
  ``Cd (zI - Phi)^-1 Gamma`` of a 3-state plant, by Leverrier's recursion (``adj(zI - Phi) = I z^2 +
  (Phi + c1 I) z + Phi^2 + c1 Phi + c2 I``, Cayley-Hamilton): exact, defective plants included;
- :func:`variance`: for ``H = B / A`` (``deg B <= deg A``), whether ``A`` has every root inside the unit
  circle (Jury's table: every leading coefficient of the reduced polynomials positive) and, if so, the sum
  of the squared impulse response ``sum_k h_k^2 = (1 / 2 pi j) ∮ H(z) H(1/z) dz / z``, by Åström's
  recursion on the same table (K. J. Åström, *Introduction to Stochastic Control Theory*, 1970, ch. 5;
  Åström & Wittenmark, *Computer-Controlled Systems*, "computation of the variance"); O(n^2);
- :func:`polymul`, :func:`polyval`: products and values (with the derivative, Horner).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["plant_polynomials", "polymul", "polyval", "stable", "variance"]

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)
def plant_polynomials(
    phi: FloatArray, gamma: FloatArray, cy: FloatArray, cd: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(den (4,), ny (3,), nd (3,))``, ascending: ``Py = ny / den``, ``Pd = nd / den`` of a 3-state plant, den monic.

    Written out in scalars (a 3x3 product through BLAS costs more than the whole recursion)."""
    p2 = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            p2[i, j] = phi[i, 0] * phi[0, j] + phi[i, 1] * phi[1, j] + phi[i, 2] * phi[2, j]
    tr = phi[0, 0] + phi[1, 1] + phi[2, 2]
    tr2 = p2[0, 0] + p2[1, 1] + p2[2, 2]
    c1 = -tr
    c2 = 0.5 * (tr * tr - tr2)
    det = (
        phi[0, 0] * (phi[1, 1] * phi[2, 2] - phi[1, 2] * phi[2, 1])
        - phi[0, 1] * (phi[1, 0] * phi[2, 2] - phi[1, 2] * phi[2, 0])
        + phi[0, 2] * (phi[1, 0] * phi[2, 1] - phi[1, 1] * phi[2, 0])
    )
    den = np.array([-det, c2, c1, 1.0])
    ny = np.zeros(3)
    nd = np.zeros(3)
    for i in range(3):
        pg = phi[i, 0] * gamma[0] + phi[i, 1] * gamma[1] + phi[i, 2] * gamma[2]  # (Phi Gamma)_i
        p2g = p2[i, 0] * gamma[0] + p2[i, 1] * gamma[1] + p2[i, 2] * gamma[2]
        g1 = pg + c1 * gamma[i]  # (Phi + c1 I) Gamma
        g0 = p2g + c1 * pg + c2 * gamma[i]  # (Phi^2 + c1 Phi + c2 I) Gamma
        ny[0] += cy[i] * g0
        ny[1] += cy[i] * g1
        ny[2] += cy[i] * gamma[i]
        nd[0] += cd[i] * g0
        nd[1] += cd[i] * g1
        nd[2] += cd[i] * gamma[i]
    return den, ny, nd


@numba.njit(cache=True)
def polymul(a: FloatArray, b: FloatArray) -> FloatArray:
    """The product of two polynomials (ascending coefficients)."""
    out = np.zeros(a.size + b.size - 1)
    for i in range(a.size):
        for j in range(b.size):
            out[i + j] += a[i] * b[j]
    return out


@numba.njit(cache=True)
def polyval(p: FloatArray, z: complex) -> tuple[complex, complex]:
    """``p(z)`` and ``p'(z)`` (ascending coefficients), by Horner."""
    v = 0j
    dv = 0j
    for i in range(p.size - 1, -1, -1):
        dv = dv * z + v
        v = v * z + p[i]
    return v, dv


@numba.njit(cache=True)
def variance(a: FloatArray, b: FloatArray) -> tuple[bool, float]:
    """``(stable, sum_k h_k^2)`` of ``H = b / a`` (ascending, ``b.size <= a.size``, ``a``'s leading coefficient > 0).

    ``stable``: every root of ``a`` strictly inside the unit circle; the sum is meaningful only then.
    """
    n = a.size - 1
    ak = a[::-1].copy()  # descending: ak[0] z^n + ... + ak[n]
    bk = np.zeros(n + 1)
    for i in range(b.size):
        bk[n - i] = b[i]
    a0 = ak[0]
    total = 0.0
    ok = a0 > 0.0
    rev = np.empty(n + 1)
    for k in range(n, 0, -1):
        alpha = ak[k] / ak[0]
        beta = bk[k] / ak[0]
        total += beta * bk[k]
        for i in range(k + 1):
            rev[i] = ak[k - i]
        for i in range(k):
            ak[i] -= alpha * rev[i]
            bk[i] -= beta * rev[i]
        if not ak[0] > 0.0:  # a root on or outside the unit circle (nan too)
            ok = False
            break
    if ok:
        total += bk[0] * bk[0] / ak[0]
    return ok, total / a0


@numba.njit(cache=True)
def stable(a: FloatArray) -> bool:
    """Whether every root of ``a`` (ascending, leading coefficient > 0) is strictly inside the unit circle (Jury)."""
    return variance(a, np.zeros(1))[0]
