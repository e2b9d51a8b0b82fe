"""The IMU noise a sweep applies and the complementary filter (Eq. 1-2) that sees it, as one picklable value.

Its own module so that :mod:`tuner.sweep.plan` (what a sweep simulates) and the judges that take the noise
(:mod:`tuner.judge.command_noise`, the design searches) need not import the compiled noisy kernel of
:mod:`tuner.sweep.noise`, which itself imports the plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from plant.rig import Rig
from plant.simulator import ImuNoise
from runtime.estimator import TIME_CONSTANT

__all__ = ["Noise", "default_noise", "noise_of"]


@dataclass(frozen=True)
class Noise:
    """IMU noise and the complementary filter that sees it.

    imu: white noise per sample (accelerometer [m/s^2] on each axis, gyro [rad/s]) and gyro bias
    [rad/s]; time_constant: t_c of Eq. 2 [s]. The defaults: 0.2 m/s^2 (about 0.02 g, what an
    MPU-class accelerometer shows on a frame with spinning propellers), 0.005 rad/s (0.3 deg/s) on
    the gyro, no bias, and the runtime's filter constant. gravity: what the accelerometer reads at
    rest [m/s^2].
    """

    imu: ImuNoise = field(default_factory=lambda: ImuNoise(accel=0.2, gyro=0.005))
    time_constant: float = TIME_CONSTANT
    gravity: float = 9.81


def default_noise(gravity: float = 9.81) -> Noise:
    """The default noise (:class:`plant.rig.Imu`'s figures) on a rig with ``gravity`` [m/s^2]."""
    return Noise(gravity=gravity)


def noise_of(rig: Rig) -> Noise:
    """The noise of ``rig``'s ``[imu]`` table (its defaults where the file says nothing): what ``tune sweep --noise`` applies
    and the command-noise claim is judged on."""
    imu = rig.imu
    return Noise(ImuNoise(accel=imu.accel_noise, gyro=imu.gyro_noise), imu.filter_time_constant, rig.params.gravity)
