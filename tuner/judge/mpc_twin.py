"""The MPC law's batched twin: candidates × scenarios × time steps of :class:`runtime.mpc.MpcLaw`, compiled.

The same per-tick arithmetic as :meth:`runtime.mpc.MpcLaw.step` (observer correction, target,
deviation state, QP, command, observer prediction; :mod:`runtime.mpc_model` gives the equations),
with the QP solved exactly by :func:`tuner.judge.mpc_qp.box_qp` instead of OSQP, on the packed
:class:`tuner.judge.evaluator.ScenarioBatch` through the evaluator's own ``plant_step`` and
``metrics_into``, so the metrics are the evaluator's. The metrics' ``u`` is the command sent
(within the box; the box is the law's clamp). A test proves the twin and the runtime law give the
same commands to 1e-6 on the same plant, and the QP solutions agree with OSQP to 1e-6.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from plant.rig import MAX_DELAY, Rig
from plant.uncertainty import nominal_scenario
from runtime.mpc_model import MpcMatrices, MpcModel
from tuner.judge.evaluator import Evaluation, ScenarioBatch, plant_step, step_arrays
from tuner.judge.metrics import scored_into
from tuner.judge.mpc_qp import box_qp

__all__ = ["MpcBatch", "MpcEvaluation", "evaluate_mpc", "pack", "prediction_model"]


def prediction_model(rig: Rig, axis: str) -> MpcModel:
    """The MPC's prediction model of ``axis``: the rig's nominal model with its actuator and delay, ZOH at the rig's Ts.

    A first-order (yaw-rate) axis has two states; it is padded to three with a decoupled zero state.
    """
    d = nominal_scenario(rig, axis).discrete(rig.sample_time)
    n = d.phi.shape[0]
    phi = np.zeros((3, 3))
    phi[:n, :n] = d.phi
    pad = np.zeros(3)
    gamma, cy, cd = pad.copy(), pad.copy(), pad.copy()
    gamma[:n], cy[:n], cd[:n] = d.gamma, d.cy, d.cd
    return MpcModel(phi, gamma, cy, cd, d.delay, d.sample_time)


@dataclass(frozen=True)
class MpcBatch:
    """MPC candidates packed for the kernel (horizons padded to the longest, ``N``); all share one delay."""

    h2: NDArray[np.float64]  #: (C, N, N)
    hinv: NDArray[np.float64]  #: (C, N, N), the inverse of each candidate's leading block
    f: NDArray[np.float64]  #: (C, N, n_w)
    k: NDArray[np.float64]  #: (C, n_w)
    xs_unit: NDArray[np.float64]  #: (C, 3)
    inv_gain: NDArray[np.float64]  #: (C,)
    az: NDArray[np.float64]  #: (C, 4, 4)
    bz: NDArray[np.float64]  #: (C, 4)
    cz: NDArray[np.float64]  #: (C, 2, 4)
    gain: NDArray[np.float64]  #: (C, 4, 2)
    u_max: NDArray[np.float64]  #: (C,)
    horizon: NDArray[np.int64]  #: (C,)
    delay: int  #: the prediction model's D [samples]

    def __len__(self) -> int:
        return int(self.horizon.shape[0])


def pack(designs: Sequence[MpcMatrices]) -> MpcBatch:
    """Pack built laws (:func:`runtime.mpc_model.build`) for :func:`evaluate_mpc`."""
    delays = {m.model.delay for m in designs}
    if len(delays) != 1:
        raise ValueError(f"candidates must share one prediction delay, got {sorted(delays)}")
    c = len(designs)
    n = max(m.horizon for m in designs)
    nw = designs[0].a.shape[0]
    h2 = np.zeros((c, n, n))
    hinv = np.zeros((c, n, n))
    f = np.zeros((c, n, nw))
    for i, m in enumerate(designs):
        h = m.horizon
        h2[i, :h, :h] = m.h2
        hinv[i, :h, :h] = np.linalg.inv(m.h2)
        f[i, :h] = m.f
    return MpcBatch(
        h2, hinv, f, np.array([m.k for m in designs]), np.array([m.xs_unit for m in designs]),
        np.array([m.inv_gain for m in designs]), np.array([m.az for m in designs]), np.array([m.bz for m in designs]),
        np.array([m.cz for m in designs]), np.array([m.gain for m in designs]), np.array([m.u_max for m in designs]),
        np.array([m.horizon for m in designs], dtype=np.int64), delays.pop(),
    )  # fmt: skip


@dataclass(frozen=True)
class MpcEvaluation(Evaluation):
    """An :class:`Evaluation` with the QP statistics: ``constrained`` (C, S) steps that needed the active set,
    ``iterations`` (C, S) the most active-set iterations of one step, ``failures`` (C, S) steps it gave up on."""

    constrained: NDArray[np.int64] | None = None
    iterations: NDArray[np.int64] | None = None
    failures: NDArray[np.int64] | None = None


@numba.njit(cache=True, parallel=True)
def _kernel(
    h2: NDArray[np.float64], hinv: NDArray[np.float64], f: NDArray[np.float64], xs_unit: NDArray[np.float64],
    inv_gain: NDArray[np.float64], az: NDArray[np.float64], bz: NDArray[np.float64], cz: NDArray[np.float64],
    gain: NDArray[np.float64], u_max_c: NDArray[np.float64], horizon: NDArray[np.int64], pdelay: int,
    phi: NDArray[np.float64], gamma: NDArray[np.float64], cy: NDArray[np.float64], cd: NDArray[np.float64],
    delay: NDArray[np.int64], r: NDArray[np.float64], t: NDArray[np.float64], band: float, guard: float,
    metrics: NDArray[np.float64], y_out: NDArray[np.float64], u_out: NDArray[np.float64], store: bool,
    constrained: NDArray[np.int64], iterations: NDArray[np.int64], failures: NDArray[np.int64],
) -> None:  # fmt: skip
    n_c = h2.shape[0]
    n_s = phi.shape[0]
    n = t.shape[0]
    nw = f.shape[2]
    mem = nw - 3
    for p in numba.prange(n_c * n_s):
        c = p // n_s
        s = p % n_s
        nh = horizon[c]
        u_max = u_max_c[c]
        fp = phi[s]
        gp = gamma[s]
        dl = delay[s]
        ref = r[s]
        ring = np.zeros(MAX_DELAY + 1)
        ys = np.empty(n)
        us = np.empty(n)
        z = np.zeros(4)
        zc = np.zeros(4)
        past = np.zeros(mem)
        w0 = np.empty(nw)
        g = np.empty(nh)
        v = np.empty(nh)
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        n_con = 0
        n_it = 0
        n_fail = 0
        for k in range(n):
            y = cy[s, 0] * x0 + cy[s, 1] * x1 + cy[s, 2] * x2
            ydot = cd[s, 0] * x0 + cd[s, 1] * x1 + cd[s, 2] * x2
            # 1. observer correction
            e0 = y - (cz[c, 0, 0] * z[0] + cz[c, 0, 1] * z[1] + cz[c, 0, 2] * z[2] + cz[c, 0, 3] * z[3])
            e1 = ydot - (cz[c, 1, 0] * z[0] + cz[c, 1, 1] * z[1] + cz[c, 1, 2] * z[2] + cz[c, 1, 3] * z[3])
            for i in range(4):
                zc[i] = z[i] + gain[c, i, 0] * e0 + gain[c, i, 1] * e1
            # 2. target, 3. deviation state
            u_s = ref * inv_gain[c] - zc[3]
            for i in range(3):
                w0[i] = zc[i] - xs_unit[c, i] * ref
            for i in range(mem):
                w0[3 + i] = past[i] - u_s
            # 4. QP, solved exactly
            for i in range(nh):
                acc = 0.0
                for j in range(nw):
                    acc += f[c, i, j] * w0[j]
                g[i] = acc
            it = box_qp(h2[c], hinv[c], g, nh, -u_max - u_s, u_max - u_s, v)
            if it != 0:
                n_con += 1
            if it < 0:
                n_fail += 1
            n_it = max(n_it, it)
            # 5. command
            u = u_s + v[0]
            if u > u_max:
                u = u_max
            elif u < -u_max:
                u = -u_max
            ys[k] = y
            us[k] = u
            # 6. observer prediction with the input that acts during the coming sample
            acting = u if pdelay == 0 else past[pdelay - 1]
            for i in range(4):
                acc = bz[c, i] * acting
                for j in range(4):
                    acc += az[c, i, j] * zc[j]
                z[i] = acc
            for i in range(mem - 1, 0, -1):
                past[i] = past[i - 1]
            past[0] = u
            x0, x1, x2 = plant_step(fp, gp, ring, k, dl, u, x0, x1, x2)
        scored_into(t, ys, us, ref, band, guard, metrics[c, s])
        constrained[c, s] = n_con
        iterations[c, s] = n_it
        failures[c, s] = n_fail
        if store:
            y_out[c, s, :] = ys
            u_out[c, s, :] = us


def evaluate_mpc(
    designs: MpcBatch | Sequence[MpcMatrices],
    scenarios: ScenarioBatch,
    reference: ArrayLike,
    horizon: float,
    band: float = 0.05,
    *,
    guard: float = 1.0,
    trajectories: bool = False,
) -> MpcEvaluation:
    """Simulate every MPC candidate on every scenario, a step of ``reference`` [rad] at t = 0 from rest.

    As :func:`tuner.judge.evaluator.evaluate` (same arguments, same metrics); ``horizon`` is the
    simulated time [s], not the MPC's.
    """
    b = designs if isinstance(designs, MpcBatch) else pack(designs)
    c, s = len(b), len(scenarios)
    t, r, metrics, y, u = step_arrays(c, scenarios, reference, horizon, trajectories)
    constrained = np.zeros((c, s), dtype=np.int64)
    iterations = np.zeros((c, s), dtype=np.int64)
    failures = np.zeros((c, s), dtype=np.int64)
    _kernel(
        b.h2, b.hinv, b.f, b.xs_unit, b.inv_gain, b.az, b.bz, b.cz, b.gain, b.u_max, b.horizon, b.delay,
        scenarios.phi, scenarios.gamma, scenarios.cy, scenarios.cd, scenarios.delay, r, t, band, guard,
        metrics, y, u, trajectories, constrained, iterations, failures,
    )  # fmt: skip
    return MpcEvaluation(
        metrics, t, y if trajectories else None, u if trajectories else None, constrained, iterations, failures
    )
