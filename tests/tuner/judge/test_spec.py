"""Spec files: the embedded default is the paper's requirements (§4.0); every bad spec is an InputError naming the field."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import pytest

from plant.errors import InputError
from plant.uncertainty import Robustness
from support import assert_names_file_and_field
from tuner.judge.spec import load_spec, spec_from_record, spec_from_text

PAPER_TEXT = (resources.files("tuner") / "specs" / "paper.toml").read_text()


def test_default_spec_is_the_papers_requirements() -> None:
    spec = load_spec()
    assert spec.source == "paper"
    for axis in ("pitch", "roll"):
        req = spec.requirements(axis)
        assert req.rise_time == 1.5  # requirement 1
        assert (req.settling_time, req.settling_band) == (2.0, 0.05)  # requirement 2
        assert req.overshoot == 10.0  # requirement 3
        assert req.u_max == 50.0  # requirement 6
        assert 0 < req.steady_state_error < req.settling_band * 100  # requirement 4, "zero" read numerically
        assert req.horizon > req.settling_time
    yaw = spec.requirements("yaw")
    assert (yaw.rise_time, yaw.settling_time, yaw.u_max) == (5.0, 8.0, 50.0)  # requirement 5
    assert yaw.overshoot == math.inf and yaw.horizon > yaw.settling_time
    assert spec.robustness == Robustness()
    assert spec.as_dict()["axes"]["pitch"]["rise_time"] == 1.5


def test_a_spec_file_by_path(tmp_path: Path) -> None:
    path = tmp_path / "spec.toml"
    path.write_text("[yaw]\nrise_time = 4.0\nsettling_time = 6.0\nsettling_band = 0.02\novershoot = 5.0\n"
                    "steady_state_error = 1.0\nu_max = 40.0\nstep = 0.3\nhorizon = 10.0\n"
                    "[robustness]\ngain = 0.1\ndelay = [1]\n")  # fmt: skip
    spec = load_spec(path)
    assert spec.source == str(path)
    assert spec.requirements("yaw").settling_band == 0.02
    assert (spec.robustness.gain, spec.robustness.delay, spec.robustness.pole) == (0.1, (1,), 0.2)
    # issue 23: the tables it leaves out are the paper spec's (the paper's pitch rise time, requirement 1)
    assert spec.requirements("pitch").rise_time == 1.5 and "[pitch]" in spec.inherited


def _replace(old: str, new: str) -> str:
    assert old in PAPER_TEXT, old
    return PAPER_TEXT.replace(old, new, 1)


BAD_SPECS = [
    ("malformed TOML", _replace("[pitch]", "[pitch"), "(syntax)"),
    ("negative limit", _replace("settling_time = 2.0 ", "settling_time = -2.0 "), "pitch.settling_time"),
    ("text for a number", _replace("overshoot = 10.0 ", 'overshoot = "ten" '), "pitch.overshoot"),
    ("infinite step", _replace("step = 0.17453292519943295  #", "step = inf  #"), "pitch.step"),
    ("band of 100 %", _replace("settling_band = 0.05        #", "settling_band = 1.0        #"), "pitch.settling_band"),
    ("unknown requirement", _replace("[roll]", "[roll]\npeak_time = 1.0"), "roll.peak_time"),
    ("unknown axis table", PAPER_TEXT + "\n[heave]\nrise_time = 1.0\n", "heave"),
    ("unknown model", _replace('models = ["identified", "first-principles"]', 'models = ["fitted"]'), "robustness.models"),
    ("delay out of range", _replace("delay = [0, 1]", "delay = [0, 7]"), "robustness.delay"),
    ("negative actuator tau", _replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [-0.05, 0.15]"), "robustness.actuator_tau"),
    ("spread of 100 %", _replace("gain = 0.2 ", "gain = 1.0 "), "robustness.gain"),
    ("unknown robustness key", _replace("[robustness]", "[robustness]\nmass = 0.1"), "robustness.mass"),
    ("nominal not a bool", _replace("nominal = true", "nominal = 1"), "robustness.nominal"),
    ("horizon too large for a float", _replace("horizon = 5.0 ", "horizon = " + "9" * 400 + " "), "pitch.horizon"),
    ("limit too large for a float", _replace("u_max = 50.0 ", "u_max = " + "9" * 400 + " "), "pitch.u_max"),
    ("spread too large for a float", _replace("gain = 0.2 ", "gain = " + "9" * 400 + " "), "robustness.gain"),
    (
        "tau too large for a float",
        _replace("actuator_tau = [0.05, 0.15]", f"actuator_tau = [{'9' * 400}]"),
        "robustness.actuator_tau",
    ),
    ("integer beyond Python's digit limit", _replace("horizon = 5.0 ", "horizon = " + "9" * 5000 + " "), "(syntax)"),
    ("arrays nested too deeply", _replace("delay = [0, 1]", "delay = " + "[" * 100000), "(syntax)"),
    ("horizon of 1e9 s", _replace("horizon = 5.0 ", "horizon = 1e9 "), "pitch.horizon"),
    ("horizon of 1e6 s", _replace("horizon = 15.0 ", "horizon = 1e6 "), "yaw.horizon"),
    ("horizon past 600 s", _replace("horizon = 5.0 ", "horizon = 600.5 "), "pitch.horizon"),
    ("huge step", _replace("step = 0.17453292519943295  #", "step = 1e300  #"), "pitch.step"),
    ("step in degrees", _replace("step = 0.5235987755982988 ", "step = 30.0 "), "yaw.step"),
    ("zero step", _replace("step = 0.17453292519943295  #", "step = 0.0  #"), "pitch.step"),
    ("tiny actuator tau", _replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [1e-300]"), "robustness.actuator_tau"),
    (
        "actuator tau below 1 ms",
        _replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [0.05, 9e-4]"),
        "robustness.actuator_tau",
    ),
    ("actuator tau above 10 s", _replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [10.5]"), "robustness.actuator_tau"),
    ("actuator tau not a list", _replace("actuator_tau = [0.05, 0.15]", "actuator_tau = 0.1"), "robustness.actuator_tau"),
]


@pytest.mark.parametrize(("text", "field"), [(t, f) for _, t, f in BAD_SPECS], ids=[n for n, _, _ in BAD_SPECS])
def test_bad_spec_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    assert_names_file_and_field(load_spec, tmp_path / "bad-spec.toml", text, field)


def test_a_spec_file_that_is_not_utf8_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.toml"
    path.write_bytes(b"[pitch]\nrise_time = 1.5 # \xff\xfe\n")
    with pytest.raises(InputError) as info:
        load_spec(path)
    assert (info.value.source, info.value.field, info.value.value) == (str(path), "(file)", "byte 0xff at offset 26")
    assert "UTF-8" in info.value.expected and "\n" not in str(info.value)


def test_the_bounds_are_in_the_message_and_their_edges_load() -> None:
    with pytest.raises(InputError) as info:
        spec_from_text(_replace("horizon = 5.0 ", "horizon = 1e9 "), "long.toml")
    assert "at most 600 s" in info.value.expected
    with pytest.raises(InputError) as info:
        spec_from_text(_replace("step = 0.5235987755982988 ", "step = 30.0 "), "deg.toml")
    assert "at most 10 rad/s" in info.value.expected
    with pytest.raises(InputError) as info:
        spec_from_text(_replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [1e-300]"), "fast.toml")
    assert "[0.001, 10] s" in info.value.expected
    with pytest.raises(InputError) as info:
        spec_from_text(_replace("horizon = 5.0 ", "horizon = " + "9" * 400 + " "), "big.toml")
    assert info.value.value == "an integer of 400 digits"
    edges = (
        _replace("horizon = 5.0 ", "horizon = 600 ")
        .replace("step = 0.17453292519943295  #", "step = 10  #", 1)
        .replace("actuator_tau = [0.05, 0.15]", "actuator_tau = [0.001, 10]")
    )
    spec = spec_from_text(edges, "edges.toml")
    assert (spec.requirements("pitch").horizon, spec.requirements("pitch").step) == (600.0, 10.0)
    assert spec.robustness.actuator_tau == (0.001, 10.0)


def test_infinite_rise_and_settling_limits_stay_allowed() -> None:
    # "no requirement" is inf (the spec file's yaw overshoot); the horizon then has no settling limit to run past
    text = _replace("rise_time = 1.5             #", "rise_time = inf  #").replace(
        "settling_time = 2.0 ", "settling_time = inf ", 1
    )
    pitch = spec_from_text(text, "open.toml").requirements("pitch")
    assert (pitch.rise_time, pitch.settling_time, pitch.horizon) == (math.inf, math.inf, 5.0)


def test_empty_and_missing_specs(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        spec_from_text("", "empty.toml")
    assert info.value.field == "(tables)"
    with pytest.raises(InputError) as info:
        load_spec(tmp_path / "absent.toml")
    assert info.value.source == str(tmp_path / "absent.toml")


def test_a_horizon_must_run_past_the_settling_limit() -> None:
    # pitch settles within 2 s (paper §4.0) and the steady-state error is the mean over the last 0.5 s of
    # the horizon (the spec file's own comment): a horizon shorter than 2.5 s cannot judge both
    for horizon in ("1.5", "2.4"):
        with pytest.raises(InputError) as info:
            spec_from_text(_replace("horizon = 5.0 ", f"horizon = {horizon} "), "short.toml")
        assert (info.value.source, info.value.field, info.value.value) == ("short.toml", "pitch.horizon", float(horizon))
        assert "settling_time + 0.5 = 2.5 s" in str(info.value)
    assert spec_from_text(_replace("horizon = 5.0 ", "horizon = 2.5 "), "edge.toml").requirements("pitch").horizon == 2.5
    unlimited = _replace("horizon = 5.0 ", "horizon = 1.0 ").replace("settling_time = 2.0 ", "settling_time = inf ", 1)
    assert spec_from_text(unlimited, "no-settling.toml").requirements("pitch").horizon == 1.0  # no limit to run past


def test_the_spec_a_gain_file_records_reads_back_as_the_spec(tmp_path: Path) -> None:
    """Issue 9: deploy judges a file against the spec it records; JSON turns tuples into lists and inf into null."""
    import json

    spec = load_spec(None)
    recorded = json.loads(json.dumps(spec.as_dict(), default=list).replace("Infinity", "null"))
    assert recorded["axes"]["yaw"]["overshoot"] is None  # as a gain file holds it
    assert spec_from_record(recorded, "g.json") == spec
    recorded["axes"]["pitch"]["horizon"] = -1.0
    with pytest.raises(InputError) as err:
        spec_from_record(recorded, "g.json")
    assert (err.value.source, err.value.field) == ("g.json", "spec.axes.pitch.horizon")
    recorded["axes"]["pitch"]["horizon"], recorded["robustness"]["delay"] = 5.0, [0, 99]
    with pytest.raises(InputError) as err:
        spec_from_record(recorded, "g.json")
    assert err.value.field == "spec.robustness.delay"


def _with_step(line: str) -> str:
    """The paper spec with its pitch step line replaced by ``line`` (empty: removed)."""
    head, rest = PAPER_TEXT.split("[pitch]", 1)
    old = next(x for x in rest.splitlines() if x.startswith("step = "))
    return head + "[pitch]" + rest.replace(old, line, 1)


def test_the_step_may_name_its_unit_in_degrees() -> None:
    """``step_deg = 10`` is the paper's 10 deg step (Figs. 14-18), the same requirement as ``step = 0.1745...`` rad."""
    spec = spec_from_text(_with_step("step_deg = 10.0"), "s.toml")
    assert spec.requirements("pitch").step == pytest.approx(math.pi / 18, rel=1e-15)
    assert spec.requirements("pitch") == load_spec().requirements("pitch")  # and what a gain file records, in rad
    assert spec_from_text(_with_step("step_rad = 0.2"), "s.toml").requirements("pitch").step == 0.2


def test_a_step_given_twice_or_in_degrees_without_saying_so_is_refused_naming_the_field() -> None:
    twice = _with_step("step = 0.2\nstep_deg = 10.0")
    with pytest.raises(InputError) as exc:
        spec_from_text(twice, "s.toml")
    assert str(exc.value).startswith("s.toml: pitch.step_deg = 10.0: expected only one of step, step_deg")
    with pytest.raises(InputError) as exc:
        spec_from_text(_with_step("step = 30"), "s.toml")  # 30 deg written into the radian field
    assert "pitch.step = 30.0" in str(exc.value) and "step_deg" in str(exc.value)
    with pytest.raises(InputError, match=r"pitch\.step_deg = 'ten'"):
        spec_from_text(_with_step('step_deg = "ten"'), "s.toml")


def test_the_paper_spec_states_its_unit_convention() -> None:
    assert "Units: SI (s, rad, rad/s, N m) or a fraction unless" in PAPER_TEXT and "_deg" in PAPER_TEXT
