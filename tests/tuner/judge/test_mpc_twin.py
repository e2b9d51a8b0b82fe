"""The MPC's batched twin against OSQP and the runtime law, and the law against an independent cvxpy formulation.

- the exact box-QP solver agrees with OSQP (eps 1e-9, polished) to 1e-6 on every QP of a test set:
  the QPs the runtime law met on closed-loop runs of several scenarios, and random ones;
- the twin's closed-loop commands agree with :class:`runtime.mpc.MpcLaw` (OSQP, no time limit) to 1e-6;
- a re-simulation that builds the MPC in cvxpy from the documented equations (non-condensed: the
  states are variables, the dynamics constraints) gives the runtime law's commands to 1e-6.
"""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse

from mpc_reference import cvxpy_commands
from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.mpc import MpcLaw
from runtime.mpc_model import MpcTuning, build
from tuner.judge.evaluator import scenario_batch
from tuner.judge.mpc_qp import box_qp
from tuner.judge.mpc_twin import evaluate_mpc, prediction_model

RIG = load_rig()
TS = RIG.sample_time
U_MAX = RIG.u_max
R = np.radians(10.0)
MODEL = prediction_model(RIG, "pitch")
TUNING = MpcTuning(q_y=1e4, q_v=50.0, r_u=0.01, r_du=1e-3, horizon=30, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=5.0, sigma_d=0.1)
PITCH = scenarios(RIG, "pitch")
CASES = [PITCH[i] for i in (0, 2, 3, 20, 41, 64)]  # nominal; vertices with delay 0 and 1, tau 0.05 and 0.15, both models
NO_TIME_LIMIT = {"time_limit": 1e10, "max_iter": 20000}


def run(law: MpcLaw, scenario: Scenario, ticks: int, record: list[tuple[np.ndarray, float, float]] | None = None) -> np.ndarray:
    """Commands of the sampled loop under ``law``; ``record`` collects each tick's QP (q, lo, hi)."""
    d = scenario.discrete(TS)
    x = np.zeros(d.phi.shape[0])
    us = np.empty(ticks)
    m = law.matrices
    for k in range(ticks):
        y, ydot = float(d.cy @ x), float(d.cd @ x)
        if record is not None:  # the QP this tick will solve, from the law's state before the step
            st = law._state
            z = st.z + m.gain @ (np.array([y, ydot]) - m.cz @ st.z)
            u_s = R * m.inv_gain - z[3]
            w0 = np.concatenate((z[:3] - m.xs_unit * R, st.past - u_s))
            record.append((m.f @ w0, -U_MAX - u_s, U_MAX - u_s))
        us[k] = law.step(y, ydot, R).u
        x = d.phi @ x + d.gamma * (us[k - d.delay] if k >= d.delay else 0.0)
    return us


def test_box_qp_agrees_with_osqp_on_every_step_of_a_test_set() -> None:
    m = build(MODEL, TUNING, U_MAX, TS)
    n = m.horizon
    qps: list[tuple[np.ndarray, float, float]] = []
    for sc in CASES:
        run(MpcLaw(MODEL, TUNING, U_MAX, TS, settings=NO_TIME_LIMIT), sc, 150, qps)
    rng = np.random.default_rng(7)
    for _ in range(100):
        w0 = np.concatenate((rng.normal(size=3) * 0.3, rng.normal(size=1) * 30.0))
        u_s = rng.uniform(-20.0, 20.0)
        qps.append((m.f @ w0, -U_MAX - u_s, U_MAX - u_s))
    solver = osqp.OSQP()
    solver.setup(
        scipy.sparse.csc_matrix(np.triu(m.h2)), np.zeros(n), scipy.sparse.identity(n, format="csc"), -np.ones(n), np.ones(n),
        eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=100000, verbose=False,
    )  # fmt: skip
    hinv = np.linalg.inv(m.h2)
    constrained = 0
    for q, lo, hi in qps:
        v = np.empty(n)
        iterations = box_qp(m.h2, hinv, q, n, lo, hi, v)
        assert iterations >= 0
        constrained += iterations > 0
        solver.update(q=q, l=np.full(n, lo), u=np.full(n, hi))
        res = solver.solve(raise_error=False)
        assert res.info.status == "solved"
        assert np.abs(res.x - v).max() < 1e-6
    assert constrained > 100  # the set holds constrained QPs, not only interior ones


def test_the_twin_gives_the_runtime_laws_commands() -> None:
    ticks = 500
    ev = evaluate_mpc([build(MODEL, TUNING, U_MAX, TS)], scenario_batch(CASES, TS), R, (ticks - 1) * TS, trajectories=True)
    assert ev.u is not None and ev.failures is not None and not ev.failures.any()
    law = MpcLaw(MODEL, TUNING, U_MAX, TS, settings=NO_TIME_LIMIT)
    for i, sc in enumerate(CASES):
        law.reset()
        us = run(law, sc, ticks)
        assert np.abs(us - ev.u[0, i]).max() < 1e-6, sc.label
    assert law.counters["qp"] > 0 and law.counters["shifted"] == law.counters["lqr"] == law.counters["inaccurate"] == 0


def cvxpy_law(ticks: int, scenario: Scenario) -> np.ndarray:
    """The documented law built in cvxpy (:func:`mpc_reference.cvxpy_commands`) with this module's model and tuning."""
    weights = {k: getattr(TUNING, k) for k in ("q_y", "q_v", "r_u", "r_du", "sigma_y", "sigma_ydot", "sigma_u", "sigma_d")}
    return cvxpy_commands(MODEL.phi, MODEL.gamma, MODEL.cy, MODEL.cd, weights, TUNING.horizon, U_MAX, R, scenario, TS, ticks)


@pytest.mark.parametrize("index", [0, 3])  # CASES[3]: a plant unlike the model, the disturbance estimate moves
def test_an_independent_cvxpy_formulation_gives_the_same_commands(index: int) -> None:
    ticks = 120
    law = MpcLaw(MODEL, TUNING, U_MAX, TS, settings=NO_TIME_LIMIT)
    mine = run(law, CASES[index], ticks)
    theirs = cvxpy_law(ticks, CASES[index])
    assert np.abs(mine).max() == U_MAX  # the box is active in this window
    assert np.abs(mine - theirs).max() < 1e-6
