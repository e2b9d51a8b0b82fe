"""The sampled loop broken at the actuator input, in frequency: its response, crossings and margins, per (law, plant) pair.

One implementation for the judge (:mod:`tuner.judge.margins`), the sweep's per-scenario judgement
(:mod:`tuner.sweep.robustness`) and the margin-aware searches (:mod:`tuner.design.margin_goal`). The loop,
with the negative-feedback convention of python-control::

    L(z) = -z^-D K(z) [Py(z); Pd(z)],   [Py; Pd] = [Cy; Cd] (zI - Phi)^-1 Gamma,   K(z) = c (zI - A)^-1 b + d,   z = e^{j w Ts}

is evaluated exactly with its derivative ``dL/du`` in ``u = log w`` (the plant's ``(zI - Phi)^-1`` by its 3x3
adjugate, defective plants included; the law by its modal form, or a pivoted LU of ``zI - A`` when its
eigenvectors are ill conditioned), by a numba kernel, one pair at a time:

1. **Coarse grid.** :data:`GRID` log-spaced frequencies from :data:`W_MIN` to the Nyquist frequency pi/Ts
   (:func:`grid`, the one place that defines it): a step of 6.6 % in frequency at 100 Hz.
2. **Brackets.** Per grid interval, a sign change of ``log|L|`` (a gain crossover), of ``Im L / sin(w Ts)``
   (a crossing of the real axis; ``Im L`` is odd about the Nyquist frequency, so the quotient has a finite,
   generally non-zero, value there and a crossing just below Nyquist is seen) and a change from rising to
   falling of ``log|S - 1/2|`` (a peak of the disk margin's function). An interval whose ends have the same
   sign but whose derivatives show an extremum heading for zero (e.g. ``log|L|`` positive at both ends,
   falling at the left and rising at the right) is split at that extremum, found by the same root finder on
   the derivative: a pair of crossings inside one interval is not missed. What can be missed is a feature
   with two extrema inside one grid step (6.6 %), which takes a pole within a few per cent of the unit
   circle; the tests check the paper rig's vertices and random interior plants and laws against a dense
   python-control response.
3. **Refinement** of every bracket by the Illinois variant of regula falsi in ``u`` to :data:`TOL`
   (1e-12 relative frequency), on the exact ``L``.

Margins from the refined crossings as :mod:`tuner.judge.margins` defines them (gain margins both
directions, phase margin, delay margin, disk margin ``1 / max |S - 1/2|``, the largest of the refined peaks
and every grid value). Stability (every eigenvalue of the unsaturated closed loop inside the unit circle) is
checked separately (:func:`closed_loops`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["GRID", "OUT", "TOL", "W_MIN", "closed_loops", "grid", "law_on_grid", "loop_response", "pair_margins"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

GRID = 200
"""Coarse grid frequencies per pair, log-spaced from :data:`W_MIN` to pi/Ts (refinement does the rest)."""

W_MIN = 1e-3
"""Lowest grid frequency [rad/s]: far below any crossover of an attitude loop (1-30 rad/s)."""

TOL = 1e-12
"""Refined crossings and peaks: bracket width in log frequency (relative frequency)."""

OUT = ("upper_db", "lower_db", "phase_deg", "delay_ms", "disk", "gain_freq", "phase_freq", "disk_freq")
"""Columns of :func:`pair_margins`' result."""

_ITER = 80  # Illinois steps at most (it takes 6-10 to TOL from a grid interval)


def grid(sample_time: float) -> FloatArray:
    """The coarse grid [rad/s]: :data:`GRID` log-spaced frequencies from :data:`W_MIN` to pi / ``sample_time``."""
    return np.geomspace(W_MIN, math.pi / sample_time, GRID)


def law_on_grid(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, z: ComplexArray) -> tuple[ComplexArray, ComplexArray]:
    """``K`` and ``dK/dz`` of stacked laws (a (C, nc, nc), b (C, nc, 2), c (C, nc), d (C, 2)) at ``z`` (W,): (C, W, 2) each."""
    cands, nc = a.shape[0], a.shape[1]
    if nc == 0:
        return np.repeat(d[:, None, :].astype(complex), z.size, axis=1), np.zeros((cands, z.size, 2), dtype=complex)
    m = z[None, :, None, None] * np.eye(nc) - a[:, None]
    x = np.linalg.solve(m, np.broadcast_to(b[:, None] + 0j, (cands, z.size, nc, 2)))
    x2 = np.linalg.solve(m, x)
    k = np.einsum("ci,cwij->cwj", c, x) + d[:, None, :]
    return np.asarray(k), np.asarray(-np.einsum("ci,cwij->cwj", c, x2))


@numba.njit(cache=True)
def _plant_at(phi: FloatArray, gamma: FloatArray, cm: FloatArray, z: complex) -> tuple[complex, complex, complex, complex]:
    """``Py, Pd`` and their ``d/dz`` at ``z`` for a 3-state plant: ``(zI - Phi)^-1`` by its adjugate (exact for any
    plant, defective ones included; ``zI - Phi`` is well away from singular on the unit circle for a plant without
    poles on it)."""
    m00, m01, m02 = z - phi[0, 0], -phi[0, 1], -phi[0, 2]
    m10, m11, m12 = -phi[1, 0], z - phi[1, 1], -phi[1, 2]
    m20, m21, m22 = -phi[2, 0], -phi[2, 1], z - phi[2, 2]
    c00, c01, c02 = m11 * m22 - m12 * m21, m12 * m20 - m10 * m22, m10 * m21 - m11 * m20
    c10, c11, c12 = m02 * m21 - m01 * m22, m00 * m22 - m02 * m20, m01 * m20 - m00 * m21
    c20, c21, c22 = m01 * m12 - m02 * m11, m02 * m10 - m00 * m12, m00 * m11 - m01 * m10
    inv = 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)
    g0, g1, g2 = gamma[0], gamma[1], gamma[2]
    x0 = (c00 * g0 + c10 * g1 + c20 * g2) * inv  # x = (zI - Phi)^-1 Gamma
    x1 = (c01 * g0 + c11 * g1 + c21 * g2) * inv
    x2 = (c02 * g0 + c12 * g1 + c22 * g2) * inv
    y0 = (c00 * x0 + c10 * x1 + c20 * x2) * inv  # (zI - Phi)^-1 x
    y1 = (c01 * x0 + c11 * x1 + c21 * x2) * inv
    y2 = (c02 * x0 + c12 * x1 + c22 * x2) * inv
    py = cm[0, 0] * x0 + cm[0, 1] * x1 + cm[0, 2] * x2
    pd = cm[1, 0] * x0 + cm[1, 1] * x1 + cm[1, 2] * x2
    return py, pd, -(cm[0, 0] * y0 + cm[0, 1] * y1 + cm[0, 2] * y2), -(cm[1, 0] * y0 + cm[1, 1] * y1 + cm[1, 2] * y2)


@numba.njit(cache=True)
def _law_at(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, z: complex, lu: ComplexArray, x: ComplexArray
) -> tuple[complex, complex, complex, complex]:
    """``K = [Ky, Kd]`` and ``dK/dz`` at ``z``: ``zI - A`` factored (LU, partial pivoting) into ``lu``; ``x`` (nc, 4) work."""
    nc = a.shape[0]
    ky, kd = complex(d[0]), complex(d[1])
    if nc == 0:
        return ky, kd, 0j, 0j
    for i in range(nc):
        for j in range(nc):
            lu[i, j] = -a[i, j]
        lu[i, i] += z
        x[i, 0], x[i, 1] = b[i, 0], b[i, 1]
    for col in range(nc):  # factor, applying the row operations to x's first two columns as they go
        piv, best = col, abs(lu[col, col])
        for r in range(col + 1, nc):
            if abs(lu[r, col]) > best:
                piv, best = r, abs(lu[r, col])
        if piv != col:
            for j in range(nc):
                lu[col, j], lu[piv, j] = lu[piv, j], lu[col, j]
            x[col, 0], x[piv, 0] = x[piv, 0], x[col, 0]
            x[col, 1], x[piv, 1] = x[piv, 1], x[col, 1]
            x[col, 2] = piv  # the pivot, kept for the second solve
        else:
            x[col, 2] = col
        for r in range(col + 1, nc):
            f = lu[r, col] / lu[col, col]
            lu[r, col] = f
            for j in range(col + 1, nc):
                lu[r, j] -= f * lu[col, j]
            x[r, 0] -= f * x[col, 0]
            x[r, 1] -= f * x[col, 1]
    _back(lu, x, 0)
    _back(lu, x, 1)
    for i in range(nc):  # the second solve: (zI - A)^-1 X, the pivots replayed
        x[i, 3] = x[i, 0]
    _forward(lu, x)
    _back(lu, x, 3)
    dky = 0j
    for i in range(nc):
        ky += c[i] * x[i, 0]
        kd += c[i] * x[i, 1]
        dky -= c[i] * x[i, 3]
        x[i, 3] = x[i, 1]
    _forward(lu, x)
    _back(lu, x, 3)
    dkd = 0j
    for i in range(nc):
        dkd -= c[i] * x[i, 3]
    return ky, kd, dky, dkd


@numba.njit(cache=True)
def _forward(lu: ComplexArray, x: ComplexArray) -> None:
    """Column 3 of ``x`` <- ``L^-1 P`` of it: the factorisation's row swaps (kept in column 2; whole rows were swapped,
    the multipliers with them) all first, then forward substitution with the unit lower triangle of ``lu``."""
    n = lu.shape[0]
    for col in range(n):
        piv = int(x[col, 2].real)
        x[col, 3], x[piv, 3] = x[piv, 3], x[col, 3]
    for col in range(n):
        for r in range(col + 1, n):
            x[r, 3] -= lu[r, col] * x[col, 3]


@numba.njit(cache=True)
def _back(lu: ComplexArray, x: ComplexArray, col: int) -> None:
    """Back substitution with the upper triangle of ``lu`` on column ``col`` of ``x``, in place."""
    n = lu.shape[0]
    for i in range(n - 1, -1, -1):
        s = x[i, col]
        for q in range(i + 1, n):
            s -= lu[i, q] * x[q, col]
        x[i, col] = s / lu[i, i]


@numba.njit(cache=True)
def _loop_at(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int,
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, lam: ComplexArray, res: ComplexArray,
    ts: float, w: float, lu: ComplexArray, x: ComplexArray,
) -> tuple[complex, complex]:  # fmt: skip
    """``L`` and ``dL/du`` (u = log w) of one pair at ``w`` [rad/s]; ``lu``, ``x`` are work arrays (:func:`_law_at`)."""
    z = complex(math.cos(w * ts), math.sin(w * ts))
    py, pd, dpy, dpd = _plant_at(phi, gamma, cm, z)
    if lam.size == a.shape[0] and lam.size > 0:  # the law's modal form: K = sum res_i / (z - lam_i) + d
        ky, kd, dky, dkd = complex(d[0]), complex(d[1]), 0j, 0j
        for i in range(lam.size):
            q = 1.0 / (z - lam[i])
            ky += res[i, 0] * q
            kd += res[i, 1] * q
            dky -= res[i, 0] * q * q
            dkd -= res[i, 1] * q * q
    else:
        ky, kd, dky, dkd = _law_at(a, b, c, d, z, lu, x)
    return _assemble(ky * py + kd * pd, dky * py + dkd * pd + ky * dpy + kd * dpd, z, delay, w, ts)


@numba.njit(cache=True)
def _assemble(kp: complex, dkp: complex, z: complex, delay: int, w: float, ts: float) -> tuple[complex, complex]:
    """``L = -KP z^-D`` and ``dL/du = w jTs z dL/dz`` from ``KP`` and ``d(KP)/dz``."""
    zd = 1.0 + 0j
    for _ in range(delay):  # z^-D; |z| = 1
        zd *= z.conjugate()
    lv = -kp * zd
    lz = -dkp * zd - delay * lv / z
    return lv, lz * 1j * ts * z * w


@numba.njit(cache=True)
def _value(kind: int, lv: complex, lu: complex, theta: float) -> float:
    """The function whose sign changes or zeros are sought, of kind 0 ``log|L|``, 1 ``Im L / sin(theta)``, 2 ``d/du
    log|S - 1/2|``, 3 ``d/du log|L|``, 4 ``d/du (Im L / sin(theta))``; ``theta = w Ts``."""
    if kind == 0:
        return math.log(abs(lv))
    if kind == 1:
        s = math.sin(theta)
        return lv.imag / s if s > 1e-14 else -lu.imag / theta
    if kind == 2:
        return -(lu / (1.0 - lv)).real - (lu / (1.0 + lv)).real
    if kind == 3:
        return (lu / lv).real
    s = math.sin(theta)
    return (lu.imag * s - theta * lv.imag * math.cos(theta)) / (s * s)


@numba.njit(cache=True)
def _root(
    kind: int, ua: float, ub: float, fa: float, fb: float,
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int,
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, lam: ComplexArray, res: ComplexArray,
    ts: float, lu: ComplexArray, x: ComplexArray,
) -> float:  # fmt: skip
    """The zero of the ``kind`` function (:func:`_value`) in ``[ua, ub]`` (log w; ``fa``, ``fb`` of opposite signs),
    by the Illinois method to :data:`TOL`."""
    side = 0
    uc = 0.5 * (ua + ub)
    for _ in range(_ITER):
        if ub - ua <= TOL:
            break
        uc = (ua * fb - ub * fa) / (fb - fa)
        if not ua < uc < ub:
            uc = 0.5 * (ua + ub)
        w = math.exp(uc)
        lv, lq = _loop_at(phi, gamma, cm, delay, a, b, c, d, lam, res, ts, w, lu, x)
        fc = _value(kind, lv, lq, w * ts)
        if fc == 0.0:
            return uc
        if (fc > 0.0) == (fa > 0.0):
            ua, fa = uc, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            ub, fb = uc, fc
            if side == -1:
                fa *= 0.5
            side = -1
    return uc if ub - ua > TOL else 0.5 * (ua + ub)


@numba.njit(cache=True)
def _near_poles(poles: ComplexArray, theta_min: float, ratio: float) -> FloatArray:
    """Extra angles [rad] around every pole within a grid step of the unit circle (the coarse grid's spacing is
    ``ratio``): at the pole's angle and at ``±delta 2^k`` from it, ``delta = |1 - |p||``, up to one grid step; a
    feature of the response narrower than the grid comes from such a pole (open loop: a peak of ``L``; closed
    loop: a peak of ``S``)."""
    out = np.empty(poles.size * 64)
    n = 0
    step = ratio - 1.0
    for p in poles:
        r = abs(p)
        if not (r > 0.5):  # nan included
            continue
        ang = abs(math.atan2(p.imag, p.real))
        delta = abs(1.0 - r)
        if ang <= theta_min or delta >= step * ang:
            continue
        if ang < math.pi:
            out[n] = ang
            n += 1
        o = max(0.5 * delta, 1e-9 * ang)
        while o < step * ang and n < out.size - 2:
            if ang - o > theta_min:
                out[n] = ang - o
                n += 1
            if ang + o < math.pi:
                out[n] = ang + o
                n += 1
            o *= 2.0
    return np.sort(out[:n])


@numba.njit(cache=True)
def _merged(wg: FloatArray, extra: FloatArray) -> tuple[FloatArray, NDArray[np.int64]]:
    """The grid ``wg`` and the sorted ``extra`` frequencies merged; ``src`` is each one's grid index, -1 for an extra."""
    n = wg.size + extra.size
    w = np.empty(n)
    src = np.empty(n, dtype=np.int64)
    i = j = 0
    for k in range(n):
        if j < extra.size and (i >= wg.size - 1 or extra[j] < wg[i]):  # the Nyquist frequency stays last
            w[k], src[k] = extra[j], -1
            j += 1
        else:
            w[k], src[k] = wg[i], i
            i += 1
    return w, src


@numba.njit(cache=True)
def _pair(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int,
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, lam: ComplexArray, res: ComplexArray,
    kg: ComplexArray, dkg: ComplexArray, wg: FloatArray, poles: ComplexArray, ts: float, out: FloatArray,
) -> None:  # fmt: skip
    """The margins of one pair into ``out`` (:data:`OUT`); ``kg``, ``dkg`` (W, 2): the law and its dK/dz on the grid
    ``wg``; ``poles``: the loop's poles, open and closed (:func:`_near_poles` adds frequencies around them)."""
    nc = a.shape[0]
    lu = np.empty((max(nc, 1), max(nc, 1)), dtype=np.complex128)
    x = np.empty((max(nc, 1), 4), dtype=np.complex128)
    w, src = _merged(wg, _near_poles(poles, wg[0] * ts, wg[1] / wg[0]) / ts)
    nw = w.size
    u = np.log(w)
    f = np.empty((5, nw))  # the five kinds of _value on the grid
    bal = np.empty(nw)
    re = np.empty(nw)
    for k in range(nw):
        theta = w[k] * ts
        z = complex(math.cos(theta), math.sin(theta))
        if k == nw - 1:
            z = -1.0 + 0j
        j = src[k]
        if j >= 0:
            py, pd, dpy, dpd = _plant_at(phi, gamma, cm, z)
            lv, lq = _assemble(kg[j, 0] * py + kg[j, 1] * pd, dkg[j, 0] * py + dkg[j, 1] * pd + kg[j, 0] * dpy + kg[j, 1] * dpd,
                               z, delay, w[k], ts)  # fmt: skip
        else:
            lv, lq = _loop_at(phi, gamma, cm, delay, a, b, c, d, lam, res, ts, w[k], lu, x)
        if k == nw - 1:  # L(-1) is real and dL/du imaginary there: rounding must not fake a crossing
            lv = complex(lv.real, 0.0)
            lq = complex(0.0, lq.imag)
        for kind in range(4):
            f[kind, k] = _value(kind, lv, lq, theta)
        f[4, k] = _value(4, lv, lq, theta) if k < nw - 1 else np.nan
        bal[k] = abs(1.0 / (1.0 + lv) - 0.5)
        re[k] = lv.real

    inf = np.inf
    upper = lower = phase = dmargin = inf
    gain_freq = phase_freq = np.nan
    best = -1.0
    disk_freq = np.nan
    for k in range(nw):
        if bal[k] > best:
            best, disk_freq = bal[k], w[k]
    if re[nw - 1] < 0.0:  # the Nyquist frequency is a phase crossover
        gm = -20.0 * math.log10(-re[nw - 1])
        if gm > 0:
            upper, gain_freq = gm, w[nw - 1]
        else:
            lower = -gm
    roots = np.empty(8)
    for k in range(nw - 1):
        for kind in range(2):  # 0 gain crossovers, 1 phase crossovers
            f0, f1 = f[kind, k], f[kind, k + 1]
            n = 0
            if f0 * f1 < 0.0:
                roots[0] = _root(kind, u[k], u[k + 1], f0, f1, phi, gamma, cm, delay, a, b, c, d, lam, res, ts, lu, x)
                n = 1
            else:  # an extremum heading for zero inside the interval: split the interval there
                g0, g1 = f[kind + 3, k], f[kind + 3, k + 1]
                if g0 * g1 < 0.0 and f0 * g0 < 0.0 and f0 * f1 > 0.0:
                    um = _root(kind + 3, u[k], u[k + 1], g0, g1, phi, gamma, cm, delay, a, b, c, d, lam, res, ts, lu, x)
                    lv, lq = _loop_at(phi, gamma, cm, delay, a, b, c, d, lam, res, ts, math.exp(um), lu, x)
                    fm = _value(kind, lv, lq, math.exp(um) * ts)
                    if fm * f0 < 0.0:
                        roots[0] = _root(kind, u[k], um, f0, fm, phi, gamma, cm, delay, a, b, c, d, lam, res, ts, lu, x)
                        roots[1] = _root(kind, um, u[k + 1], fm, f1, phi, gamma, cm, delay, a, b, c, d, lam, res, ts, lu, x)
                        n = 2
            for r in range(n):
                wr = math.exp(roots[r])
                lv, lq = _loop_at(phi, gamma, cm, delay, a, b, c, d, lam, res, ts, wr, lu, x)
                if kind == 0:
                    ang = math.degrees(math.atan2(lv.imag, lv.real))
                    pm = ang - 360.0 * math.floor(ang / 360.0) - 180.0
                    if pm < phase:
                        phase, phase_freq = pm, wr
                    dm = math.radians(pm - 360.0 * math.floor(pm / 360.0)) / wr * 1e3
                    dmargin = min(dmargin, dm)
                elif lv.real < 0.0:
                    gm = -20.0 * math.log10(-lv.real)
                    if gm > 0.0:
                        if gm < upper:
                            upper, gain_freq = gm, wr
                    else:
                        lower = min(lower, -gm)
        g0, g1 = f[2, k], f[2, k + 1]
        if g0 > 0.0 and g1 <= 0.0:  # a peak of |S - 1/2|
            wr = w[k + 1]
            if g1 < 0.0:
                wr = math.exp(_root(2, u[k], u[k + 1], g0, g1, phi, gamma, cm, delay, a, b, c, d, lam, res, ts, lu, x))
            lv, lq = _loop_at(phi, gamma, cm, delay, a, b, c, d, lam, res, ts, wr, lu, x)
            v = abs(1.0 / (1.0 + lv) - 0.5)
            if v > best:
                best, disk_freq = v, wr
    out[0], out[1], out[2], out[3] = upper, lower, phase, dmargin
    out[4], out[5], out[6], out[7] = 1.0 / best, gain_freq, phase_freq, disk_freq


@numba.njit(cache=True)
def _pairs(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: NDArray[np.int64],
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray, lam: ComplexArray, res: ComplexArray,
    modal: NDArray[np.bool_], kg: ComplexArray, dkg: ComplexArray, w: FloatArray, poles: ComplexArray, ts: float,
    out: FloatArray,
) -> None:  # fmt: skip
    """Every (law, plant) pair: ``out`` (C, S, 8); the law's modal form (``lam`` (C, nc), ``res`` (C, nc, 2)) where
    ``modal``, else its solves."""
    none = np.empty(0, dtype=np.complex128)
    for j in range(a.shape[0]):
        lj = lam[j] if modal[j] else none
        for i in range(phi.shape[0]):
            aj, bj, cj, dj = a[j], b[j], c[j], d[j]
            _pair(phi[i], gamma[i], cm[i], delay[i], aj, bj, cj, dj, lj, res[j], kg[j], dkg[j], w, poles[j, i], ts, out[j, i])


def _law_modes(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[ComplexArray, ComplexArray, NDArray[np.bool_]]:
    """Stacked laws' modal forms: poles (C, nc), residues (C, nc, 2) of ``K - d``, and whether each is usable (its
    eigenvectors well conditioned; a nearly defective law is solved instead, :func:`_law_at`)."""
    cands, nc = a.shape[0], a.shape[1]
    if nc == 0:
        return np.zeros((cands, 0), dtype=complex), np.zeros((cands, 0, 2), dtype=complex), np.zeros(cands, dtype=bool)
    lam, vec = np.linalg.eig(a)
    modal = np.linalg.cond(vec) <= 1e6
    safe = np.where(modal[:, None, None], vec, np.eye(nc))
    right = np.linalg.solve(safe, b.astype(complex))  # (C, nc, 2)
    left = np.einsum("ci,cij->cj", c, safe)  # (C, nc)
    return np.ascontiguousarray(lam, dtype=complex), np.ascontiguousarray(left[:, :, None] * right), np.asarray(modal)


def pair_margins(
    law: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: NDArray[np.int64], sample_time: float,
    closed: ComplexArray | None = None,
) -> FloatArray:  # fmt: skip
    """Margins (C, S, 8) (columns :data:`OUT`) of stacked laws ``(a (C, nc, nc), b (C, nc, 2), c (C, nc), d (C, 2))`` on
    every plant ``phi (S, n, n), gamma (S, n), cm (S, 2, n) = [Cy; Cd], delay (S,)`` [samples] at ``sample_time`` [s].

    Units: gain margins [dB], phase [deg], delay [ms], disk (a number), frequencies [rad/s]; ``inf`` where
    there is no crossing of that kind, ``nan`` frequencies with it. Stability is not checked here; ``closed`` (C, S, N)
    are the closed loops' eigenvalues if the caller has them (:func:`closed_loops`; computed here otherwise): with the
    plant's and the law's poles they place extra frequencies where the response has features narrower than the grid.
    """
    a, b, c, d = (np.ascontiguousarray(x, dtype=np.float64) for x in law)
    w = grid(sample_time)
    z = np.exp(1j * w * sample_time)
    lam, res, modal = _law_modes(a, b, c)
    q = 1.0 / (z[None, :, None] - lam[:, None, :])  # (C, W, nc): the modal form where usable (most laws)
    kg = np.einsum("cwi,cij->cwj", q, res) + d[:, None, :]
    dkg = -np.einsum("cwi,cij->cwj", q * q, res)
    if not modal.all():  # nearly defective laws: solved
        bad = ~modal
        kg[bad], dkg[bad] = law_on_grid(a[bad], b[bad], c[bad], d[bad], z)
    kg[:, -1] = kg[:, -1].real  # K(-1) is real
    out = np.empty((a.shape[0], phi.shape[0], len(OUT)))
    assert phi.shape[1:] == (3, 3), "plants are packed to 3 states"
    if closed is None:
        closed = np.asarray(np.linalg.eigvals(closed_loops((a, b, c, d), phi, gamma, cm, delay)[0]), dtype=np.complex128)
    cands, s = a.shape[0], phi.shape[0]
    opened = [np.broadcast_to(np.linalg.eigvals(phi)[None], (cands, s, 3))]
    if a.shape[1]:
        opened.append(np.broadcast_to(np.linalg.eigvals(a)[:, None], (cands, s, a.shape[1])))
    poles = np.ascontiguousarray(np.concatenate([closed, *opened], axis=-1), dtype=complex)
    _pairs(
        np.ascontiguousarray(phi, dtype=np.float64), np.ascontiguousarray(gamma, dtype=np.float64),
        np.ascontiguousarray(cm, dtype=np.float64), np.ascontiguousarray(delay, dtype=np.int64),
        a, b, c, d, lam, res, modal, kg, dkg, w, poles, float(sample_time), out,
    )  # fmt: skip
    return out


def loop_response(
    law: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int, sample_time: float, w: FloatArray,
) -> ComplexArray:  # fmt: skip
    """The loop ``L(e^{j w Ts})`` of one law ``(a (nc, nc), b (nc, 2), c (nc,), d (2,))`` on one packed plant (as
    :func:`pair_margins`) at the frequencies ``w`` [rad/s], by the kernel the margins are found with (for plots)."""
    a, b, c, d = (np.ascontiguousarray(np.asarray(x, dtype=np.float64)[None]) for x in law)
    lam, res, modal = _law_modes(a, b, c)
    nc = a.shape[1]
    lu = np.empty((max(nc, 1), max(nc, 1)), dtype=np.complex128)
    x = np.empty((max(nc, 1), 4), dtype=np.complex128)
    modes = lam[0] if modal[0] else np.empty(0, dtype=np.complex128)
    args = (np.ascontiguousarray(phi, dtype=np.float64), np.ascontiguousarray(gamma, dtype=np.float64),
            np.ascontiguousarray(cm, dtype=np.float64), int(delay), a[0], b[0], c[0], d[0],
            np.ascontiguousarray(modes), np.ascontiguousarray(res[0]))  # fmt: skip
    return np.array([_loop_at(*args, float(sample_time), float(wk), lu, x)[0] for wk in w], dtype=np.complex128)


def closed_loops(
    law: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: NDArray[np.int64],
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """The unsaturated closed loops of stacked laws (C) on plants (S) (as :func:`pair_margins`): ``A`` (C, S, N, N) and
    the command's row ``u = U X`` (C, S, N).

    State ``X = [x (n), u[k-1] .. u[k-m] (the delay line, m the longest delay), xc (the law's)]``; a plant with
    a shorter delay takes its input from the line's ``D``-th place (with none, the line is unused).
    """
    a, b, c, d = law
    cands, nc = a.shape[0], a.shape[1]
    s, nx = phi.shape[0], phi.shape[1]
    m = max(int(delay.max(initial=0)), 0)
    npl = nx + m
    n = npl + nc
    ap = np.zeros((s, npl, npl))
    bp = np.zeros((s, npl))
    ap[:, :nx, :nx] = phi
    rows = np.arange(s)
    late = delay > 0
    bp[~late, :nx] = gamma[~late]
    if m > 0:
        ap[rows[late], :nx, nx + delay[late] - 1] = gamma[late]
        bp[late, nx] = 1.0
        for j in range(1, m):
            ap[late, nx + j, nx + j - 1] = 1.0
    cp = np.zeros((s, 2, npl))
    cp[:, :, :nx] = cm
    urow = np.zeros((cands, s, n))
    urow[..., :npl] = np.einsum("cj,sjk->csk", d, cp)
    urow[..., npl:] = c[:, None, :]
    acl = np.zeros((cands, s, n, n))
    acl[:, :, :npl, :npl] = ap[None] + bp[None, :, :, None] * urow[:, :, None, :npl]
    acl[:, :, :npl, npl:] = bp[None, :, :, None] * urow[:, :, None, npl:]
    acl[:, :, npl:, :npl] = np.einsum("cij,sjk->csik", b, cp)
    acl[:, :, npl:, npl:] = a[:, None]
    return acl, urow
