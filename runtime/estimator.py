"""Attitude estimation: the complementary filter of Eq. 1-2 on the accelerometer and gyro (paper §2.1, Fig. 3).

Per angle, with the gyro rate ``w`` [rad/s] and the accelerometer angle ``theta_a`` [rad]::

    theta_n = a (theta_{n-1} + w dt) + (1 - a) theta_a,      a = t_c / (t_c + dt)      (Eq. 1-2)

Eq. 1 as printed puts ``a`` on the accelerometer term; with ``a`` from Eq. 2, close to 1 when the
time constant ``t_c`` is long against the sample period, that would make the filter almost pure
accelerometer, the opposite of what §2.1 asks of it (filter the accelerometer's noise, remove the
gyro's drift). The weights are therefore the standard complementary filter's, for which Eq. 2
defines ``a``: the gyro is trusted above ``1/(2 pi t_c)`` Hz, the accelerometer below.

The accelerometer angles, for specific force in FRD axes (level at rest it reads (0, 0, -g), see
docs/protocol.md §4): ``pitch = atan2(ax, sqrt(ay^2 + az^2))``, ``roll = atan2(-ay, -az)``.

The gyro reads body rates (p, q, r); Eq. 1 integrates Euler angle rates. They differ as soon as
the body is tilted and turning (the rig yawing while pitched or rolled: ``q`` is then
``theta_dot cos(phi) + psi_dot sin(phi) cos(theta)``, not zero at rest), so each step converts
the body rates to Euler rates with the filter's own roll and pitch (:func:`euler_rates`, the
kinematics of :mod:`plant.simulator`) before integrating them. Eq. 5's small-perturbation
relation (body rates = Euler rates) is its limit at zero tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["TIME_CONSTANT", "Attitude", "accel_attitude", "blend", "euler_rates", "filter_step", "measurement"]

TIME_CONSTANT = 0.5
"""Default t_c [s] (the paper gives none): a crossover at 0.3 Hz, below the 3-5 Hz loop bandwidth
(§2.2), so the accelerometer's noise is filtered, while a 0.01 rad/s gyro bias errs by only
0.005 rad."""

Vector3 = tuple[float, float, float]
F = TypeVar("F", float, NDArray[np.float64])


@dataclass(frozen=True)
class Attitude:
    """Estimated roll and pitch [rad]."""

    roll: float
    pitch: float


def accel_attitude(accel: Vector3) -> Attitude:
    """Roll and pitch [rad] of the gravity vector the accelerometer reads (specific force [m/s^2], FRD)."""
    ax, ay, az = accel
    return Attitude(roll=math.atan2(-ay, -az), pitch=math.atan2(ax, math.hypot(ay, az)))


def euler_rates(roll: F, pitch: F, p: F, q: F, r: F) -> tuple[F, F, F]:
    """Euler angle rates ``(phi_dot, theta_dot, psi_dot)`` [rad/s] of body rates ``(p, q, r)`` [rad/s].

    roll ``phi``, pitch ``theta`` [rad]: the attitude the rates are taken at (ZYX Euler angles, the
    kinematics of :mod:`plant.simulator`)::

        phi_dot   = p + (q sin(phi) + r cos(phi)) tan(theta)
        theta_dot = q cos(phi) - r sin(phi)
        psi_dot   = (q sin(phi) + r cos(phi)) / cos(theta)

    At zero tilt it is the identity (Eq. 5's small-perturbation relation). Singular at
    ``theta = ±90 deg``, far outside the rig's ±35 deg envelope. Floats or arrays (broadcast).
    """
    s_phi, c_phi = np.sin(roll), np.cos(roll)
    t_theta, c_theta = np.tan(pitch), np.cos(pitch)
    lateral = q * s_phi + r * c_phi
    return p + lateral * t_theta, q * c_phi - r * s_phi, lateral / c_theta  # type: ignore[return-value]


def blend(previous: float, rate: float, measured: float, time_constant: float, dt: float) -> float:
    """One step of Eq. 1 for one angle: ``a (previous + rate dt) + (1 - a) measured``, ``a`` from Eq. 2.

    previous: last estimate [rad]; rate: the angle's Euler rate [rad/s] (:func:`euler_rates`);
    measured: accelerometer angle [rad]; time_constant: t_c [s]; dt: time since the last sample [s].
    """
    a = time_constant / (time_constant + dt)
    return a * (previous + rate * dt) + (1.0 - a) * measured


def filter_step(
    state: Attitude | None, accel: Vector3, gyro: Vector3, dt: float, time_constant: float = TIME_CONSTANT
) -> Attitude:
    """The next estimate from one IMU sample; ``state=None`` starts from the accelerometer alone.

    accel: specific force [m/s^2]; gyro: body rates (p, q, r) [rad/s]; dt: sample interval [s].
    The body rates are converted to Euler rates at the last estimate (:func:`euler_rates`) and
    integrated by Eq. 1.
    """
    measured = accel_attitude(accel)
    if state is None:
        return measured
    roll_rate, pitch_rate, _ = euler_rates(state.roll, state.pitch, gyro[0], gyro[1], gyro[2])
    return Attitude(
        roll=float(blend(state.roll, roll_rate, measured.roll, time_constant, dt)),
        pitch=float(blend(state.pitch, pitch_rate, measured.pitch, time_constant, dt)),
    )


def measurement(axis: str, attitude: Attitude, gyro: Vector3) -> tuple[float, float]:
    """A law's ``(y, ydot)`` from the estimate [rad] and the gyro's body rates (p, q, r) [rad/s].

    Pitch and roll: the angle and its Euler rate at the estimate (:func:`euler_rates`), theta_dot or
    phi_dot [rad/s]. Yaw: the gyro's body yaw rate r [rad/s] and 0 (its laws have kd = 0): the yaw
    model (Eq. 20) was identified on the gyro's yaw rate and the yaw torque acts on r, so r, not
    psi_dot, is the output of the yaw-rate loop.
    """
    if axis == "yaw":
        return gyro[2], 0.0
    roll_rate, pitch_rate, _ = euler_rates(attitude.roll, attitude.pitch, gyro[0], gyro[1], gyro[2])
    if axis == "pitch":
        return attitude.pitch, float(pitch_rate)
    return attitude.roll, float(roll_rate)
