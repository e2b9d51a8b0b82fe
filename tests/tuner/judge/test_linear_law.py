"""The linear laws of tuner.judge.linear_law are the runtime's laws while nothing clamps: same commands, to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

from plant.rig import load_rig
from runtime.laws import LQRGains, PIDGains, ServoLaw
from runtime.mpc import JUDGE_SETTINGS, MpcGains
from runtime.mpc_model import MpcTuning
from tuner.judge.linear_law import linear_law
from tuner.judge.mpc_twin import prediction_model

TS = 0.01


def _run_linear(law, meas: np.ndarray) -> np.ndarray:
    a, b, c, d = law
    xc = np.zeros(a.shape[0])
    out = []
    for m in meas:
        out.append(c @ xc + d @ m)
        xc = a @ xc + b @ m
    return np.array(out)


def _measurements(n: int, scale: float) -> np.ndarray:
    rng = np.random.default_rng(11)
    return scale * np.cumsum(rng.normal(size=(n, 2)), axis=0) / np.sqrt(n)


@pytest.mark.parametrize(
    "gains",
    [PIDGains(40.0, 30.0, 8.0, 0.02).servo(1e9), LQRGains((33.1, 7.9), 50.0).servo(1e9), PIDGains(5.0, 9.0, 0.0).servo(1e9)],
)
def test_servo_linear_law_is_the_runtime_law_unclamped(gains) -> None:
    meas = _measurements(300, 0.2)
    law = ServoLaw(gains, TS)
    runtime_u = np.array([law.step(float(y), float(yd), 0.0).u for y, yd in meas])
    np.testing.assert_allclose(_run_linear(linear_law(gains, TS), meas), runtime_u, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_mpc_linear_law_is_the_osqp_law_while_its_box_is_inactive(delay: int) -> None:
    rig = load_rig("paper")
    model = prediction_model(rig, "pitch")
    model = type(model)(model.phi, model.gamma, model.cy, model.cd, delay, model.sample_time)
    tuning = MpcTuning(
        q_y=2000.0, q_v=20.0, r_u=1.0, r_du=0.5, horizon=20, sigma_y=1e-3, sigma_ydot=1e-2, sigma_u=1.0, sigma_d=0.1
    )
    gains = MpcGains(model, tuning, 50.0)
    mpc = gains.law(TS, settings=JUDGE_SETTINGS)
    meas = _measurements(300, 0.002)  # small: the plan stays inside the ±50 PWM box
    runtime = [mpc.step(float(y), float(yd), 0.0) for y, yd in meas]
    assert {mpc.last.fallback} == {"interior"} and mpc.counters["interior"] == len(meas)
    u = np.array([o.u for o in runtime])
    assert np.abs(u).max() < 50.0
    np.testing.assert_allclose(_run_linear(linear_law(gains, TS), meas), u, rtol=0, atol=1e-9 * max(1.0, np.abs(u).max()))
