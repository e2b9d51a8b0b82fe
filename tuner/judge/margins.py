"""Classical stability margins of the sampled loop broken at the actuator input, for every scenario at once.

The loop is the 100 Hz one that runs (:mod:`tuner.judge.evaluator`): the ZOH plant with its actuator
lag (:class:`plant.models.DiscretePlant`), the scenario's computational delay ``z^-D`` and the law as
a linear controller ``K(z)`` from ``[y, ydot]`` to ``u`` (:mod:`tuner.judge.linear_law`; an MPC's
unconstrained law, a 2-DOF law's feedback). Broken at the actuator input, with the negative-feedback
convention of python-control::

    L(z) = -z^-D K(z) [Py(z); Pd(z)],   Py = Cy (zI - Phi)^-1 Gamma,  Pd = Cd (zI - Phi)^-1 Gamma,  z = e^{j w Ts}

Per scenario, by :mod:`tuner.judge.loop_frequency` (the one implementation the sweep and the searches use
too): ``L`` exact on a coarse log grid to the Nyquist frequency ``pi / Ts``, every crossing and peak
bracketed there (an extremum inside a grid interval splits it) and refined on the exact ``L``:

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

A scenario whose unsaturated closed loop is unstable has every margin 0 (there is no robustness to speak of);
its step fails anyway.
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
from tuner.judge.loop_frequency import GRID, W_MIN, closed_loops, pair_margins

__all__ = [
    "GRID", "MARGINS", "W_MIN", "LoopMargins", "Plants", "closed_loop", "closed_poles", "loop_margins", "margins_of",
    "worst_margins",
]  # fmt: skip

FloatArray = NDArray[np.float64]

MARGINS = ("gain_margin_upper_db", "gain_margin_lower_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")
"""The margins' names, as gain files and the spec spell them."""

_NX = 3


@dataclass(frozen=True)
class LoopMargins:
    """Margins of every scenario, arrays of shape (S,) (module docstring for each definition); (C, S) from
    :func:`margins_of` for C stacked laws.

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


@dataclass(frozen=True)
class Plants:
    """Plants packed (states padded to 3): ``phi`` (S, 3, 3), ``gamma`` (S, 3), ``cm = [Cy; Cd]`` (S, 2, 3),
    ``delay`` (S,) [samples], one sample time [s]."""

    phi: FloatArray
    gamma: FloatArray
    cm: FloatArray
    delay: NDArray[np.int64]
    sample_time: float

    @staticmethod
    def of(plants: Sequence[DiscretePlant] | ScenarioBatch) -> Plants:
        """Pack plants that share one sample time (a scenario batch is packed already)."""
        if isinstance(plants, ScenarioBatch):
            return Plants(plants.phi, plants.gamma, np.stack((plants.cy, plants.cd), axis=1), plants.delay, plants.sample_time)
        s = len(plants)
        phi, gamma, cm = np.zeros((s, _NX, _NX)), np.zeros((s, _NX)), np.zeros((s, 2, _NX))
        for i, p in enumerate(plants):
            n = p.phi.shape[0]
            phi[i, :n, :n], gamma[i, :n], cm[i, 0, :n], cm[i, 1, :n] = p.phi, p.gamma, p.cy, p.cd
        delay = np.array([p.delay for p in plants], dtype=np.int64)
        return Plants(phi, gamma, cm, delay, plants[0].sample_time)

    def take(self, idx: NDArray[np.int64]) -> Plants:
        """The plants ``idx``."""
        return Plants(self.phi[idx], self.gamma[idx], self.cm[idx], self.delay[idx], self.sample_time)


def _stacked(law: LinearLaw) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``law`` with a leading candidate axis (a single law gets one of length 1)."""
    a, b, c, d = (np.asarray(x, dtype=np.float64) for x in law)
    if a.ndim == 2:
        a, b, c, d = a[None], b[None], c[None], d[None]
    return a, b, c, d


def closed_poles(law: LinearLaw, plants: Plants) -> NDArray[np.complex128]:
    """The eigenvalues of each (law, plant) unsaturated closed loop: (C, S, N)."""
    acl, _ = closed_loops(_stacked(law), plants.phi, plants.gamma, plants.cm, plants.delay)
    return np.asarray(np.linalg.eigvals(acl), dtype=np.complex128)


def margins_of(law: LinearLaw, plants: Plants) -> LoopMargins:
    """Margins of stacked laws (C, or a single law: C = 1) on every plant, arrays (C, S) (module docstring)."""
    poles = closed_poles(law, plants)
    stable = np.abs(poles).max(axis=-1) < 1.0  # every eigenvalue inside the unit circle
    out = pair_margins(_stacked(law), plants.phi, plants.gamma, plants.cm, plants.delay, plants.sample_time, poles)

    def unless_unstable(v: FloatArray) -> FloatArray:
        return np.where(stable, v, 0.0)

    upper, lower, phase, delay, disk = (unless_unstable(out[..., j]) for j in range(5))
    return LoopMargins(upper, lower, phase, delay, disk, stable, out[..., 5], out[..., 6], out[..., 7])


def loop_margins(law: LinearLaw, plants: Sequence[DiscretePlant] | ScenarioBatch) -> LoopMargins:
    """Margins of ``law`` on every plant (module docstring); ``plants`` share one sample time (or come packed)."""
    m = margins_of(law, Plants.of(plants))
    return LoopMargins(*(np.asarray(getattr(m, f)[0]) for f in LoopMargins.__dataclass_fields__))


def closed_loop(law: LinearLaw, batch: ScenarioBatch) -> tuple[FloatArray, FloatArray]:
    """The unsaturated closed loop of ``law`` on every packed scenario: ``(A (S, N, N), u row (S, N))``, state
    ``[x (3), delay line, law state]`` (the plant's first three)."""
    p = Plants.of(batch)
    acl, urow = closed_loops(_stacked(law), p.phi, p.gamma, p.cm, p.delay)
    return acl[0], urow[0]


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
