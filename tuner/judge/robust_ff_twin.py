"""The robust-ff law's batched twin: candidates × scenarios × time steps of :func:`runtime.robust_ff.robust_ff_step`, compiled.

The kernel compiles the runtime's own tick (:func:`runtime.robust_ff.robust_ff_step`, plain float
arithmetic) with numba and steps it on the packed :class:`tuner.judge.evaluator.ScenarioBatch`
through the evaluator's own ``plant_step`` and ``metrics_into``, so the metrics are the evaluator's.
The metrics' ``u`` is the law's demand before its clamp, as the servo evaluator's (the spec's
``u_max`` bounds what the law asks for). A test proves the twin and :class:`runtime.robust_ff.RobustFfLaw`
give the same commands to 1e-9.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.rig import MAX_DELAY
from runtime.mpc_model import MpcMatrices
from runtime.robust_ff import RobustFfGains, fir_taps, robust_ff_step
from tuner.judge.evaluator import Evaluation, ScenarioBatch, plant_step, step_arrays
from tuner.judge.metrics import scored_into

__all__ = ["RobustFfBatch", "evaluate_robust_ff", "pack"]

FloatArray = NDArray[np.float64]

_tick = numba.njit(inline="always")(robust_ff_step)


@dataclass(frozen=True)
class RobustFfBatch:
    """Robust-ff candidates packed for the kernel (FIR taps padded with zeros to the longest); all share one delay."""

    k: FloatArray  #: (C, n_w)
    gain: FloatArray  #: (C, 4, 2)
    az: FloatArray  #: (C, 4, 4)
    bz: FloatArray  #: (C, 4)
    cz: FloatArray  #: (C, 2, 4)
    phi: FloatArray  #: (C, 3, 3) reference model
    gamma: FloatArray  #: (C, 3)
    taps: FloatArray  #: (C, N + 1)
    u_max: FloatArray  #: (C,)
    delay: int

    def __len__(self) -> int:
        return int(self.u_max.shape[0])


def pack(
    feedback: Sequence[MpcMatrices], tables: Sequence[ArrayLike], u_max: ArrayLike | None = None
) -> RobustFfBatch:
    """Pack built feedbacks (:meth:`runtime.robust_ff.RobustFfGains.matrices`) with their tables ``f`` [PWM/rad].

    ``u_max`` (C,) overrides each feedback's clamp (the LP builds its linear maps with ``inf``).
    """
    delays = {m.model.delay for m in feedback}
    if len(delays) != 1:
        raise ValueError(f"candidates must share one model delay, got {sorted(delays)}")
    taps = [fir_taps(np.asarray(t, dtype=np.float64), m.inv_gain) for m, t in zip(feedback, tables, strict=True)]
    n = max(t.shape[0] for t in taps)
    padded = np.zeros((len(taps), n))
    for i, t in enumerate(taps):
        padded[i, : t.shape[0]] = t
    limits = np.array([m.u_max for m in feedback]) if u_max is None else np.broadcast_to(
        np.asarray(u_max, dtype=np.float64), (len(taps),)).copy()  # fmt: skip
    return RobustFfBatch(
        np.array([m.k for m in feedback]), np.array([m.gain for m in feedback]), np.array([m.az for m in feedback]),
        np.array([m.bz for m in feedback]), np.array([m.cz for m in feedback]),
        np.array([m.model.phi for m in feedback]), np.array([m.model.gamma for m in feedback]), padded, limits,
        delays.pop(),
    )  # fmt: skip


def packed(laws: Sequence[RobustFfGains], sample_time: float) -> RobustFfBatch:
    """Gain files' laws, built and packed."""
    return pack([g.matrices(sample_time) for g in laws], [g.feedforward for g in laws])


@numba.njit(cache=True, parallel=True)
def _kernel(
    k: FloatArray, gain: FloatArray, az: FloatArray, bz: FloatArray, cz: FloatArray, rphi: FloatArray, rgamma: FloatArray,
    taps: FloatArray, u_max_c: FloatArray, pdelay: int, phi: FloatArray, gamma: FloatArray, cy: FloatArray, cd: FloatArray,
    delay: NDArray[np.int64], r: FloatArray, t: FloatArray, band: float, guard: float,
    metrics: FloatArray, y_out: FloatArray, u_out: FloatArray, c_out: FloatArray, store: bool,
) -> None:  # fmt: skip
    n_c = k.shape[0]
    n_s = phi.shape[0]
    n = t.shape[0]
    mem = k.shape[1] - 3
    for p in numba.prange(n_c * n_s):
        c = p // n_s
        s = p % n_s
        ring = np.zeros(MAX_DELAY + 1)
        ys = np.empty(n)
        us = np.empty(n)
        cs = np.empty(n)
        z = np.zeros(4)
        zc = np.zeros(4)
        past = np.zeros(mem)
        past_ff = np.zeros(mem)
        refs = np.zeros(taps.shape[1])
        xr = np.zeros(3)
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        for i in range(n):
            y = cy[s, 0] * x0 + cy[s, 1] * x1 + cy[s, 2] * x2
            ydot = cd[s, 0] * x0 + cd[s, 1] * x1 + cd[s, 2] * x2
            u, demand = _tick(
                k[c], gain[c], az[c], bz[c], cz[c], rphi[c], rgamma[c], pdelay, taps[c], u_max_c[c], y, ydot, r[s],
                z, past, past_ff, refs, xr, zc,
            )  # fmt: skip
            ys[i] = y
            us[i] = demand
            cs[i] = u
            x0, x1, x2 = plant_step(phi[s], gamma[s], ring, i, delay[s], u, x0, x1, x2)
        scored_into(t, ys, us, r[s], band, guard, metrics[c, s])
        if store:
            y_out[c, s, :] = ys
            u_out[c, s, :] = us
            c_out[c, s, :] = cs


@dataclass(frozen=True)
class RobustFfEvaluation(Evaluation):
    """An :class:`Evaluation` with the commands sent (after the clamp), ``command`` (C, S, N), when trajectories are kept."""

    command: FloatArray | None = None


def evaluate_robust_ff(
    laws: RobustFfBatch | Sequence[RobustFfGains],
    scenarios: ScenarioBatch,
    reference: ArrayLike,
    horizon: float,
    band: float = 0.05,
    *,
    guard: float = 1.0,
    trajectories: bool = False,
) -> RobustFfEvaluation:
    """Simulate every candidate on every scenario, a step of ``reference`` at t = 0 from rest, for ``horizon`` [s].

    As :func:`tuner.judge.evaluator.evaluate` (same arguments, same metrics).
    """
    b = laws if isinstance(laws, RobustFfBatch) else packed(laws, scenarios.sample_time)
    t, r, metrics, y, u = step_arrays(len(b), scenarios, reference, horizon, trajectories)
    cmd = np.empty(y.shape)
    _kernel(
        b.k, b.gain, b.az, b.bz, b.cz, b.phi, b.gamma, b.taps, b.u_max, b.delay,
        scenarios.phi, scenarios.gamma, scenarios.cy, scenarios.cd, scenarios.delay, r, t, band, guard,
        metrics, y, u, cmd, trajectories,
    )  # fmt: skip
    if not trajectories:
        return RobustFfEvaluation(metrics, t)
    return RobustFfEvaluation(metrics, t, y, u, cmd)
