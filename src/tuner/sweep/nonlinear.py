"""The nonlinear sweep path: every drawn scenario flown on the 3-DoF rig simulator of :mod:`plant.simulator`, batched.

The simulator keeps what the linear axis model drops: the coupling terms of Eq. 3, the pendulum
torque ``m g r sin(theta)``, X-frame mixing onto four motors with their own lag, and the 0..180 PWM
motor limits, so large steps are judged honestly. Its small-angle linearisation is the rig's
nominal model (:func:`plant.simulator.sim_params`); a drawn scenario scales it the way the linear
path scales the transfer function (Eq. 13, 19):

- plant gain ``g``: the inertia of the stepped axis becomes ``I / g`` (the numerator ``4 R cos(alpha) / I``
  or ``1 / I_z`` grows by ``g``), and damping and restoring torque are divided by ``g`` too, so the
  denominator is untouched by it;
- damping and stiffness (yaw: pole) factors multiply ``b`` and ``k = m g r``;
- actuator gain and time constant replace those of the thrust (pitch, roll) or torque (yaw) actuator.

Each tick: measure (the true state, or with ``--noise`` the simulator's IMU plus the sweep's noise
through the complementary filter, as in :mod:`tuner.sweep.noise`), step the law (the one
:func:`runtime.laws.servo_step`, compiled), delay by the drawn number of samples, mix to the four
motors (:func:`runtime.mixer.mix`), and advance the simulator one sample period with the commands held.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from plant.simulator import NX, SimParams, advance, imu
from runtime.estimator import blend
from runtime.laws import servo_step
from runtime.mixer import mix
from tuner.evaluator import Evaluation
from tuner.metrics import step_metrics_batch
from tuner.sweep.noise import AXIS_CODE, noise_for
from tuner.sweep.plan import Design, Plan
from tuner.sweep.sampling import Draws

__all__ = ["accel_angles", "perturbed", "simulate_nonlinear"]

_BLOCKS = 4  # random blocks stepped together without noise
_servo = numba.njit(inline="always")(servo_step)


@numba.njit(cache=True)
def _law(
    gains: NDArray[np.float64],
    ts: float,
    integral: NDArray[np.float64],
    derivative: NDArray[np.float64],
    y: NDArray[np.float64],
    ydot: NDArray[np.float64],
    r: NDArray[np.float64],
    u: NDArray[np.float64],
    demand: NDArray[np.float64],
) -> None:
    """One sample of the law for every scenario (state updated in place)."""
    kr, ky, ki, kd, tf, u_max = gains[0], gains[1], gains[2], gains[3], gains[4], gains[5]
    for i in range(y.shape[0]):
        u[i], demand[i], integral[i], derivative[i] = _servo(
            kr, ky, ki, kd, tf, u_max, ts, integral[i], derivative[i], y[i], ydot[i], r[i]
        )


def perturbed(base: SimParams, axis: str, draws: Draws) -> SimParams:
    """``base`` with the stepped axis scaled by the draws (module docstring); every field an array (n,)."""
    n = len(draws)
    fields = {f.name: np.full(n, float(getattr(base, f.name))) for f in dataclasses.fields(SimParams)}
    g = draws.gain
    if axis == "yaw":
        fields["inertia_yaw"] = fields["inertia_yaw"] / g
        fields["damping_yaw"] = fields["damping_yaw"] * draws.stiffness / g
        fields["torque_gain"] = fields["torque_gain"] * draws.actuator_gain
        fields["torque_tau"] = draws.actuator_tau.copy()
    else:
        fields[f"inertia_{axis}"] = fields[f"inertia_{axis}"] / g
        fields[f"damping_{axis}"] = fields[f"damping_{axis}"] * draws.damping / g
        fields[f"restoring_{axis}"] = fields[f"restoring_{axis}"] * draws.stiffness / g
        fields["thrust_gain"] = fields["thrust_gain"] * draws.actuator_gain
        fields["thrust_tau"] = draws.actuator_tau.copy()
    return SimParams(**fields)


_OUTPUT = {"roll": (0, 3), "pitch": (1, 4), "yaw": (5, -1)}  # state index of y and of the gyro rate fed as ydot


def accel_angles(axis: str, accel: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pitch or roll [rad] from accelerometer readings (s, 3), as :func:`runtime.estimator.accel_attitude` computes it."""
    ax, ay, az = accel[:, 0], accel[:, 1], accel[:, 2]
    return np.arctan2(ax, np.hypot(ay, az)) if axis == "pitch" else np.arctan2(-ay, -az)


def _motors(axis: str, command: NDArray[np.float64], hover: NDArray[np.float64]) -> NDArray[np.float64]:
    """The four motor commands (s, 4) [PWM] for a command on one axis, by the runtime's mixer."""
    zero = np.zeros_like(command)
    per_axis = {"pitch": zero, "roll": zero, "yaw": zero, axis: command}
    return np.stack(mix(per_axis["pitch"], per_axis["roll"], per_axis["yaw"], hover), axis=-1)  # type: ignore[arg-type]


def _fly(
    gains: NDArray[np.float64], params: SimParams, axis: str, draws: Draws, n: int, plan: Plan
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Step responses of one design on a batch: true y (s, n) [rad or rad/s] and the law's demand u (s, n) [PWM]."""
    s, ts = len(draws), plan.sample_time
    hover = np.asarray(params.hover)
    x = np.zeros((s, NX))  # level, at rest, every motor settled at hover (zero thrust and torque deviation)
    iy, irate = _OUTPUT[axis]
    code = AXIS_CODE[axis]
    noise = noise_for(draws, plan.seed, n) if plan.noise is not None else None
    ring = np.zeros((MAX_DELAY + 1, s))
    rows = np.arange(s)
    integral, derivative = np.zeros(s), np.zeros(s)
    u, demand, estimate = np.empty(s), np.empty(s), np.zeros(s)
    zero = np.zeros(s)
    y_out, u_out = np.empty((s, n)), np.empty((s, n))
    for k in range(n):
        y_true = x[:, iy].copy()
        if noise is None or plan.noise is None:
            y = y_true
            ydot = x[:, irate].copy() if irate >= 0 else zero  # kd = 0 on yaw: no rate of the rate is measured
        else:
            nz = plan.noise
            accel, gyro = imu(x, params)
            rate = gyro[:, code] + nz.imu.gyro * noise[:, k, 3] + nz.imu.gyro_bias[code]
            if axis == "yaw":
                y, ydot = rate, zero
            else:
                measured = accel_angles(axis, accel + nz.imu.accel * noise[:, k, 0:3])
                # The filter starts from the accelerometer alone, as runtime.estimator.filter_step does.
                estimate = measured if k == 0 else np.asarray(blend(estimate, rate, measured, nz.time_constant, ts))  # type: ignore[arg-type]
                y, ydot = np.ascontiguousarray(estimate), rate
        _law(gains, ts, integral, derivative, y, ydot, draws.step, u, demand)
        y_out[:, k] = y_true
        u_out[:, k] = demand
        ring[k % (MAX_DELAY + 1)] = u
        if k == n - 1:
            break
        applied = np.where(k >= draws.delay, ring[(k - draws.delay) % (MAX_DELAY + 1), rows], 0.0)
        x = advance(x, _motors(axis, applied, hover), params, ts)
    return y_out, u_out


def simulate_nonlinear(plan: Plan, members: list[Design], draws: Draws, *, trajectories: bool = False) -> Evaluation:
    """Metrics (C, n, 5) of the designs (all of one axis) on the drawn scenarios, flown on the simulator."""
    assert plan.nonlinear is not None
    req = members[0].requirements
    axis = members[0].axis
    n = round(req.horizon / plan.sample_time) + 1
    t = np.arange(n, dtype=np.float64) * plan.sample_time
    s = len(draws)
    metrics = np.empty((len(members), s, 5))
    ys = np.empty((len(members), s, n)) if trajectories else None
    us = np.empty((len(members), s, n)) if trajectories else None
    lo = 0
    # Several random blocks per batch amortise numpy's per-call cost; one block with noise bounds its memory.
    for part in draws.parts(1 if plan.noise is not None else _BLOCKS):
        sl = slice(lo, lo + len(part))
        params = perturbed(plan.nonlinear, axis, part)
        for c, d in enumerate(members):
            y, u = _fly(d.gains, params, axis, part, n, plan)
            metrics[c, sl] = step_metrics_batch(t, y, u, part.step, req.settling_band)
            if ys is not None and us is not None:
                ys[c, sl], us[c, sl] = y, u
        lo += len(part)
    return Evaluation(metrics, t, ys, us)
