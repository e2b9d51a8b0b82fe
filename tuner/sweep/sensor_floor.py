"""The sensor's floor under the steady-state error: how far the filtered IMU estimate's mean over the final window strays.

The steady-state error is the mean output over the last :data:`tuner.judge.metrics.FINAL_WINDOW` seconds
against the reference. A law with integral action drives its *measurement* to the reference, so with IMU
noise the true angle's window mean is off by the estimate's own error averaged over the same window: a
random number whatever the design, since the window (0.5 s) is shorter than the complementary filter's
memory (t_c = 0.5 s) and every tracking loop passes such slow errors through.

Angle axes (Eq. 1-2 at rest): with ``a = t_c / (t_c + T_s)`` the estimate's error obeys
``e_k = a (e_{k-1} + T_s w_k) + (1 - a) v_k``, white gyro noise ``w`` (σ_g) and accelerometer-angle noise
``v`` (σ_a = σ/g to first order), an AR(1) process of innovation variance
``q = a² T_s² σ_g² + (1 - a)² σ_a²`` and stationary variance ``q / (1 - a²)``. The mean of ``N`` consecutive
samples has variance ``q / (1 - a²) · [N (1 + a)/(1 - a) - 2 a (1 - a^N)/(1 - a)²] / N²`` (the sum of the
autocovariances ``a^|i-j|`` over the window).

Yaw rate: the gyro is the measurement, white, so the window mean has variance ``σ_g² / N``.
"""

from __future__ import annotations

import math

from tuner.sweep.imu_noise import Noise

__all__ = ["window_mean_spread"]


def window_mean_spread(noise: Noise, axis: str, sample_time: float, samples: int) -> float:
    """Standard deviation [rad] (yaw: [rad/s]) of the estimate's error averaged over ``samples`` consecutive ticks at rest.

    noise: the IMU noise and filter constant (:class:`tuner.sweep.noise.Noise`); sample_time: T_s [s].
    """
    if samples < 1:
        raise ValueError(f"samples = {samples}: expected at least 1")
    n = samples
    sigma_g = noise.imu.gyro
    if axis == "yaw":
        return sigma_g / math.sqrt(n)
    a = noise.time_constant / (noise.time_constant + sample_time)
    sigma_a = noise.imu.accel / noise.gravity
    q = a * a * sample_time * sample_time * sigma_g * sigma_g + (1.0 - a) ** 2 * sigma_a * sigma_a
    stationary = q / (1.0 - a * a)
    pairs = n * (1.0 + a) / (1.0 - a) - 2.0 * a * (1.0 - a**n) / (1.0 - a) ** 2
    return math.sqrt(stationary * pairs) / n
