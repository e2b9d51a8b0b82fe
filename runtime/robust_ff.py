"""The robust-feedforward law (``robust-ff``, issue 19): a worst-case feedforward table on an observer-based tracking law.

Two degrees of freedom, each tick ``k`` (sample time Ts, computational delay D samples):

**Feedforward.** A finite sequence ``f[0..N-1]`` [PWM/rad] is the command per unit step of the
reference, chosen off-line by a linear program for the worst case over the scenario set
(:mod:`tuner.design.robust_ff_lp`); after it the command holds ``f_ss = 1/G``, the inverse of the
nominal model's DC gain ``G`` (:mod:`runtime.mpc_model`). Any reference, not just one step, is the
superposition of its changes, so the feedforward is an FIR filter on the reference::

    u_ff[k] = sum_{j=0..N} h[j] r[k-j],   h[0] = f[0],  h[j] = f[j] - f[j-1] (0 < j < N),  h[N] = f_ss - f[N-1]

(``r`` is 0 before the law's reset).

**Reference model.** The nominal prediction model of the MPC family (:mod:`runtime.mpc_model`:
actuator lag as a state, ZOH at Ts, delay D) run on ``u_ff``, as the 2-DOF family's model-following
reference (:mod:`runtime.model_following`): ``x_ref[k+1] = Phi x_ref[k] + Gamma u_ff[k-D]``. On
the nominal plant the tracking error is zero.

**Feedback.** The MPC family's unconstrained law, on the tracking error: the steady-state Kalman
filter on ``z = [x; d]`` (input disturbance ``d``, offset-free) and the LQR gain ``K`` of the same
weights (the Riccati solution of :func:`runtime.mpc_model.build`). With ``v = u - u_ff + d`` the
error ``e = x - x_ref`` obeys the MPC's deviation dynamics, so the law is its LQR::

    w = [x̂ - x_ref;  u[k-1] - u_ff[k-1] + d̂, .., u[k-m] - u_ff[k-m] + d̂]     (m = max(D, 1))
    u = clamp(u_ff - d̂ - K w, ±u_max)

With a constant ``u_ff = r/G`` this is exactly the MPC's law while its QP has no active bound
(``u_s = r/G - d̂``, ``x_ref = x_s``), so the loop broken at the actuator input, its margins, its
command noise and its disturbance response are those of :class:`runtime.mpc.MpcGains` of the same
model and weights; only the reference path differs.

Tick order::

    1. reference history   r[k] enters the FIR; u_ff = h · [r[k], .., r[k-N]]
    2. observer correction z = z⁻ + L ([y; ydot] - Cz z⁻)
    3. tracking error      w as above
    4. command             demand = u_ff - d̂ - K w,  u = clamp(demand, ±u_max)
    5. predictions         z⁻ = Az z + Bz u[k-D];  x_ref = Phi x_ref + Gamma u_ff[k-D]
    6. shift               u[k], u_ff[k] into the past-command lines

:func:`robust_ff_step` is that tick in plain float arithmetic on small arrays, which
:class:`RobustFfLaw` calls per tick and the tuner compiles with numba for its batched twin
(:mod:`tuner.judge.robust_ff_twin`): the law that is judged is the law that runs. Nothing here
solves an optimisation problem at run time; the matrices are built once, at load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plant.errors import InputError
from runtime.laws import LawOutput
from runtime.mpc_model import MpcMatrices, MpcModel, MpcTuning, build

__all__ = ["MAX_LENGTH", "RobustFfGains", "RobustFfLaw", "fir_taps", "robust_ff_step"]

FloatArray = NDArray[np.float64]

MAX_LENGTH = 400
"""Longest feedforward table [samples] the law accepts: 4 s at 100 Hz (the FIR costs one product per sample a tick)."""


@dataclass(frozen=True)
class RobustFfGains:
    """A robust-ff law as a gain file records it.

    ``model`` the nominal ZOH model (prediction, reference and observer model, :class:`runtime.mpc_model.MpcModel`);
    ``tuning`` the LQR weights and the observer noise levels (its ``horizon`` is unused: 1); ``u_max`` [PWM];
    ``feedforward`` the table ``f[0..N-1]`` [PWM/rad; yaw PWM s/rad] per unit step of the reference.
    """

    model: MpcModel
    tuning: MpcTuning
    u_max: float
    feedforward: tuple[float, ...]

    def matrices(self, sample_time: float, source: str = "robust-ff") -> MpcMatrices:
        """The feedback's matrices (:func:`runtime.mpc_model.build`: Riccati gain ``k``, Kalman gain, model)."""
        return build(self.model, self.tuning, self.u_max, sample_time, source)

    def law(self, sample_time: float, source: str = "robust-ff") -> RobustFfLaw:
        """The runnable law for a loop of sample time Ts [s]."""
        return RobustFfLaw(self, sample_time, source)


def fir_taps(feedforward: FloatArray, inv_gain: float) -> FloatArray:
    """The FIR taps ``h[0..N]`` of a table ``f[0..N-1]`` that holds ``f_ss = inv_gain`` after its end (module docstring)."""
    f = np.asarray(feedforward, dtype=np.float64)
    return np.asarray(np.diff(np.concatenate(([0.0], f, [inv_gain]))), dtype=np.float64)


def robust_ff_step(
    k: FloatArray, gain: FloatArray, az: FloatArray, bz: FloatArray, cz: FloatArray, phi: FloatArray, gamma: FloatArray,
    delay: int, taps: FloatArray, u_max: float, y: float, ydot: float, r: float,
    z: FloatArray, past: FloatArray, past_ff: FloatArray, refs: FloatArray, xr: FloatArray, zc: FloatArray,
) -> tuple[float, float]:  # fmt: skip
    """One tick (module docstring): ``(u, demand)`` [PWM]; the state arrays are updated in place.

    Gains: ``k`` (3 + m,) the LQR gain on ``w``; ``gain`` (4, 2) the Kalman gain; ``az`` (4, 4), ``bz`` (4,),
    ``cz`` (2, 4) the observer's model; ``phi`` (3, 3), ``gamma`` (3,) the reference model; ``delay`` D
    [samples]; ``taps`` (N + 1,) the FIR (:func:`fir_taps`); ``u_max`` [PWM]. Measurements ``y`` [rad] (yaw
    [rad/s]), ``ydot`` [rad/s]; reference ``r``. State: ``z`` (4,) the a-priori observer state, ``past``
    and ``past_ff`` (m,) the last commands and feedforwards [PWM], ``refs`` (N + 1,) the last references,
    ``xr`` (3,) the reference model's state; ``zc`` (4,) is scratch.
    """
    mem = past.shape[0]
    n = refs.shape[0]
    # 1. reference history and feedforward
    for j in range(n - 1, 0, -1):
        refs[j] = refs[j - 1]
    refs[0] = r
    u_ff = 0.0
    for j in range(n):
        u_ff += taps[j] * refs[j]
    # 2. observer correction
    e0 = y - (cz[0, 0] * z[0] + cz[0, 1] * z[1] + cz[0, 2] * z[2] + cz[0, 3] * z[3])
    e1 = ydot - (cz[1, 0] * z[0] + cz[1, 1] * z[1] + cz[1, 2] * z[2] + cz[1, 3] * z[3])
    for i in range(4):
        zc[i] = z[i] + gain[i, 0] * e0 + gain[i, 1] * e1
    d_hat = zc[3]
    # 3. tracking error and 4. command
    demand = u_ff - d_hat
    for i in range(3):
        demand -= k[i] * (zc[i] - xr[i])
    for i in range(mem):
        demand -= k[3 + i] * (past[i] - past_ff[i] + d_hat)
    u = demand
    if u > u_max:
        u = u_max
    elif u < -u_max:
        u = -u_max
    # 5. predictions with the inputs that act during the coming sample
    acting = u if delay == 0 else past[delay - 1]
    acting_ff = u_ff if delay == 0 else past_ff[delay - 1]
    x0 = phi[0, 0] * xr[0] + phi[0, 1] * xr[1] + phi[0, 2] * xr[2] + gamma[0] * acting_ff
    x1 = phi[1, 0] * xr[0] + phi[1, 1] * xr[1] + phi[1, 2] * xr[2] + gamma[1] * acting_ff
    x2 = phi[2, 0] * xr[0] + phi[2, 1] * xr[1] + phi[2, 2] * xr[2] + gamma[2] * acting_ff
    xr[0] = x0
    xr[1] = x1
    xr[2] = x2
    for i in range(4):
        acc = bz[i] * acting
        for j in range(4):
            acc += az[i, j] * zc[j]
        z[i] = acc
    # 6. shift the past-command lines
    for i in range(mem - 1, 0, -1):
        past[i] = past[i - 1]
        past_ff[i] = past_ff[i - 1]
    past[0] = u
    past_ff[0] = u_ff
    return u, demand


def validated_table(feedforward: object, source: str, field: str = "feedforward") -> tuple[float, ...]:
    """The feedforward table as floats: 1 .. :data:`MAX_LENGTH` finite numbers, else an :class:`InputError` naming ``field``."""
    values = list(feedforward) if isinstance(feedforward, list | tuple) else []
    numbers = [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)]
    if not isinstance(feedforward, list | tuple) or not 1 <= len(values) <= MAX_LENGTH or len(numbers) != len(values):
        shown = f"{type(feedforward).__name__} of {len(values)}" if isinstance(feedforward, list | tuple) else feedforward
        raise InputError(source, field, shown, f"a list of 1..{MAX_LENGTH} finite numbers [PWM/rad per unit step]")
    return tuple(numbers)


class RobustFfLaw:
    """The robust-ff law (module docstring) as a :class:`runtime.laws.Law`; a bad model or tuning is an InputError."""

    def __init__(self, gains: RobustFfGains, sample_time: float, source: str = "robust-ff") -> None:
        table = validated_table(list(gains.feedforward), source)
        self.gains = gains
        self.sample_time = sample_time  #: Ts [s]
        m = build(gains.model, gains.tuning, gains.u_max, sample_time, source)
        self.matrices = m
        self._taps = fir_taps(np.array(table), m.inv_gain)
        self._phi = np.ascontiguousarray(m.model.phi)
        self._gamma = np.ascontiguousarray(m.model.gamma)
        self.reset()

    def reset(self) -> None:
        """Observer, reference model, reference history and past commands to rest at 0 (on arm and disarm)."""
        mem = self.matrices.memory
        self._z = np.zeros(4)
        self._past = np.zeros(mem)
        self._past_ff = np.zeros(mem)
        self._refs = np.zeros(self._taps.shape[0])
        self._xr = np.zeros(3)
        self._zc = np.zeros(4)

    def step(self, y: float, ydot: float, r: float) -> LawOutput:
        """One sample: y [rad] (yaw [rad/s]), ydot [rad/s], reference r; returns the command [PWM] within ±u_max."""
        m = self.matrices
        u, demand = robust_ff_step(
            m.k, m.gain, m.az, m.bz, m.cz, self._phi, self._gamma, m.model.delay, self._taps, m.u_max, y, ydot, r,
            self._z, self._past, self._past_ff, self._refs, self._xr, self._zc,
        )  # fmt: skip
        return LawOutput(float(u), float(demand), u != demand)
