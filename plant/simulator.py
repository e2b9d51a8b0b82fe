"""The nonlinear 3-DoF rig simulator: Eq. 3 with coupling, ``m g r sin(theta)``, X-frame motors with lag and saturation, the IMU.

The rig turns freely about its pivot (three angular degrees of freedom, no translation, paper §3).
The state, SI, is ``x = [roll phi, pitch theta, yaw psi, p, q, r, F1..F4, Q1..Q4]`` (:data:`NX` = 14):
ZYX Euler angles [rad], body rates in the FRD frame [rad/s], and per motor the thrust ``F_i`` [N]
and the reaction torque ``Q_i`` [N m] as deviations from their hover values. The input is the four
motor commands ``m_i`` [servo PWM, 0..180], clamped here as the rig's ESCs clamp them.

Dynamics (:func:`dynamics`)::

    I_x p' = (I_y - I_z) q r + L        L = R sin(a) (F2 + F3 - F1 - F4) - b_x p - k_x sin(phi) cos(theta)
    I_y q' = (I_z - I_x) p r + M        M = R cos(a) (F1 + F2 - F3 - F4) - b_y q - k_y sin(theta)
    I_z r' = (I_x - I_y) p q + N        N = Q1 - Q2 + Q3 - Q4 - b_z r
    tau_F F_i' = k_F (m_i - hover) - F_i,   tau_Q Q_i' = (k_Q / 4) (m_i - hover) - Q_i   (Eq. 21-23)

with the ZYX kinematics from body rates to Euler rates. ``k = m g r`` is the pendulum's restoring
stiffness (§3.1: the CG sits ``r`` below the pivot); the gravity torque of a CG at ``(0, 0, r)`` in
FRD is ``-m g r (sin(phi) cos(theta), sin(theta), 0)``. Motor positions are those of the paper's
Fig. 2 (1 front right, 2 front left, 3 rear left, 4 rear right, at radius R and angle alpha to the
x axis), so the mixing signs of docs/reference.md §1 (``m1 = base + up - ur + uy`` ...) give positive pitch, roll
and yaw. The spin directions are taken so that raising the diagonal pair 1, 3 yaws positive (nose
right), as that yaw sign and the positive gain of Eq. 20 require; the paper does not say
from which side its "clockwise" is seen.

Linearised at hover (all angles and rates 0, every motor at ``hover``) with that mixing, the
pitch axis is ``theta/u_p = k_F/(tau_F s + 1) * (4 R cos(a)/I_y) / (s^2 + (b_y/I_y) s + k_y/I_y)``, the
roll axis the same with ``sin(a)`` and the x-axis values, and the yaw rate
``r/u_y = k_Q/(tau_Q s + 1) * (1/I_z) / (s + b_z/I_z)``. :func:`sim_params` chooses I, b and k so
that these equal the rig's nominal model of each axis exactly (see there).

Every function broadcasts over leading axes: ``x`` of shape ``(..., NX)`` (it carries the batch
shape, see :func:`rest_state`), ``u`` of shape ``(..., 4)`` and :class:`SimParams` fields that are
floats or arrays of shape ``(...)``, so one call steps one rig or a batch of scenarios (:func:`stack`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from plant.models import TransferFunction
from plant.rig import Rig

__all__ = [
    "HOVER_PWM",
    "MPU6050_NOISE",
    "NX",
    "PWM_MAX",
    "ImuNoise",
    "SimParams",
    "advance",
    "attitude",
    "dynamics",
    "imu",
    "rest_state",
    "rk4",
    "sim_params",
    "stack",
]

FloatArray = NDArray[np.float64]
Value = float | FloatArray  #: a float, or one value per scenario (leading axis)

NX = 14
"""State size: 3 Euler angles, 3 body rates, 4 motor thrusts, 4 motor reaction torques."""

HOVER_PWM = 90.0
"""Hover throttle [servo PWM]: half throttle, where the paper measured the thrust slope k_m (Fig. 11)."""

PWM_MAX = 180.0
"""Largest motor command [servo PWM]; the smallest is 0 (off)."""


@dataclass(frozen=True)
class SimParams:
    """Parameters of the simulator, SI; each a float or an array with one value per scenario.

    A robustness scenario is ``dataclasses.replace(params, damping_pitch=...)``.
    """

    inertia_roll: Value  #: I_x [kg m^2]
    inertia_pitch: Value  #: I_y [kg m^2]
    inertia_yaw: Value  #: I_z [kg m^2]
    damping_roll: Value  #: b_x [N m s]
    damping_pitch: Value  #: b_y [N m s]
    damping_yaw: Value  #: b_z [N m s]
    restoring_roll: Value  #: k_x = m g r about x [N m]
    restoring_pitch: Value  #: k_y = m g r about y [N m]
    arm: Value  #: R, pivot to motor [m]
    arm_angle: Value  #: alpha, motor arm to the x axis [rad]
    thrust_gain: Value  #: k_F, per motor [N/PWM] (Eq. 22)
    thrust_tau: Value  #: tau_F [s]
    torque_gain: Value  #: k_Q, yaw torque of the four motors per PWM of yaw command [N m/PWM] (Eq. 23)
    torque_tau: Value  #: tau_Q [s]
    gravity: Value = 9.81  #: g [m/s^2], for the accelerometer
    hover: Value = HOVER_PWM  #: motor command at which F_i = Q_i = 0 [PWM]
    disturbance_roll: Value = 0.0  #: external torque about x [N m] (a push)
    disturbance_pitch: Value = 0.0  #: external torque about y [N m]
    disturbance_yaw: Value = 0.0  #: external torque about z [N m]


@dataclass(frozen=True)
class ImuNoise:
    """White noise and bias of the IMU (standard deviations per sample)."""

    accel: float = 0.0  #: accelerometer noise [m/s^2]
    gyro: float = 0.0  #: gyro noise [rad/s]
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  #: constant gyro offset [rad/s]


MPU6050_NOISE = ImuNoise(accel=0.026, gyro=0.0006)
"""IMU noise of an MPU-6050 class sensor: its datasheet's densities (accelerometer 400 ug/sqrt(Hz), gyro
0.005 deg/s/sqrt(Hz)) over a 44 Hz low-pass band. Calibrated: no bias."""


def _second_order(tf: TransferFunction, arm: float) -> tuple[float, float, float]:
    """(I, b, k) with ``(4 arm / I) / (s^2 + (b/I) s + k/I)`` equal to ``tf``."""
    inertia = 4.0 * arm / tf.gain
    return inertia, tf.den[1] * inertia, tf.den[2] * inertia


def sim_params(rig: Rig, model: str | None = None, *, hover: float = HOVER_PWM) -> SimParams:
    """Simulator parameters whose small-angle linearisation is the rig's model of every axis.

    Pitch and roll: the rig's ``model`` (default its nominal model, the first in the rig file: the
    identified Eq. 15 for the paper's rig) ``b0 / (s^2 + a1 s + a0)`` is matched exactly by
    ``I = 4 R cos(alpha) / b0`` (roll: ``sin``), ``b = a1 I`` and ``k = m g r = a0 I``, keeping the
    paper's geometry R, alpha (Table 1) and the thrust actuator of Eq. 22. For Eq. 15 that is
    I_y = 0.01061 kg m^2, b = 0.0350 N m s, k = 0.1443 N m, against Table 1's 0.01, 0.0266 and
    0.153 (Eq. 14): an effective inertia, damping and CG offset identified from the rig, rather than
    the first-principles values, so that the gains the tuner predicted on the nominal model are the
    gains this simulator checks. ``model="first-principles"`` gives Table 1 back (I_y = 0.01).

    Yaw: Eq. 19 is ``r/tau = (1/I_z) / (s + b_z/I_z)``, so the identified Eq. 20 ``306/(s + 1.196)``
    gives ``I_z = 1/306 = 0.003268 kg m^2`` and ``b_z = 1.196/306 = 0.003908 N m s``, driven by the
    torque actuator of Eq. 23 (0.0006 N m per PWM of yaw command, 1/4 of it per motor).
    """
    p = rig.params
    pitch = rig.axis_models("pitch")[model] if model else rig.nominal_model("pitch")[1]
    roll = rig.axis_models("roll")[model] if model else rig.nominal_model("roll")[1]
    yaw = rig.nominal_model("yaw")[1]
    i_y, b_y, k_y = _second_order(pitch, p.arm * math.cos(p.arm_angle))
    i_x, b_x, k_x = _second_order(roll, p.arm * math.sin(p.arm_angle))
    return SimParams(
        inertia_roll=i_x,
        inertia_pitch=i_y,
        inertia_yaw=1.0 / yaw.gain,
        damping_roll=b_x,
        damping_pitch=b_y,
        damping_yaw=yaw.den[1] / yaw.gain,
        restoring_roll=k_x,
        restoring_pitch=k_y,
        arm=p.arm,
        arm_angle=p.arm_angle,
        thrust_gain=rig.thrust.gain,
        thrust_tau=rig.thrust.tau,
        torque_gain=rig.torque.gain,
        torque_tau=rig.torque.tau,
        gravity=p.gravity,
        hover=hover,
    )


def stack(params: Sequence[SimParams]) -> SimParams:
    """One :class:`SimParams` whose fields are arrays of shape (S,): scenario ``i`` is ``params[i]``."""
    values: dict[str, Any] = {f.name: np.array([getattr(p, f.name) for p in params], dtype=np.float64) for f in fields(SimParams)}
    return SimParams(**values)


def rest_state(params: SimParams, motors: float = 0.0, shape: tuple[int, ...] = ()) -> FloatArray:
    """The rig at rest, level, with every motor settled at ``motors`` [PWM] (0: off)."""
    x = np.zeros((*shape, NX))
    command = np.clip(motors, 0.0, PWM_MAX)
    x[..., 6:10] = (np.asarray(params.thrust_gain) * (command - np.asarray(params.hover)))[..., None]
    x[..., 10:14] = (np.asarray(params.torque_gain) / 4.0 * (command - np.asarray(params.hover)))[..., None]
    return x


def _last(value: Value) -> FloatArray:
    """``value`` with a trailing axis, to broadcast one value per scenario over the four motors."""
    return np.asarray(value)[..., None]


def dynamics(t: float, x: FloatArray, u: FloatArray, params: SimParams) -> FloatArray:
    """``dx/dt`` of the rig (module docstring); ``u`` are the four motor commands [PWM], clamped to 0..180.

    t: time [s] (the rig is autonomous; kept for the ``f(t, x, u, params)`` form).
    """
    pr = params
    phi, theta = x[..., 0], x[..., 1]
    p, q, r = x[..., 3], x[..., 4], x[..., 5]
    f1, f2, f3, f4 = x[..., 6], x[..., 7], x[..., 8], x[..., 9]
    s_phi, c_phi = np.sin(phi), np.cos(phi)
    s_theta, c_theta = np.sin(theta), np.cos(theta)
    ix, iy, iz = pr.inertia_roll, pr.inertia_pitch, pr.inertia_yaw
    torque_l = (
        pr.arm * np.sin(pr.arm_angle) * (f2 + f3 - f1 - f4)
        - pr.damping_roll * p - pr.restoring_roll * s_phi * c_theta + pr.disturbance_roll
    )  # fmt: skip
    torque_m = (
        pr.arm * np.cos(pr.arm_angle) * (f1 + f2 - f3 - f4)
        - pr.damping_pitch * q - pr.restoring_pitch * s_theta + pr.disturbance_pitch
    )  # fmt: skip
    torque_n = x[..., 10] - x[..., 11] + x[..., 12] - x[..., 13] - pr.damping_yaw * r + pr.disturbance_yaw
    turn = q * s_phi + r * c_phi
    dx = np.empty_like(x)
    dx[..., 0] = p + turn * s_theta / c_theta
    dx[..., 1] = q * c_phi - r * s_phi
    dx[..., 2] = turn / c_theta
    dx[..., 3] = ((iy - iz) * q * r + torque_l) / ix  # Eq. 3, coupling terms kept
    dx[..., 4] = ((iz - ix) * p * r + torque_m) / iy
    dx[..., 5] = ((ix - iy) * p * q + torque_n) / iz
    deviation = np.minimum(np.maximum(u, 0.0), PWM_MAX) - _last(pr.hover)
    dx[..., 6:10] = (_last(pr.thrust_gain) * deviation - x[..., 6:10]) / _last(pr.thrust_tau)
    dx[..., 10:14] = (_last(pr.torque_gain) / 4.0 * deviation - x[..., 10:14]) / _last(pr.torque_tau)
    return dx


Dynamics = Callable[[float, FloatArray, FloatArray, SimParams], FloatArray]


def rk4(f: Dynamics, t: float, x: FloatArray, u: FloatArray, params: SimParams, h: float) -> FloatArray:
    """One classical Runge-Kutta step of length ``h`` [s] with ``u`` held."""
    k1 = f(t, x, u, params)
    k2 = f(t + h / 2, x + h / 2 * k1, u, params)
    k3 = f(t + h / 2, x + h / 2 * k2, u, params)
    k4 = f(t + h, x + h * k3, u, params)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def advance(x: FloatArray, u: FloatArray, params: SimParams, dt: float, substep: float = 0.005, t: float = 0.0) -> FloatArray:
    """The state after ``dt`` [s] with the motor commands ``u`` [PWM] held (zero-order hold), by RK4.

    ``dt`` is cut into whole sub-steps no longer than ``substep`` [s]. The default 5 ms is two steps
    per 10 ms tick: the fastest mode is the 0.1 s motor lag (10 rad/s), where RK4's local error
    ``(h lambda)^5 / 120`` is 3e-9; against the exact ZOH solution of the linearised rig the
    response differs by 4e-9 of its size (1 ms steps: the same 4e-9, at 5 times the cost).
    """
    n = max(1, math.ceil(dt / substep - 1e-9))
    h = dt / n
    for i in range(n):
        x = rk4(dynamics, t + i * h, x, u, params, h)
    return x


def attitude(x: FloatArray) -> FloatArray:
    """Roll, pitch, yaw [rad], shape (..., 3)."""
    return x[..., 0:3]


def imu(
    x: FloatArray, params: SimParams, noise: ImuNoise | None = None, rng: np.random.Generator | None = None
) -> tuple[FloatArray, FloatArray]:
    """Accelerometer [m/s^2] and gyro [rad/s] readings, each (..., 3), of an IMU at the pivot.

    The pivot does not move, so the accelerometer reads minus gravity in the body frame (specific
    force, FRD): level it reads (0, 0, -g), pitched nose-up by theta it reads ``g sin(theta)`` on x.
    The gyro reads the body rates (p, q, r). ``noise`` adds white noise (drawn from ``rng``) and bias.
    """
    phi, theta = x[..., 0], x[..., 1]
    g = np.asarray(params.gravity)
    accel = np.stack([g * np.sin(theta), -g * np.sin(phi) * np.cos(theta), -g * np.cos(phi) * np.cos(theta)], axis=-1)
    gyro = x[..., 3:6].copy()
    if noise is not None:
        gen = rng if rng is not None else np.random.default_rng()
        accel = accel + noise.accel * gen.standard_normal(accel.shape)
        gyro = gyro + noise.gyro * gen.standard_normal(gyro.shape) + np.asarray(noise.gyro_bias)
    return accel, gyro
