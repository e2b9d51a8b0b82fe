"""Bulk zero-order-hold discretisation of drawn scenarios straight into the evaluator's arrays.

The same model as :func:`plant.models.augmented_state_space` and :func:`plant.models.discretise`
(controllable canonical plant states, then the actuator force/torque ``F``), built for a whole
chunk at once: ``scipy.linalg.expm`` on 10⁵ stacked 4x4 blocks takes seconds, the compiled
scaling-and-squaring Taylor series here a few milliseconds, with the same result to rounding.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from tuner.judge.evaluator import ScenarioBatch
from tuner.sweep.sampling import Draws, Space

__all__ = ["expm_batch", "scenario_batch"]

_TAYLOR = 18  # terms after scaling to norm <= 1/2: truncation below 1e-21, i.e. exact in float64


@numba.njit(cache=True)
def _expm(m: NDArray[np.float64], out: NDArray[np.float64], work: NDArray[np.float64]) -> None:
    """exp(m) into ``out``; ``work`` is scratch of the same shape (no allocation per matrix)."""
    n = m.shape[0]
    norm = 0.0
    for j in range(n):
        col = 0.0
        for i in range(n):
            col += abs(m[i, j])
        norm = max(norm, col)
    squarings = math.ceil(math.log2(norm / 0.5)) if norm > 0.5 else 0
    scale = 0.5**squarings
    # Horner form of sum_k x^k / k! with x = m * scale: e <- I + x e / k
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for k in range(_TAYLOR, 0, -1):
        c = scale / k
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for q in range(n):
                    acc += m[i, q] * out[q, j]
                work[i, j] = c * acc + (1.0 if i == j else 0.0)
        out[:, :] = work
    for _ in range(squarings):
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for q in range(n):
                    acc += out[i, q] * out[q, j]
                work[i, j] = acc
        out[:, :] = work


@numba.njit(cache=True, parallel=True)
def _expm_all(m: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    for i in numba.prange(m.shape[0]):
        _expm(m[i], out[i], np.empty_like(m[i]))


def expm_batch(m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matrix exponential of each of the stacked square matrices ``m`` (N, n, n)."""
    a = np.ascontiguousarray(m, dtype=np.float64)
    out = np.empty_like(a)
    _expm_all(a, out)
    return out


def scenario_batch(draws: Draws, space: Space, sample_time: float) -> ScenarioBatch:
    """Discretise every drawn scenario at ``sample_time`` [s] into a :class:`tuner.judge.evaluator.ScenarioBatch`.

    Each row equals ``scenario_batch([draws.scenario(j, space) for j ...], sample_time)`` of
    :mod:`tuner.judge.evaluator`; the loop over scenarios is replaced by array arithmetic.
    """
    s = len(draws)
    tf = space.plant
    n = tf.order
    num = np.zeros(n)
    num[n - len(tf.num) :] = tf.num
    den = np.array(tf.den[1:])  # a_{n-1} .. a_0 of the monic denominator
    inv_tau = 1.0 / draws.actuator_tau
    # Augmented continuous model with the input as an extra state: exp([[A, B], [0, 0]] Ts) = [[Phi, Gamma], [0, 1]].
    big = np.zeros((s, n + 2, n + 2))
    if n == 2:
        big[:, 0, 0] = -den[0] * draws.damping
        big[:, 0, 1] = -den[1] * draws.stiffness
        big[:, 1, 0] = 1.0
    else:
        big[:, 0, 0] = -den[0] * draws.stiffness
    big[:, 0, n] = 1.0
    big[:, n, n] = -inv_tau
    big[:, n, n + 1] = space.actuator.gain * draws.actuator_gain * inv_tau
    e = expm_batch(big * sample_time)
    phi = np.zeros((s, 3, 3))
    gamma = np.zeros((s, 3))
    cy = np.zeros((s, 3))
    phi[:, : n + 1, : n + 1] = e[:, : n + 1, : n + 1]
    gamma[:, : n + 1] = e[:, : n + 1, n + 1]
    cy[:, :n] = num[None, :] * draws.gain[:, None]
    cd = np.einsum("si,sij->sj", cy[:, : n + 1], big[:, : n + 1, : n + 1])
    cd_padded = np.zeros((s, 3))
    cd_padded[:, : n + 1] = cd
    return ScenarioBatch(phi, gamma, cy, cd_padded, draws.delay.astype(np.int64), sample_time)
