"""Rig files: the embedded paper rig holds Table 1, Eq. 15, 20, 22-23; every bad rig file is an InputError naming the field."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import AXES, load_rig, rig_from_text

PAPER_TEXT = (resources.files("plant") / "rigs" / "paper.toml").read_text()


def test_paper_rig_is_the_papers() -> None:
    rig = load_rig("paper")
    assert rig.name == "paper"
    assert rig.sample_time == 0.01  # 100 Hz, §2.2
    assert rig.u_max == 50.0  # ±50 servo PWM, §4.4
    p = rig.params
    assert (p.inertia, p.damping, p.mass, p.cg_offset, p.arm, p.arm_angle, p.gravity) == (
        0.01,
        0.02658,
        0.780,
        0.02,
        0.225,
        0.785,
        9.81,
    )
    assert (rig.thrust.gain, rig.thrust.tau) == (0.03, 0.1)  # Eq. 22
    assert (rig.torque.gain, rig.torque.tau) == (0.0006, 0.1)  # Eq. 23
    assert rig.actuator("pitch") == rig.thrust and rig.actuator("yaw") == rig.torque
    ident = rig.models["pitch"]["identified"]
    assert (ident.num, ident.den) == ((60.0,), (1.0, 3.3, 13.6))  # Eq. 15
    assert rig.models["yaw"]["identified"].den == (1.0, 1.196)  # Eq. 20
    assert rig.models["yaw"]["identified"].num == (306.0,)
    assert len(rig.sha256) == 64


def test_axes_models_and_nominal() -> None:
    rig = load_rig()
    assert set(rig.models) == set(AXES)
    # Roll is pitch unless the file says otherwise (geometric symmetry, §3.1).
    assert rig.models["roll"] == rig.models["pitch"]
    assert list(rig.axis_models("pitch")) == ["identified", "first-principles"]
    assert list(rig.axis_models("yaw")) == ["identified"]  # no first-principles yaw model: b_psi is unknown (§3.2)
    name, tf = rig.nominal_model("roll")
    assert name == "identified" and tf.den == (1.0, 3.3, 13.6)
    fp = rig.models["pitch"]["first-principles"]
    np.testing.assert_allclose(fp.den, (1.0, 2.658, 15.3036), rtol=1e-12)  # Eq. 13 with Table 1


def test_rig_file_by_path_with_a_roll_model(tmp_path: Path) -> None:
    text = PAPER_TEXT + "\n[models.roll]\nidentified = { num = [50.0], den = [1.0, 3.0, 12.0] }\n"
    path = tmp_path / "rig.toml"
    path.write_text(text)
    rig = load_rig(path)
    assert rig.source == str(path)
    assert rig.models["roll"]["identified"].num == (50.0,)
    assert rig.models["pitch"]["identified"].num == (60.0,)


def _replace(old: str, new: str) -> str:
    assert old in PAPER_TEXT, old
    return PAPER_TEXT.replace(old, new, 1)


BAD_RIGS = [
    ("malformed TOML", _replace("inertia = 0.01", "inertia = = 0.01"), "(syntax)"),
    ("missing field", _replace("inertia = 0.01", ""), "params.inertia"),
    ("missing table", _replace("[params]", "[parameters]"), "params"),
    ("negative inertia", _replace("inertia = 0.01", "inertia = -0.01"), "params.inertia"),
    ("zero mass", _replace("mass = 0.780", "mass = 0"), "params.mass"),
    ("text for a number", _replace("damping = 0.02658", 'damping = "low"'), "params.damping"),
    ("negative actuator tau", _replace("gain = 0.03, tau = 0.1", "gain = 0.03, tau = -0.1"), "actuator.thrust.tau"),
    ("missing actuator", _replace("torque = { gain = 0.0006, tau = 0.1 }", ""), "actuator.torque"),
    ("improper transfer function", _replace("num = [60.0]", "num = [1.0, 0.0, 60.0]"), "models.pitch.identified.num"),
    ("wrong model order", _replace("den = [1.0, 1.196]", "den = [1.0, 1.0, 1.196]"), "models.yaw.identified.den"),
    ("unknown axis", PAPER_TEXT + "\n[models.heave]\nidentified = { num = [1.0], den = [1.0, 1.0] }\n", "models.heave"),
    ("unknown model kind", _replace("identified = { num = [60.0]", "fitted = { num = [60.0]"), "models.pitch.fitted"),
    ("delay out of range", _replace("delay = 1 ", "delay = 9 "), "delay"),
    ("non-positive sample time", _replace("sample_time = 0.01", "sample_time = 0.0"), "sample_time"),
    ("sample time of 1e-300 s", _replace("sample_time = 0.01", "sample_time = 1e-300"), "sample_time"),
    ("loop faster than 10 kHz", _replace("sample_time = 0.01", "sample_time = 5e-5"), "sample_time"),
    ("loop slower than 1 Hz", _replace("sample_time = 0.01", "sample_time = 1.5"), "sample_time"),
    ("sample time of 1e6 s", _replace("sample_time = 0.01", "sample_time = 1e6"), "sample_time"),
    ("integer too large for a float", _replace("inertia = 0.01", "inertia = " + "9" * 400), "params.inertia"),
    ("actuator gain too large for a float", _replace("gain = 0.03,", f"gain = {'9' * 400},"), "actuator.thrust.gain"),
    ("model coefficient too large for a float", _replace("num = [60.0]", f"num = [{'6' * 400}]"), "models.pitch.identified.num"),
    ("integer beyond Python's digit limit", _replace("mass = 0.780", "mass = " + "7" * 5000), "(syntax)"),
    ("arrays nested too deeply", PAPER_TEXT + "\nnested = " + "[" * 100000, "(syntax)"),
    ("inline tables nested too deeply", PAPER_TEXT + "\nnested = " + "{ a = " * 100000, "(syntax)"),
]


@pytest.mark.parametrize(("text", "field"), [(t, f) for _, t, f in BAD_RIGS], ids=[n for n, _, _ in BAD_RIGS])
def test_bad_rig_file_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "bad-rig.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_rig(path)
    assert info.value.source == str(path)
    assert info.value.field == field
    message = str(info.value)
    assert str(path) in message and field in message and "expected" in message and "\n" not in message


def test_an_integer_too_large_for_a_float_is_named_by_its_size(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        rig_from_text(_replace("inertia = 0.01", "inertia = " + "9" * 400), "big.toml")
    assert info.value.value == "an integer of 400 digits" and len(str(info.value)) < 200


def test_a_rig_file_that_is_not_utf8_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.toml"
    path.write_bytes(bytes(range(256)) * 4)  # 0x80 at offset 128 is no UTF-8 start byte
    with pytest.raises(InputError) as info:
        load_rig(path)
    assert (info.value.source, info.value.field, info.value.value) == (str(path), "(file)", "byte 0x80 at offset 128")
    assert "UTF-8" in info.value.expected and "\n" not in str(info.value)


@pytest.mark.parametrize("sample_time", ["1e-4", "1.0"])
def test_the_sample_time_bounds_are_loops_of_10_khz_and_1_hz(sample_time: str) -> None:
    assert rig_from_text(_replace("sample_time = 0.01", f"sample_time = {sample_time}"), "edge.toml").sample_time == float(
        sample_time
    )
    with pytest.raises(InputError) as info:
        rig_from_text(_replace("sample_time = 0.01", "sample_time = 2.0"), "slow.toml")
    assert "1 Hz and 10 kHz" in info.value.expected


EXAMPLE_RIGS = sorted((Path(__file__).parents[2] / "examples" / "rigs").glob("*.toml"))


@pytest.mark.parametrize("rig", ["paper", *EXAMPLE_RIGS], ids=["paper", *(p.stem for p in EXAMPLE_RIGS)])
def test_the_embedded_and_example_rigs_load_without_a_warning(rig: str | Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert len(EXAMPLE_RIGS) >= 3
    load_rig(rig)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("delay = 1 ", "delay = 1\ndealy = 2 ", "dealy"),
        ("inertia = 0.01 ", "inertia = 0.01\ninertai = 0.5 ", "params.inertai"),
        ("thrust = { gain = 0.03, tau = 0.1 }", "thrust = { gain = 0.03, tau = 0.1, tua = 0.5 }", "actuator.thrust.tua"),
        ("[actuator]", "[actuator]\nthurst = { gain = 1.0, tau = 0.5 }", "actuator.thurst"),
    ],
    ids=["top-level", "params", "actuator-field", "actuator"],
)
def test_a_misspelled_key_is_one_warning_line_and_the_rig_still_loads(
    old: str, new: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    text = _replace(old, new)
    rig = rig_from_text(text, "typo.toml")
    paper = load_rig("paper")
    assert (rig.delay, rig.params, rig.thrust, rig.torque) == (paper.delay, paper.params, paper.thrust, paper.torque)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"tune: warning: typo.toml: unknown key {key!r} (ignored; known: ")
    again = rig_from_text(text, "typo.toml")  # a command loads its rig more than once: it is told once
    assert capsys.readouterr().err == "" and again == rig


def test_added_tables_and_the_misspelled_key_of_a_missing_field(capsys: pytest.CaptureFixture[str]) -> None:
    # DESIGN.md: a rig file may add tables (tune identify adds [identification]); only scalars are suspect
    added = PAPER_TEXT + '\n[identification.pitch]\nlog = "run.csv"\n\n[[notes]]\ntext = "rebuilt arm"\n'
    rig_from_text(added, "added.toml")
    assert capsys.readouterr().err == ""
    # a misspelled field that is then missing: the warning says why, the error stops the load
    with pytest.raises(InputError) as info:
        rig_from_text(_replace("inertia = 0.01 ", "inertai = 0.01 "), "missing-field.toml")
    assert info.value.field == "params.inertia"
    assert "unknown key 'params.inertai'" in capsys.readouterr().err


def test_unknown_rig_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        load_rig("no-such-rig")
    assert info.value.field == "rig"
    with pytest.raises(InputError) as info:
        load_rig(tmp_path / "absent.toml")
    assert info.value.source == str(tmp_path / "absent.toml")


def test_unknown_axis_is_an_input_error() -> None:
    rig = load_rig()
    with pytest.raises(InputError) as info:
        rig.axis_models("heave")
    assert info.value.field == "axis" and info.value.value == "heave"


def test_rig_without_a_yaw_model_says_so() -> None:
    rig = rig_from_text(
        _replace("[models.yaw]                # yaw rate r(s)/tau(s)\nidentified = { num = [306.0], den = [1.0, 1.196] }", ""),
        "noyaw.toml",
    )
    with pytest.raises(InputError) as info:
        rig.axis_models("yaw")
    assert (info.value.source, info.value.field) == ("noyaw.toml", "models.yaw")


def test_negative_cg_offset_is_the_inverted_rig() -> None:
    rig = rig_from_text(_replace("cg_offset = 0.02 ", "cg_offset = -0.02 "), "inverted.toml")
    fp = rig.models["pitch"]["first-principles"]
    assert fp.den[2] < 0 and max(r.real for r in fp.poles()) > 0
    assert math.isclose(fp.den[2], -15.3036, rel_tol=1e-12)


@pytest.mark.parametrize("alpha", ["0.0", "-0.785", "1.5707963267948966", "2.356"])
def test_an_arm_angle_outside_0_to_90_deg_is_refused(alpha: str) -> None:
    # pitch torque is 4 R cos(alpha) F (Eq. 13), roll torque goes with sin(alpha): both must be positive
    with pytest.raises(InputError) as info:
        rig_from_text(_replace("arm_angle = 0.785", f"arm_angle = {alpha}"), "bad.toml")
    assert (info.value.field, info.value.value) == ("params.arm_angle", float(alpha))
    assert "(0, pi/2)" in str(info.value)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        # b/I = 2.7e298 1/s: a mode 1e296 times faster than the 100 Hz loop, whose ZOH form overflows
        ("inertia = 0.01 ", "inertia = 1e-300 ", "params"),
        ("inertia = 0.01 ", "inertia = 1e-310 ", "params"),  # 4 R cos(alpha) / I is inf itself
        ("den = [1.0, 1.196]", "den = [1.0, 1e300]", "models.yaw.identified"),
    ],
    ids=["tiny-inertia", "subnormal-inertia", "yaw-pole-far-beyond-the-loop"],
)
def test_a_model_that_overflows_when_sampled_is_refused(old: str, new: str, field: str) -> None:
    with pytest.raises(InputError) as info:
        rig_from_text(_replace(old, new), "bad.toml")
    assert (info.value.source, info.value.field) == ("bad.toml", field)
    assert "finite" in info.value.expected and "\n" not in str(info.value)
