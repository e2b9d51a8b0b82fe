"""The robust-ff law's closed loop from r as a linear system: the law without its clamp is linear in r (issue 23).

Every part of :mod:`runtime.robust_ff` is linear while ``|u| <= u_max``: the feedforward is an FIR filter on the
reference (``u_ff = h · [r[k] .. r[k-N]]``), the reference model and the observer are linear recursions, and the
command is ``u_ff - d̂ - K w``. So the law is a discrete LTI system from ``[r, y, ydot]`` to ``u`` whose state is
``[z (4), past (m), past_ff (m), refs (N + 1), x_ref (3)]``, and its step response scales with the step size. Its
matrices are read off :func:`runtime.robust_ff.robust_ff_step` itself, tick by tick on unit vectors (the function
is linear with no offset, so each column is exact to rounding): the law that runs is the law exported. Closed on a
sampled plant (ZOH, actuator lag, delay line) it is the loop the judge simulates, from ``r`` to ``[y, u]``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from plant.models import DiscretePlant
from runtime.robust_ff import RobustFfGains, RobustFfLaw, robust_ff_step

__all__ = ["robust_ff_closed_loop", "robust_ff_controller"]


def robust_ff_controller(
    gains: RobustFfGains, sample_time: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
    """``(A, B, C, D, states)`` of the unclamped law, inputs ``[r, y, ydot]`` [rad, rad/s], output ``u`` [PWM]."""
    law = RobustFfLaw(gains, sample_time)
    m = law.matrices
    mem, n = m.memory, law._taps.shape[0]
    sizes = {"z": 4, "past": mem, "past_ff": mem, "refs": n, "xr": 3}
    names = tuple(f"{k}{i}" for k, size in sizes.items() for i in range(size))
    total = len(names)

    def tick(state: NDArray[np.float64], r: float, y: float, ydot: float) -> tuple[float, NDArray[np.float64]]:
        parts, at = {}, 0
        for key, size in sizes.items():
            parts[key] = np.array(state[at : at + size], dtype=np.float64)
            at += size
        u, _ = robust_ff_step(
            m.k, m.gain, m.az, m.bz, m.cz, law._phi, law._gamma, m.model.delay, law._taps, math.inf, y, ydot, r,
            parts["z"], parts["past"], parts["past_ff"], parts["refs"], parts["xr"], np.zeros(4),
        )  # fmt: skip
        return float(u), np.concatenate([parts[k] for k in sizes])

    a, b = np.zeros((total, total)), np.zeros((total, 3))
    c, d = np.zeros((1, total)), np.zeros((1, 3))
    for i in range(total):
        unit = np.zeros(total)
        unit[i] = 1.0
        c[0, i], a[:, i] = tick(unit, 0.0, 0.0, 0.0)
    for j in range(3):
        inputs = [0.0, 0.0, 0.0]
        inputs[j] = 1.0
        d[0, j], b[:, j] = tick(np.zeros(total), *inputs)
    return a, b, c, d, names


def robust_ff_closed_loop(
    gains: RobustFfGains, plant: DiscretePlant
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
    """``(A, B, C, D, states)`` of the unclamped law on ``plant``: input ``r``, outputs ``[y, u]``.

    The plant's state is followed by its delay line ``u[k-1] .. u[k-D]`` (the plant takes the oldest), then the law's.
    """
    ac, bc, cc, dc, names = robust_ff_controller(gains, plant.sample_time)
    n, dl = plant.phi.shape[0], plant.delay
    npl = n + dl
    ap, bp = np.zeros((npl, npl)), np.zeros((npl, 1))
    ap[:n, :n] = plant.phi
    if dl == 0:
        bp[:n, 0] = plant.gamma
    else:
        ap[:n, n + dl - 1] = plant.gamma
        bp[n, 0] = 1.0
        for j in range(1, dl):
            ap[n + j, n + j - 1] = 1.0
    cm = np.zeros((2, npl))  # [y; ydot] = cm x: the plant has no feedthrough
    cm[0, :n], cm[1, :n] = plant.cy, plant.cd
    nc = ac.shape[0]
    dy, dr = dc[:, 1:], dc[:, :1]  # u = cc xc + dr r + dy cm x
    by, br = bc[:, 1:], bc[:, :1]
    a = np.zeros((npl + nc, npl + nc))
    a[:npl, :npl] = ap + bp @ dy @ cm
    a[:npl, npl:] = bp @ cc
    a[npl:, :npl] = by @ cm
    a[npl:, npl:] = ac
    b = np.vstack((bp @ dr, br))
    c = np.zeros((2, npl + nc))
    c[0, :n] = plant.cy
    c[1, :npl], c[1, npl:] = (dy @ cm)[0], cc[0]
    d = np.array([[0.0], dr[0]])
    states = (*(f"x{i}" for i in range(n)), *(f"u[k-{j}]" for j in range(1, dl + 1)), *names)
    return a, b, c, d, states
