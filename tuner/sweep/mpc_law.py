"""The MPC law on the sweep's noisy and nonlinear paths: :meth:`runtime.mpc.MpcLaw.step`'s tick for a batch, compiled.

The linear noise-free sweep runs an MPC gain file through the batched twin
(:func:`tuner.judge.mpc_twin.evaluate_mpc`), whose kernel owns its loop over time. The noisy linear
path and the nonlinear (single-axis and coupled) paths need the law one tick at a time, fed what
the IMU and the complementary filter make of the state: :func:`mpc_tick` is that tick, the same
arithmetic as the twin's kernel and as the runtime law (observer correction, target, deviation
state, the condensed box QP solved exactly by :func:`tuner.judge.mpc_qp.box_qp`, command within the
box, observer prediction with the input that acts during the coming sample).

Why the exact QP and not OSQP itself here: OSQP with the runtime's settings polishes every
constrained solution onto its active set, so where it reports ``solved`` its plan is the exact
minimiser to its tolerance (1e-7), which is what :func:`box_qp` returns to rounding; the interior
case is the same closed form in both. The runtime's other outcomes (an iteration or time limit,
then the shifted plan or the saturated LQR) are not modelled: :func:`box_qp` counts the steps it
gives up on (none seen). A test flies :class:`runtime.mpc.MpcLaw` on OSQP over
:mod:`plant.simulator` tick by tick, per scenario, and gets this path's commands to 1e-6, with and
without noise. OSQP called per scenario and tick from Python costs some 50 µs a tick, about
25 s per 1,000 scenarios of a 5 s step, against well under a second for the compiled tick.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from runtime.mpc import MpcGains
from tuner.judge.evaluator import Evaluation, plant_step
from tuner.judge.metrics import metrics_into
from tuner.judge.mpc_qp import box_qp
from tuner.judge.mpc_twin import MpcBatch, pack
from tuner.judge.spec import Requirements
from tuner.sweep.noise import AXIS_CODE, noise_for, single_axis_filter
from tuner.sweep.plan import Plan
from tuner.sweep.sampling import Draws, Space
from tuner.sweep.zoh import scenario_batch

__all__ = ["MpcState", "evaluate_mpc_noisy", "mpc_batch", "mpc_tick", "packed"]


def packed(gains: MpcGains, sample_time: float) -> MpcBatch:
    """One MPC gain file's law, built (:func:`runtime.mpc_model.build`) and packed for the compiled tick."""
    return pack([gains.matrices(sample_time)])


@numba.njit(inline="always")
def mpc_tick(
    h2: NDArray[np.float64], hinv: NDArray[np.float64], f: NDArray[np.float64], xs_unit: NDArray[np.float64],
    inv_gain: float, az: NDArray[np.float64], bz: NDArray[np.float64], cz: NDArray[np.float64],
    gain: NDArray[np.float64], u_max: float, nh: int, pdelay: int, y: float, ydot: float, ref: float,
    z: NDArray[np.float64], past: NDArray[np.float64], zc: NDArray[np.float64], w0: NDArray[np.float64],
    g: NDArray[np.float64], v: NDArray[np.float64],
) -> tuple[float, int]:  # fmt: skip
    """One tick of one candidate's law (its arrays, unbatched): the command [PWM] and box_qp's iterations.

    ``z`` (4,) the a-priori observer state and ``past`` (m,) the past commands are updated in place;
    ``zc``, ``w0``, ``g``, ``v`` are scratch.
    """
    nw = w0.shape[0]
    mem = nw - 3
    # 1. observer correction
    e0 = y - (cz[0, 0] * z[0] + cz[0, 1] * z[1] + cz[0, 2] * z[2] + cz[0, 3] * z[3])
    e1 = ydot - (cz[1, 0] * z[0] + cz[1, 1] * z[1] + cz[1, 2] * z[2] + cz[1, 3] * z[3])
    for i in range(4):
        zc[i] = z[i] + gain[i, 0] * e0 + gain[i, 1] * e1
    # 2. target, 3. deviation state
    u_s = ref * inv_gain - zc[3]
    for i in range(3):
        w0[i] = zc[i] - xs_unit[i] * ref
    for i in range(mem):
        w0[3 + i] = past[i] - u_s
    # 4. QP, solved exactly
    for i in range(nh):
        acc = 0.0
        for j in range(nw):
            acc += f[i, j] * w0[j]
        g[i] = acc
    it = box_qp(h2, hinv, g, nh, -u_max - u_s, u_max - u_s, v)
    # 5. command
    u = u_s + v[0]
    if u > u_max:
        u = u_max
    elif u < -u_max:
        u = -u_max
    # 6. observer prediction with the input that acts during the coming sample
    acting = u if pdelay == 0 else past[pdelay - 1]
    for i in range(4):
        acc = bz[i] * acting
        for j in range(4):
            acc += az[i, j] * zc[j]
        z[i] = acc
    for i in range(mem - 1, 0, -1):
        past[i] = past[i - 1]
    past[0] = u
    return u, it


@numba.njit(cache=True, parallel=True)
def _batch_tick(
    h2: NDArray[np.float64], hinv: NDArray[np.float64], f: NDArray[np.float64], xs_unit: NDArray[np.float64],
    inv_gain: float, az: NDArray[np.float64], bz: NDArray[np.float64], cz: NDArray[np.float64],
    gain: NDArray[np.float64], u_max: float, nh: int, pdelay: int, y: NDArray[np.float64], ydot: NDArray[np.float64],
    r: NDArray[np.float64], z: NDArray[np.float64], past: NDArray[np.float64], u: NDArray[np.float64],
    failures: NDArray[np.int64],
) -> None:  # fmt: skip
    nw = f.shape[1]
    for s in numba.prange(y.shape[0]):
        zc = np.empty(4)
        w0 = np.empty(nw)
        g = np.empty(nh)
        v = np.empty(nh)
        u[s], it = mpc_tick(
            h2, hinv, f, xs_unit, inv_gain, az, bz, cz, gain, u_max, nh, pdelay, y[s], ydot[s], r[s], z[s], past[s],
            zc, w0, g, v,
        )  # fmt: skip
        if it < 0:
            failures[s] += 1


class MpcState:
    """The law's state for a batch of ``s`` scenarios: observer ``z`` (s, 4), past commands (s, m), QP give-ups (s,)."""

    def __init__(self, law: MpcBatch, s: int) -> None:
        self.law = law
        self.z = np.zeros((s, 4))
        self.past = np.zeros((s, law.f.shape[2] - 3))
        self.failures = np.zeros(s, dtype=np.int64)

    def step(self, y: NDArray[np.float64], ydot: NDArray[np.float64], r: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        """One tick for every scenario: measured ``y`` [rad], ``ydot`` [rad/s], reference ``r``; the command into ``u`` [PWM]."""
        b = self.law
        _batch_tick(
            b.h2[0], b.hinv[0], b.f[0], b.xs_unit[0], float(b.inv_gain[0]), b.az[0], b.bz[0], b.cz[0], b.gain[0],
            float(b.u_max[0]), int(b.horizon[0]), b.delay, np.ascontiguousarray(y), np.ascontiguousarray(ydot),
            np.ascontiguousarray(r), self.z, self.past, u, self.failures,
        )  # fmt: skip


def mpc_batch(law: MpcBatch, s: int) -> MpcState:
    """A fresh (reset) law state for ``s`` scenarios."""
    return MpcState(law, s)


@numba.njit(cache=True, parallel=True)
def _noisy_kernel(
    h2: NDArray[np.float64], hinv: NDArray[np.float64], f: NDArray[np.float64], xs_unit: NDArray[np.float64],
    inv_gain: float, az: NDArray[np.float64], bz: NDArray[np.float64], cz: NDArray[np.float64],
    gain: NDArray[np.float64], u_max: float, nh: int, pdelay: int,
    phi: NDArray[np.float64], gamma: NDArray[np.float64], cy: NDArray[np.float64], cd: NDArray[np.float64],
    delay: NDArray[np.int64], r: NDArray[np.float64], ts: float, t: NDArray[np.float64], band: float, axis: int,
    gravity: float, accel_sigma: float, gyro_sigma: float, gyro_bias: float, time_constant: float,
    noise: NDArray[np.float64], metrics: NDArray[np.float64], y_out: NDArray[np.float64], u_out: NDArray[np.float64],
    store: bool,
) -> None:  # fmt: skip
    """:func:`tuner.sweep.noise._kernel`'s loop (the same measurement and filter) with the MPC tick as the law."""
    n_s = phi.shape[0]
    n = t.shape[0]
    nw = f.shape[1]
    for s in numba.prange(n_s):
        fp = phi[s]
        dl = delay[s]
        ref = r[s]
        ring = np.zeros(MAX_DELAY + 1)
        ys = np.empty(n)
        us = np.empty(n)
        z = np.zeros(4)
        past = np.zeros(nw - 3)
        zc = np.empty(4)
        w0 = np.empty(nw)
        g = np.empty(nh)
        v = np.empty(nh)
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        roll = 0.0
        pitch = 0.0
        for k in range(n):
            y = cy[s, 0] * x0 + cy[s, 1] * x1 + cy[s, 2] * x2
            ydot = cd[s, 0] * x0 + cd[s, 1] * x1 + cd[s, 2] * x2
            nk = noise[s, k]
            gyro = ydot + gyro_sigma * nk[3] + gyro_bias
            roll, pitch, rate = single_axis_filter(
                axis, y, gyro, gravity, accel_sigma * nk[0], accel_sigma * nk[1], accel_sigma * nk[2], k == 0,
                roll, pitch, time_constant, ts,
            )  # fmt: skip
            estimate = pitch if axis == 1 else roll
            u, _ = mpc_tick(
                h2, hinv, f, xs_unit, inv_gain, az, bz, cz, gain, u_max, nh, pdelay, estimate, rate, ref, z, past,
                zc, w0, g, v,
            )  # fmt: skip
            ys[k] = y
            us[k] = u
            x0, x1, x2 = plant_step(fp, gamma[s], ring, k, dl, u, x0, x1, x2)
        metrics_into(t, ys, us, ref, band, metrics[0, s])
        if store:
            y_out[0, s, :] = ys
            u_out[0, s, :] = us


def evaluate_mpc_noisy(
    gains: MpcGains, draws: Draws, space: Space, plan: Plan, req: Requirements, *, trajectories: bool = False
) -> Evaluation:
    """Metrics (1, n, 5) of one MPC gain file on the drawn scenarios with IMU noise (:mod:`tuner.sweep.noise`'s model)."""
    assert plan.noise is not None
    if space.axis == "yaw":
        raise ValueError("the MPC is a pitch or roll law")  # gain files refuse yaw at load
    nz = plan.noise
    imu = nz.imu
    code = AXIS_CODE[space.axis]
    b = packed(gains, plan.sample_time)
    n = round(req.horizon / plan.sample_time) + 1
    t = np.arange(n, dtype=np.float64) * plan.sample_time
    s = len(draws)
    metrics = np.empty((1, s, 5))
    ys = np.empty((1, s, n) if trajectories else (1, 1, 1))
    us = np.empty_like(ys)
    lo = 0
    for part in draws.parts(1):  # a block at a time, as the servo path: the noise is the largest array
        hi = lo + len(part)
        batch = scenario_batch(part, space, plan.sample_time)
        m = np.empty((1, len(part), 5))
        yb = np.empty((1, len(part), n) if trajectories else (1, 1, 1))
        ub = np.empty_like(yb)
        _noisy_kernel(
            b.h2[0], b.hinv[0], b.f[0], b.xs_unit[0], float(b.inv_gain[0]), b.az[0], b.bz[0], b.cz[0], b.gain[0],
            float(b.u_max[0]), int(b.horizon[0]), b.delay,
            batch.phi, batch.gamma, batch.cy, batch.cd, batch.delay, np.ascontiguousarray(part.step), plan.sample_time, t,
            req.settling_band, code, nz.gravity, imu.accel, imu.gyro, imu.gyro_bias[code], nz.time_constant,
            noise_for(part, plan.seed, n), m, yb, ub, trajectories,
        )  # fmt: skip
        metrics[:, lo:hi] = m
        if trajectories:
            ys[:, lo:hi], us[:, lo:hi] = yb, ub
        lo = hi
    return Evaluation(metrics, t, ys if trajectories else None, us if trajectories else None)
