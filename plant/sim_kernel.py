"""The rig simulator's step compiled: :func:`plant.simulator.advance` for a batch of rigs, by numba, without the GIL.

:mod:`plant.simulator` is the reference: its :func:`~plant.simulator.dynamics` and
:func:`~plant.simulator.rk4` in numpy, readable and broadcasting over any batch shape. Stepped in
numpy a batch pays some 50 array calls per evaluation of the dynamics, 8 evaluations per 10 ms sample
(two RK4 sub-steps), whatever its size: a thousand scenarios a second in a sweep, and a few hundred
microseconds per tick for the one rig of :class:`runtime.backends.sim_rig.SimRig`. Here the same
equations (Eq. 3 with coupling, the ZYX kinematics, the motor lags of Eq. 21-23, the 0..180 PWM clamp)
and the same classical RK4 with the commands held run per rig in compiled code: :func:`advance` has
:func:`plant.simulator.advance`'s signature and result (a test compares them to 1e-9 on seeded states,
commands and parameters); the sweep's nonlinear path and the simulated rig both call it.

It runs on the calling thread and releases the GIL (``nogil``): the sweep flies pieces of a batch on threads of
its own (:mod:`tuner.sweep.nonlinear`). A numba ``prange`` per step was 8 times slower on a loaded machine: the
OpenMP threads spin at the end of each of the thousand short parallel regions of a flight.

The parameters are packed once per batch into a (S, :data:`PARAMS`) table (:func:`packed`), a column per
:class:`plant.simulator.SimParams` field in its order, with ``R sin(alpha)`` and ``R cos(alpha)`` appended.
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
from numpy.typing import NDArray

from plant.simulator import NX, PWM_MAX, SimParams

__all__ = ["FIELDS", "PARAMS", "advance", "advance_packed", "packed"]

FloatArray = NDArray[np.float64]

FIELDS = tuple(f.name for f in dataclasses.fields(SimParams))
"""The packed table's first columns: :class:`plant.simulator.SimParams`' fields, in order."""
PARAMS = len(FIELDS) + 2
"""Columns of the packed table: the fields, then ``R sin(alpha)`` and ``R cos(alpha)`` (the arms of the torques)."""


(_IX, _IY, _IZ, _BX, _BY, _BZ, _KX, _KY, _ARM, _ANGLE, _KF, _TF, _KQ, _TQ, _G, _HOVER, _DX, _DY, _DZ, _RS, _RC) = range(PARAMS)


def packed(params: SimParams, rigs: int) -> FloatArray:
    """``params`` (floats or arrays of shape (rigs,)) as the (rigs, :data:`PARAMS`) table the kernel reads."""
    out = np.empty((rigs, PARAMS))
    for j, name in enumerate(FIELDS):
        out[:, j] = np.broadcast_to(np.asarray(getattr(params, name), dtype=np.float64), (rigs,))
    out[:, _RS] = out[:, _ARM] * np.sin(out[:, _ANGLE])
    out[:, _RC] = out[:, _ARM] * np.cos(out[:, _ANGLE])
    return out


@numba.njit(cache=True, inline="always")
def _dynamics(x: FloatArray, dev: FloatArray, p: FloatArray, dx: FloatArray) -> None:
    """``dx/dt`` of one rig into ``dx`` (:func:`plant.simulator.dynamics`); ``dev``: the clamped commands less hover."""
    phi, theta = x[0], x[1]
    pr, q, r = x[3], x[4], x[5]
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    s_theta, c_theta = math.sin(theta), math.cos(theta)
    ix, iy, iz = p[_IX], p[_IY], p[_IZ]
    torque_l = p[_RS] * (x[7] + x[8] - x[6] - x[9]) - p[_BX] * pr - p[_KX] * s_phi * c_theta + p[_DX]
    torque_m = p[_RC] * (x[6] + x[7] - x[8] - x[9]) - p[_BY] * q - p[_KY] * s_theta + p[_DY]
    torque_n = x[10] - x[11] + x[12] - x[13] - p[_BZ] * r + p[_DZ]
    turn = q * s_phi + r * c_phi
    dx[0] = pr + turn * s_theta / c_theta
    dx[1] = q * c_phi - r * s_phi
    dx[2] = turn / c_theta
    dx[3] = ((iy - iz) * q * r + torque_l) / ix
    dx[4] = ((iz - ix) * pr * r + torque_m) / iy
    dx[5] = ((ix - iy) * pr * q + torque_n) / iz
    kq = p[_KQ] / 4.0
    for i in range(4):
        dx[6 + i] = (p[_KF] * dev[i] - x[6 + i]) / p[_TF]
        dx[10 + i] = (kq * dev[i] - x[10 + i]) / p[_TQ]


@numba.njit(cache=True)
def _advance_one(x: FloatArray, u: FloatArray, p: FloatArray, steps: int, h: float, out: FloatArray) -> None:
    """``steps`` RK4 steps of ``h`` [s] of one rig from ``x`` with the commands ``u`` held, into ``out``."""
    _advance_in(x, u, p, steps, h, out, np.empty((6, NX)))


@numba.njit(cache=True)
def _advance_in(x: FloatArray, u: FloatArray, p: FloatArray, steps: int, h: float, out: FloatArray, work: FloatArray) -> None:
    """:func:`_advance_one` with its scratch ``work`` (6, NX) given (a flight reuses it from sample to sample)."""
    dev = work[5]
    for i in range(4):
        dev[i] = min(max(u[i], 0.0), PWM_MAX) - p[_HOVER]
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    for i in range(NX):
        out[i] = x[i]
    half = h / 2
    sixth = h / 6
    for _ in range(steps):
        _dynamics(out, dev, p, k1)
        for i in range(NX):
            xt[i] = out[i] + half * k1[i]
        _dynamics(xt, dev, p, k2)
        for i in range(NX):
            xt[i] = out[i] + half * k2[i]
        _dynamics(xt, dev, p, k3)
        for i in range(NX):
            xt[i] = out[i] + h * k3[i]
        _dynamics(xt, dev, p, k4)
        for i in range(NX):
            out[i] = out[i] + sixth * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@numba.njit(cache=True, nogil=True)
def _advance_serial(x: FloatArray, u: FloatArray, p: FloatArray, steps: int, h: float, out: FloatArray) -> None:
    work = np.empty((6, NX))
    for s in range(x.shape[0]):
        _advance_in(x[s], u[s], p[s], steps, h, out[s], work)


def _substeps(dt: float, substep: float) -> tuple[int, float]:
    """The whole sub-steps no longer than ``substep`` that make ``dt``, as :func:`plant.simulator.advance` cuts it."""
    n = max(1, math.ceil(dt / substep - 1e-9))
    return n, dt / n


def advance_packed(x: FloatArray, u: FloatArray, table: FloatArray, dt: float, substep: float = 0.005) -> FloatArray:
    """:func:`advance` on rigs already packed: ``x`` (S, NX), ``u`` (S, 4), ``table`` (S, PARAMS) from :func:`packed`."""
    steps, h = _substeps(dt, substep)
    x = np.ascontiguousarray(x, dtype=np.float64)
    u = np.ascontiguousarray(u, dtype=np.float64)
    out = np.empty_like(x)
    _advance_serial(x, u, table, steps, h, out)
    return out


def advance(x: FloatArray, u: FloatArray, params: SimParams, dt: float, substep: float = 0.005) -> FloatArray:
    """:func:`plant.simulator.advance`, compiled: the state after ``dt`` [s] with the commands ``u`` [PWM] held.

    ``x`` (..., NX), ``u`` (..., 4) and the fields of ``params`` (floats or arrays of the batch shape) broadcast as there.
    """
    shape = np.broadcast_shapes(np.shape(x)[:-1], np.shape(u)[:-1], *(np.shape(getattr(params, f)) for f in FIELDS))
    rigs = math.prod(shape)
    xs = np.broadcast_to(np.asarray(x, dtype=np.float64), (*shape, NX)).reshape(rigs, NX)
    us = np.broadcast_to(np.asarray(u, dtype=np.float64), (*shape, 4)).reshape(rigs, 4)
    fields = {f: np.broadcast_to(np.asarray(getattr(params, f), dtype=np.float64), shape).reshape(rigs) for f in FIELDS}
    table = packed(SimParams(**fields), rigs)
    return advance_packed(xs, us, table, dt, substep).reshape(*shape, NX)
