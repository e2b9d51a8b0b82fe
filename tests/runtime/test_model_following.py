"""The model-following 2-DOF law: its trajectory, its feedforward against python-control, and its batched twin.

Independent references: the 7th-order step's derivatives from ``numpy.polynomial`` on the
coefficients of the brief (35, -84, 70, -20); the nominal model's response to ``u_ff`` from
python-control (``control.c2d`` ZOH of the rig's transfer functions, ``control.forced_response``),
never from :mod:`plant.models`; the twin against the runtime law stepped in a plain Python loop.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from plant.rig import Rig, load_rig
from plant.uncertainty import Scenario, nominal_scenario, scenarios
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains, ModelFollowingLaw, smooth_step
from tuner.judge.evaluator import evaluate
from tuner.judge.feedforward import nominal_model

TS = 0.01
STEP = np.deg2rad(10.0)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


def law_gains(rig: Rig, axis: str = "pitch", duration: float = 0.655, u_max: float = 50.0) -> ModelFollowingGains:
    fb = ServoGains(20.0, 20.0, 30.0, 4.0, 0.01, u_max) if axis != "yaw" else ServoGains(2.0, 2.0, 5.0, 0.0, 0.0, u_max)
    return ModelFollowingGains(fb, duration, nominal_model(rig, axis))


def test_smooth_step_and_its_derivatives_are_the_polynomial_of_the_brief() -> None:
    p = np.polynomial.Polynomial([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])
    for tau in np.linspace(0.0, 1.0, 41):
        got = smooth_step(float(tau))
        want = [p(tau), p.deriv(1)(tau), p.deriv(2)(tau), p.deriv(3)(tau)]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-10)
    assert smooth_step(-0.5) == (0.0, 0.0, 0.0, 0.0) and smooth_step(1.5) == (1.0, 0.0, 0.0, 0.0)


def nominal_law_run(gains: ModelFollowingGains, n: int, r: float) -> np.ndarray:
    """(y_ref, ydot_ref, u_ff) per tick of the law stepped with y = y_ref (no tracking error)."""
    law = ModelFollowingLaw(gains, TS)
    out = np.empty((n, 3))
    y = ydot = 0.0
    for k in range(n):
        law.step(y, ydot, r)
        out[k] = law.reference
        y, ydot = law.reference[0], law.reference[1]
    return out


@pytest.mark.parametrize("axis", ["pitch", "yaw"])
def test_feedforward_drives_python_controls_nominal_model_along_the_7th_order_step(rig: Rig, axis: str) -> None:
    gains = law_gains(rig, axis, duration=0.655 if axis == "pitch" else 1.5)
    sc = nominal_scenario(rig, axis)
    n = 300
    ref = nominal_law_run(gains, n, STEP)
    # python-control's ZOH model of the nominal axis, the delay as z^-d
    axis_tf = control.tf([sc.actuator.gain], [sc.actuator.tau, 1.0]) * control.tf(list(sc.plant.num), list(sc.plant.den))
    sampled = control.c2d(axis_tf, TS, "zoh") * control.tf([1.0], [1.0] + [0.0] * sc.delay, TS)
    t = np.arange(n) * TS
    y = np.asarray(control.forced_response(sampled, t, ref[:, 2]).outputs)
    # the law's y_ref is that model's response to its u_ff (consistency)
    np.testing.assert_allclose(ref[:, 0], y, rtol=0.0, atol=1e-9 * STEP)
    # and it follows the 7th-order step, delayed by the computational delay, within 0.1 % of the step
    desired = STEP * np.array([smooth_step((tk - sc.delay * TS) / gains.duration)[0] for tk in t])
    assert np.max(np.abs(y - desired)) < 1e-3 * STEP
    # at the end it rests at r with the static inverse as the command: u = den(0) r / (k b0) (hand-derived)
    assert ref[-1, 2] == pytest.approx(sc.plant.den[-1] * STEP / (sc.actuator.gain * sc.plant.num[-1]), rel=1e-12)


def test_on_the_nominal_plant_the_feedback_does_nothing(rig: Rig) -> None:
    gains = law_gains(rig)
    ev = evaluate([gains], [nominal_scenario(rig, "pitch")], STEP, 3.0, sample_time=TS, trajectories=True)
    assert ev.y is not None and ev.u is not None
    ref = nominal_law_run(gains, ev.t.size, STEP)
    np.testing.assert_allclose(ev.y[0, 0], ref[:, 0], atol=1e-12)
    np.testing.assert_allclose(ev.u[0, 0], ref[:, 2], atol=1e-9)


def runtime_trajectory(gains: ModelFollowingGains, sc: Scenario, r: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The runtime law on the scenario's ZOH plant, stepped in a plain Python loop (y and the demand)."""
    d = sc.discrete(TS)
    law = ModelFollowingLaw(gains, TS)
    x = np.zeros(d.phi.shape[0])
    sent: list[float] = []
    ys, us = np.empty(n), np.empty(n)
    for k in range(n):
        y, ydot = float(d.cy @ x), float(d.cd @ x)
        out = law.step(y, ydot, r)
        ys[k], us[k] = y, out.demand
        sent.append(out.u)
        x = d.phi @ x + d.gamma * (sent[k - d.delay] if k >= d.delay else 0.0)
    return ys, us


@pytest.mark.parametrize(
    ("axis", "step", "clamps"), [("pitch", STEP, False), ("pitch", 8 * STEP, True), ("yaw", np.deg2rad(30.0), False)]
)
def test_the_batched_twin_is_the_runtime_law(rig: Rig, axis: str, step: float, clamps: bool) -> None:
    gains = law_gains(rig, axis, duration=0.4 if axis == "pitch" else 1.0, u_max=50.0)
    cases = scenarios(rig, axis)[::7]
    horizon = 3.0
    ev = evaluate([gains], cases, step, horizon, sample_time=TS, trajectories=True)
    assert ev.y is not None and ev.u is not None
    saturated = False
    for s, sc in enumerate(cases):
        ys, us = runtime_trajectory(gains, sc, step, ev.t.size)
        np.testing.assert_allclose(ev.y[0, s], ys, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(ev.u[0, s], us, rtol=0.0, atol=1e-9)
        saturated |= bool(np.any(np.abs(us) > 50.0))
    assert saturated == clamps  # the large step exercises the clamp and the anti-windup


def test_a_change_during_a_step_starts_from_the_trajectorys_current_value(rig: Rig) -> None:
    gains = law_gains(rig, duration=0.5)
    law = ModelFollowingLaw(gains, TS)
    for _ in range(25):  # half-way through the first step
        law.step(0.0, 0.0, STEP)
    assert law._traj.target == STEP
    law.step(0.0, 0.0, 0.0)
    assert law._traj.start == pytest.approx(STEP * smooth_step(25 * TS / 0.5)[0], rel=1e-12)
    law.reset()
    assert law._traj.start == 0.0 and law._traj.target == 0.0 and law.integral == 0.0


def test_a_model_for_another_sample_time_is_refused(rig: Rig) -> None:
    with pytest.raises(ValueError, match="sampled at"):
        ModelFollowingLaw(law_gains(rig), 0.02)
