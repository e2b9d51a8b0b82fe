"""The sampled loop broken at the actuator input, in frequency: its response, crossings and margins, per (law, plant) pair.

One implementation for the judge (:mod:`tuner.judge.margins`), the sweep's per-scenario judgement
(:mod:`tuner.sweep.robustness`) and the margin-aware searches (:mod:`tuner.design.margin_goal`). The loop,
with the negative-feedback convention of python-control::

    L(z) = -z^-D K(z) [Py(z); Pd(z)],   [Py; Pd] = [Cy; Cd] (zI - Phi)^-1 Gamma,   K(z) = c (zI - A)^-1 b + d,   z = e^{j w Ts}

is evaluated exactly (a pivoted solve of ``zI - Phi`` and of ``zI - A`` at every frequency, no modal form
to condition) with its derivative ``dL/du`` in ``u = log w``, by a numba kernel, one pair at a time:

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

__all__ = ["GRID", "OUT", "TOL", "W_MIN", "closed_loops", "grid", "law_on_grid", "pair_margins"]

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
def _solve(m: ComplexArray, rhs: ComplexArray) -> None:
    """Solve ``m x = rhs`` (n, k) in place by Gaussian elimination with partial pivoting (``m`` is overwritten)."""
    n = m.shape[0]
    k = rhs.shape[1]
    for col in range(n):
        piv = col
        best = abs(m[col, col])
        for r in range(col + 1, n):
            if abs(m[r, col]) > best:
                best, piv = abs(m[r, col]), r
        if piv != col:
            for j in range(n):
                m[col, j], m[piv, j] = m[piv, j], m[col, j]
            for j in range(k):
                rhs[col, j], rhs[piv, j] = rhs[piv, j], rhs[col, j]
        for r in range(col + 1, n):
            f = m[r, col] / m[col, col]
            if f != 0:
                for j in range(col, n):
                    m[r, j] -= f * m[col, j]
                for j in range(k):
                    rhs[r, j] -= f * rhs[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(k):
            s = rhs[col, j]
            for q in range(col + 1, n):
                s -= m[col, q] * rhs[q, j]
            rhs[col, j] = s / m[col, col]


@numba.njit(cache=True)
def _resolvent(a: FloatArray, z: complex, rhs: ComplexArray, work: ComplexArray) -> None:
    """``rhs`` (n, k) <- ``(zI - a)^-1 rhs``, then its second column block ``(zI - a)^-2`` of the first (see callers)."""
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = -a[i, j]
        work[i, i] += z
    _solve(work, rhs)


@numba.njit(cache=True)
def _loop_at(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int,
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
    ts: float, w: float, wp: ComplexArray, wl: ComplexArray, rp: ComplexArray, rl: ComplexArray,
) -> tuple[complex, complex]:  # fmt: skip
    """``L`` and ``dL/du`` (u = log w) of one pair at ``w`` [rad/s]; ``wp, rp, wl, rl`` are work arrays."""
    z = complex(math.cos(w * ts), math.sin(w * ts))
    nx = phi.shape[0]
    for i in range(nx):  # x = (zI - Phi)^-1 Gamma, then (zI - Phi)^-1 x
        rp[i, 0] = gamma[i]
    _resolvent(phi, z, rp[:, 0:1], wp)
    for i in range(nx):
        rp[i, 1] = rp[i, 0]
    _resolvent(phi, z, rp[:, 1:2], wp)
    py = pd = dpy = dpd = 0j
    for i in range(nx):
        py += cm[0, i] * rp[i, 0]
        pd += cm[1, i] * rp[i, 0]
        dpy -= cm[0, i] * rp[i, 1]
        dpd -= cm[1, i] * rp[i, 1]
    nc = a.shape[0]
    ky, kd, dky, dkd = complex(d[0]), complex(d[1]), 0j, 0j
    if nc > 0:
        for i in range(nc):
            rl[i, 0], rl[i, 1] = b[i, 0], b[i, 1]
        _resolvent(a, z, rl[:, 0:2], wl)
        for i in range(nc):
            rl[i, 2], rl[i, 3] = rl[i, 0], rl[i, 1]
        _resolvent(a, z, rl[:, 2:4], wl)
        for i in range(nc):
            ky += c[i] * rl[i, 0]
            kd += c[i] * rl[i, 1]
            dky -= c[i] * rl[i, 2]
            dkd -= c[i] * rl[i, 3]
    return _assemble(ky * py + kd * pd, dky * py + dkd * pd + ky * dpy + kd * dpd, z, delay, w, ts)


@numba.njit(cache=True)
def _assemble(kp: complex, dkp: complex, z: complex, delay: int, w: float, ts: float) -> tuple[complex, complex]:
    """``L = -KP z^-D`` and ``dL/du = w jTs z dL/dz`` from ``KP`` and ``d(KP)/dz``."""
    zd = z**-delay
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
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
    ts: float, wp: ComplexArray, wl: ComplexArray, rp: ComplexArray, rl: ComplexArray,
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
        lv, lu = _loop_at(phi, gamma, cm, delay, a, b, c, d, ts, w, wp, wl, rp, rl)
        fc = _value(kind, lv, lu, w * ts)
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
def _pair(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: int,
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
    kg: ComplexArray, dkg: ComplexArray, w: FloatArray, ts: float, out: FloatArray,
) -> None:  # fmt: skip
    """The margins of one pair into ``out`` (:data:`OUT`); ``kg``, ``dkg`` (W, 2): the law and its dK/dz on the grid ``w``."""
    nw = w.size
    nx, nc = phi.shape[0], a.shape[0]
    wp = np.empty((nx, nx), dtype=np.complex128)
    rp = np.empty((nx, 2), dtype=np.complex128)
    wl = np.empty((max(nc, 1), max(nc, 1)), dtype=np.complex128)
    rl = np.empty((max(nc, 1), 4), dtype=np.complex128)
    u = np.log(w)
    f = np.empty((5, nw))  # the five kinds of _value on the grid
    bal = np.empty(nw)
    re = np.empty(nw)
    for k in range(nw):
        theta = w[k] * ts
        z = complex(math.cos(theta), math.sin(theta))
        if k == nw - 1:
            z = -1.0 + 0j
        for i in range(nx):
            rp[i, 0] = gamma[i]
        _resolvent(phi, z, rp[:, 0:1], wp)
        for i in range(nx):
            rp[i, 1] = rp[i, 0]
        _resolvent(phi, z, rp[:, 1:2], wp)
        py = pd = dpy = dpd = 0j
        for i in range(nx):
            py += cm[0, i] * rp[i, 0]
            pd += cm[1, i] * rp[i, 0]
            dpy -= cm[0, i] * rp[i, 1]
            dpd -= cm[1, i] * rp[i, 1]
        lv, lu = _assemble(kg[k, 0] * py + kg[k, 1] * pd, dkg[k, 0] * py + dkg[k, 1] * pd + kg[k, 0] * dpy + kg[k, 1] * dpd,
                           z, delay, w[k], ts)  # fmt: skip
        if k == nw - 1:  # L(-1) is real and dL/du imaginary there: rounding must not fake a crossing
            lv = complex(lv.real, 0.0)
            lu = complex(0.0, lu.imag)
        for kind in range(4):
            f[kind, k] = _value(kind, lv, lu, theta)
        f[4, k] = _value(4, lv, lu, theta) if k < nw - 1 else np.nan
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
                roots[0] = _root(kind, u[k], u[k + 1], f0, f1, phi, gamma, cm, delay, a, b, c, d, ts, wp, wl, rp, rl)
                n = 1
            else:  # an extremum heading for zero inside the interval: split the interval there
                g0, g1 = f[kind + 3, k], f[kind + 3, k + 1]
                if g0 * g1 < 0.0 and f0 * g0 < 0.0 and f0 * f1 > 0.0:
                    um = _root(kind + 3, u[k], u[k + 1], g0, g1, phi, gamma, cm, delay, a, b, c, d, ts, wp, wl, rp, rl)
                    lv, lu = _loop_at(phi, gamma, cm, delay, a, b, c, d, ts, math.exp(um), wp, wl, rp, rl)
                    fm = _value(kind, lv, lu, math.exp(um) * ts)
                    if fm * f0 < 0.0:
                        roots[0] = _root(kind, u[k], um, f0, fm, phi, gamma, cm, delay, a, b, c, d, ts, wp, wl, rp, rl)
                        roots[1] = _root(kind, um, u[k + 1], fm, f1, phi, gamma, cm, delay, a, b, c, d, ts, wp, wl, rp, rl)
                        n = 2
            for r in range(n):
                wr = math.exp(roots[r])
                lv, lu = _loop_at(phi, gamma, cm, delay, a, b, c, d, ts, wr, wp, wl, rp, rl)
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
                wr = math.exp(_root(2, u[k], u[k + 1], g0, g1, phi, gamma, cm, delay, a, b, c, d, ts, wp, wl, rp, rl))
            lv, lu = _loop_at(phi, gamma, cm, delay, a, b, c, d, ts, wr, wp, wl, rp, rl)
            v = abs(1.0 / (1.0 + lv) - 0.5)
            if v > best:
                best, disk_freq = v, wr
    out[0], out[1], out[2], out[3] = upper, lower, phase, dmargin
    out[4], out[5], out[6], out[7] = 1.0 / best, gain_freq, phase_freq, disk_freq


@numba.njit(cache=True)
def _pairs(
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: NDArray[np.int64],
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray,
    kg: ComplexArray, dkg: ComplexArray, w: FloatArray, ts: float, out: FloatArray,
) -> None:  # fmt: skip
    """Every (law, plant) pair: ``out`` (C, S, 8)."""
    for j in range(a.shape[0]):
        for i in range(phi.shape[0]):
            _pair(phi[i], gamma[i], cm[i], delay[i], a[j], b[j], c[j], d[j], kg[j], dkg[j], w, ts, out[j, i])


def pair_margins(
    law: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    phi: FloatArray, gamma: FloatArray, cm: FloatArray, delay: NDArray[np.int64], sample_time: float,
) -> FloatArray:  # fmt: skip
    """Margins (C, S, 8) (columns :data:`OUT`) of stacked laws ``(a (C, nc, nc), b (C, nc, 2), c (C, nc), d (C, 2))`` on
    every plant ``phi (S, n, n), gamma (S, n), cm (S, 2, n) = [Cy; Cd], delay (S,)`` [samples] at ``sample_time`` [s].

    Units: gain margins [dB], phase [deg], delay [ms], disk (a number), frequencies [rad/s]; ``inf`` where
    there is no crossing of that kind, ``nan`` frequencies with it. Stability is not checked here.
    """
    a, b, c, d = (np.ascontiguousarray(x, dtype=np.float64) for x in law)
    w = grid(sample_time)
    kg, dkg = law_on_grid(a, b, c, d, np.exp(1j * w * sample_time))
    kg[:, -1] = kg[:, -1].real  # K(-1) is real
    out = np.empty((a.shape[0], phi.shape[0], len(OUT)))
    _pairs(
        np.ascontiguousarray(phi, dtype=np.float64), np.ascontiguousarray(gamma, dtype=np.float64),
        np.ascontiguousarray(cm, dtype=np.float64), np.ascontiguousarray(delay, dtype=np.int64),
        a, b, c, d, kg, dkg, w, float(sample_time), out,
    )  # fmt: skip
    return out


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
