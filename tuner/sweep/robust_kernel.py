"""The sweep's robustness judge compiled: each scenario's margins and command noise from its loop's polynomials, all cores.

:mod:`tuner.sweep.robustness` judges every drawn scenario on the margin floors and the command noise.
The loop is the one :mod:`tuner.judge.margins` and :func:`tuner.judge.loop_stability.command_noise_batch`
define; here it is written as polynomials in z (:mod:`tuner.judge.loop_polynomials`), and what depends on
the gain file alone is computed once per file (:class:`LoopTables`): the law's polynomials and their
values on the frequency grid, ``z^D`` times the law's denominator for every delay, the law's poles.
Per scenario (numba, ``prange`` over scenarios):

- the plant's polynomials (Leverrier); the closed loop's characteristic polynomial
  ``z^D dk den - (nky ny + nkd nd)`` and Jury's test of it (an unstable loop has every margin 0);
- ``L = -(nky ny + nkd nd) / (z^D dk den)`` on the grid of :func:`tuner.judge.loop_frequency.grid`, and
  the crossings and peaks bracketed and refined as :mod:`tuner.judge.loop_frequency` does, with two
  differences, both to skip the derivative ``dL/du`` on the grid: it is computed only where a bracket
  or a split needs it (the peaks of ``|S - 1/2|`` are bracketed at the grid's local maxima, a pair of
  crossings inside one interval looked for at the grid's local minima of ``|f|``), and the poles near
  the unit circle (which add frequencies, :func:`tuner.judge.loop_frequency._near_poles`) are the law's,
  and the plant's and the closed loop's found by Newton's method from the grid's local minima of
  ``|den|`` and ``|1 + L| |z^D dk den|``, not by eigenvalues;
- the command noise: ``u = -(my w_y + mr w_r) den z^D / (Q den z^D + my ny + mr nd)`` (the filter and the
  law as polynomials, :func:`noise_polynomials`) and its variance by Åström's recursion.

A test compares the margins with python-control's on seeded scenarios and the noise with the Lyapunov
sums of :func:`tuner.judge.loop_stability.command_noise_batch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.linear_law import LinearLaw
from tuner.judge.loop_frequency import _ITER, TOL, _merged, _near_poles, _value, grid
from tuner.judge.loop_polynomials import plant_polynomials, polymul, polyval, variance

__all__ = ["OUT", "LoopTables", "judge_batch", "law_polynomials", "loop_tables", "noise_polynomials"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

OUT = ("upper_db", "lower_db", "phase_deg", "delay_ms", "disk", "noise_rms", "stable")
"""Columns of :func:`judge_batch`'s result (stable: 1.0 or 0.0, of the loop without the filter)."""


def law_polynomials(law: LinearLaw) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(dk, nky, nkd)`` ascending: ``K = [nky, nkd] / dk`` of a linear law, by ``c (zI - A)^-1 b_j = (det(zI - A + b_j c)
    - det(zI - A)) / det(zI - A)`` (the matrix determinant lemma)."""
    a, b, c, d = (np.asarray(x, dtype=np.float64) for x in law)
    dk = np.poly(a) if a.shape[0] else np.ones(1)
    nums = []
    for j in range(2):
        num = d[j] * dk
        if a.shape[0]:
            num = num + np.poly(a - np.outer(b[:, j], c)) - dk
        nums.append(np.ascontiguousarray(num[::-1], dtype=np.float64))
    return np.ascontiguousarray(dk[::-1], dtype=np.float64), nums[0], nums[1]


def noise_polynomials(
    row: NDArray[np.float64], sample_time: float, time_constant: float, angle: bool
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(Q, my, mr)`` ascending: the filter and law about rest as ``u = -(my (y + w_y) + mr (ydot + w_r)) / Q``.

    row: ``[kr, ky, ki, kd, tf, u_max]``. The law (:func:`runtime.laws.servo_step` at r = 0, unclamped) is
    ``u = -(ky + ki Ts z / (z - 1)) e - (1 - ad) kd z / (z - ad) rate``; ``e`` is the complementary filter's
    ``z (a Ts rate + (1 - a) y_a) / (z - a)`` (Eq. 1-2, ``a = t_c / (t_c + Ts)``) on an angle axis, the measured
    ``y`` on the yaw-rate axis or with ``t_c = 0``.
    """
    _, ky, ki, kd, tf, _ = (float(v) for v in row)
    ts = sample_time
    ad = tf / (tf + ts)
    ke = np.array([-ky, ky + ki * ts])  # K_E (z - 1)
    kr_ = np.array([0.0, (1.0 - ad) * kd])  # K_R (z - ad)
    zm1, zmad = np.array([-1.0, 1.0]), np.array([-ad, 1.0])
    if angle and time_constant > 0.0:
        a = time_constant / (time_constant + ts)
        zma = np.array([-a, 1.0])
        q = polymul(polymul(zm1, zma), zmad)
        my = polymul(polymul(ke, np.array([0.0, 1.0 - a])), zmad)
        mr = polymul(polymul(ke, np.array([0.0, a * ts])), zmad) + polymul(polymul(kr_, zm1), zma)
    else:
        q = polymul(zm1, zmad)
        my = polymul(ke, zmad)
        mr = polymul(kr_, zm1)
    return q, my, mr


@dataclass(frozen=True)
class LoopTables:
    """What one gain file's judge needs, computed once (module docstring); see :func:`loop_tables`."""

    dk: FloatArray
    nky: FloatArray
    nkd: FloatArray
    w: FloatArray  #: the grid [rad/s]
    z: ComplexArray  #: e^{j w Ts}, the last exactly -1
    kyg: ComplexArray  #: nky(z)
    kdg: ComplexArray  #: nkd(z)
    dkg: ComplexArray  #: (MAX_DELAY + 1, W): z^D dk(z)
    law_poles: ComplexArray
    q: FloatArray
    my: FloatArray
    mr: FloatArray
    var_y: float  #: noise variance on the measured y [rad^2 or rad^2/s^2]
    var_r: float  #: noise variance on the rate [rad^2/s^2]
    sample_time: float
    margins: bool
    noise: bool


def loop_tables(
    law: LinearLaw, row: NDArray[np.float64] | None, sample_time: float, noise_var: tuple[float, float],
    time_constant: float, angle: bool, margins: bool = True,
) -> LoopTables:  # fmt: skip
    """The tables of one gain file: ``law`` for the margins, ``row`` (6,) for the command noise (None: not judged);
    ``noise_var``: the accelerometer angle's [rad^2] and the gyro's [rad^2/s^2] variances per sample."""
    dk, nky, nkd = law_polynomials(law)
    w = grid(sample_time)
    z = np.exp(1j * w * sample_time)
    z[-1] = -1.0
    kyg = np.polynomial.polynomial.polyval(z, nky)
    kdg = np.polynomial.polynomial.polyval(z, nkd)
    dkz = np.polynomial.polynomial.polyval(z, dk)
    dkg = np.stack([dkz * z**d for d in range(MAX_DELAY + 1)])
    poles = np.linalg.eigvals(law.a).astype(np.complex128) if law.a.shape[0] else np.zeros(0, dtype=np.complex128)
    if row is not None:
        q, my, mr = noise_polynomials(row, sample_time, time_constant, angle)
    else:
        q, my, mr = np.ones(1), np.zeros(1), np.zeros(1)
    var_y, var_r = (noise_var[0], noise_var[1]) if angle else (noise_var[1], 0.0)
    c = np.ascontiguousarray
    return LoopTables(
        c(dk), c(nky), c(nkd), c(w), c(z), c(kyg), c(kdg), c(dkg), c(poles), c(q), c(my), c(mr), float(var_y),
        float(var_r), float(sample_time), margins, row is not None,
    )  # fmt: skip


def judge_batch(tables: LoopTables, batch: ScenarioBatch) -> FloatArray:
    """Margins, command noise and stability (S, 7) (columns :data:`OUT`) of every packed scenario."""
    out = np.empty((len(batch), len(OUT)))
    t = tables
    _judge_all(
        np.ascontiguousarray(batch.phi), np.ascontiguousarray(batch.gamma), np.ascontiguousarray(batch.cy),
        np.ascontiguousarray(batch.cd), np.ascontiguousarray(batch.delay, dtype=np.int64),
        t.dk, t.nky, t.nkd, t.w, t.z, t.kyg, t.kdg, t.dkg, t.law_poles, t.q, t.my, t.mr, t.var_y, t.var_r,
        t.sample_time, t.margins, t.noise, out,
    )  # fmt: skip
    return out


@numba.njit(cache=True)
def _shifted(p: FloatArray, d: int) -> FloatArray:
    """``z^d p``."""
    out = np.zeros(p.size + d)
    out[d:] = p
    return out


@numba.njit(cache=True)
def _padded_sum(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.zeros(max(a.size, b.size))
    out[: a.size] += a
    out[: b.size] += b
    return out


@numba.njit(cache=True)
def _loop(z: complex, w: float, ts: float, nl: FloatArray, dl: FloatArray) -> tuple[complex, complex]:
    """``L = nl / dl`` and ``dL/du`` (u = log w) at ``z = e^{j w Ts}``."""
    vn, dn = polyval(nl, z)
    vd, dd = polyval(dl, z)
    lv = vn / vd
    return lv, (dn - lv * dd) / vd * 1j * ts * z * w


@numba.njit(cache=True)
def _at(w: float, ts: float) -> complex:
    return complex(math.cos(w * ts), math.sin(w * ts))


@numba.njit(cache=True)
def _root(kind: int, ua: float, ub: float, fa: float, fb: float, ts: float, nl: FloatArray, dl: FloatArray) -> float:
    """The zero of :func:`tuner.judge.loop_frequency._value` of ``kind`` in ``[ua, ub]`` (log w), Illinois to TOL."""
    side = 0
    uc = 0.5 * (ua + ub)
    for _ in range(_ITER):
        if ub - ua <= TOL:
            break
        uc = (ua * fb - ub * fa) / (fb - fa)
        if not ua < uc < ub:
            uc = 0.5 * (ua + ub)
        w = math.exp(uc)
        lv, lq = _loop(_at(w, ts), w, ts, nl, dl)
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
def _crossing(kind: int, ua: float, ub: float, fa: float, fb: float, ts: float, nl: FloatArray, dl: FloatArray) -> float:
    """The zero in ``[ua, ub]`` (log w) of a crossing function (kind 0 or 1 of :func:`tuner.judge.loop_frequency._value`),
    ``fa``, ``fb`` of opposite signs: Newton's method on its exact derivative (kind + 3), kept inside the bracket by
    bisection, to TOL (three or four steps from a grid interval where Illinois takes six to ten)."""
    uc = (ua * fb - ub * fa) / (fb - fa)
    if not ua < uc < ub:
        uc = 0.5 * (ua + ub)
    for _ in range(_ITER):
        w = math.exp(uc)
        lv, lq = _loop(_at(w, ts), w, ts, nl, dl)
        fc = _value(kind, lv, lq, w * ts)
        if fc == 0.0:
            return uc
        if (fc > 0.0) == (fa > 0.0):
            ua, fa = uc, fc
        else:
            ub, fb = uc, fc
        step = fc / _value(kind + 3, lv, lq, w * ts)
        un = uc - step
        if not ua < un < ub:
            un = 0.5 * (ua + ub)
        if abs(un - uc) <= TOL or ub - ua <= TOL:
            return un
        uc = un
    return uc


@numba.njit(cache=True)
def _newton_roots(p: FloatArray, zs: ComplexArray, theta: FloatArray, mags: FloatArray, out: ComplexArray, n: int) -> int:
    """Roots of ``p`` near the unit circle: Newton's method from every grid point ``zs[k]`` (angle ``theta[k]``) where
    ``mags = |p(zs)|^2`` has a local minimum and the first step is short enough for a root within a grid step or two
    of it (a pole :func:`tuner.judge.loop_frequency._near_poles` would act on); appended to ``out`` from ``n``."""
    for k in range(1, zs.size - 1):
        if not (mags[k] <= mags[k - 1] and mags[k] < mags[k + 1]) or n >= out.size:
            continue
        z = zs[k]
        for it in range(40):
            v, dv = polyval(p, z)
            if dv == 0:
                break
            step = v / dv
            if it == 0 and abs(step) > 0.2 * theta[k]:
                break
            z -= step
            if abs(step) < 1e-13:
                out[n] = z
                n += 1
                break
    return n


@numba.njit(cache=True)
def _derivative(k: int, z: ComplexArray, w: FloatArray, ts: float, nl: FloatArray, dl: FloatArray,
                lq: ComplexArray, have: NDArray[np.bool_]) -> complex:  # fmt: skip
    """``dL/du`` at frequency ``k``, computed once (at the Nyquist frequency, imaginary: ``L(-1)`` is real)."""
    if not have[k]:
        q = _loop(z[k], w[k], ts, nl, dl)[1]
        lq[k] = complex(0.0, q.imag) if k == w.size - 1 else q
        have[k] = True
    return complex(lq[k])


@numba.njit(cache=True)
def _near_minimum(f: FloatArray, k: int) -> bool:
    """Whether the interval ``k, k + 1`` touches a local minimum of ``f`` (>= 0) on the grid, where a pair of crossings
    inside one interval shows."""
    n = f.size
    at_k = (k == 0 or f[k] <= f[k - 1]) and f[k] <= f[k + 1]
    return at_k or (f[k + 1] <= f[k] and (k + 2 == n or f[k + 1] <= f[k + 2]))


@numba.njit(cache=True)
def _margins(
    w: FloatArray, u: FloatArray, z: ComplexArray, lr: FloatArray, li: FloatArray, invsin: FloatArray, ts: float,
    nl: FloatArray, dl: FloatArray, out: FloatArray,
) -> None:  # fmt: skip
    """Margins (out[:5]: upper, lower, phase, delay, disk) from ``L = lr + j li`` on the frequencies ``w`` (the last
    the Nyquist one, ``z`` there exactly -1; ``invsin``: 1 / sin(w Ts), unused there), as
    :func:`tuner.judge.loop_frequency._pair` takes them (module docstring for the differences)."""
    nw = w.size
    last = nw - 1
    m2 = lr * lr + li * li
    bal2 = ((1.0 - lr) ** 2 + li * li) / (4.0 * ((1.0 + lr) ** 2 + li * li))  # |S - 1/2|^2
    lq = np.zeros(nw, dtype=np.complex128)
    have = np.zeros(nw, dtype=np.bool_)
    f1 = li * invsin  # Im L / sin(w Ts)
    lv_last = complex(lr[last], 0.0)
    f1[last] = _value(1, lv_last, _derivative(last, z, w, ts, nl, dl, lq, have), math.pi)
    dist = np.empty((2, nw))  # how far each f is from zero, for the splits: max(|L|^2, |L|^-2) and |f1|
    for k in range(nw):
        dist[0, k] = max(m2[k], 1.0 / m2[k])
        dist[1, k] = abs(f1[k])
    inf = np.inf
    upper = lower = phase = dmargin = inf
    best2 = bal2.max()
    if lr[last] < 0.0:  # the Nyquist frequency is a phase crossover
        gm = -20.0 * math.log10(-lr[last])
        if gm > 0:
            upper = gm
        else:
            lower = -gm
    roots = np.empty(2)
    for k in range(nw - 1):
        for kind in range(2):
            if kind == 0:
                s0, s1 = m2[k] - 1.0, m2[k + 1] - 1.0
            else:
                s0, s1 = f1[k], f1[k + 1]
            n = 0
            if s0 * s1 < 0.0:
                f0 = 0.5 * math.log(m2[k]) if kind == 0 else s0
                fe = 0.5 * math.log(m2[k + 1]) if kind == 0 else s1
                if kind == 1 and lr[k] > 0.0 and lr[k + 1] > 0.0:
                    continue  # a crossing of the positive real axis: no gain margin there
                roots[0] = _crossing(kind, u[k], u[k + 1], f0, fe, ts, nl, dl)
                n = 1
            elif s0 * s1 > 0.0 and _near_minimum(dist[kind], k):
                f0 = 0.5 * math.log(m2[k]) if kind == 0 else s0
                fe = 0.5 * math.log(m2[k + 1]) if kind == 0 else s1
                q0 = _derivative(k, z, w, ts, nl, dl, lq, have)
                q1 = _derivative(k + 1, z, w, ts, nl, dl, lq, have)
                g0 = _value(kind + 3, complex(lr[k], li[k]), q0, w[k] * ts)
                g1 = _value(kind + 3, complex(lr[k + 1], li[k + 1]), q1, w[k + 1] * ts) if k + 1 < last or kind == 0 else np.nan
                if g0 * g1 < 0.0 and f0 * g0 < 0.0:
                    um = _root(kind + 3, u[k], u[k + 1], g0, g1, ts, nl, dl)
                    wm = math.exp(um)
                    lvm, lqm = _loop(_at(wm, ts), wm, ts, nl, dl)
                    fm = _value(kind, lvm, lqm, wm * ts)
                    if fm * f0 < 0.0:
                        roots[0] = _crossing(kind, u[k], um, f0, fm, ts, nl, dl)
                        roots[1] = _crossing(kind, um, u[k + 1], fm, fe, ts, nl, dl)
                        n = 2
            for r in range(n):
                wr = math.exp(roots[r])
                lv = _loop(_at(wr, ts), wr, ts, nl, dl)[0]
                if kind == 0:
                    ang = math.degrees(math.atan2(lv.imag, lv.real))
                    pm = ang - 360.0 * math.floor(ang / 360.0) - 180.0
                    phase = min(phase, pm)
                    dmargin = min(dmargin, math.radians(pm - 360.0 * math.floor(pm / 360.0)) / wr * 1e3)
                elif lv.real < 0.0:
                    gm = -20.0 * math.log10(-lv.real)
                    if gm > 0.0:
                        upper = min(upper, gm)
                    else:
                        lower = min(lower, -gm)
    best = math.sqrt(best2)
    for m in range(1, nw):  # peaks of |S - 1/2|: bracketed around the grid's local maxima
        if not (bal2[m] >= bal2[m - 1] and (m == last or bal2[m] >= bal2[m + 1])):
            continue
        for k in (m - 1, m):
            if k + 1 > last:
                continue
            g0 = _value(2, complex(lr[k], li[k]), _derivative(k, z, w, ts, nl, dl, lq, have), w[k] * ts)
            g1 = _value(2, complex(lr[k + 1], li[k + 1]), _derivative(k + 1, z, w, ts, nl, dl, lq, have), w[k + 1] * ts)
            if g0 > 0.0 and g1 < 0.0:
                wr = math.exp(_root(2, u[k], u[k + 1], g0, g1, ts, nl, dl))
                best = max(best, abs(1.0 / (1.0 + _loop(_at(wr, ts), wr, ts, nl, dl)[0]) - 0.5))
    out[0], out[1], out[2], out[3], out[4] = upper, lower, phase, dmargin, 1.0 / best


@numba.njit(cache=True, parallel=True)
def _judge_all(
    phi: FloatArray, gamma: FloatArray, cy: FloatArray, cd: FloatArray, delay: NDArray[np.int64],
    dk: FloatArray, nky: FloatArray, nkd: FloatArray, wg: FloatArray, zg: ComplexArray, kyg: ComplexArray,
    kdg: ComplexArray, dkg: ComplexArray, law_poles: ComplexArray, q: FloatArray, my: FloatArray, mr: FloatArray,
    var_y: float, var_r: float, ts: float, do_margins: bool, do_noise: bool, out: FloatArray,
) -> None:  # fmt: skip
    nw = wg.size
    theta = wg * ts
    theta_min = theta[0]
    ratio = wg[1] / wg[0]
    zr, zi = zg.real.copy(), zg.imag.copy()
    z2 = zg * zg
    z2r, z2i = z2.real.copy(), z2.imag.copy()
    z3 = z2 * zg
    z3r, z3i = z3.real.copy(), z3.imag.copy()
    kyr, kyi, kdr, kdi = kyg.real.copy(), kyg.imag.copy(), kdg.real.copy(), kdg.imag.copy()
    dkr, dki = dkg.real.copy(), dkg.imag.copy()
    invsin = 1.0 / np.sin(theta)
    invsin[nw - 1] = 0.0
    ug = np.log(wg)
    for s in numba.prange(phi.shape[0]):
        d = delay[s]
        den, ny, nd = plant_polynomials(phi[s], gamma[s], cy[s], cd[s])
        row = out[s]
        for j in range(6):
            row[j] = np.nan
        if do_margins:
            dl = _shifted(polymul(dk, den), d)
            nl = -_padded_sum(polymul(nky, ny), polymul(nkd, nd))
            cl = _padded_sum(dl, nl)
            ok = variance(cl, np.zeros(1))[0]
            row[6] = 1.0 if ok else 0.0
            if not ok:
                for j in range(5):
                    row[j] = 0.0
            else:
                lr, li = np.empty(nw), np.empty(nw)
                mden, mcl = np.empty(nw), np.empty(nw)
                c0, c1, c2 = den[0], den[1], den[2]
                y0, y1, y2 = ny[0], ny[1], ny[2]
                e0, e1, e2 = nd[0], nd[1], nd[2]
                for k in range(nw):  # L on the grid, in real arithmetic (vectorised)
                    dre = z3r[k] + c2 * z2r[k] + c1 * zr[k] + c0
                    dim = z3i[k] + c2 * z2i[k] + c1 * zi[k]
                    yre = y2 * z2r[k] + y1 * zr[k] + y0
                    yim = y2 * z2i[k] + y1 * zi[k]
                    ere = e2 * z2r[k] + e1 * zr[k] + e0
                    eim = e2 * z2i[k] + e1 * zi[k]
                    nre = -(kyr[k] * yre - kyi[k] * yim + kdr[k] * ere - kdi[k] * eim)
                    nim = -(kyr[k] * yim + kyi[k] * yre + kdr[k] * eim + kdi[k] * ere)
                    lre = dkr[d, k] * dre - dki[d, k] * dim
                    lim = dkr[d, k] * dim + dki[d, k] * dre
                    inv = 1.0 / (lre * lre + lim * lim)
                    lr[k] = (nre * lre + nim * lim) * inv
                    li[k] = (nim * lre - nre * lim) * inv
                    mden[k] = dre * dre + dim * dim
                    mcl[k] = (lre + nre) ** 2 + (lim + nim) ** 2
                li[nw - 1] = 0.0  # L(-1) is real
                cands = np.empty(law_poles.size + 2 * nw, dtype=np.complex128)
                cands[: law_poles.size] = law_poles
                n = _newton_roots(den, zg, theta, mden, cands, law_poles.size)
                n = _newton_roots(cl, zg, theta, mcl, cands, n)
                extra = _near_poles(cands[:n], theta_min, ratio) / ts
                if extra.size:
                    w, src = _merged(wg, extra)
                    zz = np.exp(1j * w * ts)
                    zz[-1] = -1.0
                    er, ei = np.empty(w.size), np.empty(w.size)
                    for k in range(w.size):
                        if src[k] >= 0:
                            er[k], ei[k] = lr[src[k]], li[src[k]]
                        else:
                            lv = _loop(zz[k], w[k], ts, nl, dl)[0]
                            er[k], ei[k] = lv.real, lv.imag
                    isin = 1.0 / np.sin(w * ts)
                    isin[-1] = 0.0
                    _margins(w, np.log(w), zz, er, ei, isin, ts, nl, dl, row)
                else:
                    _margins(wg, ug, zg, lr, li, invsin, ts, nl, dl, row)
        if do_noise:
            base = _shifted(den, d)
            cln = _padded_sum(polymul(q, base), _padded_sum(polymul(my, ny), polymul(mr, nd)))
            ok_y, iy = variance(cln, -polymul(my, base))
            ok_r, ir = variance(cln, -polymul(mr, base)) if var_r > 0.0 else (ok_y, 0.0)
            row[5] = math.sqrt(max(var_y * iy + var_r * ir, 0.0)) if ok_y and ok_r else np.inf
