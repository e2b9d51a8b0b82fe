"""The worst-case feedforward LP, re-judged outside the judge: the runtime law on python-control's plants.

For a fixed feedback, :func:`tuner.design.robust_ff_lp.worst_case_feedforward` returns a table and a
settling index k*. On every scenario it was designed for, the runtime law (:class:`runtime.robust_ff.RobustFfLaw`)
is ticked on the plant as ``control.c2d`` discretises it (:func:`support.law_step_response`), and the response
must be inside the band from k* on, below the overshoot limit (the nominal: below r until k*), and within the box less the
margin and the reserve; and
``control.step_info``'s settling time must be at most k* samples (one sample of slack, its resolution).
"""

from __future__ import annotations

import control as ct
import numpy as np

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.mpc_model import MpcMatrices, MpcTuning, build
from runtime.robust_ff import RobustFfGains
from support import law_step_response
from tuner.design.robust_ff_lp import EFFORT_RESERVE, LENGTH, LinearMaps, worst_case_feedforward
from tuner.judge.evaluator import scenario_batch
from tuner.judge.mpc_twin import prediction_model
from tuner.judge.spec import load_spec

RIG = load_rig()
TS = RIG.sample_time
REQ = load_spec(None).requirements("pitch")
MODEL = prediction_model(RIG, "pitch")
TUNING = MpcTuning(q_y=1e4, q_v=250.0, r_u=1.0, r_du=0.25, horizon=1, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=30.0, sigma_d=0.7)
CASES = [scenarios(RIG, "pitch")[i] for i in (0, 1, 3, 20, 41, 64)]  # nominal; both models, tau 0.05/0.15, delay 0/1


def test_the_table_settles_every_scenario_by_its_index_on_python_control_plants() -> None:
    m = build(MODEL, TUNING, RIG.u_max, TS)
    lp = worst_case_feedforward(m, scenario_batch(CASES, TS), REQ, RIG.u_max)
    assert lp is not None and lp.table.shape == (LENGTH,)
    assert lp.margin >= 0.12
    law = RobustFfGains(MODEL, TUNING, RIG.u_max, tuple(lp.table)).law(TS)
    r, band = REQ.step, REQ.settling_band
    worst = 0.0
    for sc in CASES:
        t, y, u = law_step_response(law, sc, TS, r, REQ.horizon)
        late = np.arange(t.size) >= lp.settling_index
        assert np.all(np.abs(y[late] - r) <= band * r * (1 - lp.margin) + 1e-9), sc.label
        assert y.max() <= r * (1 + REQ.overshoot / 100 * (1 - lp.margin)) + 1e-9, sc.label
        if sc is CASES[0]:  # the nominal follows the reference exactly; the reference stays below r until k*
            assert y[~late].max() <= r + 1e-9
        assert np.abs(u).max() <= RIG.u_max * (1 - lp.margin - EFFORT_RESERVE) + 1e-6, sc.label
        info = ct.step_info(y, t, yfinal=r, SettlingTimeThreshold=band)
        worst = max(worst, info["SettlingTime"])
    assert worst <= lp.settling_index * TS + TS
    assert worst < 0.6  # the reference alone needs the table's 0.6 s; the LP beats it on the worst scenario


def _cvxpy_program(maps: LinearMaps, m: MpcMatrices, k_star: int) -> tuple[np.ndarray, float]:
    """The program of tuner.design.robust_ff_lp's docstring at settling index ``k_star`` on every (scenario, sample) row
    at once, written in cvxpy from the docstring (not from the module's matrices): the reference the module's own
    matrices and HiGHS call must reproduce. Returns (table [PWM/rad], tau)."""
    import cvxpy as cp

    r, u_max = REQ.step, RIG.u_max
    o, b, e = REQ.overshoot / 100.0, REQ.settling_band, REQ.steady_state_error / 100.0
    n_s, n = maps.y0.shape
    g, tau = cp.Variable(LENGTH), cp.Variable()  # the table in units of the box, as the module scales it
    f = g * u_max / r
    slack = 1.0 - tau
    k = np.arange(n)
    final = maps.t >= maps.t[-1] - 0.5
    phi, gamma = m.model.phi, m.model.gamma
    rest = np.column_stack([np.linalg.matrix_power(phi, LENGTH - 1 - j) @ gamma for j in range(LENGTH)])
    cons = [rest @ f == m.xs_unit, g <= 1.0, g >= -1.0, tau >= 0.0, tau <= 1.0]
    for s in range(n_s):
        err = maps.y0[s] + maps.Y[s] @ f - 1.0  # (y - r) / r
        u = (maps.u0[s] + maps.U[s] @ f) * r / u_max  # in units of the box
        mean = cp.sum(err[final]) / int(final.sum())
        ceiling = 0.0 if s == 0 else o
        cons += [
            err[k < k_star] <= slack * ceiling,
            u <= slack - EFFORT_RESERVE,
            -u <= slack - EFFORT_RESERVE,
            mean <= slack * e,
            -mean <= slack * e,
            err[k >= k_star] <= slack * b,
            -err[k >= k_star] <= slack * b,
        ]
        if o < b:  # the overshoot row binds after k* too
            cons += [err[k >= k_star] <= slack * ceiling]
    problem = cp.Problem(cp.Maximize(tau), cons)
    problem.solve(solver=cp.SCIPY, scipy_options={"method": "highs-ds"})  # type: ignore[no-untyped-call]  # as before issue 25
    assert problem.status == cp.OPTIMAL
    return np.asarray(g.value) * u_max / r, float(np.asarray(tau.value))


def test_the_program_solved_from_its_own_matrices_equals_cvxpy_on_every_row() -> None:
    from tuner.design.robust_ff_lp import _Program, linear_maps

    m = build(MODEL, TUNING, RIG.u_max, TS)
    maps = linear_maps(m, scenario_batch(CASES, TS), REQ)
    lp = worst_case_feedforward(m, scenario_batch(CASES, TS), REQ, RIG.u_max, maps=maps)
    assert lp is not None
    for k_star in (lp.settling_index, lp.settling_index + 5, LENGTH):
        got = _Program(maps, m, REQ, RIG.u_max).solve(k_star)
        assert got is not None
        table, tau = got
        ref_table, ref_tau = _cvxpy_program(maps, m, k_star)
        assert abs(tau - ref_tau) <= 1e-6, k_star  # the same optimum (the lazy rows lose none)
        # the module's table is feasible for every row of cvxpy's program with the margin it reports
        err = maps.y0 + maps.Y @ table - 1.0
        u = (maps.u0 + maps.U @ table) * REQ.step
        late = np.arange(err.shape[1]) >= k_star
        assert np.abs(err[:, late]).max() <= (1 - tau) * REQ.settling_band + 1e-7
        assert np.abs(u).max() <= (1 - tau - EFFORT_RESERVE) * RIG.u_max * (1 + 1e-7)
        assert err[0, ~late].max() <= 1e-7
        assert np.abs(table - ref_table).max() <= 1e-6 * np.abs(ref_table).max(), k_star  # and the same table
