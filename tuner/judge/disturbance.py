"""Disturbance rejection: a step torque at the plant input, on the sampled loop of every scenario.

The paper's rig is pushed by hand in its experiments; a design that tracks a step fast but
rejects a push slowly is a poor one. The loop starts at rest on its reference (r = 0, the linear
loop about any attitude), and at t = 0 a torque ``tau_d`` [N m] steps on and stays. It acts on the
body, where the actuator's output acts: after the actuator lag, not through it. In the plant's input
units (:func:`input_per_torque`) it is ``F_d = tau_d / (4 R cos(alpha))`` [N] on pitch and roll (the
torque of one newton of differential thrust, Eq. 13's input gain) and ``tau_d`` itself on the yaw
rate (whose input is the yaw torque, Eq. 20); the command that holds it in steady state is
``F_d / k_actuator`` [PWM] (:func:`equivalent_pwm`; 0.05 N m on the paper's pitch is 2.6 PWM).

Scored per scenario: the peak deviation ``max |y|`` [rad] (yaw: [rad/s]), the recovery time [s]
(the last time ``|y|`` leaves the band ``±b``, interpolated between samples as the step's settling
time is; ``inf`` if it is outside at the horizon's end) and the peak demand ``max |u|`` [PWM].

The servo families (PID, PI, LQR, LQR-FF, and the 2-DOF law, whose reference model stays at rest)
run in a compiled kernel built like :mod:`tuner.judge.evaluator`'s: :func:`runtime.laws.servo_step`
with its clamp and anti-windup, the evaluator's delay line, the plant's ZOH step plus the
disturbance's. The MPC (and the robust-ff law, its reference path at rest) runs as its unconstrained
linear law (:mod:`tuner.judge.linear_law`): a push the rig's ±u_max box would clip makes its recovery ``inf``
(judged failing, never guessed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.models import augmented_state_space
from plant.rig import MAX_DELAY, Rig
from plant.uncertainty import Scenario, torque_input
from runtime.laws import ServoGains, servo_step
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.robust_ff import RobustFfGains
from tuner.judge.evaluator import SERIAL_STEPS, ScenarioBatch, gains_array, plant_step, scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.margins import closed_loop

__all__ = [
    "DisturbanceResponse", "disturbance_gamma", "equivalent_pwm", "input_per_torque", "recovery_time", "reject", "trajectories",
]  # fmt: skip

FloatArray = NDArray[np.float64]

_servo = numba.njit(inline="always")(servo_step)


def input_per_torque(rig: Rig, axis: str) -> float:
    """The plant input equivalent to 1 N m of torque on the body: [N/(N m)] on pitch and roll, 1 on the yaw rate."""
    return torque_input(rig, axis)


def equivalent_pwm(rig: Rig, axis: str, torque: float) -> float:
    """The steady command [PWM] that cancels ``torque`` [N m]: its plant-input equivalent over the actuator gain."""
    return torque * input_per_torque(rig, axis) / rig.actuator(axis).gain


def disturbance_gamma(scenario: Scenario, sample_time: float, phi: FloatArray | None = None) -> FloatArray:
    """ZOH input vector (padded to 3) of a unit constant plant input that bypasses the actuator (module docstring).

    ``integral_0^Ts e^(A t) dt e0``: with the scenario's ``phi = e^(A Ts)`` given (the evaluator's), it is
    ``A^-1 (phi - I) e0`` where A is well conditioned, else the matrix exponential of the augmented block.
    """
    a, _, _, _ = augmented_state_space(scenario.plant, scenario.actuator.gain, scenario.actuator.tau)
    n = a.shape[0]
    if phi is not None and np.linalg.cond(a) < 1e8:
        out = np.zeros(3)
        out[:n] = np.linalg.solve(a, phi[:n, 0] - np.eye(n)[:, 0])
        return out
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a
    block[0, n] = 1.0  # the plant's input enters its first (controllable canonical) state, as the actuator's output does
    e = scipy.linalg.expm(block * sample_time)
    out = np.zeros(3)
    out[:n] = e[:n, n]
    return out


@numba.njit(cache=True)
def recovery_time(t: FloatArray, y: FloatArray, band: float) -> float:
    """The last time ``|y|`` leaves ``±band`` [s], interpolated; 0 if never outside, inf if outside at the end."""
    n = y.shape[0]
    last = -1
    for k in range(n - 1, -1, -1):
        if abs(y[k]) > band:
            last = k
            break
    if last == n - 1:
        return math.inf
    if last < 0:
        return 0.0
    yk = y[last]
    level = band if yk > 0.0 else -band
    frac = (yk - level) / (yk - y[last + 1])
    return float(t[last] + frac * (t[last + 1] - t[last]) - t[0])


@numba.njit(cache=True)
def _respond(
    g: FloatArray, f: FloatArray, gm: FloatArray, w: FloatArray, cy: FloatArray, cd: FloatArray, delay: int, ts: float,
    ys: FloatArray, us: FloatArray,
) -> None:  # fmt: skip
    """One (law, plant) pair from rest with the push ``w`` (3,) added to the state each sample: ``y`` and the demand
    ``u`` [PWM] (before the clamp) into ``ys``, ``us`` (N,); ``g`` a row of :func:`tuner.judge.evaluator.gains_array`."""
    kr, ky, ki, kd, tf, u_max = g[0], g[1], g[2], g[3], g[4], g[5]
    ring = np.zeros(MAX_DELAY + 1)
    x0 = 0.0
    x1 = 0.0
    x2 = 0.0
    integ = 0.0
    deriv = 0.0
    for k in range(ys.shape[0]):
        y = cy[0] * x0 + cy[1] * x1 + cy[2] * x2
        ydot = cd[0] * x0 + cd[1] * x1 + cd[2] * x2
        u, demand, integ, deriv = _servo(kr, ky, ki, kd, tf, u_max, ts, integ, deriv, y, ydot, 0.0, 0.0, 0.0)
        ys[k] = y
        us[k] = demand
        x0, x1, x2 = plant_step(f, gm, ring, k, delay, u, x0, x1, x2)
        x0, x1, x2 = x0 + w[0], x1 + w[1], x2 + w[2]


@numba.njit(cache=True)
def _pairs(
    lo: int, hi: int, gains: FloatArray, phi: FloatArray, gamma: FloatArray, gd: FloatArray, cy: FloatArray, cd: FloatArray,
    delay: NDArray[np.int64], dist: FloatArray, ts: float, t: FloatArray, band: float, out: FloatArray,
) -> None:  # fmt: skip
    """The (candidate, scenario) pairs ``lo .. hi - 1`` (pair p: candidate p // S, scenario p % S) into ``out``."""
    n_s = phi.shape[0]
    n = t.shape[0]
    ys = np.empty(n)
    us = np.empty(n)
    for p in range(lo, hi):
        c = p // n_s
        s = p % n_s
        _respond(gains[c], phi[s], gamma[s], gd[s] * dist[s], cy[s], cd[s], delay[s], ts, ys, us)
        out[c, s, 0] = np.abs(ys).max()
        out[c, s, 1] = recovery_time(t, ys, band)
        out[c, s, 2] = np.abs(us).max()


@numba.njit(cache=True, parallel=True)
def _kernel(
    gains: FloatArray, phi: FloatArray, gamma: FloatArray, gd: FloatArray, cy: FloatArray, cd: FloatArray,
    delay: NDArray[np.int64], dist: FloatArray, ts: float, t: FloatArray, band: float, out: FloatArray,
) -> None:  # fmt: skip
    pairs = gains.shape[0] * phi.shape[0]
    chunks = min(pairs, _CHUNKS)
    for j in numba.prange(chunks):
        _pairs(j * pairs // chunks, (j + 1) * pairs // chunks, gains, phi, gamma, gd, cy, cd, delay, dist, ts, t, band, out)


_CHUNKS = 64  # chunks of pairs the threads share out


@dataclass(frozen=True)
class DisturbanceResponse:
    """The torque step's response on every scenario: arrays (S,) (module docstring)."""

    torque: float  #: N m
    band: float  #: recovery band [rad] (yaw: [rad/s])
    peak: FloatArray  #: max |y| [rad] (yaw: [rad/s])
    recovery: FloatArray  #: s
    peak_u: FloatArray  #: max |u| demand [PWM]

    def block(self, labels: Sequence[str], pwm: float) -> dict[str, Any]:
        """The ``disturbance`` block of a gain file: worst peak and recovery over the set with their scenarios."""
        ip, ir = int(np.argmax(self.peak)), int(np.argmax(self.recovery))
        return {
            "torque_nm": self.torque,
            "equivalent_pwm": pwm,
            "band_deg": math.degrees(self.band),
            "worst": {
                "peak_deg": {"value": math.degrees(float(self.peak[ip])), "scenario": labels[ip]},
                "recovery_time": {"value": float(self.recovery[ir]), "scenario": labels[ir]},
                "peak_u": float(self.peak_u.max()),
            },
            "nominal": {
                "peak_deg": math.degrees(float(self.peak[0])),
                "recovery_time": float(self.recovery[0]),
                "peak_u": float(self.peak_u[0]),
            },
        }


def reject(
    gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains,
    cases: Sequence[Scenario],
    sample_time: float,
    torque: float,
    per_torque: float,
    band: float,
    horizon: float,
    *,
    batch: ScenarioBatch | None = None,
) -> DisturbanceResponse:
    """Simulate the torque step ``torque`` [N m] (``per_torque`` plant input per N m) on every case over ``horizon`` [s].

    ``band`` is the recovery band [rad] (yaw: [rad/s]); ``batch`` the cases already packed.
    """
    batch = scenario_batch(cases, sample_time) if batch is None else batch
    gd = np.array([disturbance_gamma(c, sample_time, batch.phi[i]) for i, c in enumerate(cases)])
    dist = np.full(len(cases), torque * per_torque)
    n = round(horizon / sample_time) + 1
    t = np.arange(n, dtype=np.float64) * sample_time
    if isinstance(gains, MpcGains | RobustFfGains):  # robust-ff at r = 0: the MPC's unconstrained law (runtime.robust_ff)
        peak, rec, pu = _linear(gains, batch, gd, dist, t, band)
        rec = np.where(pu >= gains.u_max, math.inf, rec)  # the box would clip this push: not the linear law's response
    else:
        peak, rec, pu = reject_batch(gains_array([gains]), batch, gd, dist, horizon, band)[0].T
    return DisturbanceResponse(torque, band, peak, rec, pu)


def trajectories(
    gains: ServoGains | ModelFollowingGains | MpcGains | RobustFfGains,
    cases: Sequence[Scenario],
    sample_time: float,
    torque: float,
    per_torque: float,
    horizon: float,
    *,
    batch: ScenarioBatch | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The torque step's responses that :func:`reject` scores, for plots: ``t`` (N,) [s], ``y`` (S, N) [rad] (yaw:
    [rad/s]) and the demand ``u`` (S, N) [PWM] on every case (the MPC: its unconstrained linear law)."""
    batch = scenario_batch(cases, sample_time) if batch is None else batch
    gd = np.array([disturbance_gamma(c, sample_time, batch.phi[i]) for i, c in enumerate(cases)])
    dist = np.full(len(cases), torque * per_torque)
    t = np.arange(round(horizon / sample_time) + 1, dtype=np.float64) * sample_time
    if isinstance(gains, MpcGains | RobustFfGains):  # robust-ff at r = 0: the MPC's unconstrained law (runtime.robust_ff)
        ys, us = _linear_responses(gains, batch, gd, dist, t)
        return t, ys, us
    g = gains_array([gains])[0]
    ys, us = np.empty((len(cases), t.size)), np.empty((len(cases), t.size))
    for s in range(len(cases)):
        _respond(g, batch.phi[s], batch.gamma[s], np.ascontiguousarray(gd[s] * dist[s]), batch.cy[s], batch.cd[s],
                 int(batch.delay[s]), sample_time, ys[s], us[s])  # fmt: skip
    return t, ys, us


def reject_batch(
    gains: FloatArray, batch: ScenarioBatch, gd: FloatArray, dist: FloatArray, horizon: float, band: float
) -> FloatArray:
    """The compiled kernel: candidates (C, 6) of :func:`tuner.judge.evaluator.gains_array` on a packed batch.

    ``gd`` (S, 3) the disturbance's ZOH input vectors (:func:`disturbance_gamma`), ``dist`` (S,) its size in plant
    input units, ``band`` [rad]. Returns (C, S, 3): peak |y|, recovery time [s], peak |u| [PWM].
    """
    ts = batch.sample_time
    n = round(horizon / ts) + 1
    t = np.arange(n, dtype=np.float64) * ts
    out = np.empty((gains.shape[0], len(batch), 3))
    g = np.ascontiguousarray(gains, dtype=np.float64)
    args = (g, batch.phi, batch.gamma, np.ascontiguousarray(gd), batch.cy, batch.cd, batch.delay, dist, ts, t, band, out)
    if g.shape[0] * len(batch) * n < SERIAL_STEPS:  # one candidate of a polish: waking numba's threads costs more
        _pairs(0, g.shape[0] * len(batch), *args)
    else:
        _kernel(*args)
    return out


def _linear_responses(
    gains: MpcGains | RobustFfGains, batch: ScenarioBatch, gd: FloatArray, dist: FloatArray, t: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The MPC's unconstrained law on every scenario: ``y`` (S, N) and the demand ``u`` (S, N)."""
    acl, urow = closed_loop(linear_law(gains, batch.sample_time), batch)
    s = len(batch)
    x = np.zeros((s, acl.shape[1]))
    push = np.zeros_like(x)
    push[:, :3] = gd * dist[:, None]  # the torque acts on the plant's states, after the actuator
    ys = np.empty((s, t.size))
    us = np.empty((s, t.size))
    for k in range(t.size):
        ys[:, k] = np.einsum("si,si->s", batch.cy, x[:, :3])
        us[:, k] = np.einsum("si,si->s", urow, x)
        x = np.einsum("sij,sj->si", acl, x) + push
    return ys, us


def _linear(
    gains: MpcGains | RobustFfGains, batch: ScenarioBatch, gd: FloatArray, dist: FloatArray, t: FloatArray, band: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The MPC's unconstrained law on every scenario: ``(peak |y|, recovery time, peak |u|)``, each (S,)."""
    ys, us = _linear_responses(gains, batch, gd, dist, t)
    recovery = np.array([recovery_time(t, y, band) for y in ys])
    return np.abs(ys).max(axis=1), recovery, np.abs(us).max(axis=1)
