"""Command noise: the RMS of the law's command caused by the IMU's noise through the complementary filter (Eq. 1-2).

A fast design can meet every step requirement by trusting its sensors too much and chatter the motors
with their noise. This is judged analytically, per scenario, on the sampled loop that runs: the plant
(ZOH, actuator lag, computational delay), the complementary filter of :mod:`runtime.estimator` on the
accelerometer angle and the gyro rate, and the law, all linear about rest (the noise is small: the
clamp and, for the MPC, the ±u_max box are inactive, so the MPC is its unconstrained law, the one the
runtime takes on the interior path). The closed loop from the two white noises ``w = (n_a, n_g)`` to
the demand ``u`` is read off one tick of the loop written with the runtime's own arithmetic
(:func:`runtime.laws.servo_step`, :func:`runtime.estimator.blend`; the MPC's per-tick equations of
:mod:`runtime.mpc_model`): ``X+ = A X + B w``, ``u = C X + D w``, exact because the tick is linear. Its
stationary RMS is ``sqrt(C P C' + D W D')`` with ``P = A P A' + B W B'`` (discrete Lyapunov), ``inf``
for an unstable loop.

The accelerometer angle's noise is ``sigma_accel / g`` [rad] (first order in the noise, at any angle:
the noise along and across gravity add to ``(sigma/g)^2 (cos^2 + sin^2)``); the gyro's ``sigma_gyro``
[rad/s] enters the filter and the law's rate term. The yaw-rate law sees the gyro's rate directly.
A test checks the analytic RMS against a seeded simulation of the runtime's laws (the MPC on OSQP)
with noise on the nonlinear accelerometer model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.models import DiscretePlant
from runtime.estimator import blend
from runtime.laws import ServoGains, servo_step
from runtime.model_following import ModelFollowingGains
from runtime.mpc import MpcGains
from runtime.mpc_model import MpcMatrices
from runtime.robust_ff import RobustFfGains
from tuner.judge.lyapunov import lyapunov_sum
from tuner.sweep.imu_noise import Noise, default_noise

__all__ = ["NOISE_NOTE", "STABLE", "UNREACHED", "command_noise", "loop_matrices", "stationary_rms"]

NOISE_NOTE = (
    "stationary RMS of the demand [PWM] from the IMU's white noise (accelerometer {accel:g} m/s^2, gyro {gyro:g} rad/s "
    "per sample, tune sweep --noise's) through the complementary filter (t_c = {tc:g} s) and the linear loop about rest "
    "(the MPC: its unconstrained law), from the closed-loop noise-to-u transfer (discrete Lyapunov), worst over the "
    "scenarios"
)

Law = ServoGains | ModelFollowingGains | MpcGains | MpcMatrices | RobustFfGains
Loop = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
"""A linear loop ``(A, B, C, D)``: ``X+ = A X + B w``, ``u = C X + D w``."""
LawStep = Callable[
    [NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]
]
"""One tick of a law about rest on a batch of columns: ``step(state (n, k), y (k,), ydot (k,)) -> (state, u (k,))``."""


def _servo_law(g: ServoGains, ts: float) -> tuple[int, LawStep]:
    def law(
        state: NDArray[np.float64], y: NDArray[np.float64], ydot: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        out, u = np.empty_like(state), np.empty(y.shape[0])
        for j in range(y.shape[0]):  # column by column through the runtime's own scalar law
            # u_max = inf: the loop about rest is unclamped, and the probe stays exactly linear
            _, u[j], out[0, j], out[1, j] = servo_step(
                g.kr, g.ky, g.ki, g.kd, g.tf, math.inf, ts, state[0, j], state[1, j], y[j], ydot[j], 0.0
            )
        return out, u

    return 2, law


def _mpc_law(g: MpcGains | MpcMatrices, ts: float) -> tuple[int, LawStep]:
    m = g.matrices(ts) if isinstance(g, MpcGains) else g
    first = -(np.linalg.inv(m.h2) @ m.f)[0]  # the unconstrained QP's first move per unit of w0 (the interior path)
    mem, delay = m.memory, m.model.delay

    def law(
        state: NDArray[np.float64], y: NDArray[np.float64], ydot: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        z, past = state[:4], state[4:]
        z = z + m.gain @ (np.vstack((y, ydot)) - m.cz @ z)  # observer correction
        u_s = -z[3]  # target at r = 0
        u = u_s + first @ np.vstack((z[:3], past - u_s))
        acting = u if delay == 0 else past[delay - 1]
        return np.vstack((m.az @ z + np.outer(m.bz, acting), u[None], past[: mem - 1])), u

    return 4 + mem, law


def _law_step(law: Law, ts: float) -> tuple[int, LawStep]:
    """The law about rest as ``(state size, step)`` (:data:`LawStep`), built once."""
    if isinstance(law, RobustFfGains):  # about rest (r = 0) it is the MPC's unconstrained law (runtime.robust_ff)
        return _mpc_law(law.matrices(ts), ts)
    if isinstance(law, MpcGains | MpcMatrices):
        return _mpc_law(law, ts)
    return _servo_law(law.feedback if isinstance(law, ModelFollowingGains) else law, ts)


def loop_matrices(
    law: Law | tuple[int, LawStep], plant: DiscretePlant, angle: bool, time_constant: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(A, B, C, D)`` of the closed loop from the noises ``(n_a [rad], n_g [rad/s])`` to the demand ``u`` [PWM].

    State ``X = [plant x, past commands u[k-1..k-D], filter estimate (angle axes), law state]``. The tick
    is applied to the unit vectors all at once (a column each), which the loop's linearity makes exact.
    """
    ts = plant.sample_time
    nl, step = law if isinstance(law, tuple) else _law_step(law, ts)
    nx, dl = plant.phi.shape[0], plant.delay
    ne = 1 if angle else 0
    a_blend = time_constant > 0.0

    def tick(xv: NDArray[np.float64], w: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        x, ring, est, ls = xv[:nx], xv[nx : nx + dl], xv[nx + dl : nx + dl + ne], xv[nx + dl + ne :]
        y, ydot = plant.cy @ x, plant.cd @ x
        if angle:
            rate = ydot + w[1]
            e = np.asarray(blend(est[0], rate, y + w[0], time_constant, ts), dtype=np.float64) if a_blend else y + w[0]
            ls2, u = step(ls, e, rate)
            est2 = e[None]
        else:
            ls2, u = step(ls, y + w[1], ydot)
            est2 = np.zeros((0, xv.shape[1]))
        acting = u if dl == 0 else ring[dl - 1]
        x2 = plant.phi @ x + np.outer(plant.gamma, acting)
        ring2 = np.vstack((u[None], ring[: dl - 1])) if dl else np.zeros((0, xv.shape[1]))
        return np.vstack((x2, ring2, est2, ls2)), u

    n = nx + dl + ne + nl
    a, c = tick(np.eye(n), np.zeros((2, n)))
    b, d = tick(np.zeros((n, 2)), np.eye(2))
    return a, b, c[None, :], d[None, :]


STABLE = 1.0 - 1e-9
"""A mode is stable if its eigenvalue's magnitude is below this (a mode at 1, an integrator, is not)."""

UNREACHED = 1e-9
"""Unstable modes count as unreached by the noise where their part of ``B`` is below this fraction of ``B``'s norm."""


def _reachable(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], d: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The loop on its stable modes, or None if the noise reaches a mode that is not stable (the RMS is then inf).

    An integrator with ki = 0 is a mode at 1 the noise never drives; it must not make the loop's noise infinite. The
    ordered real Schur form ``A = U [[T11, T12], [0, T22]] U'`` puts the stable modes in ``T11`` and the others in
    ``T22``; the left-invariant subspace ``U2`` of ``T22`` evolves as ``z2+ = T22 z2 + U2' B w``, so where
    ``U2' B = 0`` it stays at rest and the loop is exactly ``(T11, U1' B, C U1, D)``. Schur vectors are orthonormal
    and computed backward-stably, so this never turns a stable loop unstable, as restricting ``A`` to a numerical
    basis of its Krylov space ``[B, AB, A^2 B, ...]`` did: the powers of a loop with a spectral radius near 1 make that
    basis inexact, and the compression of a non-normal ``A`` onto an inexact subspace can have eigenvalues beyond the
    unit circle (spectral radius 0.986 full, 1.009 reduced, on an H-infinity loop of issue 19).
    """
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return None
    if a.shape[0] == 0:
        return a, b, c, d
    t, u, k = scipy.linalg.schur(a, output="real", sort=lambda re, im: re * re + im * im < STABLE * STABLE)
    if k < a.shape[0] and np.linalg.norm(u[:, k:].T @ b) > UNREACHED * max(float(np.linalg.norm(b)), 1e-300):
        return None
    u1 = u[:, :k]
    return t[:k, :k], u1.T @ b, c @ u1, d


def command_noise(
    law: Law, plants: Sequence[DiscretePlant], angle: bool, noise: Noise | None = None, gravity: float = 9.81
) -> NDArray[np.float64]:
    """Stationary RMS [PWM] of the demand from IMU noise on each plant (module docstring); ``inf`` if a loop is unstable.

    ``angle``: an attitude axis (the law sees the complementary filter's angle), else the yaw-rate axis.
    ``noise``: the IMU's (default :func:`tuner.sweep.noise.default_noise`, what ``tune sweep --noise`` applies).
    """
    nz = noise or default_noise(gravity)
    w = np.diag([(nz.imu.accel / nz.gravity) ** 2, nz.imu.gyro**2])
    built = _law_step(law, plants[0].sample_time) if plants else (0, None)
    return stationary_rms([loop_matrices(built, p, angle, nz.time_constant) for p in plants], w)  # type: ignore[arg-type]


def stationary_rms(loops: Sequence[Loop], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Stationary RMS of the output of each loop ``(A, B, C, D)`` driven by white noise of covariance ``w``.

    ``sqrt(C P C' + D W D')`` with ``P = A P A' + B W B'`` on the loop's stable modes (:func:`_reachable`); ``inf``
    where the noise reaches a mode that is not stable.
    """
    out = np.full(len(loops), math.inf)
    reduced = [_reachable(*lp) for lp in loops]
    # an unstable loop's noise grows without bound: None there, and its RMS stays inf
    for size in sorted({lp[0].shape[0] for lp in reduced if lp is not None}):  # one size at once: one batched sum
        idx = [i for i, lp in enumerate(reduced) if lp is not None and lp[0].shape[0] == size]
        a, b, c, d = (np.stack([reduced[i][j] for i in idx]) for j in range(4))  # type: ignore[index]
        cov = lyapunov_sum(a, b @ w @ np.swapaxes(b, 1, 2))
        var = (c @ cov @ np.swapaxes(c, 1, 2) + d @ w @ np.swapaxes(d, 1, 2))[:, 0, 0]
        out[np.asarray(idx)] = np.sqrt(np.maximum(var, 0.0))
    return out
