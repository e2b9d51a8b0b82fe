"""The IPOPT envelope problem differentiates the same loop the evaluator simulates, and its proposals are only proposals."""

from __future__ import annotations

import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains, PIDGains, ServoGains
from tuner.design.envelope import refine, trajectories
from tuner.judge.evaluator import evaluate, gains_array, scenario_batch
from tuner.judge.spec import load_spec

RIG = load_rig()
SPEC = load_spec()
UNCLAMPED = 1e12  # [PWM]: the envelope has no clamp, so the evaluator must not clamp either


@pytest.mark.parametrize(
    "servo",
    [
        PIDGains(18.0, 50.0, 7.9, 0.0).servo(UNCLAMPED),  # Table 2, kd from Eq. 29
        PIDGains(10.0, 20.0, 3.0, 0.02).servo(UNCLAMPED),  # with a derivative filter
        LQRGains((33.1, 7.9), 50.0, kff=24.1).servo(UNCLAMPED),  # §4.3.1 with feedforward
    ],
    ids=["table-2-pid", "filtered-pid", "paper-lqr-ff"],
)
def test_the_unrolled_graph_equals_the_evaluator_on_every_scenario(servo: ServoGains) -> None:
    req = SPEC.requirements("pitch")
    batch = scenario_batch(scenarios(RIG, "pitch", SPEC.robustness), RIG.sample_time)  # both delays, both models
    row = gains_array([servo])[0]
    y, u = trajectories(row, batch, req.step, req.horizon)
    ev = evaluate([servo], batch, req.step, req.horizon, trajectories=True)
    assert ev.y is not None and ev.u is not None
    np.testing.assert_allclose(y, ev.y[0], rtol=0, atol=1e-9 * req.step)
    np.testing.assert_allclose(u, ev.u[0], rtol=0, atol=1e-9 * max(1.0, float(np.abs(ev.u[0]).max())))


def test_refine_moves_a_failing_pid_toward_the_envelope() -> None:
    # a sluggish PID (kp 2, ki 2) misses the rise time on every scenario; IPOPT must find gains whose
    # shared envelope margin is better than the start's, inside the bounds it was given
    req = SPEC.requirements("pitch")
    cases = scenarios(RIG, "pitch", SPEC.robustness)[::8]
    batch = scenario_batch(cases, RIG.sample_time)
    start = gains_array([PIDGains(2.0, 2.0, 0.5, 0.0).servo(RIG.u_max)])[0]
    lower, upper = [0.5, 0.5, 0.05, 0.0], [300.0, 1000.0, 60.0, 0.1]
    row, gamma, status = refine(start, [(0, 1), (2,), (3,), (4,)], lower, upper, batch, req, time_margin=0.05)
    assert status in ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded")
    # inside the bounds up to IPOPT's bound relaxation (1e-8 relative; the caller clips proposals to the family's bounds)
    assert all(lo - 1e-7 <= v <= hi * (1 + 1e-7) for v, lo, hi in zip(row[[0, 2, 3, 4]], lower, upper, strict=True))
    assert row[0] == row[1]  # kr and ky are one decision variable, kp
    before = evaluate(start[None, :], batch, req.step, req.horizon).metrics[0]
    after = evaluate(np.clip(row, 0.0, None)[None, :], batch, req.step, req.horizon).metrics[0]
    assert np.isinf(before[:, 0]).all() or before[:, 0].max() > req.rise_time  # the start really fails the rise time
    assert after[:, 0].max() < before[:, 0].max() and gamma > -1.0
