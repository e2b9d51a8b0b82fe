"""The noisy linear path: IMU noise through the complementary filter, against the runtime's own estimator and law."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.rig import load_rig
from plant.simulator import ImuNoise
from runtime.estimator import filter_step, measurement
from runtime.laws import LawState, ServoGains, step
from tuner.judge.evaluator import evaluate
from tuner.judge.spec import load_spec
from tuner.sweep.noise import AXIS_CODE, Noise, evaluate_noisy, noise_for
from tuner.sweep.plan import Plan
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import BLOCK, draw
from tuner.sweep.zoh import scenario_batch

RIG = load_rig("paper")
SPEC = load_spec()
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
FILES = {"pitch": "paper-lqr-ff-pitch.json", "roll": "paper-pid-roll.json", "yaw": "paper-pi-yaw.json"}
NOISY = Noise(ImuNoise(accel=0.5, gyro=0.02, gyro_bias=(0.01, -0.02, 0.03)), time_constant=0.3, gravity=9.81)


def plan_for(axis: str, noise: Noise, samples: int = 40) -> Plan:
    plan = plan_sweep([EXAMPLES / FILES[axis]], RIG, SPEC, SweepOptions(samples=samples, spread=0.3, seed=5))
    return dataclasses.replace(plan, noise=noise)


def runtime_response(plan: Plan, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Scenario ``j`` stepped sample by sample with the runtime's filter_step and law step, on plant.models.discretise."""
    d = plan.designs[0]
    nz = plan.noise
    assert nz is not None
    draws = draw(d.space, plan.seed, j, j + 1)
    p = draws.scenario(0, d.space).discrete(plan.sample_time)
    gains = ServoGains(*d.gains)
    ts, r, g = plan.sample_time, float(draws.step[0]), nz.gravity
    n = round(d.requirements.horizon / ts) + 1
    noise = noise_for(draws, plan.seed, n)[0]
    code = AXIS_CODE[d.axis]
    x = np.zeros(p.phi.shape[0])
    state, estimate, applied = LawState(), None, [0.0] * (p.delay + 1)
    ys, us = [], []
    for k in range(n):
        y, ydot = float(p.cy @ x), float(p.cd @ x)
        a, w = nz.imu.accel * noise[k, :3], nz.imu.gyro * noise[k, 3] + nz.imu.gyro_bias[code]
        if d.axis == "yaw":
            measured, rate = y + w, ydot
        else:
            gyro = [0.0, 0.0, 0.0]
            gyro[code] = ydot + w
            if d.axis == "pitch":
                accel = (g * np.sin(y) + a[0], a[1], -g * np.cos(y) + a[2])
            else:
                accel = (a[0], -g * np.sin(y) + a[1], -g * np.cos(y) + a[2])
            estimate = filter_step(estimate, accel, (gyro[0], gyro[1], gyro[2]), ts, nz.time_constant)
            measured, rate = measurement(d.axis, estimate, (gyro[0], gyro[1], gyro[2]))  # what runtime.loop gives the law
        out, state = step(gains, state, measured, rate, r, ts)
        ys.append(y)
        us.append(out.demand)
        applied.append(out.u)
        x = p.phi @ x + p.gamma * applied[-1 - p.delay]
    return np.array(ys), np.array(us)


@pytest.mark.parametrize("axis", ["pitch", "roll", "yaw"])
def test_noisy_kernel_equals_the_runtime_filter_and_law(axis: str) -> None:
    plan = plan_for(axis, NOISY)
    d = plan.designs[0]
    draws = draw(d.space, plan.seed, 0, plan.samples)
    ev = evaluate_noisy(d.gains[None, :], draws, d.space, plan, d.requirements, trajectories=True)
    assert ev.y is not None and ev.u is not None
    for j in (0, 7, 39):
        y, u = runtime_response(plan, j)
        np.testing.assert_allclose(ev.y[0, j], y, rtol=0, atol=1e-9 * d.requirements.step)
        np.testing.assert_allclose(ev.u[0, j], u, rtol=0, atol=1e-9)


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_without_noise_and_filter_lag_it_is_the_evaluator(axis: str) -> None:
    """Zero noise and t_c = 0: the estimate is the accelerometer angle, which is the true angle."""
    plan = plan_for(axis, Noise(ImuNoise(), time_constant=0.0), samples=200)
    d = plan.designs[0]
    draws = draw(d.space, plan.seed, 0, plan.samples)
    noisy = evaluate_noisy(d.gains[None, :], draws, d.space, plan, d.requirements, trajectories=True)
    req = d.requirements
    clean = evaluate(
        d.gains[None, :],
        scenario_batch(draws, d.space, plan.sample_time),
        draws.step,
        req.horizon,
        req.settling_band,
        trajectories=True,
    )
    assert noisy.y is not None and clean.y is not None
    np.testing.assert_allclose(noisy.y, clean.y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(noisy.metrics, clean.metrics, rtol=1e-9, atol=1e-12)


def test_noise_of_a_scenario_does_not_depend_on_the_range_drawn() -> None:
    plan = plan_for("pitch", NOISY)
    sp = plan.designs[0].space
    whole = noise_for(draw(sp, 5, 0, BLOCK + 10), 5, 30)
    part = noise_for(draw(sp, 5, BLOCK - 3, BLOCK + 4), 5, 30)
    np.testing.assert_array_equal(part, whole[BLOCK - 3 : BLOCK + 4])


def test_a_gyro_bias_leaves_the_steady_state_error_the_filter_predicts() -> None:
    """Eq. 1-2 at rest with a gyro bias b: est = a (est + b Ts) + (1 - a) theta, so est - theta = b Ts a / (1 - a) = b t_c.

    The integrator drives the estimate to r, so the true angle settles at r - b t_c: a steady-state
    error of 100 b t_c / r percent, whatever the plant.
    """
    bias, tc = 0.004, 0.2
    plan = plan_for("pitch", Noise(ImuNoise(gyro_bias=(0.0, bias, 0.0)), time_constant=tc), samples=50)
    d = plan.designs[0]
    draws = draw(d.space, plan.seed, 0, plan.samples)
    m = evaluate_noisy(d.gains[None, :], draws, d.space, plan, dataclasses.replace(d.requirements, horizon=15.0)).metrics[0]
    np.testing.assert_allclose(m[:, 3], 100.0 * bias * tc / draws.step, rtol=1e-3)
