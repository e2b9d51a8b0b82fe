"""An identified rig file's range widens the spec's, never silently narrows it; a spec step in degrees is refused.

The chain is the README's, through the real CLI: `tune excite`, `tune deploy --sim --profile`,
`tune identify --write`, `tune design --rig`. The facts checked come from outside the code: the
paper spec file's ±20 % (read with tomllib), the rig file `tune identify` wrote (read with tomllib),
the paper's Eq. 15 model, and the ±35 deg envelope of the runtime's safe stop.
"""

from __future__ import annotations

import json
import math
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from plant.rig import load_rig
from plant.uncertainty import Robustness, robustness_for, scenarios
from support import REPO, run_tune
from tuner.judge.spec import load_spec

SPEC_TEXT = (resources.files("tuner") / "specs" / "paper.toml").read_text()
SPEC = tomllib.loads(SPEC_TEXT)["robustness"]  # the paper spec's ±20 %, as the file says it
PAPER_RIG = (REPO / "plant" / "rigs" / "paper.toml").read_text()


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rig file `tune identify --write` makes from a simulated PRBS run of the paper rig's pitch axis."""
    out = tmp_path_factory.mktemp("chain")
    profile, log, rig = out / "pitch-prbs.csv", out / "pitch-run.csv", out / "my-rig.toml"
    for args in (
        ("excite", "--axis", "pitch", "--signal", "prbs", "--out", str(profile)),
        ("deploy", "--sim", "--noise", "--profile", str(profile), "--log", str(log)),
        ("identify", str(log), "--axis", "pitch", "--rig", "paper", "--write", str(rig)),
    ):
        run = run_tune(*args)
        assert run.returncode == 0, (args, run.stderr)
    return rig


@pytest.mark.slow
def test_design_on_an_identified_rig_keeps_the_specs_wider_range(identified: Path, tmp_path: Path) -> None:
    data = tomllib.loads(identified.read_text())
    pitch_range = data["uncertainty"]["pitch"]
    assert set(data["uncertainty"]) == {"pitch"}  # roll and yaw were not identified
    assert max(pitch_range.values()) < SPEC["gain"] == SPEC["damping"] == SPEC["stiffness"] == 0.2  # the data are narrower

    out = tmp_path / "gains"
    # one family on every axis is enough: the judged set is the axis's, whatever the family
    run = run_tune("design", "--rig", str(identified), "--controller", "lqr", "--out", str(out))
    assert run.returncode in (0, 1), run.stderr
    said = " ".join(run.stdout.split())  # the table wraps; the sentence is one line
    summary = (out / "summary.md").read_text()
    for axis in ("pitch", "roll"):
        sentence = f"{axis} judged on gain ±20 %, damping ±20 %, stiffness ±20 % (the spec's;"
        assert sentence in said and sentence in summary
    assert "[uncertainty.pitch]" in said and "is narrower and does not replace it" in said
    assert "yaw judged on gain ±20 %, pole ±20 % (the spec's; the rig file identified no range for yaw)" in summary

    for path in sorted(out.glob("*.json")):
        doc = json.loads(path.read_text())
        judged = doc["design"]["uncertainty_set"]
        names = ("gain", "pole") if doc["axis"] == "yaw" else ("gain", "damping", "stiffness")
        assert {n: judged[n] for n in names} == {n: SPEC[n] for n in names}, path.name
        assert set(judged["spreads_from"].values()) == {"spec [robustness]"}, path.name
        tables = {v["table"] for v in judged.get("identified_spreads", {}).values()}
        assert tables == (set() if doc["axis"] == "yaw" else {"uncertainty.pitch"}), path.name  # roll cites pitch's, which exists
        if doc["axis"] != "yaw":
            assert doc["predicted"]["scenarios"] == 66  # 2 models x 2^3 vertices x 2 lags x 2 delays + 2 nominals
    assert "uncertainty.roll" not in " ".join([run.stdout, summary, *(p.read_text() for p in out.glob("*.json"))])


def test_the_judged_vertices_are_the_specs_around_the_identified_model(identified: Path) -> None:
    rig = load_rig(identified)
    model = rig.nominal_model("pitch")[1]
    for axis in ("pitch", "roll"):
        cases = [c for c in scenarios(rig, axis, load_spec().robustness) if c.model == "identified" and "nominal" not in c.label]
        ratios = {round(c.plant.num[0] / model.num[0], 12) for c in cases}
        ratios |= {round(c.plant.den[i] / model.den[i], 12) for c in cases for i in (1, 2)}
        assert ratios == {0.8, 1.2}, (axis, ratios)


def rig_with(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(PAPER_RIG + "\n" + extra)
    return path


def test_a_wider_identified_range_widens_the_set_coefficient_by_coefficient(tmp_path: Path) -> None:
    spec = Robustness(gain=0.2, damping=0.2, stiffness=0.2, pole=0.2)
    rig = load_rig(rig_with(tmp_path, "[uncertainty.pitch]\ngain = 0.3\ndamping = 0.05\n\n[uncertainty.yaw]\npole = 0.35\n"))
    assert robustness_for(rig, "pitch", spec) == Robustness(gain=0.3, damping=0.2, stiffness=0.2, pole=0.2)
    assert robustness_for(rig, "roll", spec) == robustness_for(rig, "pitch", spec)  # roll's model is pitch's (no [models.roll])
    assert robustness_for(rig, "yaw", spec) == Robustness(gain=0.2, damping=0.2, stiffness=0.2, pole=0.35)
    gains = {round(c.plant.num[0] / 60.0, 12) for c in scenarios(rig, "pitch", spec) if c.model == "identified"}
    assert gains == {0.7, 1.0, 1.3}  # Eq. 15's 60 at ±30 %, and the nominal
    assert robustness_for(rig, "pitch", Robustness(gain=0.0, damping=0.0, stiffness=0.0)) == Robustness(
        gain=0.3, damping=0.05, stiffness=0.0
    )  # a spec that asks for no range of its own gets the data's: narrowing is asked for, in the spec


def test_roll_with_a_model_of_its_own_keeps_the_specs_range(tmp_path: Path) -> None:
    own_roll = "[models.roll]\nidentified = { num = [55.0], den = [1.0, 3.0, 12.0] }\n\n"
    rig = load_rig(rig_with(tmp_path, own_roll + "[uncertainty.pitch]\ngain = 0.4\n"))
    assert robustness_for(rig, "roll", Robustness()) == Robustness()  # roll was not identified: the spec's
    assert robustness_for(rig, "pitch", Robustness()).gain == 0.4


# ---------------------------------------------------------------------- a spec step in degrees


def spec_with_step(tmp_path: Path, axis: str, step: float) -> Path:
    data = SPEC_TEXT.split(f"[{axis}]", 1)
    head, rest = data[0], data[1]
    line = next(x for x in rest.splitlines() if x.startswith("step = "))
    path = tmp_path / "deg.toml"
    path.write_text(head + f"[{axis}]" + rest.replace(line, f"step = {step!r}", 1))
    return path


def test_a_pitch_step_in_degrees_is_refused_before_any_tuning(tmp_path: Path) -> None:
    spec = spec_with_step(tmp_path, "pitch", 10.0)  # 10 deg typed into a rad field: 573 deg
    out = tmp_path / "g"
    run = run_tune("design", "--spec", str(spec), "--axis", "pitch", "--out", str(out))
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    expected = f"tune: error: {spec}: pitch.step = 10.0: expected a step (rad) below the ±35 deg safety envelope"
    assert line.startswith(expected), line
    assert "573 deg" in line and "--force" in line and not out.exists()
    sweep = run_tune("sweep", str(REPO / "tuner" / "examples" / "paper-pid-pitch.json"), "--spec", str(spec),
                     "--samples", "10", "--out", str(tmp_path / "s"))  # fmt: skip
    assert sweep.returncode == 2 and "pitch.step = 10.0" in sweep.stderr and not (tmp_path / "s").exists()


def test_a_yaw_step_beyond_what_the_rig_can_hold_is_refused_and_force_warns(tmp_path: Path) -> None:
    # the paper rig holds 50 PWM x 0.0006 N m/PWM x 306/1.196 = 7.68 rad/s of yaw rate at full command (Eq. 20, 23)
    reach = 50.0 * 0.0006 * 306.0 / 1.196
    spec = spec_with_step(tmp_path, "yaw", 9.0)
    run = run_tune("design", "--spec", str(spec), "--axis", "yaw", "--nominal", "--out", str(tmp_path / "g"))
    [line] = run.stderr.strip().splitlines()
    assert run.returncode == 2 and line.startswith(f"tune: error: {spec}: yaw.step = 9.0: expected a step (rad/s) below "), line
    assert f"({reach:.3g} rad/s)" in line and f"{math.degrees(reach):.3g} deg/s" in line
    forced = run_tune("design", "--spec", str(spec), "--axis", "yaw", "--nominal", "--out", str(tmp_path / "g"), "--force")
    assert forced.returncode in (0, 1) and forced.stderr.startswith("tune: warning (--force): ")
    ok = spec_with_step(tmp_path, "yaw", 0.5 * reach)
    assert "warning" not in run_tune("design", "--spec", str(ok), "--axis", "yaw", "--nominal", "--out",
                                     str(tmp_path / "h")).stderr  # fmt: skip
