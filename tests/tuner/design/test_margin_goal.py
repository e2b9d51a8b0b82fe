"""Margin-aware search (issue 11): the designs the searches return meet the spec's stability-margin floors, as
python-control judges them on loops the test builds itself, and a floor no design can meet is said to bind.

The reference loops are built with python-control only, from the paper's numbers: the pitch models of Eq. 13-14
(first principles, 63.6 / (s^2 + 2.66 s + 15.3)) and Eq. 15 (identified, 60 / (s^2 + 3.3 s + 13.6)) with the
spec's ±20 % on gain, damping and stiffness, the actuator lag 0.03 / (tau s + 1) of Eq. 22 with tau at the
spec's ends, one sample of computational delay, ZOH at 100 Hz; the law written from its gain file's numbers.
"""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from runtime.laws import LQRGains
from support import REPO
from tuner.design.axis import design
from tuner.design.margin_goal import GUARD, margin_term, servo_laws
from tuner.judge.evaluator import scenario_batch
from tuner.judge.linear_law import linear_law
from tuner.judge.margins import loop_margins
from tuner.judge.spec import load_spec, spec_from_text

TS = 0.01
MODELS = {"identified": (60.0, 3.3, 13.6), "first-principles": (63.6, 2.66, 15.3)}  # Eq. 15, Eq. 13-14
EFFORT = 0.125  # an eighth of a full design's search budget (1,024 Sobol candidates): seconds, not a minute


def _loop(label: str, ky: float, ki: float, kd: float) -> ct.StateSpace:
    """L(z) of the LQR law u = -(ky + ki Ts z/(z-1)) theta - kd theta_dot on the scenario ``label`` names, broken at u.

    ``label`` as the judge names scenarios, e.g. ``first-principles gain+20% damping-20% stiffness+20% tau=0.15s
    delay=1``; the loop is built from the paper's numbers, not from the judge's scenario.
    """
    b, a1, a0 = MODELS[label.split()[0]]

    def factor(name: str) -> float:
        m = re.search(rf"{name}([+-]\d+)%", label)
        return 1.0 + (int(m.group(1)) / 100 if m else 0.0)

    tau = float(re.search(r"tau=([0-9.]+)s", label).group(1))
    delay = int(re.search(r"delay=(\d)", label).group(1))
    s = ct.tf("s")
    plant = ct.ss(b * factor("gain") / (s**2 + a1 * factor("damping") * s + a0 * factor("stiffness")) * 0.03 / (tau * s + 1.0))
    both = ct.ss(plant.A, plant.B, np.vstack((plant.C, plant.C @ plant.A)), np.zeros((2, 1)))  # [theta, theta_dot]
    p = ct.c2d(both, TS, "zoh")
    z = ct.tf([1.0, 0.0], [1.0], TS)
    loop = ct.ss(ky + ki * TS * z / (z - 1)) * p[0, 0] + kd * p[1, 0]
    return loop * ct.ss(z**-delay) if delay else loop


def _reference_margins(loop: ct.StateSpace) -> tuple[float, float, float, float]:
    """(gain margin [dB, the smaller direction], phase [deg], delay [ms], disk margin) of a stable ``loop``."""
    assert np.abs(ct.poles(ct.feedback(loop, 1))).max() < 1.0
    gm, pm, _sm, _w180, wc, _ws = ct.stability_margins(loop, returnall=True)
    gms = [abs(20 * np.log10(g)) for g in gm if np.isfinite(g) and g > 0]
    dm = min(np.radians(np.remainder(pm, 360.0)) / wc) * 1e3
    disk, _, _ = ct.disk_margins(loop, np.geomspace(1e-2, 0.999 * np.pi / TS, 20001), skew=0.0)
    return (min(gms) if gms else np.inf), float(min(pm)), float(dm), float(disk)


@pytest.fixture(scope="module")
def lqr_design():
    """A margin-aware pitch LQR at reduced effort on the paper rig and spec."""
    return design(load_rig("paper"), load_spec(), "pitch", "lqr", effort=EFFORT)


@pytest.mark.filterwarnings("ignore:stability_margins", "ignore:Badly conditioned")
def test_a_margin_aware_lqr_meets_every_floor_on_the_stress_vertices_as_python_control_judges(lqr_design) -> None:
    req = load_spec().requirements("pitch")
    floors = (req.gain_margin_db, req.phase_margin_deg, req.delay_margin_ms, req.disk_margin)
    assert all(f > 0 for f in floors)
    ky, kd = lqr_design.gains["K"]
    ki = lqr_design.gains["ki"]
    # the worst vertex of each margin, as the design records it: +20 % gain, one more sample of delay
    worst = lqr_design.assessment.margins_block()["worst"]
    labels = {worst[n]["scenario"] for n in ("gain_margin_upper_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")}
    assert all(re.search(r"gain\+20% .*delay=1$", label) for label in labels), labels
    found = np.array([_reference_margins(_loop(label, ky, ki, kd)) for label in labels])
    worst_ref = found.min(axis=0)
    for value, floor in zip(worst_ref, floors, strict=True):
        assert value >= floor, (worst_ref, floors)
    # and the design is judged to pass on all 66 scenarios, margins included
    assert lqr_design.assessment.passed, (lqr_design.assessment.binding, lqr_design.assessment.margin)


def test_the_search_without_the_floors_finds_a_design_that_fails_them(lqr_design) -> None:
    """The same search on the step's requirements alone (the spec without its margin lines) fails the gain margin:
    the floors, not the reduced budget, are why the design above passes them."""
    text = (REPO / "tuner" / "specs" / "paper.toml").read_text()
    for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin"):
        text = re.sub(rf"^{key} = [0-9.]+", f"{key} = 0.0", text, flags=re.M)
    step_only = design(load_rig("paper"), spec_from_text(text, "step-only"), "pitch", "lqr", effort=EFFORT)
    ours = lqr_design.assessment.stability.value("gain_margin_db").min()
    theirs = step_only.assessment.stability.value("gain_margin_db").min()
    assert theirs < load_spec().requirements("pitch").gain_margin_db < ours


def test_a_floor_no_design_meets_is_reported_as_binding_and_by_how_much() -> None:
    """A 40 dB gain-margin floor (the loop gain may grow 100-fold on every vertex) cannot be met by an LQR that
    must also settle within 2 s: the design fails, and the gain margin binds, with its relative shortfall.

    The robust search is max-min, so at its optimum the floor ties with the step requirement it trades against
    (detuning buys gain margin and costs settling): the gain margin's shortfall is then the design's margin, to
    within the last Nelder-Mead step, and the report names whichever of the tied two is the smaller. The pitch push
    is switched off here: a loop that gentle lets a hand push the rig beyond the 10 deg peak limit, and that
    requirement would bind instead."""
    text = (REPO / "tuner" / "specs" / "paper.toml").read_text()
    text = re.sub(r"^gain_margin_db = 6\.0", "gain_margin_db = 40.0", text, count=1, flags=re.M)
    text = re.sub(r"^disturbance_torque = 0\.05", "disturbance_torque = 0.0", text, count=1, flags=re.M)
    spec = spec_from_text(text, "impossible-gain-margin")
    assert spec.requirements("pitch").gain_margin_db == 40.0 and spec.requirements("pitch").disturbance_torque == 0.0
    d = design(load_rig("paper"), spec, "pitch", "lqr", effort=0.0625)
    a = d.assessment
    gm = a.stability.value("gain_margin_db")
    shortfall = (gm.min() - 40.0) / 40.0
    assert not a.passed and shortfall < -0.1  # far from 40 dB: the box and the step cannot give it
    assert shortfall == pytest.approx(a.margin, abs=0.02)  # the gain margin binds (tied with the settling it costs)
    assert a.binding in ("gain_margin_db", "settling_time", "rise_time"), a.binding
    if a.binding == "gain_margin_db":
        assert a.margin == pytest.approx(shortfall, rel=1e-9) and a.binding_scenario == a.labels[int(np.argmin(gm))]
    # on the paper's floor (6 dB) the same search's gain margin is far smaller: this one climbed toward 40 dB
    assert gm.min() > 12.0


def test_the_search_term_is_the_judges_margins() -> None:
    """The search's margin term (tuner.design.margin_goal) judges with the judge's own implementation
    (tuner.judge.margins): for the paper's LQR and two detuned versions on all 66 pitch scenarios its relative
    margins are the judge's, floor by floor, to rounding (one implementation, issue 11)."""
    from tuner.design.goal import Goal

    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    batch = scenario_batch(scenarios(rig, "pitch", spec.robustness), TS)
    term = margin_term(req, batch, Goal("robust"))
    assert term is not None
    servos = [LQRGains((33.1 * f, 7.9 * f), 50.0 * f).servo(50.0) for f in (0.5, 0.8, 1.0)]
    rows = np.array([[s.kr, s.ky, s.ki, s.kd, s.tf, s.u_max] for s in servos])
    rel = term.relative(servo_laws(rows, TS), np.arange(len(batch)))  # (3, 66, 4)
    for c, servo in enumerate(servos):
        judge = loop_margins(linear_law(servo, TS), batch)
        assert judge.stable.all()
        for j, (name, floor) in enumerate(term.floors().items()):
            assert np.allclose(rel[c, :, j], (judge.value(name) - floor) / floor, rtol=1e-9, atol=1e-12), (c, name)


def test_the_mpc_screen_puts_the_candidates_that_meet_the_floors_first() -> None:
    """Of a Sobol pool of MPC weights, the pre-screen (tuner.design.mpc_search's, before any step simulation) ranks
    every law the judge's own margins (tuner.judge.margins, on the term's scenarios) find above the floors before
    every law they find below them."""
    from scipy.stats import qmc

    from tuner.design.goal import Goal
    from tuner.design.margin_goal import margin_term, stacked
    from tuner.design.mpc_search import BOUNDS, MpcJudge
    from tuner.judge.linear_law import mpc_linear_law
    from tuner.judge.mpc_twin import prediction_model

    rig, spec = load_rig("paper"), load_spec()
    req = spec.requirements("pitch")
    cases = scenarios(rig, "pitch", spec.robustness)
    batch = scenario_batch(cases, TS)
    judge = MpcJudge(prediction_model(rig, "pitch"), batch, req, rig.u_max)
    theta = BOUNDS[:, 0] + (BOUNDS[:, 1] - BOUNDS[:, 0]) * qmc.Sobol(len(BOUNDS), scramble=True, seed=3).random(64)
    laws = [m for m in (judge.built(row) for row in theta) if m is not None]
    term = margin_term(req, batch, Goal("fast"), mpc=True)
    assert term is not None
    order = list(term.feasible_first(stacked([mpc_linear_law(m) for m in laws]), len(laws)))
    assert sorted(order) == list(range(len(laws)))
    assert term.subset is not None
    judged = scenario_batch([cases[i] for i in term.subset], TS)
    floors = {n: getattr(req, n) for n in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "disk_margin")}
    rel = []
    for m in laws:
        exact = loop_margins(mpc_linear_law(m), judged)
        rel.append(min(float(np.min((exact.value(n) - f) / f)) for n, f in floors.items()))
    above = [order.index(i) for i, r in enumerate(rel) if r > GUARD + 0.005]
    below = [order.index(i) for i, r in enumerate(rel) if r < GUARD - 0.005]
    assert above and below  # the pool holds both
    assert max(above) < min(below)
