"""The MPC law: its unconstrained move is the LQR (Riccati terminal cost), it is offset-free, its fallbacks, its bad input."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.mpc import FALLBACKS, MpcLaw
from runtime.mpc_model import MpcModel, MpcTuning, build
from tuner.judge.mpc_twin import prediction_model

RIG = load_rig()
TS = RIG.sample_time
U_MAX = RIG.u_max
MODEL = prediction_model(RIG, "pitch")
TUNING = MpcTuning(q_y=1e4, q_v=50.0, r_u=0.01, r_du=1e-3, horizon=30, sigma_y=2e-3, sigma_ydot=5e-3, sigma_u=5.0, sigma_d=0.1)
PITCH = scenarios(RIG, "pitch")


def run(law: MpcLaw, scenario: Scenario, r: float, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """The sampled loop (ZOH plant, its actuator lag and delay) from rest under ``law``: (y, u) per tick."""
    d = scenario.discrete(TS)
    x = np.zeros(d.phi.shape[0])
    ys, us = np.empty(ticks), np.empty(ticks)
    for k in range(ticks):
        ys[k] = d.cy @ x
        us[k] = law.step(float(ys[k]), float(d.cd @ x), r).u
        x = d.phi @ x + d.gamma * (us[k - d.delay] if k >= d.delay else 0.0)
    return ys, us


def test_the_unconstrained_first_move_is_the_lqr_of_the_documented_cost() -> None:
    """With the Riccati terminal cost the condensed QP's unconstrained minimiser is the infinite-horizon LQR (control.dlqr)."""
    m = build(MODEL, TUNING, U_MAX, TS)
    # the documented deviation model and stage cost, rebuilt here: w = [x; u[k-1]], delay 1
    a = np.zeros((4, 4))
    a[:3, :3] = MODEL.phi
    a[:3, 3] = MODEL.gamma
    b = np.array([0.0, 0.0, 0.0, 1.0])
    cw = np.zeros((2, 4))
    cw[0, :3], cw[1, :3] = MODEL.cy, MODEL.cd
    e1 = b
    q = cw.T @ np.diag([TUNING.q_y, TUNING.q_v]) @ cw + TUNING.r_du * np.outer(e1, e1)
    k, _, _ = control.dlqr(a, b[:, None], q, np.array([[TUNING.r_u + TUNING.r_du]]), -TUNING.r_du * e1[:, None])
    rng = np.random.default_rng(3)
    for _ in range(20):
        w0 = rng.normal(size=4) * np.array([0.01, 0.01, 0.01, 5.0])
        first = -np.linalg.solve(m.h2, m.f @ w0)[0]
        assert first == pytest.approx(float(-(k @ w0)[0]), rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("index", [1, 33, 65])
def test_offset_free_on_a_plant_that_is_not_the_model(index: int) -> None:
    """The input-disturbance estimate removes the offset a ±20 % plant leaves: y ends at r, u within the box throughout."""
    sc = PITCH[index]
    assert sc.plant != RIG.nominal_model("pitch")[1] or sc.delay != RIG.delay or sc.actuator != RIG.thrust
    law = MpcLaw(MODEL, TUNING, U_MAX, TS)
    r = np.radians(10.0)
    ys, us = run(law, sc, r, 1000)
    assert abs(ys[-1] - r) < 1e-6 * r
    assert np.abs(us).max() <= U_MAX
    assert np.abs(us).max() == U_MAX  # a 10 deg step uses the box


def test_every_tick_is_counted_and_a_failed_solve_falls_back_to_the_plan_then_the_lqr() -> None:
    """With one OSQP iteration allowed no constrained solve succeeds: no plan -> saturated LQR; commands stay in the box."""
    law = MpcLaw(MODEL, TUNING, U_MAX, TS, settings={"max_iter": 1, "polishing": False})
    m = law.matrices
    r = np.radians(10.0)
    u = law.step(0.0, 0.0, r)
    assert law.last.fallback == "lqr"
    # the first tick from rest: z = 0, so u_s = r/G and w0 = [-x_s r; -u_s]
    u_s = r * m.inv_gain
    w0 = np.concatenate((-m.xs_unit * r, [-u_s]))
    assert u.demand == pytest.approx(u_s - m.k @ w0)
    assert u.u == U_MAX and u.saturated
    _, us = run(law, PITCH[0], r, 300)
    assert np.abs(us).max() <= U_MAX
    assert sum(law.counters.values()) == 301
    assert set(law.counters) == set(FALLBACKS)
    assert law.counters["lqr"] > 0


def test_a_solve_that_fails_after_a_plan_uses_the_shifted_plan() -> None:
    """A solved tick, then a solver limited to one iteration: the next constrained tick applies the plan's second input."""
    law = MpcLaw(MODEL, TUNING, U_MAX, TS)
    r = np.radians(10.0)
    law.step(0.0, 0.0, r)
    assert law.last.fallback == "qp"
    plan = law._state.plan
    assert plan is not None
    law._solver.update_settings(max_iter=1, polishing=False)
    out = law.step(0.0, 0.0, r)
    assert law.last.fallback == "shifted" and out.u == pytest.approx(plan[1])
    law.reset()
    assert law._state.plan is None and not law._state.z.any()


def bad_inputs() -> list[tuple[str, dict[str, object], dict[str, object], float]]:
    return [
        ("model.phi", {"phi": np.eye(2)}, {}, TS),
        ("model.gamma", {"gamma": np.zeros(4)}, {}, TS),
        ("tuning.horizon", {}, {"horizon": 0}, TS),
        ("tuning.r_u", {}, {"r_u": 0.0}, TS),
        ("tuning.q_v", {}, {"q_v": -1.0}, TS),
        ("tuning.sigma_y", {}, {"sigma_y": 0.0}, TS),
        ("model.sample_time", {"sample_time": 0.02}, {}, TS),
    ]


@pytest.mark.parametrize(("field", "model", "tuning", "ts"), bad_inputs())
def test_bad_input_is_one_line_naming_the_field(
    field: str, model: dict[str, object], tuning: dict[str, object], ts: float
) -> None:
    bad_model = dataclasses.replace(MODEL, **model)  # type: ignore[arg-type]
    bad_tuning = dataclasses.replace(TUNING, **tuning)  # type: ignore[arg-type]
    with pytest.raises(InputError) as info:
        MpcLaw(bad_model, bad_tuning, U_MAX, ts, source="pitch-mpc.json")
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"pitch-mpc.json: {field} = ")


def test_a_model_for_another_sample_time_is_refused_even_if_its_shapes_are_right() -> None:
    other = prediction_model(dataclasses.replace(RIG, sample_time=0.02), "pitch")
    assert isinstance(other, MpcModel) and other.sample_time == 0.02
    with pytest.raises(InputError, match=r"model\.sample_time = 0\.02: expected the loop's sample time 0\.01 s"):
        MpcLaw(other, TUNING, U_MAX, TS)
