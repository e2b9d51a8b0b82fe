"""The sampled attitude loop broken at the actuator input, built from python-control alone (importable as ``reference_loop``).

An independent reference for the judge's margins (:mod:`tuner.judge.margins`): the plant ``num/den``
times the actuator lag ``gain / (tau s + 1)``, ZOH-discretised by ``control.c2d`` with outputs
[theta, theta_dot], the law ``u = -(kp + ki Ts z/(z-1)) theta - kd theta_dot`` (integrate first, as
:func:`runtime.laws.servo_step`), and ``delay`` samples of computational delay.
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np

__all__ = ["attitude_loop"]


def attitude_loop(
    num: Sequence[float], den: Sequence[float], gain: float, tau: float, delay: int, kp: float, ki: float, kd: float, ts: float
) -> ct.StateSpace:
    """``L(z)`` in python-control's negative-feedback convention (module docstring)."""
    s = ct.tf("s")
    plant = ct.ss(ct.tf(list(num), list(den)) * gain / (tau * s + 1.0))
    # theta_dot = C A x: the plant has relative degree 3, so C B = 0
    both = ct.ss(plant.A, plant.B, np.vstack((plant.C, plant.C @ plant.A)), np.zeros((2, 1)))
    p = ct.c2d(both, ts, "zoh")
    z = ct.tf([1.0, 0.0], [1.0], ts)
    # kept in state space: see tests/tuner/judge/test_margins.py
    loop = ct.ss(kp + ki * ts * z / (z - 1)) * p[0, 0] + kd * p[1, 0]
    return loop * ct.ss(z ** (-delay)) if delay else loop
