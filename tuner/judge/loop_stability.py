"""Closed-loop stability of servo laws on packed scenarios, with the complementary filter in the loop, batched.

A step response judged over a finite horizon can look settled while a slowly growing oscillation has not
shown yet (a 2-DOF design passed every 5 s step and rang into a limit cycle by 10 s on 4 of the paper rig's
66 vertices). :func:`spectral_radius` builds the linear loop about rest of every (candidate, scenario) pair
at once: the packed ZOH plant (:class:`tuner.judge.evaluator.ScenarioBatch`), the delay line, the
complementary filter of Eq. 1-2 on the angle (:func:`runtime.estimator.blend`) and the canonical law
:func:`runtime.laws.servo_step` unclamped, and returns the largest eigenvalue magnitude of each. It is the
same loop as :func:`tuner.judge.command_noise.loop_matrices` (a test compares them), in numpy for a batch.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.lyapunov import lyapunov_sum

__all__ = ["command_noise_batch", "loop_batch", "spectral_radius"]


def loop_batch(
    rows: NDArray[np.float64], batch: ScenarioBatch, time_constant: float, *, angle: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(A (C,S,n,n), B (C,S,n,2), Cu (C,S,n), Du (C,S,2))`` of each loop from the noises ``(n_a, n_g)`` to the demand.

    rows: (C, 6) canonical law parameters ``[kr, ky, ki, kd, tf, u_max]``; time_constant: the filter's t_c [s]
    (0: the law sees the true angle); angle: False for the yaw-rate loop (no filter; the gyro's noise is on y).
    """
    c, s = rows.shape[0], len(batch)
    ts = batch.sample_time
    r = MAX_DELAY
    n = 3 + r + 3  # x (3), past commands u[k-1..k-r], filter estimate, integral, derivative
    iring, iest, ii, idd = 3, 3 + r, 4 + r, 5 + r
    eye = np.eye(n)
    y = np.zeros((s, n))
    y[:, :3] = batch.cy
    yd = np.zeros((s, n))
    yd[:, :3] = batch.cd
    filtered = angle and time_constant > 0.0
    if filtered:
        a = time_constant / (time_constant + ts)
        est, est_w = a * (eye[iest][None, :] + ts * yd) + (1.0 - a) * y, np.array([1.0 - a, a * ts])  # (S, n), (2,)
    else:
        est, est_w = y, np.array([1.0, 0.0]) if angle else np.array([0.0, 1.0])
    ky, ki, kd, tf = rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]
    ad = tf / (tf + ts)
    rate_w = np.array([0.0, 1.0]) if angle else np.zeros(2)  # the law's rate: the gyro (angle axes), the model's (yaw)
    d_new = ad[:, None, None] * eye[idd][None, None, :] - ((1.0 - ad) * kd)[:, None, None] * yd[None]  # (C, S, n)
    d_w = -((1.0 - ad) * kd)[:, None] * rate_w[None, :]  # (C, 2)
    i_new = eye[ii][None, None, :] - (ki * ts)[:, None, None] * est[None]
    i_w = -(ki * ts)[:, None] * est_w[None, :]
    u = -ky[:, None, None] * est[None] + i_new + d_new
    u_w = np.broadcast_to((-ky[:, None] * est_w[None, :] + i_w + d_w)[:, None, :], (c, s, 2))
    ring = eye[iring : iring + r]  # (r, n)
    delayed = ring[np.maximum(batch.delay - 1, 0)]  # (S, n): u[k-D]
    now = (batch.delay == 0)[None, :, None]
    acting = np.where(now, u, delayed[None])
    acting_w = np.where(now, u_w, 0.0)
    big = np.zeros((c, s, n, n))
    big[:, :, :3, :3] = batch.phi[None]
    big[:, :, :3, :] += batch.gamma[None, :, :, None] * acting[:, :, None, :]
    big[:, :, iring, :] = u
    big[:, :, iring + 1 : iring + r, :] = ring[: r - 1]
    if filtered:
        big[:, :, iest, :] = est[None]
    big[:, :, ii, :] = i_new
    big[:, :, idd, :] = d_new
    bw = np.zeros((c, s, n, 2))
    bw[:, :, :3, :] = batch.gamma[None, :, :, None] * acting_w[:, :, None, :]
    bw[:, :, iring, :] = u_w
    if filtered:
        bw[:, :, iest, :] = est_w
    bw[:, :, ii, :] = i_w[:, None, :]
    bw[:, :, idd, :] = d_w[:, None, :]
    return big, bw, u, np.ascontiguousarray(u_w)


def spectral_radius(
    rows: NDArray[np.float64], batch: ScenarioBatch, time_constant: float, *, angle: bool = True
) -> NDArray[np.float64]:
    """Largest |eigenvalue| (C, S) of each candidate's loop on each scenario (:func:`loop_batch`); >= 1 is unstable."""
    big = loop_batch(rows, batch, time_constant, angle=angle)[0]
    return np.asarray(np.abs(np.linalg.eigvals(big)).max(axis=-1), dtype=np.float64)


def command_noise_batch(
    rows: NDArray[np.float64], batch: ScenarioBatch, noise_var: tuple[float, float], time_constant: float, *, angle: bool = True
) -> NDArray[np.float64]:
    """Stationary RMS (C, S) [PWM] of the demand from white noises of variances ``noise_var`` ([rad^2], [rad^2/s^2]);
    ``inf`` where the loop is unstable (:func:`tuner.judge.command_noise.command_noise`, batched)."""
    a, b, cu, du = loop_batch(rows, batch, time_constant, angle=angle)
    w = np.diag(noise_var)
    p = lyapunov_sum(a, b @ w @ np.swapaxes(b, -1, -2))
    # an unstable candidate's sum diverges to inf/nan: expected (it is reported as inf below), not a warning to show
    with np.errstate(over="ignore", invalid="ignore"):
        var = np.einsum("csi,csij,csj->cs", cu, p, cu) + np.einsum("csi,ij,csj->cs", du, w, du)
    stable = np.abs(np.linalg.eigvals(a)).max(axis=-1) < 1.0
    return np.asarray(np.where(stable, np.sqrt(np.maximum(var, 0.0)), np.inf), dtype=np.float64)
