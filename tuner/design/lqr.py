"""Integral LQR (type-1 servo, paper §4.3, Fig. 15, Eq. 31-35): Q, R -> K, kI by the continuous Riccati equation.

The design model is the paper's: the axis plant with the actuator taken as its static gain (Eq. 26),
``x = [theta, theta_dot]`` (yaw: ``x = [r]``), augmented with the integral of the error,
``A~ = [[A, 0], [-C, 0]]``, ``B~ = [B; 0]``. ``u = -K~ e`` with ``K~ = [K, -kI]``.

Continuous, as the paper: the Riccati map is only the parameterisation of the gains the tuner
searches; every candidate is judged on the sampled 100 Hz loop with actuator lag and delay, and at
100 Hz (20-30x the loop bandwidth, §2.2) continuous and discrete Riccati gains differ by a few
per cent, which the search absorbs.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from plant.errors import InputError
from plant.models import TransferFunction

__all__ = ["design_model", "lqr_gains", "lqr_gains_batch"]


def design_model(
    plant: TransferFunction, actuator_gain: float, source: str = "rig"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Physical ``(A, B)`` of ``b0 / (s^2 + a1 s + a0)`` on x = [theta, theta_dot] (or ``b0/(s + a0)`` on x = [r]).

    With the paper's Table 1 model and the 0.03 actuator gain this is A = [[0, 1], [-15.3, -2.66]],
    B = [0; 1.908]. (The paper's Eq. 30 prints A with the two coefficients swapped and B = [0; 1];
    its gains K = [33.1, 7.9], kI = 50 come from the physical A and B used here.)
    """
    if len(plant.num) != 1:
        raise InputError(source, "models.num", list(plant.num), "a constant numerator for an LQR design on [theta, theta_dot]")
    b = plant.num[0] * actuator_gain
    if plant.order == 2:
        return np.array([[0.0, 1.0], [-plant.den[2], -plant.den[1]]]), np.array([[0.0], [b]])
    return np.array([[-plant.den[1]]]), np.array([[b]])


def _augmented(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = a.shape[0]
    at = np.zeros((n + 1, n + 1))
    at[:n, :n] = a
    at[n, 0] = -1.0  # xi_dot = r - y, y = x[0]
    bt = np.vstack([b, [[0.0]]])
    return at, bt


def lqr_gains(a: NDArray[np.float64], b: NDArray[np.float64], q: ArrayLike, r: float) -> tuple[tuple[float, ...], float]:
    """``(K, kI)`` minimising ∫ e'Qe + R u² for the augmented system; ``q`` is the diagonal of Q."""
    at, bt = _augmented(a, b)
    qm = np.diag(np.asarray(q, dtype=float))
    p = scipy.linalg.solve_continuous_are(at, bt, qm, np.array([[r]]))
    k = (bt.T @ p / r).ravel()
    return tuple(float(v) for v in k[:-1]), float(-k[-1])


def lqr_gains_batch(
    a: NDArray[np.float64], b: NDArray[np.float64], q: NDArray[np.float64], r: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Rows ``[K..., kI]`` for each row of ``q`` (M, n+1, the diagonals of Q) and entry of ``r`` (M,).

    Solved for all rows at once through the stable invariant subspace of the Hamiltonian
    ``[[A, -B B'/R], [-Q, -A']]`` (batched eigen-decomposition), which is what a Riccati solver
    does for one; rows where that subspace is ill-defined are NaN.
    """
    at, bt = _augmented(a, b)
    n = at.shape[0]
    m = q.shape[0]
    h = np.zeros((m, 2 * n, 2 * n))
    h[:, :n, :n] = at
    h[:, :n, n:] = -(bt @ bt.T)[None, :, :] / r[:, None, None]
    h[:, n:, :n] = -q[:, :, None] * np.eye(n)[None, :, :]
    h[:, n:, n:] = -at.T
    w, v = np.linalg.eig(h)
    order = np.argsort(w.real, axis=1)[:, :n]
    stable = np.take_along_axis(v, order[:, None, :], axis=2)
    x1, x2 = stable[:, :n, :], stable[:, n:, :]
    with np.errstate(all="ignore"):
        try:
            p = np.real(x2 @ np.linalg.inv(x1))
        except np.linalg.LinAlgError:
            p = np.stack([np.real(x2[i] @ np.linalg.pinv(x1[i])) for i in range(m)])
    k = (bt.T[None, :, :] @ p)[:, 0, :] / r[:, None]
    ok = np.take_along_axis(w.real, order, axis=1).max(axis=1) < 0
    k[~ok] = np.nan
    k[:, -1] *= -1.0
    return np.asarray(k, dtype=np.float64)
