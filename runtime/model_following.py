"""The model-following two-degree-of-freedom law: a smooth reference, its model-inverse feedforward, PID on the tracking error.

Three parts, each tick ``k`` (sample time Ts):

**Trajectory.** A change of the reference ``r_prev -> r`` starts a smooth 7th-order step of
duration T from the trajectory's current value ``y0``::

    y_d(sigma) = y0 + (r - y0) s(sigma / T),   s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7

(``s`` and its first three derivatives are 0 at tau = 0 and, but for s = 1, at tau = 1; tau is
clipped to [0, 1]). ``sigma`` is time since the change as the actuator sees it: the command
computed on tick ``k0 + j`` acts from tick ``k0 + j + delay`` for one sample, so it is evaluated at
the middle of that sample, ``sigma_j = (j + 1/2) Ts``. At reset the trajectory rests at 0 (the
plant's rest); a change while a step is under way starts the new step from where the
trajectory is (``y_d(j Ts)``), with zero initial slope.

**Feedforward.** ``u_ff`` is the inverse of the axis's NOMINAL model applied to the trajectory.
The nominal model is the actuator ``k / (tau_a s + 1)`` (Eq. 21-23) times the all-pole plant
``b0 / den(s)`` (pitch/roll Eq. 15, second order; yaw Eq. 20, first order), so::

    u_ff = (tau_a s + 1) den(s) y_d / (k b0) = p0 y_d + p1 y_d' + p2 y_d'' + p3 y_d'''

with the coefficients ``p`` of that polynomial (:meth:`NominalModel.inverse`; ``p3 = 0`` for yaw).

**Reference.** ``y_ref, ydot_ref`` are what the nominal sampled model (ZOH at Ts with its nominal
computational delay, :class:`NominalModel`'s ``phi, gamma, cy, cd``) does under ``u_ff``: the
model is stepped with ``u_ff`` every tick, so reference and feedforward are consistent whatever
the sampling error of the inverse. On the nominal plant the tracking error is then zero.

**Feedback.** PID on the tracking error, :func:`runtime.laws.servo_step` with ``r = y_ref``,
``rdot = ydot_ref`` and the feedforward added::

    e = y_ref - y,   D = a D - (1 - a) kd (ydot - ydot_ref),   I = I + ki Ts e
    u = u_ff + kp e + I + D,   clamped to ±u_max, I held as servo_step holds it

The reference model runs on ``u_ff`` unclamped (it is the nominal plan, not the command).
Everything is plain float arithmetic, so the tuner's batched twin compiles the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from runtime.laws import LawOutput, ServoGains, servo_step

__all__ = ["ModelFollowingGains", "ModelFollowingLaw", "NominalModel", "feedforward", "smooth_step", "trajectory_value"]

MAX_STATES = 3  #: nominal model states (second-order plant + actuator)
MAX_DELAY = 4  #: nominal computational delay [samples] the law supports


def smooth_step(tau: float) -> tuple[float, float, float, float]:
    """``s(tau)`` and its first three derivatives in tau; tau is clipped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    s = t3 * tau * (35.0 + tau * (-84.0 + tau * (70.0 - 20.0 * tau)))
    s1 = t3 * (140.0 + tau * (-420.0 + tau * (420.0 - 140.0 * tau)))
    s2 = t2 * (420.0 + tau * (-1680.0 + tau * (2100.0 - 840.0 * tau)))
    s3 = tau * (840.0 + tau * (-5040.0 + tau * (8400.0 - 4200.0 * tau)))
    return s, s1, s2, s3


def trajectory_value(start: float, change: float, duration: float, sigma: float) -> float:
    """``y_d(sigma) = start + change * s(sigma / T)``; sigma and duration T in s."""
    return start + change * smooth_step(sigma / duration)[0]


def feedforward(
    p0: float, p1: float, p2: float, p3: float, start: float, change: float, duration: float, sigma: float
) -> float:
    """``u_ff = p0 y_d + p1 y_d' + p2 y_d'' + p3 y_d'''`` at ``sigma`` [s] of a step ``start -> start + change`` lasting T [s]."""
    s, s1, s2, s3 = smooth_step(sigma / duration)
    inv = 1.0 / duration
    return p0 * (start + change * s) + change * inv * (p1 * s1 + inv * (p2 * s2 + inv * p3 * s3))


@dataclass(frozen=True)
class NominalModel:
    """The nominal axis model the feedforward inverts and the reference model runs.

    Continuous: actuator ``actuator_gain / (actuator_tau s + 1)`` [PWM -> N or N m], plant
    ``num / den`` (all-pole, monic ``den``, highest power first) [N -> rad, or N m -> rad/s].
    Sampled (ZOH at ``sample_time`` [s]): ``x[k+1] = phi x[k] + gamma u[k - delay]``, ``y = cy x``,
    ``ydot = cd x``, as :func:`plant.models.discretise` gives it (the tuner computes it; the
    runtime only runs it, so the gain file's numbers are the ones that run).
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    actuator_gain: float
    actuator_tau: float  #: [s]
    delay: int  #: computational delay [samples]
    sample_time: float  #: [s]
    phi: tuple[tuple[float, ...], ...]
    gamma: tuple[float, ...]
    cy: tuple[float, ...]
    cd: tuple[float, ...]

    def inverse(self) -> tuple[float, float, float, float]:
        """``(p0, p1, p2, p3)`` of ``(tau_a s + 1) den(s) / (k b0)``, lowest power first."""
        d = list(reversed(self.den))  # d0, d1[, d2]
        poly = [d[i] + (self.actuator_tau * d[i - 1] if i > 0 else 0.0) for i in range(len(d))] + [self.actuator_tau * d[-1]]
        scale = 1.0 / (self.actuator_gain * self.num[-1])
        coeffs = [c * scale for c in poly] + [0.0] * (4 - len(poly))
        return coeffs[0], coeffs[1], coeffs[2], coeffs[3]


@dataclass(frozen=True)
class ModelFollowingGains:
    """A 2-DOF law: the PID feedback in canonical form (``kr = ky = kp``), the trajectory duration and the nominal model."""

    feedback: ServoGains
    duration: float  #: T of the 7th-order step [s]
    model: NominalModel


@dataclass
class _Trajectory:
    start: float = 0.0  #: y0 [rad or rad/s]
    target: float = 0.0  #: r of the step under way
    ticks: int = 0  #: samples since the step began
    x: list[float] = field(default_factory=lambda: [0.0] * MAX_STATES)  #: nominal model state
    ring: list[float] = field(default_factory=lambda: [0.0] * (MAX_DELAY + 1))  #: the last u_ff [PWM]


class ModelFollowingLaw:
    """The 2-DOF law (module docstring) as a :class:`runtime.laws.Law`."""

    def __init__(self, gains: ModelFollowingGains, sample_time: float) -> None:
        if abs(gains.model.sample_time - sample_time) > 1e-12 * sample_time:
            raise ValueError(f"nominal model sampled at {gains.model.sample_time} s, loop at {sample_time} s")
        self.gains = gains
        self.sample_time = sample_time
        self._p = gains.model.inverse()
        self.reset()

    def reset(self) -> None:
        """Trajectory and nominal model at rest at 0, integrator and derivative term zero."""
        self._traj = _Trajectory()
        self._tick = 0
        self.integral = 0.0
        self.derivative = 0.0
        self.reference = (0.0, 0.0, 0.0)  #: (y_ref, ydot_ref, u_ff) of the last step

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        """One sample: y [rad] (yaw [rad/s]), ydot [rad/s], reference r; returns the command [PWM]."""
        g, m, tr, ts = self.gains, self.gains.model, self._traj, self.sample_time
        if r != tr.target:
            tr.start = trajectory_value(tr.start, tr.target - tr.start, g.duration, tr.ticks * ts)
            tr.target = r
            tr.ticks = 0
        u_ff = feedforward(*self._p, tr.start, tr.target - tr.start, g.duration, (tr.ticks + 0.5) * ts)
        n = len(m.gamma)
        x = tr.x
        y_ref = 0.0
        ydot_ref = 0.0
        for i in range(n):
            y_ref += m.cy[i] * x[i]
            ydot_ref += m.cd[i] * x[i]
        f = g.feedback
        u, demand, self.integral, self.derivative = servo_step(
            f.kr, f.ky, f.ki, f.kd, f.tf, f.u_max, ts, self.integral, self.derivative, y, ydot, y_ref, ydot_ref, u_ff
        )
        # the reference model: u_ff on its delay line, then one ZOH step of the nominal model
        k = self._tick
        tr.ring[k % (MAX_DELAY + 1)] = u_ff
        ua = tr.ring[(k - m.delay) % (MAX_DELAY + 1)] if k >= m.delay else 0.0
        tr.x = [sum(m.phi[i][j] * x[j] for j in range(n)) + m.gamma[i] * ua for i in range(n)] + [0.0] * (MAX_STATES - n)
        tr.ticks += 1
        self._tick += 1
        self.reference = (y_ref, ydot_ref, u_ff)
        return LawOutput(u, demand, u != demand)
