"""The nonlinear sweep path: small steps on the 3-DoF simulator respond as the linear model; large ones do not."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.rig import load_rig
from plant.simulator import ImuNoise, sim_params
from tuner.judge.evaluator import evaluate
from tuner.judge.spec import load_spec
from tuner.sweep.noise import Noise
from tuner.sweep.nonlinear import perturbed, simulate_nonlinear
from tuner.sweep.plan import Plan
from tuner.sweep.run import SweepOptions, plan_sweep
from tuner.sweep.sampling import draw
from tuner.sweep.zoh import scenario_batch

RIG = load_rig("paper")
SPEC = load_spec()
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
FILES = {"pitch": "paper-lqr-ff-pitch.json", "roll": "paper-pid-roll.json", "yaw": "paper-pi-yaw.json"}


def plans(axis: str, step_scale: float, samples: int = 60) -> tuple[Plan, Plan]:
    """The linear plan and its nonlinear twin, with the spec's step scaled by ``step_scale``."""
    base = plan_sweep([EXAMPLES / FILES[axis]], RIG, SPEC, SweepOptions(samples=samples, spread=0.3, seed=2))
    d = base.designs[0]
    d = dataclasses.replace(d, space=dataclasses.replace(d.space, step=d.space.step * step_scale))
    linear = dataclasses.replace(base, designs=(d,))
    return linear, dataclasses.replace(linear, nonlinear=sim_params(RIG))


def both(linear: Plan, nonlinear: Plan) -> tuple[object, object, object]:
    d = linear.designs[0]
    draws = draw(d.space, linear.seed, 0, linear.samples)
    req = d.requirements
    lin = evaluate(
        d.gains[None, :],
        scenario_batch(draws, d.space, linear.sample_time),
        draws.step,
        req.horizon,
        req.settling_band,
        trajectories=True,
    )
    non = simulate_nonlinear(nonlinear, [d], draws, trajectories=True)
    return draws, lin, non


@pytest.mark.parametrize("axis", ["pitch", "roll", "yaw"])
def test_small_angle_response_matches_the_linear_model_within_one_percent(axis: str) -> None:
    """A 1 deg (yaw: 3 deg/s) step over ±30 % plants: responses within 1 % of the step, metrics within 1 %."""
    linear, nonlinear = plans(axis, 0.1)
    draws, lin, non = both(linear, nonlinear)
    assert lin.y is not None and non.y is not None  # type: ignore[attr-defined]
    scale = draws.step[None, :, None]  # type: ignore[attr-defined]
    assert np.abs(non.y - lin.y).max() / 1.0 <= 0.01 * scale.min()  # type: ignore[attr-defined]
    for j in (0, 1, 4):  # rise time, settling time, peak |u|
        np.testing.assert_allclose(non.metrics[0][:, j], lin.metrics[0][:, j], rtol=0.01)  # type: ignore[attr-defined]


def test_a_large_pitch_step_holds_against_the_pendulum_torque_m_g_r_sin_theta() -> None:
    """Settled at theta = r, the motors hold k sin(r) instead of k r: the final demand is the linear one times sin(r)/r.

    At the 40 deg nominal step sin(r)/r = 0.921, a difference the linear model cannot show.
    """
    linear, nonlinear = plans("pitch", 4.0, samples=10)
    draws, lin, non = both(linear, nonlinear)
    r = draws.step  # type: ignore[attr-defined]
    ratio = non.u[0, :, -1] / lin.u[0, :, -1]  # type: ignore[attr-defined]
    np.testing.assert_allclose(ratio, np.sin(r) / r, rtol=2e-3)
    assert np.all(np.sin(r) / r < 0.97)  # steps of 28 to 52 deg: 3 to 12 % below the linear demand


def test_perturbed_parameters_linearise_to_the_scaled_model() -> None:
    """The simulator's linearisation (plant.simulator docstring): 4 R cos(a) / I, b / I, k / I against the scaled Eq. 15."""
    linear, _ = plans("pitch", 1.0, samples=20)
    sp = linear.designs[0].space
    draws = draw(sp, 2, 0, 20)
    p = perturbed(sim_params(RIG), "pitch", draws)
    arm = RIG.params.arm * np.cos(RIG.params.arm_angle)
    b0, a1, a0 = sp.plant.num[-1], sp.plant.den[1], sp.plant.den[2]
    np.testing.assert_allclose(4 * arm / p.inertia_pitch, b0 * draws.gain, rtol=1e-12)  # type: ignore[operator]
    np.testing.assert_allclose(p.damping_pitch / p.inertia_pitch, a1 * draws.damping, rtol=1e-12)  # type: ignore[operator]
    np.testing.assert_allclose(p.restoring_pitch / p.inertia_pitch, a0 * draws.stiffness, rtol=1e-12)  # type: ignore[operator]
    np.testing.assert_allclose(p.thrust_gain, RIG.thrust.gain * draws.actuator_gain, rtol=1e-12)
    np.testing.assert_allclose(p.thrust_tau, draws.actuator_tau, rtol=0)


def test_noise_path_without_noise_or_filter_lag_flies_the_same() -> None:
    """The simulator's accelerometer at rest reads gravity exactly, so with t_c = 0 the estimate is the true angle."""
    linear, nonlinear = plans("pitch", 1.0, samples=8)
    d = linear.designs[0]
    draws = draw(d.space, linear.seed, 0, linear.samples)
    clean = simulate_nonlinear(nonlinear, [d], draws, trajectories=True)
    quiet = simulate_nonlinear(
        dataclasses.replace(nonlinear, noise=Noise(ImuNoise(), time_constant=0.0)), [d], draws, trajectories=True
    )
    assert clean.y is not None and quiet.y is not None
    np.testing.assert_allclose(quiet.y, clean.y, rtol=0, atol=1e-12)
