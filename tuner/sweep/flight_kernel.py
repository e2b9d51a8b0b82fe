"""A noise-free flight of servo laws on the rig simulator, compiled: :func:`tuner.sweep.nonlinear.fly`'s loop per scenario.

:func:`tuner.sweep.nonlinear.fly` steps a batch in numpy, sample by sample: some thirty array calls per
sample besides the simulator's step. Without IMU noise and with servo laws only (no MPC), a scenario's
whole flight needs nothing from the others, so here each scenario is flown start to end by one thread
(numba ``prange``, one parallel region per batch): per sample the true attitude and the Euler rates at it
(:func:`runtime.estimator.euler_rates`), each loop's :func:`runtime.laws.servo_step` with its reference
profile, its delay line, the mix onto the four motors (:func:`runtime.mixer.mix`) and the simulator's
RK4 step (:mod:`plant.sim_kernel`), in the same order and arithmetic as ``fly``. A test compares the two.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from plant.sim_kernel import _HOVER, _advance_in
from plant.simulator import NX
from runtime.laws import servo_step

__all__ = ["AXES", "fly_servo"]

AXES = {"roll": 0, "pitch": 1, "yaw": 2}
"""Axis codes of the kernel."""

_servo = numba.njit(inline="always")(servo_step)
_PARTS = 64  # pieces of a batch the threads share out


@numba.njit(cache=True)
def _fly_one(
    s: int, axes: NDArray[np.int64], gains: NDArray[np.float64], profiles: NDArray[np.float64],
    steps: NDArray[np.float64], delays: NDArray[np.int64], p: NDArray[np.float64], ts: float, sub: int, h: float,
    y_out: NDArray[np.float64], u_out: NDArray[np.float64],
) -> None:  # fmt: skip
    n_loops = axes.size
    n = y_out.shape[1]
    x = np.zeros(NX)
    nxt = np.empty(NX)
    work = np.empty((6, NX))
    motors = np.empty(4)
    integ = np.zeros(n_loops)
    deriv = np.zeros(n_loops)
    ring = np.zeros((n_loops, MAX_DELAY + 1))
    cmd = np.zeros(3)  # roll, pitch, yaw command acting this sample
    hover = p[_HOVER]
    for k in range(n):
        roll, pitch = x[0], x[1]
        pr, q, r = x[3], x[4], x[5]
        s_phi, c_phi = math.sin(roll), math.cos(roll)  # runtime.estimator.euler_rates at the true attitude
        t_theta = math.tan(pitch)  # (the yaw rate, lateral / cos(pitch), no law uses)
        lateral = q * s_phi + r * c_phi
        rates0 = pr + lateral * t_theta
        rates1 = q * c_phi - r * s_phi
        for j in range(n_loops):
            a = axes[j]
            if a == 2:
                y_true = x[5]
                y, ydot = x[5], 0.0
            elif a == 1:
                y_true = x[1]
                y, ydot = x[1], rates1
            else:
                y_true = x[0]
                y, ydot = x[0], rates0
            prof = profiles[j, min(k, profiles.shape[1] - 1)]
            ref = steps[j, s]
            g = gains[j]
            u, demand, integ[j], deriv[j] = _servo(
                g[0], g[1], g[2], g[3], g[4], g[5], ts, integ[j], deriv[j], y, ydot, ref * prof[0], ref * prof[1],
                ref * prof[2],
            )  # fmt: skip
            if j == 0:
                y_out[s, k] = y_true
                u_out[s, k] = demand
            ring[j, k % (MAX_DELAY + 1)] = u
            dl = delays[j, s]
            cmd[a] = ring[j, (k - dl) % (MAX_DELAY + 1)] if k >= dl else 0.0
        if k < n - 1:
            pitch_c, roll_c, yaw_c = cmd[1], cmd[0], cmd[2]
            motors[0] = hover + pitch_c - roll_c + yaw_c  # runtime.mixer.mix
            motors[1] = hover + pitch_c + roll_c - yaw_c
            motors[2] = hover - pitch_c + roll_c + yaw_c
            motors[3] = hover - pitch_c - roll_c - yaw_c
            _advance_in(x, motors, p, sub, h, nxt, work)
            x, nxt = nxt, x


@numba.njit(cache=True, parallel=True)
def _fly_all(
    axes: NDArray[np.int64], gains: NDArray[np.float64], profiles: NDArray[np.float64], steps: NDArray[np.float64],
    delays: NDArray[np.int64], table: NDArray[np.float64], ts: float, sub: int, h: float,
    y_out: NDArray[np.float64], u_out: NDArray[np.float64],
) -> None:  # fmt: skip
    n_s = table.shape[0]
    parts = min(n_s, _PARTS)
    for part in numba.prange(parts):
        for s in range(part * n_s // parts, (part + 1) * n_s // parts):
            _fly_one(s, axes, gains, profiles, steps, delays, table[s], ts, sub, h, y_out, u_out)


def fly_servo(
    axes: list[str], gains: NDArray[np.float64], profiles: NDArray[np.float64], steps: NDArray[np.float64],
    delays: NDArray[np.int64], table: NDArray[np.float64], n: int, sample_time: float, substep: float = 0.005,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """The first loop's true output y (S, n) and its law's demand u (S, n) of noise-free flights with every loop closed.

    axes: each loop's axis (the judged first); gains (L, 6) ``[kr, ky, ki, kd, tf, u_max]``; profiles (L, N', 3) the
    unit-step (r, rdot, u_ff) per sample (a constant-reference law: (1, 0, 0)); steps (L, S) [rad, rad/s]; delays
    (L, S) [samples]; table (S, PARAMS): the simulator's packed parameters (:func:`plant.sim_kernel.packed`).
    """
    s = table.shape[0]
    sub = max(1, math.ceil(sample_time / substep - 1e-9))
    y, u = np.empty((s, n)), np.empty((s, n))
    c = np.ascontiguousarray
    _fly_all(
        c(np.array([AXES[a] for a in axes], dtype=np.int64)), c(gains, dtype=np.float64), c(profiles, dtype=np.float64),
        c(steps, dtype=np.float64), c(delays, dtype=np.int64), c(table, dtype=np.float64), float(sample_time), sub,
        sample_time / sub, y, u,
    )  # fmt: skip
    return y, u
