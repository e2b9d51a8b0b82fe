"""The uncertainty box's interior: its plants, the interior check, and the worst-case search with re-tuning (issues 10, 11)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import tuner.design.axis as axis_module
from plant.rig import load_rig
from plant.uncertainty import Scenario, scenarios
from runtime.laws import ServoGains
from support import REPO
from tuner.design.axis import design
from tuner.design.interior import INTERIOR_PLANTS, Points, box, interior_check
from tuner.design.worst_case import tune_robustly, worst_inside
from tuner.gainfile import load_gain_file
from tuner.judge.evaluator import scenario_batch
from tuner.judge.reference import step_response
from tuner.judge.spec import load_spec, spec_from_text

RIG = load_rig("paper")
SPEC = load_spec()

FIXTURE = """
[pitch]
rise_time = 1.5
settling_time = 0.78
settling_band = 0.05
overshoot = 5.0
steady_state_error = 0.5
u_max = 50.0
step = 0.17453292519943295
horizon = 5.0
command_noise = inf
gain_margin_db = 0.0
phase_margin_deg = 0.0
delay_margin_ms = 0.0
disk_margin = 0.0
disturbance_torque = 0.0

[robustness]
models = ["identified"]
gain = 0.5
damping = 0.0
stiffness = 0.0
actuator_tau = [0.1]
delay = [1]
nominal = true
"""
"""A rig whose worst plant is inside the box: the paper's identified pitch model with its plant gain on ±50 % (the one
coordinate), the rig's nominal lag and delay, and a settling limit an LQR-FF meets on the three plants of the set
(gain x0.5, x1, x1.5) with little to spare. Settling time is a sawtooth in the plant gain (a peak of the response
crosses the band edge at some gain inside, and the response settles a half-period later there), so the worst plant
of a design tuned on the corners is inside."""


def _settling(scenario: Scenario, law: ServoGains, band: float = 0.05, step: float = 0.17453292519943295) -> float:
    """Settling time [s] into ±band of the reference, from python-control's simulation of the sampled loop (independent).

    The last exit from the band, interpolated linearly between the samples on either side of it (DESIGN.md's metrics).
    """
    t, y, _ = step_response(law, scenario, RIG.sample_time, step, 5.0)
    e = np.abs(y - step) - band * step
    outside = np.flatnonzero(e > 0)
    if not outside.size:
        return 0.0
    i = int(outside[-1])
    return float(t[i] + (t[i + 1] - t[i]) * e[i] / (e[i] - e[i + 1]))


def _gain_factor(label: str) -> float:
    found = re.search(r"gain x([0-9.]+)", label)
    assert found, label
    return float(found.group(1))


def test_the_corners_of_the_box_are_the_vertices_of_the_scenario_set() -> None:
    bx = box(RIG, "pitch", SPEC.robustness)
    vertices = [s for s in scenarios(RIG, "pitch", SPEC.robustness) if "nominal" not in s.label]
    # the vertex labels read e.g. "identified gain-20% damping+20% stiffness-20% tau=0.05s delay=1"
    rows = []
    for s in vertices:
        signs = [float(v) for v in re.findall(r"(?:gain|damping|stiffness)([+-]\d+)%", s.label)]
        x = [(1 + v / 20) / 2 for v in signs] + [0.0 if "tau=0.05s" in s.label else 1.0]
        rows.append((0 if s.model == "identified" else 1, s.delay, x))
    pts = Points(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows], dtype=float))
    ours, theirs = bx.batch(pts, RIG.sample_time), scenario_batch(vertices, RIG.sample_time)
    for name in ("phi", "gamma", "cy", "cd", "delay"):
        np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), rtol=1e-12, atol=1e-15)
    # and one interior plant built as a Scenario discretises as the bulk batch does
    inside = bx.sample(5, 3)
    one = scenario_batch([bx.scenario(inside, j) for j in range(5)], RIG.sample_time)
    np.testing.assert_allclose(bx.batch(inside, RIG.sample_time).phi, one.phi, rtol=1e-12, atol=1e-15)


def test_the_interior_check_is_seeded_and_names_what_fails_where() -> None:
    law = load_gain_file(REPO / "tuner" / "examples" / "paper-lqr-pitch.json").servo()
    req = SPEC.requirements("pitch")
    first = interior_check(law, RIG, "pitch", SPEC.robustness, req)
    again = interior_check(law, RIG, "pitch", SPEC.robustness, req)
    assert first == again and first.plants == INTERIOR_PLANTS >= 1000
    # the paper's LQR is slow (Table 3: it fails the rig): some interior plants miss the 2 s settling
    assert not first.passed and first.failures > 0 and first.binding == "settling_time" and first.margin < 0
    # the plant named as worst really settles after 2 s in python-control's simulation of the same loop
    bx = box(RIG, "pitch", SPEC.robustness)
    pts = bx.sample(INTERIOR_PLANTS, first.seed)
    j = next(j for j in range(INTERIOR_PLANTS) if bx.describe(pts, j) == first.plant)
    assert isinstance(law, ServoGains)
    assert _settling(bx.scenario(pts, j), law) >= 2.0 - RIG.sample_time


@pytest.fixture(scope="module")
def small_budget() -> object:
    """The search's budgets cut (1,024 candidates, 100 polish evaluations) so that a design takes a few seconds."""
    saved = axis_module.SCREEN_CANDIDATES, axis_module.POLISH_EVALUATIONS
    axis_module.SCREEN_CANDIDATES, axis_module.POLISH_EVALUATIONS = 1024, 100
    yield
    axis_module.SCREEN_CANDIDATES, axis_module.POLISH_EVALUATIONS = saved


def test_the_search_finds_the_worst_plant_inside_the_box(small_budget: object) -> None:
    spec = spec_from_text(FIXTURE, "fixture")
    d = design(RIG, spec, "pitch", "lqr-ff")
    law = d.servo
    assert isinstance(law, ServoGains)
    # every plant of the set settles within 0.78 s, by python-control
    assert d.assessment.passed and max(_settling(s, law) for s in d.cases) < 0.78
    found = worst_inside(law, box(RIG, "pitch", spec.robustness), spec.requirements("pitch"), RIG.sample_time)
    g = _gain_factor(found.plant.label)
    assert 0.55 < g < 1.45, found.plant.label  # inside, not on a corner
    assert not found.passed and found.requirement == "settling_time"
    assert _settling(found.plant, law) > 0.78  # python-control agrees it fails there
    # and it is at least as bad as a fine grid of the gain axis finds, within the grid's resolution
    grid = [found.plant.plant.scaled(gain=f / g) for f in np.linspace(0.5, 1.5, 201)]
    worst_grid = max(_settling(Scenario("pitch", "identified", p, found.plant.actuator, 1, ""), law) for p in grid)
    assert _settling(found.plant, law) >= worst_grid - 2 * RIG.sample_time


def test_a_design_failing_inside_is_re_tuned_with_that_plant_until_none_fails(small_budget: object) -> None:
    spec = spec_from_text(FIXTURE, "fixture")
    d = tune_robustly(RIG, spec, "pitch", "lqr-ff")
    block = d.parameters["worst_case_search"]
    assert block["run"] and block["plants_added"] >= 1 and not block["cap_bound"]
    assert block["rounds"][0]["passed"] is False  # the first design failed inside
    assert block["worst_margin_inside"] >= 0 and d.assessment.passed
    law = d.servo
    assert isinstance(law, ServoGains)
    added = [c for c in d.cases if c.label.startswith("interior")]
    assert [c.label for c in added] == block["added"]
    assert all(_settling(c, law) < 0.78 for c in added)  # the re-tuned design passes the plants it was tuned on
