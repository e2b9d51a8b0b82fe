"""The noisy linear path: IMU noise through the complementary filter (Eq. 1-2) on the sampled loop, batched and compiled.

The evaluator's loop feeds the law the true ``y`` and ``ydot``. Here, as on the rig, the law sees
what the IMU and the filter make of them. For an angle axis each sample: the accelerometer reads the
specific force of gravity at the true angle plus white noise on each of its three axes, the gyro
the true rate plus white noise and bias; the estimate is :func:`runtime.estimator.blend` (Eq. 1-2,
compiled) of the gyro rate and the accelerometer angle, and the law gets ``(estimate, Euler rate)``.
Both angles are filtered, as :func:`runtime.estimator.filter_step` does, and the gyro's body rates
(the other axes' at rest, read without noise) are converted to Euler rates at the estimate
(:func:`single_axis_filter`); at rest the other angle's estimate is the accelerometer's noise, so
the conversion changes the rate by a factor ``cos`` of it, about 2e-4.
For the yaw-rate axis the law gets the gyro's yaw rate directly (no filter: the gyro measures it).

With zero noise and a zero filter time constant the estimate is the accelerometer angle, which is
the true angle, and the result equals :func:`tuner.judge.evaluator.evaluate` to rounding (a test checks it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from runtime.estimator import blend, euler_rates
from runtime.laws import servo_step
from tuner.judge.evaluator import Evaluation, plant_step
from tuner.judge.feedforward import constant_profile
from tuner.judge.metrics import metrics_into
from tuner.judge.spec import Requirements
from tuner.sweep.imu_noise import Noise, default_noise, noise_of
from tuner.sweep.plan import Plan
from tuner.sweep.sampling import Draws, Space, by_block, noise_block
from tuner.sweep.zoh import scenario_batch

__all__ = [
    "AXIS_CODE", "CHANNELS", "Noise", "accel_angle", "default_noise", "evaluate_noisy", "noise_for", "noise_of",
    "single_axis_filter",
]  # fmt: skip

CHANNELS = 4
"""Noise numbers per scenario and sample: accelerometer x, y, z and the gyro rate of the swept axis."""

AXIS_CODE = {"roll": 0, "pitch": 1, "yaw": 2}
"""Kernel code of each axis, also the index of its body rate in the gyro's (p, q, r)."""


_servo = numba.njit(inline="always")(servo_step)
_blend = numba.njit(inline="always")(blend)
_euler = cast(  # its floats' instance (euler_rates is generic over floats and arrays)
    Callable[[float, float, float, float, float], tuple[float, float, float]], numba.njit(inline="always")(euler_rates)
)


@numba.njit(inline="always")
def accel_angle(axis: int, angle: float, gravity: float, nx: float, ny: float, nz: float) -> float:
    """The accelerometer angle [rad] (:func:`runtime.estimator.accel_attitude`) at a true ``angle``, noise ``n*`` [m/s^2]."""
    if axis == 1:  # pitch: specific force (g sin(theta), 0, -g cos(theta)) in FRD
        ax, ay, az = gravity * math.sin(angle) + nx, ny, -gravity * math.cos(angle) + nz
        return math.atan2(ax, math.hypot(ay, az))
    ax, ay, az = nx, -gravity * math.sin(angle) + ny, -gravity * math.cos(angle) + nz  # roll
    return math.atan2(-ay, -az)


@numba.njit(inline="always")
def single_axis_filter(
    axis: int, angle: float, rate: float, gravity: float, nx: float, ny: float, nz: float, first: bool,
    roll: float, pitch: float, time_constant: float, ts: float,
) -> tuple[float, float, float]:  # fmt: skip
    """:func:`runtime.estimator.filter_step` on a single-axis flight: new (roll, pitch) [rad], the axis's Euler rate [rad/s].

    axis 1 pitch or 0 roll at the true ``angle`` [rad], its gyro reading ``rate`` [rad/s] (the
    other body rates zero), accelerometer noise ``n*`` [m/s^2]; ``roll``, ``pitch``: last estimates.
    """
    p, q = (0.0, rate) if axis == 1 else (rate, 0.0)
    if axis == 1:
        ax, ay, az = gravity * math.sin(angle) + nx, ny, -gravity * math.cos(angle) + nz
    else:
        ax, ay, az = nx, -gravity * math.sin(angle) + ny, -gravity * math.cos(angle) + nz
    roll_m, pitch_m = math.atan2(-ay, -az), math.atan2(ax, math.hypot(ay, az))
    if first:
        roll, pitch = roll_m, pitch_m
    else:
        roll_rate, pitch_rate, _ = _euler(roll, pitch, p, q, 0.0)
        roll = _blend(roll, roll_rate, roll_m, time_constant, ts)
        pitch = _blend(pitch, pitch_rate, pitch_m, time_constant, ts)
    roll_rate, pitch_rate, _ = _euler(roll, pitch, p, q, 0.0)
    return roll, pitch, pitch_rate if axis == 1 else roll_rate


@numba.njit(cache=True, parallel=True)
def _kernel(
    gains: NDArray[np.float64],
    profiles: NDArray[np.float64],
    phi: NDArray[np.float64],
    gamma: NDArray[np.float64],
    cy: NDArray[np.float64],
    cd: NDArray[np.float64],
    delay: NDArray[np.int64],
    r: NDArray[np.float64],
    ts: float,
    t: NDArray[np.float64],
    band: float,
    axis: int,
    gravity: float,
    accel_sigma: float,
    gyro_sigma: float,
    gyro_bias: float,
    time_constant: float,
    noise: NDArray[np.float64],
    metrics: NDArray[np.float64],
    y_out: NDArray[np.float64],
    u_out: NDArray[np.float64],
    store: bool,
) -> None:
    n_c = gains.shape[0]
    n_s = phi.shape[0]
    n = t.shape[0]
    for p in numba.prange(n_c * n_s):
        c = p // n_s
        s = p % n_s
        kr, ky, ki, kd, tf, u_max = gains[c, 0], gains[c, 1], gains[c, 2], gains[c, 3], gains[c, 4], gains[c, 5]
        f = phi[s]
        dl = delay[s]
        ref = r[s]
        prof = profiles[c if profiles.shape[0] > 1 else 0]
        ring = np.zeros(MAX_DELAY + 1)
        ys = np.empty(n)
        us = np.empty(n)
        x0 = 0.0
        x1 = 0.0
        x2 = 0.0
        integ = 0.0
        deriv = 0.0
        roll = 0.0
        pitch = 0.0
        for k in range(n):
            y = cy[s, 0] * x0 + cy[s, 1] * x1 + cy[s, 2] * x2
            ydot = cd[s, 0] * x0 + cd[s, 1] * x1 + cd[s, 2] * x2
            nk = noise[s, k]
            if axis == 2:
                y_meas = y + gyro_sigma * nk[3] + gyro_bias
                rate = ydot  # kd = 0 on yaw: the law takes no rate of the rate
            else:
                gyro = ydot + gyro_sigma * nk[3] + gyro_bias
                roll, pitch, rate = single_axis_filter(
                    axis, y, gyro, gravity, accel_sigma * nk[0], accel_sigma * nk[1], accel_sigma * nk[2], k == 0,
                    roll, pitch, time_constant, ts,
                )  # fmt: skip
                y_meas = pitch if axis == 1 else roll
            u, demand, integ, deriv = _servo(
                kr, ky, ki, kd, tf, u_max, ts, integ, deriv, y_meas, rate, ref * prof[k, 0], ref * prof[k, 1], ref * prof[k, 2]
            )
            ys[k] = y
            us[k] = demand
            x0, x1, x2 = plant_step(f, gamma[s], ring, k, dl, u, x0, x1, x2)
        metrics_into(t, ys, us, ref, band, metrics[c, s])
        if store:
            y_out[c, s, :] = ys
            u_out[c, s, :] = us


def noise_for(draws: Draws, seed: int, samples: int) -> NDArray[np.float64]:
    """The standard normal noise (n, samples, CHANNELS) of the drawn scenarios, whatever their numbers."""
    return by_block(draws.index, lambda b: noise_block(seed, b, samples, CHANNELS))


def evaluate_noisy(
    gains: NDArray[np.float64],
    draws: Draws,
    space: Space,
    plan: Plan,
    req: Requirements,
    *,
    trajectories: bool = False,
    profiles: NDArray[np.float64] | None = None,
) -> Evaluation:
    """Metrics (C, n, 5) of the designs on the drawn scenarios with IMU noise, block by block (bounded memory).

    ``profiles``: the designs' reference profiles (C, N, 3) (:mod:`tuner.judge.feedforward`), None for constant references.
    """
    assert plan.noise is not None
    nz = plan.noise
    imu = nz.imu
    code = AXIS_CODE[space.axis]
    n = round(req.horizon / plan.sample_time) + 1
    t = np.arange(n, dtype=np.float64) * plan.sample_time
    s = len(draws)
    c = gains.shape[0]
    metrics = np.empty((c, s, 5))
    ys = np.empty((c, s, n) if trajectories else (1, 1, 1))
    us = np.empty_like(ys)
    g = np.ascontiguousarray(gains, dtype=np.float64)
    prof = np.ascontiguousarray(constant_profile(n) if profiles is None else profiles, dtype=np.float64)
    # A block of scenarios at a time: its noise, BLOCK x n x CHANNELS numbers, is the largest array of the path.
    lo = 0
    for part in draws.parts(1):
        hi = lo + len(part)
        batch = scenario_batch(part, space, plan.sample_time)
        m = np.empty((c, len(part), 5))
        yb = np.empty((c, len(part), n) if trajectories else (1, 1, 1))
        ub = np.empty_like(yb)
        _kernel(
            g, prof, batch.phi, batch.gamma, batch.cy, batch.cd, batch.delay, np.ascontiguousarray(part.step),
            plan.sample_time, t,
            req.settling_band, code, nz.gravity, imu.accel, imu.gyro, imu.gyro_bias[code], nz.time_constant,
            noise_for(part, plan.seed, n), m, yb, ub, trajectories,
        )  # fmt: skip
        metrics[:, lo:hi] = m
        if trajectories:
            ys[:, lo:hi], us[:, lo:hi] = yb, ub
        lo = hi
    return Evaluation(metrics, t, ys if trajectories else None, us if trajectories else None)
