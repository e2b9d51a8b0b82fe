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
from runtime.mpc_model import MpcTuning, build
from runtime.robust_ff import RobustFfGains
from support import law_step_response
from tuner.design.robust_ff_lp import EFFORT_RESERVE, LENGTH, worst_case_feedforward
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
