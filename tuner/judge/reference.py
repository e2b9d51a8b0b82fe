"""The sampled closed loop assembled with python-control alone: a second, independent implementation.

It shares no code with the evaluator's kernel or the metrics: the ZOH plant and its gyro-rate
channel come from ``control.c2d``, the law from its linear recursion written as discrete transfer
functions in z (valid while the output stays inside ±u_max), the delay as ``z^-d``, all joined by
``control.interconnect``. The spec-compliance suite re-checks gain files with it, and the
benchmarks time it as the baseline the evaluator is compared with.
"""

from __future__ import annotations

import control
import numpy as np
from numpy.typing import NDArray

from plant.uncertainty import Scenario
from runtime.laws import ServoGains
from runtime.model_following import ModelFollowingGains

__all__ = ["control_loop", "step_response"]


def control_loop(gains: ServoGains, scenario: Scenario, sample_time: float) -> control.InputOutputSystem:
    """The unsaturated sampled loop r -> (y, u) of ``scenario`` under ``gains`` at ``sample_time`` [s]."""
    ts = sample_time
    act, plant = scenario.actuator, scenario.plant
    axis = control.tf([act.gain], [act.tau, 1.0]) * control.tf(list(plant.num), list(plant.den))
    y_of_u = control.c2d(axis, ts, "zoh")
    # gyro channel: ydot = s G(s) u, proper for the angle axes (relative degree >= 2); yaw uses no rate
    rate_of_u = control.c2d(control.tf([1.0, 0.0], [1.0]) * axis, ts, "zoh") if plant.order == 2 else control.tf([0.0], [1.0], ts)
    y_of_u.set_inputs("ua"), y_of_u.set_outputs("y")
    rate_of_u.set_inputs("ua"), rate_of_u.set_outputs("ydot")
    delay = control.tf([1.0], [1.0] + [0.0] * scenario.delay, ts, inputs="u", outputs="ua")
    a = gains.tf / (gains.tf + ts)
    integral = control.tf([gains.ki * ts, 0.0], [1.0, -1.0], ts, inputs="e", outputs="I")  # I_k = I_{k-1} + ki Ts e_k
    derivative = control.tf([-(1.0 - a) * gains.kd, 0.0], [1.0, -a], ts, inputs="ydot", outputs="D")
    error = control.summing_junction(inputs=["r", "-y"], output="e", dt=ts)
    law = control.ss(
        np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)), [[gains.kr, -gains.ky, 1.0, 1.0]], ts,
        inputs=["r", "y", "I", "D"], outputs="u",
    )  # fmt: skip
    parts = [y_of_u, rate_of_u, delay, integral, derivative, error, law]
    return control.interconnect(parts, inputs="r", outputs=["y", "u"], dt=ts)


def step_response(
    gains: ServoGains | ModelFollowingGains, scenario: Scenario, sample_time: float, reference: float, horizon: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(t, y, u)`` of a step of ``reference`` over ``horizon`` [s], by ``control.forced_response``."""
    n = round(horizon / sample_time) + 1
    t = np.arange(n, dtype=np.float64) * sample_time
    if isinstance(gains, ModelFollowingGains):
        return _model_following(gains, scenario, sample_time, reference, t)
    out = np.asarray(control.forced_response(control_loop(gains, scenario, sample_time), t, np.full(n, reference)).outputs)
    return t, np.asarray(out[0], dtype=np.float64), np.asarray(out[1], dtype=np.float64)


def _response(sys: control.InputOutputSystem, t: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(control.forced_response(sys, t, u).outputs, dtype=np.float64)


def _model_following(
    gains: ModelFollowingGains, scenario: Scenario, ts: float, reference: float, t: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The 2-DOF law (unsaturated) from its documented equations: python-control's ZOH of the recorded continuous
    nominal model under the inverse-model feedforward of the 7th-order step, then the feedback loop driven by them."""
    m, fb, n = gains.model, gains.feedback, t.size
    nominal = control.tf([m.actuator_gain], [m.actuator_tau, 1.0]) * control.tf(list(m.num), list(m.den))
    inverse = np.polymul([m.actuator_tau, 1.0], list(m.den)) / (m.actuator_gain * m.num[0])  # highest power first
    poly = np.polynomial.Polynomial([0, 0, 0, 0, 35.0, -84.0, 70.0, -20.0])
    tau = (np.arange(n) + 0.5) * ts / gains.duration
    derivs = [np.where(tau < 1, poly.deriv(i)(np.minimum(tau, 1)), 1.0 if i == 0 else 0.0) / gains.duration**i for i in range(4)]
    u_ff = reference * sum(c * derivs[len(inverse) - 1 - j] for j, c in enumerate(inverse))
    delay_n = control.tf([1.0], [1.0] + [0.0] * m.delay, ts)
    y_ref = _response(control.c2d(nominal, ts, "zoh") * delay_n, t, u_ff)
    ydot_ref = _response(control.c2d(control.tf([1.0, 0.0], [1.0]) * nominal, ts, "zoh") * delay_n, t, u_ff)
    act, plant = scenario.actuator, scenario.plant
    axis = control.tf([act.gain], [act.tau, 1.0]) * control.tf(list(plant.num), list(plant.den))
    delay = control.tf([1.0], [1.0] + [0.0] * scenario.delay, ts)
    p_y = control.c2d(axis, ts, "zoh") * delay
    p_rate = (
        control.c2d(control.tf([1.0, 0.0], [1.0]) * axis, ts, "zoh") * delay if plant.order == 2 else control.tf([0.0], [1.0], ts)
    )
    a = fb.tf / (fb.tf + ts)
    on_error = fb.kr + control.tf([fb.ki * ts, 0.0], [1.0, -1.0], ts)  # kp + I_k = I_{k-1} + ki Ts e_k, on e = y_ref - y
    on_rate = control.tf([(1.0 - a) * fb.kd, 0.0], [1.0, -a], ts)  # D on the rate error ydot_ref - ydot
    # u = u_ff + C_e (y_ref - P_y u) + C_d (ydot_ref - P_rate u)  =>  u = S (u_ff + C_e y_ref + C_d ydot_ref)
    sens = control.feedback(control.tf([1.0], [1.0], ts), on_error * p_y + on_rate * p_rate)
    u = _response(sens, t, u_ff + _response(on_error, t, y_ref) + _response(on_rate, t, ydot_ref))
    return t, _response(p_y, t, u), u
