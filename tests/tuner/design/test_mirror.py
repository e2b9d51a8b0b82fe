"""Roll's design on a symmetric rig: pitch's search reused, and its verdict too where roll's plants are pitch's.

On the paper rig roll's model is pitch's (plant/rigs/paper.toml: "roll is the same unless [models.roll] says
otherwise"), so the job reuses pitch's claimed verdict on roll instead of judging the same law on the same plants
again (issue 25). Each test judges the law afresh on roll, as the job did before, and finds what the reuse writes.
"""

from __future__ import annotations

import math
from pathlib import Path

from plant.rig import load_rig
from tuner.design.axis import design
from tuner.design.claim import claimed
from tuner.design.job import _mirror, _mirrored, gain_file_of
from tuner.design.problem import Problem
from tuner.judge.spec import load_spec

RIG = load_rig()
SPEC = load_spec(None)


def test_the_reused_verdict_on_roll_is_the_one_judging_it_on_roll_gives() -> None:
    problem = Problem.build(RIG, SPEC, ["pitch", "roll"])
    assert problem.same_plants("roll", "pitch")
    pitch = claimed(design(RIG, SPEC, "pitch", "lqr", effort=0.02, problem=problem), RIG, SPEC, problem)
    reused = _mirrored(pitch, RIG, SPEC, problem)
    judged = claimed(_mirror(pitch, RIG, SPEC, problem), RIG, SPEC, problem)  # roll's scenarios, box and noise, afresh
    assert reused.axis == judged.axis == "roll" and all(c.axis == "roll" for c in reused.cases)
    assert [c.label for c in reused.cases] == [c.label for c in judged.cases]
    a = gain_file_of(reused, RIG, SPEC, False, problem).extra
    b = gain_file_of(judged, RIG, SPEC, False, problem).extra
    assert a["predicted"] == b["predicted"]  # every figure: scenarios, interior plants, command noise, margins, push
    assert a["design"]["uncertainty_set"] == b["design"]["uncertainty_set"]
    assert "pitch's plant for plant" in reused.method and "plant for plant" not in judged.method


def test_a_rig_whose_roll_differs_is_judged_on_roll(tmp_path: Path) -> None:
    text = (Path(__file__).parents[3] / "plant" / "rigs" / "paper.toml").read_text()
    rig_file = tmp_path / "lopsided.toml"
    rig_file.write_text(text.replace("[models.yaw]", "[models.roll]\nidentified = { num = [66.0], den = [1.0, 3.3, 13.6] }\n\n"
                                                     "[models.yaw]"))  # fmt: skip
    rig = load_rig(rig_file)
    problem = Problem.build(rig, SPEC, ["pitch", "roll"])
    assert not problem.same_plants("roll", "pitch")
    pitch = claimed(design(rig, SPEC, "pitch", "lqr", effort=0.02, problem=problem), rig, SPEC, problem)
    roll = _mirrored(pitch, rig, SPEC, problem)
    assert "plant for plant" not in roll.method
    # judged on roll's plants (its nominal has 10 % more gain): its figures are not pitch's
    assert not math.isclose(roll.assessment.nominal["peak_u"], pitch.assessment.nominal["peak_u"], rel_tol=1e-6)
