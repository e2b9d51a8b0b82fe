"""Gradient-based refinement of PID gains and the feedforward gain: step-response envelopes on every scenario, by IPOPT.

The formulation of step-response envelope optimisers: the unsaturated sampled loop of every
scenario is unrolled over the horizon as a CasADi graph (one discrete step, the same recursion as
:func:`runtime.laws.servo_step` and the evaluator, mapped over time and over scenarios), and the
requirements become envelope constraints on the trajectories, sharing one margin ``gamma`` that is
maximised::

    y/r - 1            <= overshoot (1 - gamma)          for all t          (overshoot ceiling)
    y/r                >= 0.9 + 0.1 gamma                on [T_r', T_s')    (rise: reached 90 % by T_r')
    |y/r - 1|          <= band (1 - gamma)               for t >= T_s'      (settling band)
    |u|                <= u_max (1 - gamma)              for all t          (no saturation)

with ``T_r' = T_r (1 - m)``, ``T_s' = T_s (1 - m)`` for a chosen time margin ``m``. Each
constraint is aggregated over time per scenario by a Kreisselmeier-Steinhauser smooth maximum, so
the problem has 4 constraints per scenario however long the horizon (the KS maximum is an upper
bound, so the envelope is conservative). Every constraint carries ``gamma``, so the problem is
feasible from any start: a negative ``gamma`` measures how far the envelope is violated. Because the clamp, the
aggregation and the fixed time margin make this an approximation of the judge, its result is only
a proposal: the caller re-judges it exactly with the batched evaluator.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from plant.rig import MAX_DELAY
from tuner.judge.evaluator import ScenarioBatch
from tuner.judge.spec import Requirements

__all__ = ["refine", "trajectories"]

_KS_RHO = 3000.0


def _step_function(sample_time: float, reference: float) -> ca.Function:
    """One sample of the closed loop: (z, p, c) -> (z_next, [y; u]).

    z = [x (3), past commands u[k-1..k-MAX_DELAY], I, D]; p = [kr, ky, ki, kd, tf];
    c = [phi (row-major 9), gamma (3), cy (3), cd (3), one-hot delay (MAX_DELAY + 1)].
    """
    m = MAX_DELAY
    z = ca.SX.sym("z", 3 + m + 2)
    p = ca.SX.sym("p", 5)
    c = ca.SX.sym("c", 18 + m + 1)
    x, past, integral, deriv = z[0:3], z[3 : 3 + m], z[3 + m], z[4 + m]
    kr, ky, ki, kd, tf = p[0], p[1], p[2], p[3], p[4]
    phi = ca.reshape(c[0:9], 3, 3).T
    gamma, cy, cd, sel = c[9:12], c[12:15], c[15:18], c[18 : 19 + m]
    y = ca.dot(cy, x)
    ydot = ca.dot(cd, x)
    a = tf / (tf + sample_time)
    deriv = a * deriv - (1 - a) * kd * ydot
    integral = integral + ki * sample_time * (reference - y)
    u = kr * reference - ky * y + integral + deriv
    applied = sel[0] * u + sum(sel[j] * past[j - 1] for j in range(1, m + 1))
    z_next = ca.vertcat(ca.mtimes(phi, x) + gamma * applied, u, past[0 : m - 1], integral, deriv)
    return ca.Function("loop_step", [z, p, c], [z_next, ca.vertcat(y, u)])


def _constants(batch: ScenarioBatch) -> NDArray[np.float64]:
    s = len(batch)
    c = np.zeros((18 + MAX_DELAY + 1, s))
    c[0:9] = batch.phi.reshape(s, 9).T
    c[9:12] = batch.gamma.T
    c[12:15] = batch.cy.T
    c[15:18] = batch.cd.T
    c[18 + batch.delay, np.arange(s)] = 1.0
    return c


def _responses(p: ca.MX, batch: ScenarioBatch, reference: float, horizon: float) -> tuple[ca.MX, ca.MX]:
    """``(y / r, u)``, each (N, S): the unsaturated loop of every scenario unrolled over the horizon, as functions of ``p``."""
    ts = batch.sample_time
    n = round(horizon / ts) + 1
    s = len(batch)
    step = _step_function(ts, reference)
    nz = step.size1_in(0)
    pp = ca.MX.sym("p", 5)
    cc = ca.MX.sym("c", step.size1_in(2))
    _, yu = step.mapaccum("horizon", n)(ca.DM.zeros(nz), ca.repmat(pp, 1, n), ca.repmat(cc, 1, n))
    one = ca.Function("response", [pp, cc], [yu]).expand()  # an SX graph: fast to evaluate and differentiate
    yu_all = one.map(s, "thread", 2)(p, ca.DM(_constants(batch)))
    return ca.reshape(yu_all[0, :], n, s) / reference, ca.reshape(yu_all[1, :], n, s)


def trajectories(
    row: NDArray[np.float64], batch: ScenarioBatch, reference: float, horizon: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The unrolled graph evaluated at the law row ``[kr, ky, ki, kd, tf, ...]``: ``(y, u)`` each (S, N), [rad], [PWM].

    What IPOPT differentiates, for checking against the evaluator (no clamp: the envelope has none).
    """
    y, u = _responses(ca.MX(ca.DM(np.asarray(row[:5], dtype=float))), batch, reference, horizon)
    values = ca.Function("trajectories", [], [y, u])()
    return np.array(values["o0"]).T * reference, np.array(values["o1"]).T


def _smooth_max(g: ca.MX) -> ca.MX:
    top = ca.mmax(g)
    return top + ca.log(ca.sum1(ca.exp(_KS_RHO * (g - top)))) / _KS_RHO


def refine(
    start: NDArray[np.float64],
    free: Sequence[tuple[int, ...]],
    lower: Sequence[float],
    upper: Sequence[float],
    batch: ScenarioBatch,
    req: Requirements,
    time_margin: float,
    max_iterations: int = 60,
) -> tuple[NDArray[np.float64], float, str]:
    """Maximise the shared envelope margin over the free law parameters.

    Parameters
    ----------
    start : canonical law row ``[kr, ky, ki, kd, tf, u_max]`` to start from (and to take fixed values from)
    free : for each decision variable, the canonical indices it sets (e.g. PID ``[(0, 1), (2,), (3,), (4,)]``)
    lower, upper : bounds of the decision variables
    batch : every scenario of the uncertainty set
    req : the axis's requirements
    time_margin : m, the relative margin kept on the rise and settling times

    Returns
    -------
    (row, gamma, status): the proposed canonical row, the envelope margin reached, IPOPT's status.
    """
    ts = batch.sample_time
    n = round(req.horizon / ts) + 1
    s = len(batch)
    # decision variables: the free law parameters and the shared margin gamma
    w = ca.MX.sym("w", len(free))
    gam = ca.MX.sym("gamma")
    params = [ca.MX(float(v)) for v in start[:5]]
    for j, idx in enumerate(free):
        for i in idx:
            params[i] = w[j]
    p = ca.vertcat(*params)
    # dynamics: one step mapped over the horizon, then over the scenarios
    y, u = _responses(p, batch, req.step, req.horizon)
    # constraints: the envelope, aggregated over time per scenario
    # a requirement without limit (inf) puts its envelope past the horizon: no rise window, no settling band
    k_rise = int(np.floor(min(req.rise_time * (1 - time_margin) / ts, n - 2)))
    k_settle = int(np.ceil(min(req.settling_time * (1 - time_margin) / ts, n - 1)))
    g = []
    for q in range(s):
        yq, uq = y[:, q], u[:, q]
        if np.isfinite(req.overshoot):
            g.append(_smooth_max(yq - 1) - req.overshoot / 100 * (1 - gam))
        if k_settle > k_rise:
            g.append(_smooth_max(0.9 - yq[k_rise:k_settle]) + 0.1 * gam)
        g.append(_smooth_max(ca.fabs(yq[k_settle:] - 1)) - req.settling_band * (1 - gam))
        g.append(_smooth_max(ca.fabs(uq)) / req.u_max - (1 - gam))
    # objective: the margin (ties are broken afterwards, by the exact judge)
    f = -gam
    # initial guess and solve
    x0 = [float(start[idx[0]]) for idx in free] + [0.0]
    solver = ca.nlpsol(
        "envelope", "ipopt", {"x": ca.vertcat(w, gam), "f": f, "g": ca.vertcat(*g)},
        {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": max_iterations, "ipopt.tol": 1e-6,
         "ipopt.hessian_approximation": "limited-memory"},
    )  # fmt: skip
    sol = solver(x0=x0, lbx=[*lower, -1.0], ubx=[*upper, 1.0], ubg=0.0)
    # post-process: write the solution back into a canonical row
    wopt = np.array(sol["x"]).ravel()
    row = np.array(start, dtype=float).copy()
    for j, idx in enumerate(free):
        for i in idx:
            row[i] = wopt[j]
    return row, float(wopt[-1]), str(solver.stats()["return_status"])
