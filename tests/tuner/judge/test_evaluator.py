"""The batched evaluator against python-control: the sampled closed loop built with ``control``, run by ``forced_response``.

The reference loop (:func:`tuner.judge.reference.control_loop`, python-control alone) is assembled independently
of :mod:`plant.models` and :mod:`runtime.laws`: ZOH plant by ``control.c2d`` of actuator × plant, the law as
discrete transfer functions in z (integral ``ki Ts z/(z - 1)``, filtered derivative ``-(1 - a) kd z/(z - a)`` on
the measured rate with ``a = tf/(tf + Ts)``), the computational delay as ``z^-d``.
"""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from numpy.typing import NDArray

from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import LQRGains, PIDGains, ServoGains
from tuner.judge.evaluator import evaluate, gains_array, scenario_batch
from tuner.judge.metrics import METRICS, step_metrics
from tuner.judge.reference import control_loop
from tuner.judge.spec import load_spec

FloatArray = NDArray[np.float64]

TS = 0.01  # s
HORIZON = 5.0  # s
UNSATURATED = 1e9  # PWM: a clamp that never acts
RIG = load_rig()
SPEC = load_spec()
PITCH = scenarios(RIG, "pitch")
YAW = scenarios(RIG, "yaw")


def forced(gains: ServoGains, scenario: Scenario, r: float) -> tuple[FloatArray, FloatArray]:
    n = round(HORIZON / TS) + 1
    t = np.arange(n) * TS
    out = np.asarray(control.forced_response(control_loop(gains, scenario, TS), t, np.full(n, r)).outputs)
    return out[0], out[1]


PID = PIDGains(18.0, 50.0, 7.9, tf=0.02).servo(UNSATURATED)
PI_YAW = PIDGains(10.0, 50.0, 0.0).servo(UNSATURATED)
LQR = LQRGains((33.1, 7.9), 50.0).servo(UNSATURATED)
LQR_FF = LQRGains((33.1, 7.9), 50.0, 24.1).servo(UNSATURATED)
LQR_FF_YAW = LQRGains((2.0,), 40.0, 8.0).servo(UNSATURATED)


def _with_delay(sc: Scenario, delay: int) -> Scenario:
    return dataclasses.replace(sc, delay=delay, label=f"{sc.label} delay={delay}")


CASES = [
    ("pid tf>0 pitch", PID, "pitch"),
    ("lqr pitch", LQR, "pitch"),
    ("lqr-ff pitch", LQR_FF, "pitch"),
    ("pi yaw", PI_YAW, "yaw"),
    ("lqr-ff yaw", LQR_FF_YAW, "yaw"),
]


@pytest.mark.parametrize("delay", [0, 1, 2])
@pytest.mark.parametrize(("gains", "axis"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_unsaturated_response_equals_control_forced_response(gains: ServoGains, axis: str, delay: int) -> None:
    # The nominal identified model and a first-principles/perturbed vertex of the uncertainty set.
    cases = (
        [_with_delay(PITCH[0], delay), _with_delay(PITCH[45], delay)]
        if axis == "pitch"
        else [_with_delay(YAW[0], delay), _with_delay(YAW[9], delay)]
    )
    r = SPEC.requirements(axis).step
    ev = evaluate([gains], scenario_batch(cases, TS), r, HORIZON, trajectories=True)
    assert ev.y is not None and ev.u is not None
    for s, sc in enumerate(cases):
        y, u = forced(gains, sc, r)
        np.testing.assert_allclose(ev.y[0, s], y, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ev.u[0, s], u, rtol=0, atol=1e-9)
        # The metrics the kernel computes are those of the python-control response.
        want = step_metrics(ev.t, y, u, r, SPEC.requirements(axis).settling_band)
        np.testing.assert_allclose(ev.metrics[0, s], [getattr(want, k) for k in METRICS], rtol=1e-7, atol=1e-9)


def test_many_candidates_many_scenarios_index_like_single_pairs() -> None:
    candidates = [PIDGains(kp, 50.0, kd).servo(50.0) for kp in (10.0, 18.0, 30.0) for kd in (4.0, 7.9)]
    candidates.append(LQRGains((33.1, 7.9), 50.0, 24.1).servo(50.0))
    cases = PITCH[::9]
    refs = np.linspace(0.1, 0.3, len(cases))  # one reference per scenario
    batch = scenario_batch(cases, TS)
    whole = evaluate(gains_array(candidates), batch, refs, HORIZON, trajectories=True)
    assert whole.metrics.shape == (len(candidates), len(cases), len(METRICS))
    assert whole.y is not None and whole.y.shape == (len(candidates), len(cases), whole.t.size)
    for c, g in enumerate(candidates):
        for s, sc in enumerate(cases):
            one = evaluate([g], [sc], refs[s], HORIZON, sample_time=TS, trajectories=True)
            assert one.y is not None
            np.testing.assert_array_equal(whole.metrics[c, s], one.metrics[0, 0])
            np.testing.assert_array_equal(whole.y[c, s], one.y[0, 0])
    # Metrics without trajectories are the same numbers.
    np.testing.assert_array_equal(evaluate(candidates, batch, refs, HORIZON).metrics, whole.metrics)


def test_peak_u_is_the_demand_before_the_clamp() -> None:
    big = PIDGains(600.0, 50.0, 7.9).servo(50.0)
    ev = evaluate([big], [PITCH[0]], 0.17, HORIZON, sample_time=TS, trajectories=True)
    assert ev.u is not None
    # First sample: kp r, the integrator held (saturated in the direction of e); the clamp sent 50.
    assert ev.u[0, 0, 0] == pytest.approx(600.0 * 0.17, rel=1e-15)
    assert ev.metrics[0, 0, METRICS.index("peak_u")] == np.abs(ev.u[0, 0]).max() > 50.0


def test_time_grid_and_missing_sample_time() -> None:
    ev = evaluate([LQR], [PITCH[0]], 0.17, 1.0, sample_time=TS)
    np.testing.assert_allclose(ev.t, np.arange(101) * TS, rtol=0, atol=1e-15)
    assert ev.y is None and ev.u is None
    with pytest.raises(ValueError, match="sample_time"):
        evaluate([LQR], [PITCH[0]], 0.17, 1.0)
