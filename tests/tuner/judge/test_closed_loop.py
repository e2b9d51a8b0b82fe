"""The closed-loop matrices are the loop the evaluator simulates: their python-control step response is the evaluator's."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import control
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import LQRGains, PIDGains, ServoGains
from tuner.gainfile import load_gain_file
from tuner.judge.closed_loop import closed_loop_matrices
from tuner.judge.evaluator import evaluate
from tuner.judge.spec import load_spec

RIG = load_rig("paper")
SPEC = load_spec(None)
TS = RIG.sample_time
UNCLAMPED = 1e12  # [PWM]: nothing saturates, so the evaluator runs the linear loop
EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def _example(name: str) -> ServoGains:
    return dataclasses.replace(load_gain_file(EXAMPLES / f"{name}.json").servo(), u_max=UNCLAMPED)


DESIGNS = {
    "pid (tf > 0)": ("pitch", dataclasses.replace(_example("paper-pid-pitch"), tf=0.02)),
    "lqr": ("pitch", _example("paper-lqr-pitch")),
    "lqr-ff": ("pitch", _example("paper-lqr-ff-pitch")),
    "pi": ("yaw", _example("paper-pi-yaw")),
    "yaw lqr-ff": ("yaw", LQRGains((8.0,), 40.0, 6.0).servo(UNCLAMPED)),
}


def _cases(axis: str) -> list[Scenario]:
    """The nominal scenario (delay 1) and the first vertex at both delays (0 and 1)."""
    cases = scenarios(RIG, axis, SPEC.robustness)
    vertex = cases[1]
    return [cases[0], *(c for c in cases[1:] if (c.model, c.plant, c.actuator) == (vertex.model, vertex.plant, vertex.actuator))]


def _response(servo: ServoGains, case: Scenario, r: float, t: np.ndarray) -> np.ndarray:
    """python-control's response [y; u] of the closed-loop matrices to a step r from rest."""
    a, b, c, d = closed_loop_matrices(servo, case.discrete(TS))
    out = control.forced_response(control.ss(a, b, c, d, dt=TS), T=t, U=np.full(t.shape, r))
    return np.asarray(out.outputs)


@pytest.mark.parametrize("design", list(DESIGNS))
def test_step_response_equals_the_evaluator(design: str) -> None:
    axis, servo = DESIGNS[design]
    req = SPEC.requirements(axis)
    cases = _cases(axis)
    assert {c.delay for c in cases} == {0, 1}
    ev = evaluate([servo], cases, req.step, req.horizon, sample_time=TS, trajectories=True)
    assert ev.y is not None and ev.u is not None
    for s, case in enumerate(cases):
        yu = _response(servo, case, req.step, ev.t)
        np.testing.assert_allclose(yu[0], ev.y[0, s], rtol=0, atol=1e-9, err_msg=case.label)
        np.testing.assert_allclose(yu[1], ev.u[0, s], rtol=0, atol=1e-9, err_msg=case.label)


def _converges(servo: ServoGains, case: Scenario, r: float) -> bool:
    """The evaluator's own verdict: after 40 s the output sits on the reference (integral action) and is still."""
    ev = evaluate([servo], [case], r, 40.0, sample_time=TS, trajectories=True)
    assert ev.y is not None
    tail = ev.y[0, 0, -500:]
    return bool(np.all(np.isfinite(tail)) and np.max(np.abs(tail - r)) < 1e-6 * r)


def test_spectral_radius_below_one_exactly_when_the_response_converges() -> None:
    pid = PIDGains(18.0, 50.0, 7.9, 0.02)
    servos = [
        _example("paper-lqr-ff-pitch"),
        pid.servo(UNCLAMPED),
        dataclasses.replace(pid, kp=pid.kp * 30).servo(UNCLAMPED),  # far too stiff for the delay
        dataclasses.replace(pid, kd=pid.kd * 10).servo(UNCLAMPED),  # rate gain beyond what the sampling allows
        dataclasses.replace(pid, ki=-pid.ki).servo(UNCLAMPED),  # integrator of the wrong sign
    ]
    r = SPEC.requirements("pitch").step
    verdicts = []
    for servo in servos:
        for case in _cases("pitch"):
            radius = max(abs(np.linalg.eigvals(closed_loop_matrices(servo, case.discrete(TS)).a)))
            assert abs(radius - 1.0) > 2e-3, "keep the cases away from the boundary, where 40 s cannot tell"
            converges = _converges(servo, case, r)
            assert (radius < 1.0) == converges, (servo, case.label, radius)
            verdicts.append(converges)
    assert any(verdicts) and not all(verdicts)


def test_a_longer_command_buffer_adds_only_eigenvalues_at_zero() -> None:
    servo = _example("paper-lqr-ff-pitch")
    for case in _cases("pitch"):
        plant = case.discrete(TS)
        own = np.linalg.eigvals(closed_loop_matrices(servo, plant).a)
        padded = np.linalg.eigvals(closed_loop_matrices(servo, plant, buffer=plant.delay + 2).a)
        expected = np.concatenate([own, np.zeros(2)])
        # atol: a chain of zero eigenvalues (a Jordan block) is computed only to about eps**(1/3)
        np.testing.assert_allclose(np.sort_complex(padded), np.sort_complex(expected), atol=1e-4)


def test_a_buffer_shorter_than_the_delay_is_refused() -> None:
    plant = scenarios(RIG, "pitch")[0].discrete(TS)
    assert plant.delay == 1
    with pytest.raises(ValueError, match="shorter than the delay"):
        closed_loop_matrices(_example("paper-lqr-pitch"), plant, buffer=0)
