"""A prototype, not used by the sweep: gain and phase crossovers as real roots of polynomials in x = cos(w Ts).

    PYTHONPATH=. python benchmarks/margins_cos.py [--samples 8192] [--file paper-lqr-ff-pitch.json]

For the sampled loop ``L = N(z) / D(z)`` (:mod:`tuner.sweep.robust_kernel`'s ``nl``, ``dl``) on the unit circle,
``|N|^2 - |D|^2 = sum_k a_k cos(k theta)`` and ``Im(N conj D) = sin(theta) sum_k c_k U_{k-1}(cos theta)``: real
polynomials in ``x = cos theta`` (Chebyshev's ``T_k``, ``U_k``), whose signs on the judge's grid are those of
``log|L|`` and ``Im L / sin theta``. Their sign changes bracket the crossings, refined by Newton in ``x`` (real
arithmetic, no sine or logarithm); a gain crossover is then polished by two Newton steps in ``theta`` on the exact
``log|L|`` (``x`` near 1 is ill conditioned: without them the phase margins differ from the judge's by up to 1e-5).
The script times that (one thread, the plant's polynomials included) against the whole compiled judge on the same
scenarios (spread 0.3, seed 4) and prints the largest relative difference of the upper and lower gain margins and
the phase margin from the judge's on the stable scenarios.

Not handled (the judge does them): a pair of crossings inside one grid interval, the extra frequencies near poles
close to the unit circle, the disk margin, the delay margin, the command noise. See docs/benchmarks.md, issue 25.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from importlib import resources
from pathlib import Path

if os.path.dirname(os.path.abspath(__file__)) in sys.path:  # benchmarks/runtime.py would shadow the runtime package
    sys.path.remove(os.path.dirname(os.path.abspath(__file__)))

import numba
import numpy as np
from numpy.typing import NDArray

from benchmarks.isa import isa
from plant.rig import load_rig
from tuner.judge.loop_polynomials import plant_polynomials, polymul, polyval
from tuner.judge.spec import load_spec
from tuner.sweep.robust_kernel import judge_batch
from tuner.sweep.robustness import robust_judge
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw
from tuner.sweep.zoh import scenario_batch

FloatArray = NDArray[np.float64]
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
NMAX = 16  # degree bound of the loop's polynomials


def chebyshev_tables() -> tuple[FloatArray, FloatArray]:
    """Power-basis coefficients (ascending) of T_k and U_k, k < NMAX."""
    t, u = np.zeros((NMAX, NMAX)), np.zeros((NMAX, NMAX))
    t[0, 0] = u[0, 0] = 1.0
    t[1, 1], u[1, 1] = 1.0, 2.0
    for k in range(2, NMAX):
        t[k, 1:], u[k, 1:] = 2.0 * t[k - 1, :-1], 2.0 * u[k - 1, :-1]
        t[k] -= t[k - 2]
        u[k] -= u[k - 2]
    return t, u


@numba.njit(cache=True)
def _horner(p: FloatArray, x: float) -> tuple[float, float]:
    v = dv = 0.0
    for i in range(p.size - 1, -1, -1):
        dv = dv * x + v
        v = v * x + p[i]
    return v, dv


@numba.njit(cache=True)
def _refine(p: FloatArray, a: float, b: float, fa: float) -> float:
    """The root of ``p`` between ``a`` and ``b`` (``p(a) = fa``, opposite signs): Newton kept inside by bisection."""
    x = 0.5 * (a + b)
    for _ in range(60):
        v, dv = _horner(p, x)
        if v == 0.0:
            return x
        if (v > 0.0) == (fa > 0.0):
            a = x
        else:
            b = x
        xn = x - v / dv if dv != 0.0 else 0.5 * (a + b)
        if not min(a, b) < xn < max(a, b):
            xn = 0.5 * (a + b)
        if abs(xn - x) <= 1e-15:
            return xn
        x = xn
    return x


@numba.njit(cache=True)
def _gain(lv: complex, upper: float, lower: float) -> tuple[float, float]:
    if lv.real < 0.0:
        gm = -20.0 * math.log10(-lv.real)
        if gm > 0.0:
            upper = min(upper, gm)
        else:
            lower = min(lower, -gm)
    return upper, lower


@numba.njit(cache=True)
def _crossovers(
    phi: FloatArray, gamma: FloatArray, cy: FloatArray, cd: FloatArray, delay: NDArray[np.int64], dk: FloatArray,
    nky: FloatArray, nkd: FloatArray, xg: FloatArray, tt: FloatArray, uu: FloatArray, out: FloatArray,
) -> None:  # fmt: skip
    for s in range(phi.shape[0]):
        den, ny, nd = plant_polynomials(phi[s], gamma[s], cy[s], cd[s])
        dl0 = polymul(dk, den)
        nl0 = polymul(nky, ny)
        nl1 = polymul(nkd, nd)
        m = max(dl0.size + delay[s], nl0.size, nl1.size)
        nl, dl = np.zeros(m), np.zeros(m)
        nl[: nl0.size] -= nl0
        nl[: nl1.size] -= nl1
        dl[delay[s] : delay[s] + dl0.size] = dl0
        g, h = np.zeros(m), np.zeros(m)  # |N|^2 - |D|^2 and Im(N conj D) / sin, power basis in x
        for k in range(m):
            a = c = 0.0
            for i in range(m - k):
                a += nl[i] * nl[i + k] - dl[i] * dl[i + k]
                c += nl[i + k] * dl[i] - nl[i] * dl[i + k]
            if k > 0:
                a *= 2.0
                for j in range(k):
                    h[j] += c * uu[k - 1, j]
            for j in range(k + 1):
                g[j] += a * tt[k, j]
        upper = lower = phase = np.inf
        gp, hp = _horner(g, xg[0])[0], _horner(h, xg[0])[0]
        for k in range(1, xg.size):
            gk, hk = _horner(g, xg[k])[0], _horner(h, xg[k])[0]
            if gp * gk < 0.0:
                th = math.acos(_refine(g, xg[k - 1], xg[k], gp))
                for _ in range(2):  # polish on the exact log|L|
                    z = complex(math.cos(th), math.sin(th))
                    vn, dn = polyval(nl, z)
                    vd, dd = polyval(dl, z)
                    th -= math.log(abs(vn / vd)) / (1j * z * (dn / vn - dd / vd)).real
                z = complex(math.cos(th), math.sin(th))
                lv = polyval(nl, z)[0] / polyval(dl, z)[0]
                ang = math.degrees(math.atan2(lv.imag, lv.real))
                phase = min(phase, ang - 360.0 * math.floor(ang / 360.0) - 180.0)
            if hp * hk < 0.0:
                x = _refine(h, xg[k - 1], xg[k], hp)
                z = complex(x, math.sqrt(max(0.0, 1.0 - x * x)))
                upper, lower = _gain(polyval(nl, z)[0] / polyval(dl, z)[0], upper, lower)
            gp, hp = gk, hk
        upper, lower = _gain(polyval(nl, -1.0 + 0j)[0] / polyval(dl, -1.0 + 0j)[0], upper, lower)
        out[s, 0], out[s, 1], out[s, 2] = upper, lower, phase


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=8192)
    parser.add_argument("--file", default="paper-lqr-ff-pitch.json", help="a gain file of tuner/examples")
    args = parser.parse_args()
    numba.set_num_threads(1)
    options = SweepOptions(samples=args.samples, spread=0.3, seed=4)
    plan = plan_sweep([EXAMPLES / args.file], load_rig("paper"), load_spec(), options)
    design = plan.designs[0]
    batch = scenario_batch(draw(design.space, plan.seed, 0, args.samples), design.space, plan.sample_time)
    judge = robust_judge(design, plan)
    assert judge is not None and judge.tables is not None
    tab = judge.tables
    xg = np.cos(tab.w * tab.sample_time)
    xg[-1] = -1.0
    tt, uu = chebyshev_tables()
    out = np.empty((args.samples, 3))
    delay = np.ascontiguousarray(batch.delay, dtype=np.int64)
    call = (batch.phi, batch.gamma, batch.cy, batch.cd, delay, tab.dk, tab.nky, tab.nkd, xg, tt, uu, out)
    _crossovers(*call)
    start = time.process_time()
    _crossovers(*call)
    proto = (time.process_time() - start) / args.samples * 1e6
    judge_batch(tab, batch)
    start = time.process_time()
    ref = judge_batch(tab, batch)
    whole = (time.process_time() - start) / args.samples * 1e6
    stable = ref[:, 6] > 0.5
    load = os.getloadavg()[0]
    print(f"{args.file}: crossovers by polynomials in cos {proto:.2f} us a scenario, the whole judge {whole:.2f} us "
          f"(one thread); {int(stable.sum())} of {args.samples} loops stable [{isa()}, load {load:.1f}]")  # fmt: skip
    for j, name in enumerate(("upper gain margin", "lower gain margin", "phase margin")):
        a, r = out[stable, j], ref[stable, j]
        both = np.isfinite(a) & np.isfinite(r)
        rel = float(np.max(np.abs(a[both] - r[both]) / np.maximum(1.0, np.abs(r[both])))) if both.any() else 0.0
        print(f"  {name}: {int((np.isfinite(a) != np.isfinite(r)).sum())} scenarios where one finds a crossing the "
              f"other does not; largest relative difference {rel:.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
