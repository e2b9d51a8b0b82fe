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
    gains: ServoGains, scenario: Scenario, sample_time: float, reference: float, horizon: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(t, y, u)`` of a step of ``reference`` over ``horizon`` [s], by ``control.forced_response``."""
    n = round(horizon / sample_time) + 1
    t = np.arange(n, dtype=np.float64) * sample_time
    out = np.asarray(control.forced_response(control_loop(gains, scenario, sample_time), t, np.full(n, reference)).outputs)
    return t, np.asarray(out[0], dtype=np.float64), np.asarray(out[1], dtype=np.float64)
