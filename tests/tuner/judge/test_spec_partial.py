"""Issue 23: a spec file states what it changes; the rest is the paper's spec (tuner/specs/paper.toml), said in one line.

Also: a time in milliseconds is refused as a unit slip on the field that holds it, and a misspelt field is answered
with the nearest one. The facts are the paper's requirements (section 4.0) and the file the user wrote.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from plant.errors import InputError
from tuner.judge.spec import inherited_note, load_spec


def _spec_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "partial.toml"
    path.write_text(text)
    return path


def test_a_spec_that_sets_one_field_takes_every_other_from_the_paper(tmp_path: Path) -> None:
    spec = load_spec(_spec_file(tmp_path, "[pitch]\nsettling_time = 1.0\n"))
    pitch = spec.requirements("pitch")
    assert pitch.settling_time == 1.0  # what the file says
    # the paper's section 4.0: rise 1.5 s, 10 % overshoot, 50 PWM; yaw 5 s / 8 s; a 10 deg step
    assert (pitch.rise_time, pitch.overshoot, pitch.u_max) == (1.5, 10.0, 50.0)
    assert pitch.step == pytest.approx(math.radians(10.0), rel=1e-15)
    assert (spec.requirements("yaw").rise_time, spec.requirements("yaw").settling_time) == (5.0, 8.0)
    assert spec.requirements("roll").settling_time == 2.0  # roll is its own table, inherited whole
    assert spec.robustness.gain == 0.2 and spec.robustness.delay == (0, 1)
    assert "pitch.settling_time" not in spec.inherited and "pitch.rise_time" in spec.inherited
    assert {"[roll]", "[yaw]", "[robustness]"} <= set(spec.inherited)
    note = inherited_note(spec)
    assert note is not None and "\n" not in note and "tuner/specs/paper.toml" in note
    assert "rise_time" in note and "[roll]" in note and "settling_time," not in note.split("pitch.")[1].split("}")[0]


def test_the_full_effective_spec_is_what_a_gain_file_records(tmp_path: Path) -> None:
    record = load_spec(_spec_file(tmp_path, "[pitch]\nsettling_time = 1.0\n")).as_dict()
    paper = load_spec().as_dict()
    assert record["axes"]["pitch"] == {**paper["axes"]["pitch"], "settling_time": 1.0}
    assert record["axes"]["yaw"] == paper["axes"]["yaw"] and record["robustness"] == paper["robustness"]
    assert "pitch.rise_time" in record["inherited"]


def test_the_paper_spec_and_a_whole_file_inherit_nothing(tmp_path: Path) -> None:
    assert load_spec().inherited == () and inherited_note(load_spec()) is None
    whole = Path(__file__).parents[3] / "tuner" / "specs" / "paper.toml"
    copy = _spec_file(tmp_path, whole.read_text())
    assert load_spec(copy).inherited == ()


def test_a_step_in_degrees_replaces_the_papers_step_in_radians(tmp_path: Path) -> None:
    spec = load_spec(_spec_file(tmp_path, "[pitch]\nstep_deg = 5.0\n"))
    assert spec.requirements("pitch").step == pytest.approx(math.radians(5.0), rel=1e-15)


def test_an_inherited_horizon_too_short_for_the_files_settling_time_says_it_is_the_papers(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        load_spec(_spec_file(tmp_path, "[pitch]\nsettling_time = 6.0\n"))  # the paper's horizon is 5 s
    assert info.value.field == "pitch.horizon" and "the paper spec's: set pitch.horizon in the file" in str(info.value)


@pytest.mark.parametrize(
    ("line", "field", "reading"),
    [
        ("settling_time = 800", "pitch.settling_time", "800 ms would be 0.8 s"),
        ("rise_time = 700", "pitch.rise_time", "700 ms would be 0.7 s"),
        ("disturbance_recovery = 4000", "pitch.disturbance_recovery", "4000 ms would be 4 s"),
        ("horizon = 5000\nsettling_time = 2000", "pitch.settling_time", "2000 ms would be 2 s"),
    ],
)
def test_a_time_in_milliseconds_is_a_unit_slip_on_its_own_field(tmp_path: Path, line: str, field: str, reading: str) -> None:
    path = _spec_file(tmp_path, f"[pitch]\n{line}\n")
    with pytest.raises(InputError) as info:
        load_spec(path)
    message = str(info.value)
    assert (info.value.source, info.value.field) == (str(path), field)
    assert f"a unit slip? {reading}" in message and "\n" not in message and "horizon = 5.0" not in message


def test_a_long_time_in_seconds_within_the_bounds_still_loads(tmp_path: Path) -> None:
    spec = load_spec(_spec_file(tmp_path, "[yaw]\nsettling_time = 60\nrise_time = 30\nhorizon = 61\n"))
    assert (spec.requirements("yaw").settling_time, spec.requirements("yaw").horizon) == (60.0, 61.0)


@pytest.mark.parametrize(
    ("text", "field", "hint"),
    [
        ("[pitch]\nsetling_time = 1.0\n", "pitch.setling_time", "did you mean settling_time?"),
        ("[robustness]\ndelays = [0]\n", "robustness.delays", "did you mean delay?"),
        ("[pich]\nrise_time = 1.0\n", "pich", "did you mean [pitch]?"),
    ],
)
def test_a_misspelt_name_is_answered_with_the_nearest(tmp_path: Path, text: str, field: str, hint: str) -> None:
    with pytest.raises(InputError) as info:
        load_spec(_spec_file(tmp_path, text))
    assert info.value.field == field and hint in str(info.value)
    assert "step_rad" not in str(info.value)  # not the list of every field


def test_a_name_near_nothing_still_lists_the_fields(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        load_spec(_spec_file(tmp_path, "[pitch]\nzzzz = 1.0\n"))
    assert "one of rise_time, settling_time" in str(info.value)


def test_a_missing_spec_file_is_one_clean_line(tmp_path: Path) -> None:
    path = tmp_path / "nothere.toml"
    with pytest.raises(InputError) as info:
        load_spec(path)
    assert str(info.value) == f"{path}: no such file or directory: expected a readable spec file (TOML)"
