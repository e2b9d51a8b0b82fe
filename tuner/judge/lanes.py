"""The evaluator's kernel in lanes: :data:`LANES` scenarios of one candidate simulated in lock step.

One closed-loop sample depends on the last, so one (candidate, scenario) pair is a serial chain that
no vector unit can shorten. :data:`LANES` pairs of the same candidate are independent chains: the
kernel runs them side by side, the time loop outside and the lane loop inside, and the lane loop is
branch-free (selects only, no call) so that LLVM turns it into vector instructions (``<8 x double>``
on this AVX-512 machine, ``<4 x double>`` with AVX2). The parameters and state of every lane live in
one flat array of rows of LANES doubles at constant offsets, so the compiler sees that the rows cannot
overlap. Why each of these is needed: docs/decisions.md, "Issue 11 part 7: the evaluator's lanes".
The arithmetic of each lane is that of
:func:`tuner.judge.evaluator._pairs`, operation for operation, so the results are bit for bit
the same (no fastmath: it would reorder the sums):

- the law is :func:`servo_lane`, :func:`runtime.laws.servo_step` with its two branches written as
  selects (both demands computed, one kept), proven equal to it in the tests;
- the delay line is four registers per lane and a select on the lane's delay;
- z = y / r of every sample is stored per lane (one store a sample); the loop keeps only indices:
  the first samples at or above 10 % and 90 %, the last sample outside the band (and the guard
  band), the last turning point, as doubles (exact below 2^53); after the loop the metrics read z
  at those indices (:func:`tuner.judge.metrics.crossing_at`, :func:`tuner.judge.metrics.settling_after`),
  and the final window is summed backwards, in the reference's order.

A block is (candidate, LANES consecutive scenarios); the last block of a candidate is padded with
copies of its last scenario, whose results are dropped.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, cast

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from tuner.judge.metrics import crossing_at, final_window_start, settling_after

__all__ = ["LANES", "Pairs", "blocks", "lane_blocks", "servo_lane"]

LANES = 16
"""Scenarios run in lock step: two AVX-512 vectors of eight doubles (8 and 32 were slower here)."""

# offsets of the rows (LANES doubles each) of the one flat lane array: first the parameters
_F00, _F01, _F02, _F10, _F11, _F12, _F20, _F21, _F22 = (LANES * i for i in range(9))
_G0, _G1, _G2, _C0, _C1, _C2, _D0, _D1, _D2, _DL, _REF = (LANES * i for i in range(9, 20))
# then the state: plant, law, delay line, last outputs, then the metrics' bookkeeping
_X0, _X1, _X2, _INTEG, _DERIV, _U1, _U2, _U3, _U4, _ZP, _ZP2, _Y, _DEMAND = (LANES * i for i in range(20, 33))
_K10, _K90, _PEAK, _PEAK_U, _OUT, _G_OUT, _TURN = (LANES * i for i in range(33, 40))
_ROWS = 40


@intrinsic
def _select_intrinsic(typingctx: object, cond: types.Type, a: types.Type, b: types.Type) -> tuple[object, object] | None:
    """``a if cond else b`` as one LLVM ``select`` (a ternary is two branches, which stop the vectoriser)."""
    if not (isinstance(cond, types.Boolean) and a == types.float64 and b == types.float64):
        return None

    def codegen(context: object, builder: object, signature: object, args: tuple[object, object, object]) -> object:
        return builder.select(*args)  # type: ignore[attr-defined]

    return types.float64(types.boolean, types.float64, types.float64), codegen


_select = cast(Callable[[bool, float, float], float], _select_intrinsic)


@numba.njit(cache=True, inline="always")
def servo_lane(
    law: tuple[float, float, float, float, float, float],
    state: tuple[float, float],
    y: float,
    ydot: float,
    r: float,
    rdot: float,
    u_ff: float,
    sample_time: float,
) -> tuple[float, float, float, float]:
    """:func:`runtime.laws.servo_step` without branches: ``(u, demand, integral, derivative)``, bit for bit.

    ``law`` is the canonical gains ``(kr, ky, ki, kd, tf, u_max)`` and ``state`` the law's ``(integral, derivative)``
    (:func:`runtime.laws.step`'s gains and state); the other arguments are servo_step's. Both demands (integral
    advanced and held) are computed and the anti-windup condition selects one; the clamp is a select too. Every value
    is computed by the same operations in the same order.
    """
    kr, ky, ki, kd, tf, u_max = law
    integral, derivative = state
    e = r - y
    a = tf / (tf + sample_time)
    derivative = a * derivative - (1.0 - a) * kd * (ydot - rdot)
    held = integral
    advanced = integral + ki * sample_time * e
    demand_advanced = kr * r - ky * y + advanced + derivative + u_ff
    demand_held = kr * r - ky * y + held + derivative + u_ff
    wind = ((demand_advanced > u_max) & (e > 0.0)) | ((demand_advanced < -u_max) & (e < 0.0))
    integral = _select(wind, held, advanced)
    demand = _select(wind, demand_held, demand_advanced)
    u = _select(demand < -u_max, -u_max, demand)  # the upper limit second: it wins, as in servo_step
    u = _select(demand > u_max, u_max, u)
    return u, demand, integral, derivative


class Pairs(NamedTuple):
    """The (candidate, scenario) pairs of one evaluator call, as every kernel takes them, and where their results go.

    Pair (c, s) is candidate c of ``gains`` (C, 6) ``[kr, ky, ki, kd, tf, u_max]`` with its unit-step reference
    profile ``profiles[c]`` (or ``profiles[0]`` for all: (C or 1, N', 3), :mod:`tuner.judge.feedforward`) on
    scenario s of the packed batch (``phi`` (S, 3, 3), ``gamma``, ``cy``, ``cd`` (S, 3), ``delay`` (S,) [samples])
    with a step of ``r[s]`` [rad] (yaw [rad/s]); ``ts`` the sample time [s], ``t`` (N,) the sample times [s],
    ``band`` the settling band and ``guard`` its guard (1: none), fractions of r. Results: ``metrics`` (C, S, 5),
    and if ``store`` the output ``y_out`` and demand ``u_out`` (C, S, N).
    """

    gains: NDArray[np.float64]
    profiles: NDArray[np.float64]
    phi: NDArray[np.float64]
    gamma: NDArray[np.float64]
    cy: NDArray[np.float64]
    cd: NDArray[np.float64]
    delay: NDArray[np.int64]
    r: NDArray[np.float64]
    ts: float
    t: NDArray[np.float64]
    band: float
    guard: float
    metrics: NDArray[np.float64]
    y_out: NDArray[np.float64]
    u_out: NDArray[np.float64]
    store: bool


@numba.njit(cache=True, error_model="numpy")
def lane_blocks(lo: int, hi: int, pairs: Pairs) -> None:
    """Simulate and score the blocks ``lo..hi-1``: block b is candidate b // B, scenarios LANES (b % B) on (B: :func:`blocks`).

    The pairs are those of :func:`tuner.judge.evaluator._pairs`; the results are bit for bit its.
    """
    gains, profiles, phi, gamma, cy, cd, delay, r, ts, t, band, guard, metrics, y_out, u_out, store = pairs
    n_s = phi.shape[0]
    per_candidate = blocks(n_s)
    n = t.shape[0]
    k0 = final_window_start(t)
    guarded = guard < 1.0
    gband = guard * band
    v = np.zeros(_ROWS * LANES)  # one array: the compiler sees that its rows do not overlap
    zs = np.empty(n * LANES)  # z of every sample and lane: the metrics read z at their indices after the loop
    ys = np.empty((n if store else 1) * LANES)
    us = np.empty((n if store else 1) * LANES)
    for b in range(lo, hi):
        c = b // per_candidate
        s0 = (b % per_candidate) * LANES
        for lane in range(LANES):
            s = min(s0 + lane, n_s - 1)
            v[_F00 + lane], v[_F01 + lane], v[_F02 + lane] = phi[s, 0, 0], phi[s, 0, 1], phi[s, 0, 2]
            v[_F10 + lane], v[_F11 + lane], v[_F12 + lane] = phi[s, 1, 0], phi[s, 1, 1], phi[s, 1, 2]
            v[_F20 + lane], v[_F21 + lane], v[_F22 + lane] = phi[s, 2, 0], phi[s, 2, 1], phi[s, 2, 2]
            v[_G0 + lane], v[_G1 + lane], v[_G2 + lane] = gamma[s, 0], gamma[s, 1], gamma[s, 2]
            v[_C0 + lane], v[_C1 + lane], v[_C2 + lane] = cy[s, 0], cy[s, 1], cy[s, 2]
            v[_D0 + lane], v[_D1 + lane], v[_D2 + lane] = cd[s, 0], cd[s, 1], cd[s, 2]
            v[_DL + lane] = float(delay[s])
            v[_REF + lane] = r[s]
        v[_X0:] = 0.0
        for row in (_K10, _K90, _OUT, _G_OUT, _TURN):
            v[row : row + LANES] = -1.0
        law = (gains[c, 0], gains[c, 1], gains[c, 2], gains[c, 3], gains[c, 4], gains[c, 5])
        prof = profiles[c if profiles.shape[0] > 1 else 0]
        for k in range(n):
            kf = float(k)
            r0, r1, r2 = prof[k, 0], prof[k, 1], prof[k, 2]
            first = k == 0
            turning = k >= 2
            for lane in range(LANES):  # one sample of every lane, selects only (no call here: it would stop the vectoriser)
                x0 = v[_X0 + lane]
                x1 = v[_X1 + lane]
                x2 = v[_X2 + lane]
                y = v[_C0 + lane] * x0 + v[_C1 + lane] * x1 + v[_C2 + lane] * x2
                ydot = v[_D0 + lane] * x0 + v[_D1 + lane] * x1 + v[_D2 + lane] * x2
                ref = v[_REF + lane]
                state = (v[_INTEG + lane], v[_DERIV + lane])
                u, demand, integ, deriv = servo_lane(law, state, y, ydot, ref * r0, ref * r1, ref * r2, ts)
                v[_INTEG + lane] = integ
                v[_DERIV + lane] = deriv
                dl = v[_DL + lane]
                u1 = v[_U1 + lane]
                u2 = v[_U2 + lane]
                u3 = v[_U3 + lane]
                u4 = v[_U4 + lane]
                ua = u4  # the sample sent dl samples ago: a chain of two-way selects (a nested one stays branches)
                ua = _select(dl == 3.0, u3, ua)
                ua = _select(dl == 2.0, u2, ua)
                ua = _select(dl == 1.0, u1, ua)
                ua = _select(dl == 0.0, u, ua)
                v[_X0 + lane] = v[_F00 + lane] * x0 + v[_F01 + lane] * x1 + v[_F02 + lane] * x2 + v[_G0 + lane] * ua
                v[_X1 + lane] = v[_F10 + lane] * x0 + v[_F11 + lane] * x1 + v[_F12 + lane] * x2 + v[_G1 + lane] * ua
                v[_X2 + lane] = v[_F20 + lane] * x0 + v[_F21 + lane] * x1 + v[_F22 + lane] * x2 + v[_G2 + lane] * ua
                v[_U4 + lane] = u3
                v[_U3 + lane] = u2
                v[_U2 + lane] = u1
                v[_U1 + lane] = u
                v[_Y + lane] = y
                v[_DEMAND + lane] = demand
                # the step metrics of the sample: every value read first, so that each update is a select of two values
                z = y / ref
                zp = v[_ZP + lane]
                zp2 = v[_ZP2 + lane]
                k10 = v[_K10 + lane]
                k90 = v[_K90 + lane]
                peak = v[_PEAK + lane]
                peak_u = v[_PEAK_U + lane]
                out = v[_OUT + lane]
                hit = (k10 < 0.0) & (z >= 0.1)
                v[_K10 + lane] = _select(hit, kf, k10)
                hit = (k90 < 0.0) & (z >= 0.9)
                v[_K90 + lane] = _select(hit, kf, k90)
                peak = _select(first, z, peak)
                v[_PEAK + lane] = max(peak, z)
                v[_PEAK_U + lane] = max(peak_u, abs(demand))
                outside = abs(z - 1.0) > band
                v[_OUT + lane] = _select(outside, kf, out)
                # the guard band and the turning points (a guard of 1 selects nothing: no branch in the lane loop)
                g_out = v[_G_OUT + lane]
                turn = v[_TURN + lane]
                outside = guarded & (abs(z - 1.0) > gband)
                v[_G_OUT + lane] = _select(outside, kf, g_out)
                turning_here = guarded & turning & ((zp - zp2) * (z - zp) <= 0.0) & (abs(zp - 1.0) > gband)
                v[_TURN + lane] = _select(turning_here, kf - 1.0, turn)
                v[_ZP2 + lane] = zp
                v[_ZP + lane] = z
                zs[k * LANES + lane] = z
            if store:
                for lane in range(LANES):
                    ys[k * LANES + lane] = v[_Y + lane]
                    us[k * LANES + lane] = v[_DEMAND + lane]
        for lane in range(min(LANES, n_s - s0)):
            s = s0 + lane
            k10 = int(v[_K10 + lane])
            k90 = int(v[_K90 + lane])
            t10 = math.inf if k10 < 0 else crossing_at(t, k10, _z(zs, k10 - 1, lane), zs[k10 * LANES + lane], 0.1)
            t90 = math.inf if k90 < 0 else crossing_at(t, k90, _z(zs, k90 - 1, lane), zs[k90 * LANES + lane], 0.9)
            out = int(v[_OUT + lane])
            m = metrics[c, s]
            m[0] = math.inf if math.isinf(t90) else t90 - t10
            m[1] = settling_after(t, n, out, _z(zs, out, lane), _z(zs, min(out + 1, n - 1), lane), band)
            if guarded and not math.isinf(m[1]) and int(v[_TURN + lane]) >= max(out + 1, 1):
                g_out = int(v[_G_OUT + lane])
                m[1] = settling_after(t, n, g_out, _z(zs, g_out, lane), _z(zs, min(g_out + 1, n - 1), lane), gband)
            m[2] = max(0.0, (v[_PEAK + lane] - 1.0) * 100.0)
            total = 0.0
            for j in range(n - k0 - 1, -1, -1):
                total += zs[(k0 + j) * LANES + lane]
            m[3] = abs(1.0 - total / (n - k0)) * 100.0
            m[4] = v[_PEAK_U + lane]
            if store:
                for k in range(n):
                    y_out[c, s, k] = ys[k * LANES + lane]
                    u_out[c, s, k] = us[k * LANES + lane]


@numba.njit(cache=True, inline="always")
def _z(zs: NDArray[np.float64], k: int, lane: int) -> float:
    """z of sample ``k`` of ``lane``; 0 (the output at rest) before the first sample."""
    return zs[k * LANES + lane] if k >= 0 else 0.0


@numba.njit(cache=True, inline="always")
def blocks(scenarios: int) -> int:
    """Blocks of :data:`LANES` scenarios one candidate needs (the last one padded)."""
    return (scenarios + LANES - 1) // LANES
