"""Classical stability margins of the sampled loop broken at the actuator input, for every scenario at once.

The loop is the 100 Hz one that runs (:mod:`tuner.judge.evaluator`): the ZOH plant with its actuator
lag (:class:`plant.models.DiscretePlant`), the scenario's computational delay ``z^-D`` and the law as
a linear controller ``K(z)`` from ``[y, ydot]`` to ``u`` (:mod:`tuner.judge.linear_law`; an MPC's
unconstrained law, a 2-DOF law's feedback). Broken at the actuator input, with the negative-feedback
convention of python-control::

    L(z) = -z^-D K(z) [Py(z); Pd(z)],   Py = Cy (zI - Phi)^-1 Gamma,  Pd = Cd (zI - Phi)^-1 Gamma,  z = e^{j w Ts}

Per scenario (all at once with numpy: L on a log grid of :data:`GRID` frequencies from
:data:`W_MIN` to the Nyquist frequency ``pi / Ts``, then every crossing refined on its own bracket):

- gain margins [dB], both directions: at each phase crossover (``L`` real and negative, the Nyquist
  frequency included when ``L(-1) < 0``), ``-20 log10 |L|``. ``upper`` is the smallest factor the
  loop gain may grow by (crossings with ``|L| < 1``), ``lower`` the smallest it may shrink by
  (crossings with ``|L| > 1``, given as a positive number of dB); ``inf`` where there is none;
- phase margin [deg]: ``180 + arg L`` in [-180, 180) at each gain crossover ``|L| = 1``, the smallest;
- delay margin [ms]: the smallest extra delay that brings a gain crossover to -180°, ``min_i PM_i / w_i``
  with ``PM_i`` taken in [0, 360) (MATLAB's ``allmargin`` gives it in samples for a discrete loop);
- disk margin: python-control's ``disk_margins`` with skew 0, the balanced one,
  ``alpha = 1 / max_w |S - 1/2|``, ``S = 1 / (1 + L)``; the loop stays stable for any gain and phase
  change inside the disk it defines (alpha 0.4 is a ±3.5 dB, ±22.6° disk).

Crossings are bracketed on the grid and refined by bisection in log frequency, disk-margin peaks by
golden-section search, to 1e-12 in relative frequency. Two crossings closer than one grid step
(0.85 %) can be missed; no loop of this rig has them. A scenario whose unsaturated closed loop is
unstable has every margin 0 (there is no robustness to speak of); its step fails anyway.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.models import DiscretePlant
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.linear_law import LinearLaw

__all__ = ["GRID", "MARGINS", "W_MIN", "LoopMargins", "closed_loop", "loop_margins", "worst_margins"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

GRID = 1200
"""Grid frequencies per scenario: log-spaced, a step of 0.85 % (refinement does the rest)."""

W_MIN = 1e-3
"""Lowest grid frequency [rad/s]: far below any crossover of an attitude loop (1-30 rad/s)."""

MARGINS = ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
"""The margins' names, as gain files and the spec spell them."""

_NX = 3
_STEPS = 40  # refinement steps: bisection takes a 0.85 % bracket to 1e-14, golden section a 1.7 % one to 1e-10
_PEAKS = 3  # local maxima of |S - 1/2| refined per scenario


@dataclass(frozen=True)
class LoopMargins:
    """Margins of every scenario, arrays of shape (S,) (module docstring for each definition).

    ``*_freq`` [rad/s] are where each margin is taken (nan when there is no such crossing).
    """

    gain_margin_upper_db: FloatArray
    gain_margin_lower_db: FloatArray
    phase_margin_deg: FloatArray
    delay_margin_ms: FloatArray
    disk_margin: FloatArray
    stable: NDArray[np.bool_]
    gain_freq: FloatArray  #: phase crossover of the upper gain margin
    phase_freq: FloatArray  #: gain crossover of the phase margin
    disk_freq: FloatArray  #: peak of |S - 1/2|

    def value(self, name: str) -> FloatArray:
        """One margin by its :data:`MARGINS` name; ``gain_margin_db`` is the smaller of the two directions."""
        if name == "gain_margin_db":
            return np.minimum(self.gain_margin_upper_db, self.gain_margin_lower_db)
        return np.asarray(getattr(self, name))


class _Loop:
    """The loop's pieces packed for evaluation at (scenario, frequency) pairs."""

    def __init__(self, law: LinearLaw, plants: Sequence[DiscretePlant] | ScenarioBatch) -> None:
        self.law = law
        if isinstance(plants, ScenarioBatch):  # already packed (padded to 3 states) by the evaluator
            self.ts = plants.sample_time
            self.phi, self.gamma, self.delay = plants.phi, plants.gamma, plants.delay
            self.cm = np.stack((plants.cy, plants.cd), axis=1)
            return
        s = len(plants)
        self.ts = plants[0].sample_time
        self.phi = np.zeros((s, _NX, _NX))
        self.gamma = np.zeros((s, _NX))
        self.cm = np.zeros((s, 2, _NX))
        self.delay = np.array([p.delay for p in plants], dtype=np.int64)
        for i, p in enumerate(plants):
            n = p.phi.shape[0]
            self.phi[i, :n, :n] = p.phi
            self.gamma[i, :n] = p.gamma
            self.cm[i, 0, :n] = p.cy
            self.cm[i, 1, :n] = p.cd

    def _solved(self, sidx: NDArray[np.int64], z: ComplexArray) -> ComplexArray:
        """``[Py, Pd]`` (..., 2) at the pairs ``(sidx, z)`` by a linear solve per pair."""
        x = np.linalg.solve(z[..., None, None] * np.eye(_NX) - self.phi[sidx], self.gamma[sidx][..., None].astype(complex))
        return np.asarray(np.einsum("...ij,...j->...i", self.cm[sidx], x[..., 0]))

    def _modes(self) -> tuple[ComplexArray, ComplexArray, NDArray[np.bool_]]:
        """Each plant's modal (partial-fraction) form: poles (S, 3), residues (S, 2, 3), and whether it is usable
        (eigenvectors well conditioned; a nearly defective plant is solved instead). Computed once."""
        if not hasattr(self, "_modal"):
            lam, vec = np.linalg.eig(self.phi)
            usable = np.linalg.cond(vec) <= 1e6
            safe = np.where(usable[:, None, None], vec, np.eye(_NX))
            weights = np.linalg.solve(safe, self.gamma.astype(complex)[..., None])[..., 0]  # (S, 3)
            residues = (self.cm @ safe) * weights[:, None, :]  # (S, 2, 3)
            self._modal = (
                np.asarray(lam, dtype=np.complex128), np.asarray(residues, dtype=np.complex128), np.asarray(usable, dtype=bool)
            )
        return self._modal

    def _plant(self, sidx: NDArray[np.int64], z: ComplexArray) -> ComplexArray:
        """``[Py, Pd]`` (..., 2) at the pairs ``(sidx, z)``: by the modal form where usable, else solved."""
        lam, residues, usable = self._modes()
        p = np.einsum("...jk,...k->...j", residues[sidx], 1.0 / (z[..., None] - lam[sidx]))
        bad = ~usable[sidx]
        if bad.any():
            p[bad] = self._solved(sidx[bad], z[bad])
        return np.asarray(p)

    def response(self, sidx: NDArray[np.int64], w: FloatArray) -> ComplexArray:
        """``L`` at the pairs ``(sidx[j], w[j])`` [rad/s]; any common shape."""
        sidx = np.asarray(sidx)
        z = np.exp(1j * w * self.ts)
        p = self._plant(sidx, z)  # [Py, Pd]
        return np.asarray(-np.einsum("...i,...i->...", self._controller(z), p) * z ** (-self.delay[sidx]))

    def on_grid(self, w: FloatArray) -> ComplexArray:
        """``L`` of every scenario at the frequencies ``w`` (W,) [rad/s], shape (S, W).

        The same function as :meth:`response`, the law evaluated once for all scenarios.
        """
        z = np.exp(1j * w * self.ts)
        k = self._controller(z)  # (W, 2)
        lam, residues, usable = self._modes()
        # K P = sum over the plant's poles of (K [residue_y; residue_d]) / (z - pole): the law folded in first
        folded = k[None, :, 0, None] * residues[:, None, 0, :] + k[None, :, 1, None] * residues[:, None, 1, :]  # (S, W, 3)
        kp = (folded / (z[None, :, None] - lam[:, None, :])).sum(axis=-1)  # (S, W)
        for i in np.flatnonzero(~usable):  # nearly defective: solved instead
            kp[i] = np.einsum("wj,wj->w", k, self._solved(np.full(w.size, i), z))
        powers = z[None, :] ** -np.arange(int(self.delay.max(initial=0)) + 1)[:, None]  # z^-D for each D in use
        return np.asarray(-kp * powers[self.delay])

    def _controller(self, z: ComplexArray) -> ComplexArray:
        """``K(z)`` (..., 2): by the law's modal form when its eigenvectors are well conditioned, else a solve per point."""
        a, b, c, d = self.law
        nc = a.shape[0]
        if nc == 0:
            return np.broadcast_to(d.astype(complex), (*z.shape, 2)).copy()
        lam, vec = np.linalg.eig(a)
        if np.linalg.cond(vec) <= 1e6:
            left, right = c @ vec, np.linalg.solve(vec, b.astype(complex))  # (nc,), (nc, 2)
            return np.asarray((left / (z[..., None] - lam)) @ right + d)
        xc = np.linalg.solve(z[..., None, None] * np.eye(nc) - a, np.broadcast_to(b.astype(complex), (*z.shape, nc, 2)))
        return np.asarray(np.einsum("i,...ij->...j", c, xc) + d)

    def closed_loop(self) -> tuple[FloatArray, FloatArray]:
        """The unsaturated closed loop of every scenario: ``A`` (S, N, N) and the command's row ``u = U X`` (S, N).

        State ``X = [x (3), u[k-1] .. u[k-m] (the delay line, m the longest delay), xc (the law's)]``.
        """
        a, b, c, d = self.law
        nc = a.shape[0]
        s = self.phi.shape[0]
        m = max(int(self.delay.max()), 0)
        n = _NX + m + nc
        acl = np.zeros((s, n, n))
        urow = np.zeros((s, n))
        for i in range(s):
            dl = int(self.delay[i])
            ap = np.zeros((_NX + m, _NX + m))
            bp = np.zeros(_NX + m)
            ap[:_NX, :_NX] = self.phi[i]
            if dl == 0:
                bp[:_NX] = self.gamma[i]
            else:  # u[k] enters the delay line, u[k - dl] the plant
                ap[:_NX, _NX + dl - 1] = self.gamma[i]
                bp[_NX] = 1.0
                for j in range(1, m):
                    ap[_NX + j, _NX + j - 1] = 1.0
            cp = np.zeros((2, _NX + m))
            cp[:, :_NX] = self.cm[i]
            urow[i, : _NX + m] = d @ cp
            urow[i, _NX + m :] = c
            acl[i, : _NX + m] = np.hstack((ap, np.zeros((_NX + m, nc)))) + np.outer(bp, urow[i])
            acl[i, _NX + m :, : _NX + m] = b @ cp
            acl[i, _NX + m :, _NX + m :] = a
        return acl, urow

    def stable(self) -> NDArray[np.bool_]:
        """Whether each scenario's unsaturated closed loop is stable (every eigenvalue inside the unit circle)."""
        acl, _ = self.closed_loop()
        return np.asarray(np.abs(np.linalg.eigvals(acl)).max(axis=1) < 1.0)


def _refine(
    loop: _Loop,
    gain: tuple[NDArray[np.int64], FloatArray, FloatArray],
    phase: tuple[NDArray[np.int64], FloatArray, FloatArray],
    disk: tuple[NDArray[np.int64], FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Each bracket ``(scenario, lo, hi)`` [rad/s] refined, all in one evaluation of ``L`` per step.

    Gain crossovers (a sign change of log|L|) and phase crossovers (of Im L) by bisection in log w,
    peaks of |S - 1/2| by golden-section search in log w. Returns the three sets of frequencies.
    """
    g = (math.sqrt(5.0) - 1.0) / 2.0
    (gs, glo, ghi), (ps, plo, phi), (ds, dlo, dhi) = gain, phase, disk
    ng, np_ = gs.size, ps.size
    sidx = np.concatenate((gs, ps, ds, ds))

    def at(w: FloatArray) -> tuple[ComplexArray, ComplexArray, FloatArray, FloatArray]:
        r = loop.response(sidx, w)
        bal = np.abs(1.0 / (1.0 + r[ng + np_ :]) - 0.5)
        return r[:ng], r[ng : ng + np_], bal[: ds.size], bal[ds.size :]

    lo, hi = np.log(np.concatenate((glo, plo))), np.log(np.concatenate((ghi, phi)))
    a, b = np.log(dlo), np.log(dhi)
    c, d = b - g * (b - a), a + g * (b - a)
    rg, rp, _, _ = at(np.exp(np.concatenate((lo, c, d))))
    flo = np.sign(np.concatenate((np.log(np.abs(rg)), rp.imag)))
    fc = fd = None
    for _ in range(_STEPS):
        mid = 0.5 * (lo + hi)
        rg, rp, fc, fd = at(np.exp(np.concatenate((mid, c, d))))
        left = np.sign(np.concatenate((np.log(np.abs(rg)), rp.imag))) == flo
        lo, hi = np.where(left, mid, lo), np.where(left, hi, mid)
        up = fc > fd  # the peak is in [a, d], else in [c, b]
        a, b = np.where(up, a, c), np.where(up, d, b)
        c, d = b - g * (b - a), a + g * (b - a)
    root = np.exp(0.5 * (lo + hi))
    return root[:ng], root[ng:], np.exp(0.5 * (a + b))


def _min_by(index: NDArray[np.int64], values: FloatArray, size: int, at: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per scenario, the smallest of ``values`` (inf if none) and the ``at`` where it is (nan if none)."""
    best = np.full(size, np.inf)
    where = np.full(size, np.nan)
    order = np.argsort(-values, kind="stable")  # largest first, so the smallest is written last
    best[index[order]] = values[order]
    where[index[order]] = at[order]
    return best, where


def loop_margins(law: LinearLaw, plants: Sequence[DiscretePlant] | ScenarioBatch) -> LoopMargins:
    """Margins of ``law`` on every plant (module docstring); ``plants`` share one sample time (or come packed)."""
    loop = _Loop(law, plants)
    s = loop.phi.shape[0]
    nyquist = math.pi / loop.ts
    grid = np.geomspace(W_MIN, nyquist, GRID)
    lg = loop.on_grid(grid)
    lg[:, -1] = lg[:, -1].real  # L(-1) is real: its rounding must not fake a crossing

    lm = np.log(np.abs(lg))
    gs, gw = np.nonzero(np.sign(lm[:, :-1]) * np.sign(lm[:, 1:]) < 0)  # gain crossovers
    im = lg.imag
    ps, pw = np.nonzero((np.sign(im[:, :-1]) * np.sign(im[:, 1:]) < 0) & ((lg.real[:, :-1] < 0) | (lg.real[:, 1:] < 0)))
    bal = np.abs(1.0 / (1.0 + lg) - 0.5)  # disk margin: the peaks of |S - 1/2|
    padded = np.pad(bal, ((0, 0), (1, 1)), constant_values=-np.inf)
    ranked = np.where((padded[:, 1:-1] >= padded[:, :-2]) & (padded[:, 1:-1] >= padded[:, 2:]), bal, -np.inf)
    top = np.argsort(-ranked, axis=1)[:, :_PEAKS]
    ds, dw = np.repeat(np.arange(s), top.shape[1]), top.ravel()
    ds, dw = ds[np.isfinite(ranked[ds, dw])], dw[np.isfinite(ranked[ds, dw])]
    wc, w180, wpk = _refine(
        loop, (gs, grid[gw], grid[gw + 1]), (ps, grid[pw], grid[pw + 1]),
        (ds, grid[np.maximum(dw - 1, 0)], grid[np.minimum(dw + 1, GRID - 1)]),
    )  # fmt: skip
    rc, r180, rpk = np.split(
        loop.response(np.concatenate((gs, ps, ds)), np.concatenate((wc, w180, wpk))), [gs.size, gs.size + ps.size]
    )

    # gain crossovers -> phase and delay margins
    pm = np.remainder(np.angle(rc, deg=True), 360.0) - 180.0
    phase, phase_freq = _min_by(gs, pm, s, wc)
    delay, _ = _min_by(gs, np.radians(np.remainder(pm, 360.0)) / wc * 1e3, s, wc)

    # phase crossovers (the Nyquist frequency too, where L is real) -> gain margins, both directions
    keep = r180.real < 0
    at_nyquist = np.nonzero(lg[:, -1].real < 0)[0]
    ps = np.concatenate((ps[keep], at_nyquist))
    w180 = np.concatenate((w180[keep], np.full(at_nyquist.size, nyquist)))
    gm = -20.0 * np.log10(np.abs(np.concatenate((r180.real[keep], lg[at_nyquist, -1].real))))
    up = gm > 0
    upper, gain_freq = _min_by(ps[up], gm[up], s, w180[up])
    lower, _ = _min_by(ps[~up], -gm[~up], s, w180[~up])

    # disk margin: the highest refined peak (never below its grid value)
    fpk = np.maximum(np.abs(1.0 / (1.0 + rpk) - 0.5), bal[ds, dw])
    worst_bal, disk_freq = _min_by(ds, -fpk, s, wpk)
    disk = 1.0 / -worst_bal

    stable = loop.stable()

    def unless_unstable(v: FloatArray) -> FloatArray:
        return np.where(stable, v, 0.0)

    return LoopMargins(
        unless_unstable(upper), unless_unstable(lower), unless_unstable(phase), unless_unstable(delay),
        unless_unstable(disk), stable, gain_freq, phase_freq, disk_freq,
    )  # fmt: skip


def closed_loop(law: LinearLaw, batch: ScenarioBatch) -> tuple[FloatArray, FloatArray]:
    """The unsaturated closed loop of ``law`` on every packed scenario: ``(A (S, N, N), u row (S, N))``, state
    ``[x (3), delay line, law state]`` (the plant's first three)."""
    return _Loop(law, batch).closed_loop()


def worst_margins(margins: LoopMargins, labels: Sequence[str]) -> dict[str, Any]:
    """The ``margins`` block of a gain file: each margin's worst (smallest) value over the set and its scenario.

    ``nominal`` holds the first scenario's values (the nominal model). Infinite values (no crossing
    of that kind) are written as null by the gain-file writer.
    """
    out: dict[str, Any] = {
        "loop": "sampled loop broken at the actuator input (the MPC: its unconstrained law; the 2-DOF: its feedback)"
    }
    worst: dict[str, Any] = {}
    for name in MARGINS:
        v = margins.value(name)
        i = int(np.argmin(v))
        worst[name] = {"value": float(v[i]), "scenario": labels[i] if math.isfinite(v[i]) else None}  # inf: none anywhere
    out["worst"] = worst
    out["nominal"] = {name: float(margins.value(name)[0]) for name in MARGINS}
    out["unstable_scenarios"] = int(np.count_nonzero(~margins.stable))
    return out
