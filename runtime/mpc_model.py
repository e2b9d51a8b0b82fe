"""The offset-free MPC's matrices, built once from the prediction model, the weights, the horizon and the observer noise.

Prediction model (one axis, nominal identified model Eq. 15 pitch/roll or Eq. 20 yaw rate, with the
actuator lag of Eq. 22-23 as a state, ZOH at Ts; :func:`plant.models.discretise`)::

    x[k+1] = Phi x[k] + Gamma (u[k-D] + d[k]),    d[k+1] = d[k]          (input disturbance, offset-free)
    y[k] = Cy x[k] [rad],   ydot[k] = Cd x[k] [rad/s]

``D`` is the computational delay in samples (one on the rig): the command computed at tick k acts
from tick k+D. The D past commands are states of the MPC, ``b = [u[k-1], ..., u[k-m]]``, ``m = max(D, 1)``
(with D = 0 the one past command is kept only for the rate-of-change weight).

Target calculation (steady state for the reference r and the disturbance estimate d̂)::

    G = Cy (I - Phi)^-1 Gamma                (DC gain of the model, PWM -> rad)
    u_s = r / G - d̂,    x_s = (I - Phi)^-1 Gamma r / G,    b_s = u_s

Deviation state ``w = [x - x_s; b - u_s]`` (n_w = 3 + m) and input ``v = u - u_s``; ``d`` cancels
from the deviation dynamics ``w+ = A w + B v``. Stage cost and terminal cost::

    l(w, v) = q_y (y - r)^2 + q_v ydot^2 + r_u (u - u_s)^2 + r_du (u[k] - u[k-1])^2
            = w' Q w + R v^2 + 2 w' S v,   Q = Cw' diag(q_y, q_v) Cw + r_du e1 e1',  R = r_u + r_du,  S = -r_du e1
    V_f(w) = w' P w,    P from the discrete Riccati equation of (A, B, Q, R, S)  (so the
             unconstrained MPC is the LQR  v = -K w)

with ``e1`` picking ``u[k-1]`` from ``w``. The condensed QP in the N inputs ``V = [v_0 .. v_{N-1}]``::

    minimise  1/2 V' H2 V + (F w_0)' V      subject to  -u_max - u_s <= v_i <= u_max - u_s
    W = Sx w_0 + Su V (W = [w_0 .. w_N]),  H2 = 2 (Su' Qb Su + Rb + Su' Sb + Sb' Su),  F = 2 (Su' Qb + Sb') Sx

``Qb = blkdiag(Q, .., Q, P)`` (N+1 blocks), ``Rb = R I_N``, ``Sb`` holds S on its first N diagonal
blocks. Only the first input is applied: ``u = u_s + v_0``.

Observer: a steady-state Kalman filter (predictor-corrector) on ``z = [x; d]`` with the measurement
``m = [y; ydot]`` (complementary-filter angle and gyro rate) and the known delayed input::

    z[k|k]   = z[k|k-1] + L (m[k] - Cz z[k|k-1])
    z[k+1|k] = Az z[k|k] + Bz u[k-D]
    process noise: sigma_u on the input (Gamma sigma_u on x), sigma_d on d's random walk; measurement
    noise sigma_y [rad], sigma_ydot [rad/s];  L = P Cz' (Cz P Cz' + Rn)^-1, P the a-priori DARE solution.

All arithmetic here is numpy/scipy; nothing of it runs per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.errors import InputError

__all__ = ["MAX_HORIZON", "PROCESS_NOISE_FLOOR", "MpcMatrices", "MpcModel", "MpcTuning", "build"]

FloatArray = NDArray[np.float64]

PROCESS_NOISE_FLOOR = 1e-12
"""Added to every diagonal entry of the observer's process-noise covariance: a state the noise does not reach (the
padding of a first-order axis) gets this floor so that the Kalman filter's Riccati equation is well posed."""

MAX_HORIZON = 200
"""Longest horizon [samples] the law accepts: 2 s at 100 Hz; the condensed QP grows as N^2."""


@dataclass(frozen=True)
class MpcModel:
    """The ZOH prediction model (see module docstring): ``phi`` (3, 3), ``gamma`` (3,), ``cy`` (3,), ``cd`` (3,).

    A first-order (yaw-rate) axis is padded to three states as :mod:`plant.models` gives it (2 states,
    padded here with a decoupled zero state). ``delay`` D [samples]; ``sample_time`` [s].
    """

    phi: FloatArray
    gamma: FloatArray
    cy: FloatArray
    cd: FloatArray
    delay: int
    sample_time: float


@dataclass(frozen=True)
class MpcTuning:
    """What the search chooses: the weights, the horizon and the observer's noise levels.

    q_y [PWM^2/rad^2] on (y - r)^2, q_v [PWM^2 s^2/rad^2] on ydot^2, r_u [1] on (u - u_s)^2, r_du [1] on
    (Δu)^2; horizon N [samples]; sigma_y [rad], sigma_ydot [rad/s] measurement noise, sigma_u [PWM]
    input process noise, sigma_d [PWM] disturbance random walk per sample.
    """

    q_y: float
    q_v: float
    r_u: float
    r_du: float
    horizon: int
    sigma_y: float
    sigma_ydot: float
    sigma_u: float
    sigma_d: float


@dataclass(frozen=True)
class MpcMatrices:
    """Everything the law computes per tick with, built by :func:`build` (shapes with n_w = 3 + m, N = horizon)."""

    model: MpcModel
    tuning: MpcTuning
    u_max: float  #: [PWM]
    a: FloatArray  #: (n_w, n_w) deviation dynamics
    b: FloatArray  #: (n_w,)
    p: FloatArray  #: (n_w, n_w) Riccati terminal weight
    k: FloatArray  #: (n_w,) LQR gain, v = -k w
    h2: FloatArray  #: (N, N) QP Hessian (OSQP's P)
    f: FloatArray  #: (N, n_w) QP gradient map, q = f w_0
    xs_unit: FloatArray  #: (3,) x_s per unit reference
    inv_gain: float  #: 1 / G [PWM/rad]
    az: FloatArray  #: (4, 4) observer model on z = [x; d]
    bz: FloatArray  #: (4,)
    cz: FloatArray  #: (2, 4)
    gain: FloatArray  #: (4, 2) steady-state Kalman gain L

    @property
    def horizon(self) -> int:
        """N [samples]."""
        return self.tuning.horizon

    @property
    def memory(self) -> int:
        """m = max(D, 1), the past commands kept in the state."""
        return max(self.model.delay, 1)


def _array(value: object, shape: tuple[int, ...], source: str, field: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise InputError(source, field, f"shape {arr.shape}", f"an array of shape {shape}")
    if not np.isfinite(arr).all():
        raise InputError(source, field, "non-finite entries", "finite numbers")
    return arr


def _weight(value: float, source: str, field: str, *, positive: bool) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value)) or value < 0 or (positive and value <= 0):
        raise InputError(source, field, value, "a positive finite weight" if positive else "a finite weight >= 0")
    return float(value)


def validated(
    model: MpcModel, tuning: MpcTuning, u_max: float, sample_time: float, source: str = "mpc"
) -> tuple[MpcModel, MpcTuning]:
    """The model and tuning, checked; a bad one is an :class:`InputError` naming the field.

    ``sample_time`` is the loop's Ts [s]: a model sampled at another rate is refused.
    """
    phi = _array(model.phi, (3, 3), source, "model.phi")
    gamma = _array(model.gamma, (3,), source, "model.gamma")
    cy = _array(model.cy, (3,), source, "model.cy")
    cd = _array(model.cd, (3,), source, "model.cd")
    if isinstance(model.delay, bool) or not isinstance(model.delay, int | np.integer) or not 0 <= model.delay <= 4:
        raise InputError(source, "model.delay", model.delay, "an integer delay in 0..4 samples")
    if not (math.isfinite(model.sample_time) and abs(model.sample_time - sample_time) <= 1e-12 * sample_time):
        raise InputError(source, "model.sample_time", model.sample_time, f"the loop's sample time {sample_time:g} s")
    h = tuning.horizon
    if isinstance(h, bool) or not isinstance(h, int | np.integer) or not 1 <= h <= MAX_HORIZON:
        raise InputError(source, "tuning.horizon", h, f"an integer horizon in 1..{MAX_HORIZON} samples")
    for name in ("q_y", "q_v", "r_du"):
        _weight(getattr(tuning, name), source, f"tuning.{name}", positive=False)
    _weight(tuning.r_u, source, "tuning.r_u", positive=True)
    for name in ("sigma_y", "sigma_ydot"):
        _weight(getattr(tuning, name), source, f"tuning.{name}", positive=True)
    for name in ("sigma_u", "sigma_d"):
        _weight(getattr(tuning, name), source, f"tuning.{name}", positive=True)
    if tuning.q_y <= 0:
        raise InputError(source, "tuning.q_y", tuning.q_y, "a positive weight on (y - r)^2 (else nothing is tracked)")
    if not (isinstance(u_max, int | float) and math.isfinite(u_max) and u_max > 0):
        raise InputError(source, "u_max", u_max, "a positive command limit [PWM]")
    eye = np.eye(3)
    if abs(np.linalg.det(eye - phi)) < 1e-14:
        raise InputError(source, "model.phi", "an integrator (Phi has an eigenvalue 1)", "a model with a finite DC gain")
    dc = float(cy @ np.linalg.solve(eye - phi, gamma))
    if abs(dc) < 1e-12:
        raise InputError(source, "model.cy", cy.tolist(), "an output with a non-zero DC gain")
    return MpcModel(phi, gamma, cy, cd, int(model.delay), float(model.sample_time)), tuning


def build(model: MpcModel, tuning: MpcTuning, u_max: float, sample_time: float, source: str = "mpc") -> MpcMatrices:
    """Validate and build the law's matrices (module docstring); ``sample_time`` is the loop's Ts [s]."""
    model, tuning = validated(model, tuning, u_max, sample_time, source)
    d, m, n = model.delay, max(model.delay, 1), tuning.horizon
    nw = 3 + m
    # deviation dynamics w = [x; b_1..b_m]
    a = np.zeros((nw, nw))
    b = np.zeros(nw)
    a[:3, :3] = model.phi
    if d == 0:
        b[:3] = model.gamma
    else:
        a[:3, 3 + d - 1] = model.gamma
    b[3] = 1.0
    for i in range(1, m):
        a[3 + i, 3 + i - 1] = 1.0
    cw = np.zeros((2, nw))
    cw[0, :3] = model.cy
    cw[1, :3] = model.cd
    e1 = np.zeros(nw)
    e1[3] = 1.0
    q = cw.T @ np.diag([tuning.q_y, tuning.q_v]) @ cw + tuning.r_du * np.outer(e1, e1)
    r = tuning.r_u + tuning.r_du
    s = -tuning.r_du * e1
    try:
        p = scipy.linalg.solve_discrete_are(a, b[:, None], q, np.array([[r]]), s=s[:, None])
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise InputError(
            source, "tuning", "weights without a stabilising Riccati solution", f"detectable weights ({exc})"
        ) from None
    p = 0.5 * (p + p.T)
    k = (b @ p @ a + s) / (r + b @ p @ b)
    # condensed prediction W = Sx w0 + Su V
    sx = np.zeros(((n + 1) * nw, nw))
    su = np.zeros(((n + 1) * nw, n))
    power = np.eye(nw)
    for i in range(n + 1):
        sx[i * nw : (i + 1) * nw] = power
        power = a @ power
    ab = np.empty((n, nw))  # A^k b, k = 0 .. n - 1: the Toeplitz blocks of Su
    ab[0] = b
    for i in range(1, n):
        ab[i] = a @ ab[i - 1]
    for i in range(1, n + 1):
        for j in range(i):
            su[i * nw : (i + 1) * nw, j] = ab[i - 1 - j]
    qb = scipy.linalg.block_diag(*([q] * n), p)
    sb = np.zeros(((n + 1) * nw, n))
    for i in range(n):
        sb[i * nw : (i + 1) * nw, i] = s
    h2 = 2.0 * (su.T @ qb @ su + r * np.eye(n) + su.T @ sb + sb.T @ su)
    h2 = 0.5 * (h2 + h2.T)
    f = 2.0 * (su.T @ qb + sb.T) @ sx
    steady = np.linalg.solve(np.eye(3) - model.phi, model.gamma)
    dc = float(model.cy @ steady)
    xs_unit = np.asarray(steady / dc, dtype=np.float64)
    az, bz, cz, gain = _observer(model, tuning, source)
    return MpcMatrices(model, tuning, float(u_max), a, b, p, k, h2, f, xs_unit, 1.0 / dc, az, bz, cz, gain)


def _observer(model: MpcModel, tuning: MpcTuning, source: str) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Steady-state Kalman filter on z = [x; d] (module docstring): ``(Az, Bz, Cz, L)``."""
    az = np.eye(4)
    az[:3, :3] = model.phi
    az[:3, 3] = model.gamma
    bz = np.zeros(4)
    bz[:3] = model.gamma
    cz = np.zeros((2, 4))
    cz[0, :3] = model.cy
    cz[1, :3] = model.cd
    g = np.zeros((4, 2))
    g[:3, 0] = model.gamma
    g[3, 1] = 1.0
    qn = g @ np.diag([tuning.sigma_u**2, tuning.sigma_d**2]) @ g.T
    qn = qn + PROCESS_NOISE_FLOOR * np.eye(4)
    rn = np.diag([tuning.sigma_y**2, tuning.sigma_ydot**2])
    try:
        p = scipy.linalg.solve_discrete_are(az.T, cz.T, qn, rn)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise InputError(
            source, "tuning", "observer noise levels without a Kalman solution", f"positive noise levels ({exc})"
        ) from None
    gain = p @ cz.T @ np.linalg.inv(cz @ p @ cz.T + rn)
    return az, bz, cz, gain
