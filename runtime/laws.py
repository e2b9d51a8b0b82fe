"""The control laws, exactly as they run at 100 Hz: PID/PI (Eq. 24), LQR type-1 servo (Fig. 15, Eq. 31-35), LQR-FF (Fig. 17).

Every law is converted once, when its gains are loaded, into one canonical two-degree-of-freedom
servo form, and :func:`servo_step` is the only implementation of the arithmetic::

    e  = r - y
    D  = a*D - (1 - a)*kd*(ydot - rdot),   a = tf / (tf + Ts)     (derivative on the measured rate)
    I  = I + ki*Ts*e                       (held while the output is saturated in the direction of e)
    u  = kr*r - ky*y + I + D + u_ff,       clamped to ±u_max

PID: ``kr = ky = kp``. LQR: ``kr = 0, ky = K[0], kd = K[1], tf = 0``, ``I = kI*xi`` with
``xi += Ts*(r - y)``. LQR-FF: as LQR with ``kr = kff``. A yaw-rate LQR has ``K = [K0]`` and ``kd = 0``.
These laws have a constant reference: ``rdot = 0`` and ``u_ff = 0``. The model-following 2-DOF law
(:mod:`runtime.model_following`) runs the same arithmetic with ``r``, ``rdot`` and ``u_ff`` from its
reference model, each tick. The constrained MPC (:mod:`runtime.mpc`, model, cost, constraints and
observer in :mod:`runtime.mpc_model`) is a law of its own on OSQP, with a compiled twin proven equal; the
robust-feedforward law (:mod:`runtime.robust_ff`) runs the MPC's unconstrained law on a worst-case feedforward table.

Every law the loop runs offers the small :class:`Law` interface (``reset``, ``step``);
:class:`ServoLaw` is that interface over :func:`step`.

:func:`servo_step` uses plain float arithmetic only, so the tuner compiles the very same function
with numba for its batched evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

__all__ = [
    "CONTROLLERS",
    "LQRGains",
    "Law",
    "LawOutput",
    "LawState",
    "LawTick",
    "PIDGains",
    "ServoGains",
    "ServoLaw",
    "SolvedLaw",
    "servo_step",
    "step",
]

CONTROLLERS = ("pid", "pi", "lqr", "lqr-ff", "2dof", "mpc", "robust-ff")


@dataclass(frozen=True)
class ServoGains:
    """Canonical law parameters (see module docstring); units for an angle axis.

    kr: reference gain [PWM/rad]; ky: output gain [PWM/rad]; ki: integral gain [PWM/(rad s)];
    kd: rate gain [PWM s/rad]; tf: derivative filter time constant [s]; u_max: output limit [PWM].
    For the yaw-rate axis replace rad by rad/s.
    """

    kr: float
    ky: float
    ki: float
    kd: float
    tf: float
    u_max: float


@dataclass(frozen=True)
class PIDGains:
    """Parallel PID of Eq. 24 with the derivative on the measured rate; PI has ``kd = 0``."""

    kp: float  #: [PWM/rad]
    ki: float  #: [PWM/(rad s)]
    kd: float  #: [PWM s/rad]
    tf: float = 0.0  #: derivative filter time constant [s]

    def servo(self, u_max: float) -> ServoGains:
        """Canonical form."""
        return ServoGains(self.kp, self.kp, self.ki, self.kd, self.tf, u_max)


@dataclass(frozen=True)
class LQRGains:
    """Integral LQR ``u = -K x + kI xi (+ kff r)``, x = [theta, theta_dot] (or [r] for yaw)."""

    k: tuple[float, ...]  #: state feedback K [PWM/rad, PWM s/rad]
    ki: float  #: integral gain kI [PWM/(rad s)]
    kff: float = 0.0  #: feedforward gain [PWM/rad]; 0 is the plain LQR of §4.3

    def servo(self, u_max: float) -> ServoGains:
        """Canonical form."""
        kd = self.k[1] if len(self.k) > 1 else 0.0
        return ServoGains(self.kff, self.k[0], self.ki, kd, 0.0, u_max)


@dataclass(frozen=True)
class LawState:
    """Integrator ``I`` [PWM] and filtered derivative term ``D`` [PWM]; zero on arm and disarm."""

    integral: float = 0.0
    derivative: float = 0.0


@dataclass(frozen=True)
class LawOutput:
    """What a law step returns: the clamped command, the demand before the clamp, and whether it clamped."""

    u: float  #: command sent [PWM]
    demand: float  #: unclamped demand [PWM]
    saturated: bool


def servo_step(
    kr: float,
    ky: float,
    ki: float,
    kd: float,
    tf: float,
    u_max: float,
    sample_time: float,
    integral: float,
    derivative: float,
    y: float,
    ydot: float,
    r: float,
    rdot: float = 0.0,
    u_ff: float = 0.0,
) -> tuple[float, float, float, float]:
    """One sample of the canonical law; returns ``(u, demand, integral, derivative)``.

    y: measured output [rad] (yaw: [rad/s]); ydot: measured rate [rad/s]; r: reference;
    rdot: the reference's rate [rad/s] (0 for a constant reference); u_ff: feedforward command [PWM];
    sample_time: Ts [s]. ``u`` is clamped to ±u_max; ``demand`` is the value before the clamp.
    With ``rdot = u_ff = 0`` the arithmetic is bit for bit that of the constant-reference laws.
    """
    e = r - y
    a = tf / (tf + sample_time)
    derivative = a * derivative - (1.0 - a) * kd * (ydot - rdot)
    held = integral
    integral = integral + ki * sample_time * e
    demand = kr * r - ky * y + integral + derivative + u_ff
    if (demand > u_max and e > 0.0) or (demand < -u_max and e < 0.0):
        integral = held
        demand = kr * r - ky * y + integral + derivative + u_ff
    u = demand
    if u > u_max:
        u = u_max
    elif u < -u_max:
        u = -u_max
    return u, demand, integral, derivative


def step(gains: ServoGains, state: LawState, y: float, ydot: float, r: float, sample_time: float) -> tuple[LawOutput, LawState]:
    """Step a law one sample: ``step(gains, state, measurement, reference) -> (output, state)``."""
    u, demand, integral, derivative = servo_step(
        gains.kr, gains.ky, gains.ki, gains.kd, gains.tf, gains.u_max, sample_time,
        state.integral, state.derivative, y, ydot, r,
    )  # fmt: skip
    return LawOutput(u, demand, u != demand), LawState(integral, derivative)


@runtime_checkable
class Law(Protocol):
    """What the loop runs on an axis: reset on arm and disarm, and one step a sample."""

    def reset(self) -> None:
        """Forget all state (integrators, filters, reference model): the law starts from rest."""

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        """One sample: measured output y [rad] (yaw: [rad/s]), rate ydot [rad/s], reference r."""


class LawTick(Protocol):
    """One tick of a law that solves an optimisation problem: what the run log records (:mod:`runtime.runlog`).

    ``status`` the solver's outcome, ``iterations``, ``solve_us`` its own run time [us], ``fallback`` where the command came from.
    """

    @property
    def status(self) -> str: ...
    @property
    def iterations(self) -> int: ...
    @property
    def solve_us(self) -> float: ...
    @property
    def fallback(self) -> str: ...


@runtime_checkable
class SolvedLaw(Protocol):
    """A :class:`Law` on a solver (the MPC of :mod:`runtime.mpc`): its last tick, its fallback uses and time-limit hits."""

    def reset(self) -> None: ...
    def step(self, y: float, ydot: float, r: float) -> LawOutput: ...
    @property
    def last(self) -> LawTick: ...
    @property
    def counters(self) -> dict[str, int]: ...
    @property
    def time_limits(self) -> int: ...


class ServoLaw:
    """A constant-reference law of canonical gains (PID, PI, LQR, LQR-FF) as a :class:`Law`."""

    def __init__(self, gains: ServoGains, sample_time: float) -> None:
        self.gains = gains
        self.sample_time = sample_time  #: Ts [s]
        self.state = LawState()

    def reset(self) -> None:
        """Integrator and derivative term to zero."""
        self.state = LawState()

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        """One sample of :func:`step`."""
        out, self.state = step(self.gains, self.state, y, ydot, r, self.sample_time)
        return out
