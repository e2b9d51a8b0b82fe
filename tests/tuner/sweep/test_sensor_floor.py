"""The sensor's floor under the steady-state error: the closed form against the runtime's own filter, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from plant.simulator import ImuNoise
from runtime.estimator import filter_step
from tuner.sweep.noise import Noise
from tuner.sweep.sensor_floor import window_mean_spread

TS = 0.01  # s
WINDOW = 51  # samples: the last 0.5 s of a sampled response, both ends included


def _window_means_at_rest(noise: Noise, axis: str, windows: int, seed: int) -> np.ndarray:
    """Means over consecutive windows of the error of :func:`runtime.estimator.filter_step` at rest, level (rad)."""
    rng = np.random.default_rng(seed)
    g, sa, sg = noise.gravity, noise.imu.accel, noise.imu.gyro
    settle = 400  # ticks: eight filter time constants, the start forgotten
    n = settle + windows * WINDOW
    accel = rng.standard_normal((n, 3)) * sa + np.array([0.0, 0.0, -g])
    gyro = rng.standard_normal(n) * sg
    state = None
    errors = np.empty(n)
    for k in range(n):
        rates = (0.0, gyro[k], 0.0) if axis == "pitch" else (gyro[k], 0.0, 0.0)
        state = filter_step(state, tuple(accel[k]), rates, TS, noise.time_constant)
        errors[k] = state.pitch if axis == "pitch" else state.roll
    return errors[settle:].reshape(windows, WINDOW).mean(axis=1)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_the_window_mean_of_the_filters_error_spreads_as_the_closed_form_says(axis: str) -> None:
    noise = Noise(ImuNoise(accel=0.2, gyro=0.05), time_constant=0.5, gravity=9.81)
    means = _window_means_at_rest(noise, axis, windows=3000, seed=11)
    # 3000 windows, about 2 apart in correlation: the sample standard deviation is within ~2 % (1 sigma)
    assert np.std(means) == pytest.approx(window_mean_spread(noise, axis, TS, WINDOW), rel=0.08)


def test_one_sample_is_the_stationary_spread_and_a_white_yaw_rate_averages_down_as_one_over_root_n() -> None:
    noise = Noise(ImuNoise(accel=0.2, gyro=0.0), time_constant=0.5, gravity=9.81)
    a = 0.5 / 0.51
    # one sample: the AR(1)'s stationary deviation (1 - a) sigma_a / sqrt(1 - a^2), by hand
    assert window_mean_spread(noise, "pitch", TS, 1) == pytest.approx((1 - a) * 0.2 / 9.81 / np.sqrt(1 - a * a), rel=1e-12)
    yaw = Noise(ImuNoise(accel=0.0, gyro=0.005))
    assert window_mean_spread(yaw, "yaw", TS, 50) == pytest.approx(0.005 / np.sqrt(50), rel=1e-12)
    with pytest.raises(ValueError, match="samples = 0"):
        window_mean_spread(yaw, "yaw", TS, 0)
