"""An independent formulation of the documented MPC law (:mod:`runtime.mpc_model`'s docstring), in cvxpy, for tests.

Built from the documented equations only, not from quadtune's matrices: the observer's Kalman gain
from its own DARE, the Riccati terminal cost from its own DARE, and the QP non-condensed (the
states are variables, the dynamics constraints), solved by Clarabel. Takes the numbers a gain file
records (model matrices, weights, horizon, noise levels, u_max) as plain arrays and floats.
"""

from __future__ import annotations

from collections.abc import Mapping

import cvxpy as cp
import numpy as np
import scipy.linalg

from plant.uncertainty import Scenario

__all__ = ["cvxpy_commands"]


def cvxpy_commands(
    phi: np.ndarray, gamma: np.ndarray, cy: np.ndarray, cd: np.ndarray, weights: Mapping[str, float], horizon: int,
    u_max: float, r: float, scenario: Scenario, sample_time: float, ticks: int,
) -> np.ndarray:  # fmt: skip
    """Commands [PWM] of the documented law (prediction delay of one sample) in the sampled loop on ``scenario``, from rest."""
    t = weights
    # observer on z = [x; d] (module docstring of runtime.mpc_model)
    az = np.block([[phi, gamma[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    bz = np.append(gamma, 0.0)
    cz = np.vstack([np.append(cy, 0.0), np.append(cd, 0.0)])
    g = np.zeros((4, 2))
    g[:3, 0], g[3, 1] = gamma, 1.0
    qn = g @ np.diag([t["sigma_u"] ** 2, t["sigma_d"] ** 2]) @ g.T + 1e-12 * np.eye(4)
    rn = np.diag([t["sigma_y"] ** 2, t["sigma_ydot"] ** 2])
    pz = scipy.linalg.solve_discrete_are(az.T, cz.T, qn, rn)
    gain = pz @ cz.T @ np.linalg.inv(cz @ pz @ cz.T + rn)
    # prediction model in absolute variables: plant state x, the one-sample delayed input b, and the estimated
    # input disturbance d held over the horizon (offset-free: it moves the steady state the cost aims at)
    xs_unit = np.linalg.solve(np.eye(3) - phi, gamma)
    dc = cy @ xs_unit
    a = np.zeros((4, 4))
    a[:3, :3], a[:3, 3] = phi, gamma
    b = np.array([0.0, 0.0, 0.0, 1.0])
    cw = np.zeros((2, 4))
    cw[0, :3], cw[1, :3] = cy, cd
    q = cw.T @ np.diag([t["q_y"], t["q_v"]]) @ cw + t["r_du"] * np.outer(b, b)
    p = scipy.linalg.solve_discrete_are(a, b[:, None], q, np.array([[t["r_u"] + t["r_du"]]]), s=-t["r_du"] * b[:, None])
    n = horizon
    w0 = cp.Parameter(4)
    ws = cp.Parameter(4)
    us_ = cp.Parameter()
    dh = cp.Parameter()  # the disturbance estimate, acting with the input in the prediction (x+ = Phi x + Gamma (u + d))
    ed = np.append(gamma, 0.0)
    w = cp.Variable((4, n + 1))
    u = cp.Variable(n)
    # the terminal cost as |L^T (w_N - w_s)|^2 with P = L L^T: quad_form of an argument that holds a parameter is not
    # DPP for a QP solver, and cvxpy would then compile the problem anew on every tick
    cost = cp.sum_squares(np.linalg.cholesky(p).T @ (w[:, n] - ws))
    cons = [w[:, 0] == w0, cp.abs(u) <= u_max]
    for i in range(n):
        dw = w[:, i] - ws
        cost += t["q_y"] * cp.square(cw[0] @ dw) + t["q_v"] * cp.square(cw[1] @ dw)
        cost += t["r_u"] * cp.square(u[i] - us_) + t["r_du"] * cp.square(u[i] - w[3, i])
        cons.append(w[:, i + 1] == a @ w[:, i] + b * u[i] + ed * dh)
    problem = cp.Problem(cp.Minimize(cost / t["q_y"]), cons)  # scaled: Clarabel is inaccurate on a cost of 1e4 PWM^2/rad^2
    d = scenario.discrete(sample_time)
    x = np.zeros(d.phi.shape[0])
    z = np.zeros(4)
    past = 0.0
    out = np.empty(ticks)
    for k in range(ticks):
        zc = z + gain @ (np.array([d.cy @ x, d.cd @ x]) - cz @ z)
        u_s = r / dc - zc[3]
        w0.value = np.append(zc[:3], past)
        ws.value = np.append(xs_unit * r / dc, u_s)
        us_.value = u_s
        dh.value = zc[3]
        problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        out[k] = float(np.clip(u.value[0], -u_max, u_max))
        z = az @ zc + bz * past
        past = out[k]
        x = d.phi @ x + d.gamma * (out[k - d.delay] if k >= d.delay else 0.0)
    return out
