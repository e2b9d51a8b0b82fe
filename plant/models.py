"""Axis models: transfer functions (Eq. 13-15, 19-20), the actuator lag (Eq. 21-23) and their 100 Hz ZOH form.

An axis is ``u [PWM] -> actuator k/(tau s + 1) -> F [N] or tau [N m] -> plant num/den -> y``.
The actuator state is kept as a state of the axis, so the measured rate ``ydot`` (the gyro) is a
linear function of the state for any strictly proper plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.errors import InputError

__all__ = ["DiscretePlant", "TransferFunction", "augmented_state_space", "discretise", "first_principles_pitch"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TransferFunction:
    """A strictly proper continuous transfer function ``num(s)/den(s)``, highest power first.

    ``den`` is normalised to be monic on construction through :meth:`checked`.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]

    @classmethod
    def checked(cls, num: object, den: object, source: str, field: str) -> TransferFunction:
        """Validate coefficient lists from a file and return the monic form."""
        n = _coefficients(num, source, f"{field}.num")
        d = _coefficients(den, source, f"{field}.den")
        if d[0] == 0.0:
            raise InputError(source, f"{field}.den", list(d), "a non-zero leading coefficient")
        if len(d) < 2 or len(d) > 3:
            raise InputError(source, f"{field}.den", list(d), "a first- or second-order denominator")
        while len(n) > 1 and n[0] == 0.0:
            n = n[1:]
        if len(n) >= len(d):
            raise InputError(source, f"{field}.num", list(n), "a strictly proper model (numerator order < denominator order)")
        if all(c == 0.0 for c in n):
            raise InputError(source, f"{field}.num", list(n), "a non-zero numerator")
        lead = d[0]
        return cls(tuple(c / lead for c in n), tuple(c / lead for c in d))

    @property
    def order(self) -> int:
        """Order of the denominator."""
        return len(self.den) - 1

    @property
    def gain(self) -> float:
        """The numerator's constant term b0 (the "plant gain" the uncertainty set scales)."""
        return self.num[-1]

    def poles(self) -> NDArray[np.complex128]:
        """Poles [1/s]."""
        return np.asarray(np.roots(self.den), dtype=np.complex128)

    def scaled(self, gain: float = 1.0, damping: float = 1.0, stiffness: float = 1.0) -> TransferFunction:
        """Scale the numerator by ``gain``, ``s^1`` by ``damping`` and ``s^0`` by ``stiffness``.

        For a first-order model ``b0/(s + a0)`` the pole ``a0`` is scaled by ``stiffness``.
        """
        den = list(self.den)
        den[-1] *= stiffness
        if self.order == 2:
            den[1] *= damping
        return TransferFunction(tuple(c * gain for c in self.num), tuple(den))


def _coefficients(value: object, source: str, field: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise InputError(source, field, value, "a non-empty list of numbers")
    out = []
    for c in value:
        if isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c):
            raise InputError(source, field, value, "a list of finite numbers")
        out.append(float(c))
    return tuple(out)


def first_principles_pitch(
    inertia: float, damping: float, mass: float, cg_offset: float, arm: float, arm_angle: float, gravity: float
) -> TransferFunction:
    """theta(s)/F(s) = (4 R cos(alpha)/I) / (s^2 + (b/I) s + m g r / I), paper Eq. 13.

    Parameters in SI (Table 1): inertia [kg m^2], damping [N m s], mass [kg], cg_offset r [m]
    (negative for the inverted rig, which makes the model open-loop unstable), arm R [m],
    arm_angle alpha [rad], gravity [m/s^2]. F is the thrust of one motor [N]; theta in rad.
    With Table 1 this gives 63.6 / (s^2 + 2.66 s + 15.3) (Eq. 14).
    """
    b0 = 4.0 * arm * math.cos(arm_angle) / inertia
    return TransferFunction((b0,), (1.0, damping / inertia, mass * gravity * cg_offset / inertia))


def augmented_state_space(
    plant: TransferFunction, actuator_gain: float, actuator_tau: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Continuous ``(A, B, Cy, Cd)`` of actuator + plant with input u [PWM].

    State ``[x_plant (controllable canonical), F]``; ``y = Cy x`` is the axis output (rad or rad/s)
    and ``ydot = Cd x`` its time derivative (what the gyro measures for an angle axis).
    """
    n = plant.order
    a = np.array(plant.den[1:], dtype=float)
    num = np.zeros(n)
    num[n - len(plant.num) :] = plant.num
    ap = np.zeros((n, n))
    ap[0, :] = -a
    ap[1:, :-1] = np.eye(n - 1)
    bp = np.zeros(n)
    bp[0] = 1.0
    cp = num  # controllable canonical form: y = b1 x1 + b0 x2 with x1 = s/den, x2 = 1/den
    big_a = np.zeros((n + 1, n + 1))
    big_a[:n, :n] = ap
    big_a[:n, n] = bp
    big_a[n, n] = -1.0 / actuator_tau
    big_b = np.zeros(n + 1)
    big_b[n] = actuator_gain / actuator_tau
    cy = np.zeros(n + 1)
    cy[:n] = cp
    cd = cy @ big_a
    return big_a, big_b, cy, cd


@dataclass(frozen=True)
class DiscretePlant:
    """ZOH-discretised axis at sample time ``Ts``: ``x[k+1] = Phi x[k] + Gamma u[k - delay]``.

    ``y[k] = Cy x[k]`` [rad or rad/s], ``ydot[k] = Cd x[k]``; ``delay`` is the computational delay in
    samples between the law's output and the actuator.
    """

    phi: FloatArray
    gamma: FloatArray
    cy: FloatArray
    cd: FloatArray
    delay: int
    sample_time: float


def discretise(
    plant: TransferFunction, actuator_gain: float, actuator_tau: float, sample_time: float, delay: int
) -> DiscretePlant:
    """Zero-order-hold discretisation of :func:`augmented_state_space` (exact, via the matrix exponential)."""
    a, b, cy, cd = augmented_state_space(plant, actuator_gain, actuator_tau)
    n = a.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a
    block[:n, n] = b
    e = scipy.linalg.expm(block * sample_time)
    return DiscretePlant(e[:n, :n], e[:n, n].copy(), cy, cd, delay, sample_time)
