"""The design output is honest when a design fails or costs something (issue 23, a new user's report items 1-3, 10, 13,
16, 17): every failing requirement is named, a failing design is never framed as recommended, and the recommendation
says what it costs.

The designs are the paper's own gains (tuner/examples/, §4.3.1), judged by the real judge on the paper rig's
uncertainty set, against a spec built so that requirements fail for reasons checked by hand or by python-control:

- ``settling_time = 0.05`` s. From rest, the force of the thrust actuator 0.03/(0.1 s + 1) (Eq. 22) is at most
  0.03 x 50 = 1.5 N (its impulse response is positive, and |u| <= 50 PWM is clamped). The plant b/(s^2 + a1 s + a0)
  (Eq. 13-15, every vertex: complex poles with a positive real part of damping) has the impulse response
  b e^{-sigma t} sin(w t)/w, positive and at most b t until t = pi/w (> 0.6 s on every vertex). So for t <= 0.05 s,
  theta(t) <= 1.5 N x b t^2 / 2 <= 1.5 x (1.2 x 63.6) x 0.05^2 / 2 = 0.143 rad, below 95 % of the 10 deg step
  (0.166 rad): at 0.05 s every response is still outside the band, so no design settles within 0.05 s.
- ``u_max = 0.5`` PWM. Holding 10 deg needs a steady force theta a0 / b, at least 0.1745 x (0.8 x 13.6) / (1.2 x 60)
  = 0.0264 N on the softest, strongest vertex, i.e. 0.88 PWM: a design within the 0.5 % steady-state error demands
  more than 0.5 PWM, so it fails peak |u| or the steady-state error.
- ``gain_margin_db`` 3 dB above, and ``disk_margin`` 0.05 above, the nominal loop's own margins as python-control
  computes them (``control.stability_margins``, ``control.disk_margins``, on :func:`tuner.api.loop`): the worst over
  the set is at most the nominal, so both fail.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import warnings
from importlib import resources
from pathlib import Path

import control
import matplotlib
import numpy as np
import pytest

from plant.rig import load_rig
from plant.uncertainty import scenarios
from tuner.api import closed_loop, loop
from tuner.design.claim import claimed
from tuner.design.loop_plot import plot_loops
from tuner.design.plot import plot_axis
from tuner.design.problem import Problem
from tuner.design.push_plot import plot_pushes
from tuner.design.recommend import recommend
from tuner.design.recommend_text import cost, headline, summary_lines, verdict
from tuner.design.tuned import Design
from tuner.gainfile import load_gain_file
from tuner.judge.assess import assess_on
from tuner.judge.certificate import certify
from tuner.judge.failing import failures
from tuner.judge.spec import Spec, load_spec

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
LQR_FF = EXAMPLES / "paper-lqr-ff-pitch.json"
LQR = EXAMPLES / "paper-lqr-pitch.json"


def _nominal_margins() -> tuple[float, float]:
    """(gain margin [dB], disk margin) of the paper LQR-FF's nominal loop, by python-control alone."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control's note that it uses the frequency response
        ell = loop(LQR_FF)
        gm, *_ = control.stability_margins(ell)
        w = np.geomspace(0.05, 0.999 * math.pi / 0.01, 4000)
        dm, *_ = control.disk_margins(ell, w, skew=0.0)
    return 20 * math.log10(gm), float(np.min(dm))


def _design(path: Path, spec: Spec) -> Design:
    """The gain file's law as a Design, judged on the paper rig's set against ``spec`` and claimed (interior, noise)."""
    rig = load_rig("paper")
    gf = load_gain_file(path)
    cases = scenarios(rig, gf.axis, spec.robustness)
    req = spec.requirements(gf.axis)
    a = assess_on(gf.servo(), cases, req, rig.sample_time, trajectories=True, rig=rig)
    cert = certify(gf.servo(), [c.discrete(rig.sample_time) for c in cases]).as_dict()
    d = Design(gf.axis, gf.controller, gf.gains, {}, gf.servo(), a, cert, "the paper's gains", [], 0, 0.0, 0, cases)
    return claimed(d, rig, spec)


@pytest.fixture(scope="module")
def nominal() -> tuple[float, float]:
    return _nominal_margins()


@pytest.fixture(scope="module")
def impossible(nominal: tuple[float, float]) -> tuple[Design, Spec]:
    gm, dm = nominal
    paper = load_spec()
    pitch = dataclasses.replace(paper.axes["pitch"], settling_time=0.05, u_max=0.5, gain_margin_db=gm + 3.0,
                                disk_margin=dm + 0.05)  # fmt: skip
    spec = Spec({"pitch": pitch}, paper.robustness, "two-and-more-fail")
    return _design(LQR_FF, spec), spec


@pytest.fixture(scope="module")
def paper_designs() -> tuple[list[Design], Spec]:
    spec = load_spec()
    return [_design(LQR_FF, spec), _design(LQR, spec)], spec


def test_every_failing_requirement_is_named_with_its_value_and_bound(impossible, nominal) -> None:  # type: ignore[no-untyped-def]
    d, spec = impossible
    req = spec.requirements("pitch")
    found = {f.requirement: f for f in failures(d.assessment, req)}
    assert not d.assessment.passed
    assert {"settling_time", "gain_margin_db", "disk_margin"} <= set(found)  # the hand-derived and python-control ones
    assert {"peak_u", "steady_state_error"} & set(found)  # one of the two, by the steady-force argument
    assert len(found) >= 4
    labels = set(d.assessment.labels)
    for f in found.values():
        assert f.margin <= 0 and f.scenario in labels | {f.scenario for f in found.values() if f.requirement == "interior"}
    assert found["settling_time"].bound == "below 0.05 s"
    gm, dm = nominal
    assert float(found["gain_margin_db"].value.split()[0]) <= gm + 1e-6  # the worst is at most the nominal
    assert float(found["disk_margin"].value) <= dm + 1e-3
    # what passes is not named: the paper LQR-FF's rise time (10-90 %) is far below the 1.5 s limit on every vertex
    assert "rise_time" not in found and "overshoot" not in found


def test_a_failing_choice_is_not_recommended_and_the_sentence_ends(impossible) -> None:  # type: ignore[no-untyped-def]
    d, spec = impossible
    req = spec.requirements("pitch")
    r = recommend([d], req)
    line = headline(r)
    assert line.startswith("NO DESIGN PASSES; the best failing design is pitch-lqr-ff.json (largest worst-case spec margin")
    assert line.endswith("written but not recommended")
    said = " ".join(verdict(r, [d], req))
    for name in ("settling time", "gain margin", "disk margin"):
        assert name in said
    summary = "\n".join(summary_lines("pitch", r, [d], req, "binds"))
    assert "none is recommended" in summary and "most robust" not in summary
    assert "settling time" in summary and "gain margin" in summary and "disk margin" in summary


def test_the_gain_file_lists_every_failure(impossible) -> None:  # type: ignore[no-untyped-def]
    from tuner.design.job import gain_file_of

    d, spec = impossible
    rig = load_rig("paper")
    gf = gain_file_of(d, rig, spec, False, Problem.build(rig, spec, ["pitch"]))
    listed = {f["requirement"] for f in gf.extra["predicted"]["failing"]}
    assert {f.requirement for f in failures(d.assessment, spec.requirements("pitch"))} == listed
    assert {"settling_time", "gain_margin_db", "disk_margin"} <= listed
    assert json.loads(json.dumps(gf.extra["predicted"]["failing"]))  # plain JSON


def _svg_text(path: Path) -> str:
    """The text drawn in an SVG written with its text kept as text, its white space (a wrapped title's lines) as one."""
    return " ".join(re.sub(r"<[^>]+>", " ", path.read_text()).split())


def test_the_plots_never_frame_a_failing_design_as_recommended(impossible, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    d, spec = impossible
    req = spec.requirements("pitch")
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        steps = _svg_text(plot_axis([d], req, tmp_path / "pitch.svg", "paper", recommended="lqr-ff"))
        loops = _svg_text(plot_loops([d], req, tmp_path / "pitch-loop.svg", "paper", 0.01, recommended="lqr-ff"))
        pushed = plot_pushes([d], req, tmp_path / "pitch-disturbance.svg", "paper", 0.01, recommended="lqr-ff")
    assert pushed is not None and "(recommended)" not in _svg_text(pushed) and "least failing" in _svg_text(pushed)
    assert "RECOMMENDED" not in steps and "NO DESIGN PASSES; least failing" in steps
    assert "settling time" in steps and "gain margin" in steps and "disk margin" in steps  # every failure in the title
    assert "(recommended)" not in loops and "least failing" in loops


def test_the_loop_plot_says_which_scenario_its_marks_are_from(paper_designs, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Judged on two vertices, one with the smaller disk margin (the plot's) and the other with the smaller gain and
    delay margins (the table's worst): the plot's labels give the set's worst beside the drawn scenario's own."""
    (lqr_ff, _), spec = paper_designs
    m = lqr_ff.assessment.stability
    assert m is not None
    dm, gm, dl = m.disk_margin, m.gain_margin_upper_db, m.delay_margin_ms
    i, j = next((i, j) for i in range(len(dm)) for j in range(len(dm))
                if dm[i] < dm[j] and round(gm[j], 1) < round(gm[i], 1) and round(dl[j], 1) < round(dl[i], 1))  # fmt: skip
    rig, req = load_rig("paper"), spec.requirements("pitch")
    cases = [lqr_ff.cases[i], lqr_ff.cases[j]]
    two = dataclasses.replace(lqr_ff, cases=cases, assessment=assess_on(lqr_ff.servo, cases, req, 0.01, trajectories=True,
                                                                        rig=rig))  # fmt: skip
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        text = _svg_text(plot_loops([two], req, tmp_path / "l.svg", "paper", 0.01))
    assert "every mark on the scenario of the worst disk margin" in text and cases[0].label in text
    assert f"gain margin {gm[i]:.1f} dB" in text and f"(worst of the set {gm[j]:.1f} dB)" in text
    assert f"delay margin {dl[i]:.1f} ms here (worst of the set {dl[j]:.1f} ms)" in text


def test_the_cost_is_the_peak_demand_python_control_finds_on_the_scenario_it_names(paper_designs) -> None:  # type: ignore[no-untyped-def]
    designs, spec = paper_designs
    req = spec.requirements("pitch")
    d = designs[0]
    line = cost(d, req, designs)
    found = re.match(r"peak \|u\| ([0-9.]+) of 50 PWM \(\d+%, worst of 66 scenarios, on (.+?)\); command noise ([0-9.]+) "
                     r"PWM RMS, limit 2.5 \(", line)  # fmt: skip
    assert found, line
    peak, label = float(found[1]), found[2]
    # the closed loop on that scenario, stepped by python-control (linear: the demand stays far below the 50 PWM clamp)
    cl = closed_loop(LQR_FF, scenario=label)
    t = np.arange(501) * 0.01
    u = control.forced_response(cl, T=t, U=np.full(t.shape, req.step)).outputs[1]
    assert float(np.max(np.abs(u))) == pytest.approx(peak, abs=0.051)
    # and no scenario of the set asks more
    for s in scenarios(load_rig("paper"), "pitch", spec.robustness)[:: 11]:
        other = control.forced_response(closed_loop(LQR_FF, scenario=s), T=t, U=np.full(t.shape, req.step)).outputs[1]
        assert float(np.max(np.abs(other))) <= peak + 0.051


def test_a_passing_choice_below_the_rules_floors_says_which_and_by_how_much(paper_designs) -> None:  # type: ignore[no-untyped-def]
    designs, spec = paper_designs
    req = spec.requirements("pitch")
    lqr_ff, lqr = designs
    assert lqr_ff.assessment.passed and not lqr.assessment.passed  # the paper's LQR settles too slowly (Table 3)
    r = recommend(designs, req)
    assert r.chosen is lqr_ff and headline(r) == "recommended pitch-lqr-ff.json passes"
    said = verdict(r, designs, req)
    floors = said[0]
    disk = float(np.min(lqr_ff.assessment.stability.value("disk_margin")))  # type: ignore[union-attr]
    assert floors.startswith("it passes the spec but misses the rule's spec margin floor")
    assert f"disk margin {disk:.3f} below the 0.5 floor ({0.5 - disk:.3f} short)" in floors
    assert "no design judged here meets it" in floors  # the other design fails the spec
    assert said[1].startswith("costs: peak |u| ")


def test_the_certificate_explanation_is_said_once(paper_designs) -> None:  # type: ignore[no-untyped-def]
    from tuner.design.certificate_text import certificate_lines

    designs, _ = paper_designs
    text = "\n".join(certificate_lines(designs))
    for d in designs:
        assert text.count(f"`{d.axis}-{d.controller}`") >= 1
        covers = d.certificate["covers"]
        rest = covers.partition(". ")[2]
        if rest:
            assert text.count(rest.rstrip(".")) == 1  # the shared remainder once, however many designs share it
        assert covers.partition(". ")[0] in text  # each design's own first sentence (its numbers) kept


def test_a_missed_settling_goal_says_which_judged_designs_meet_it(paper_designs) -> None:  # type: ignore[no-untyped-def]
    from tuner.design.recommend import settling
    from tuner.design.recommend_text import met_by

    (lqr_ff, lqr), _ = paper_designs
    worst = settling(lqr_ff)
    # python-control's settling time of the paper LQR-FF on its nominal loop is below the worst case over the set
    cl = closed_loop(LQR_FF)
    info = control.step_info(cl[0, 0], T=np.arange(501) * 0.01, SettlingTimeThreshold=0.05)
    assert info["SettlingTime"] <= worst + 0.01
    assert met_by(lqr, [lqr_ff, lqr], worst + 0.05) == f"met in this run by pitch-lqr-ff ({worst:.3f} s worst case)"
    assert met_by(lqr, [lqr_ff, lqr], worst - 0.05) == "no design tuned on pitch in this run meets it"
    assert met_by(lqr_ff, [lqr_ff], 0.5).startswith("no other family was tuned on pitch in this run")
    assert met_by(lqr_ff, [lqr_ff, lqr], 5.0) == "no design tuned on pitch in this run meets it"  # the LQR fails the spec
