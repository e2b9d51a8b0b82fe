"""Gain files (DESIGN.md format): the examples, the canonical law they give, writing without overwriting, bad input."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from plant.errors import InputError
from runtime.laws import LQRGains, PIDGains, ServoGains
from support import assert_names_file_and_field
from tuner.gainfile import SCHEMA, GainFile, load_gain_file, write_gain_file

EXAMPLES = Path(str(resources.files("tuner") / "examples"))


def test_examples_load_into_their_laws() -> None:
    pid = load_gain_file(EXAMPLES / "paper-pid-pitch.json")
    assert (pid.axis, pid.controller, pid.sample_time, pid.u_max) == ("pitch", "pid", 0.01, 50.0)
    assert isinstance(pid.law(), PIDGains)
    assert pid.servo() == ServoGains(
        kr=pid.gains["kp"], ky=pid.gains["kp"], ki=50.0, kd=pid.gains["kd"], tf=pid.gains["tf"], u_max=50.0
    )
    ff = load_gain_file(EXAMPLES / "paper-lqr-ff-pitch.json")
    assert ff.law() == LQRGains((33.1, 7.9), 50.0, ff.gains["kff"])
    assert ff.servo() == ServoGains(kr=ff.gains["kff"], ky=33.1, ki=50.0, kd=7.9, tf=0.0, u_max=50.0)
    lqr = load_gain_file(EXAMPLES / "paper-lqr-pitch.json")
    assert lqr.servo().kr == 0.0  # plain LQR of §4.3: no feedforward
    pi = load_gain_file(EXAMPLES / "paper-pi-yaw.json")
    assert pi.servo() == ServoGains(10.0, 10.0, 50.0, 0.0, 0.0, 50.0)  # Table 2, yaw
    assert pi.passed is None  # the examples make no "predicted" claim
    assert "design" in pi.extra and "rig" in pi.extra


def test_write_then_read_round_trip_and_no_overwrite(tmp_path: Path) -> None:
    gf = GainFile("roll", "pi", 0.01, 50.0, {"kp": 3.0, "ki": 4.0, "kd": 0.0, "tf": 0.0}, {"predicted": {"pass": True}})
    path = write_gain_file(tmp_path / "g" / "roll.json", gf)
    back = load_gain_file(path)
    assert (back.axis, back.controller, back.gains, back.passed) == ("roll", "pi", gf.gains, True)
    data = json.loads(path.read_text())
    assert list(data)[:6] == ["schema", "axis", "controller", "sample_time", "u_max", "gains"]
    assert data["schema"] == SCHEMA and "created" in data and "version" in data
    before = path.read_text()
    with pytest.raises(InputError) as info:
        write_gain_file(path, GainFile("roll", "pi", 0.01, 50.0, {"kp": 9.0, "ki": 9.0, "kd": 0.0, "tf": 0.0}))
    assert info.value.source == str(path) and "--force" in info.value.expected
    assert path.read_text() == before
    write_gain_file(path, GainFile("roll", "pi", 0.01, 50.0, {"kp": 9.0, "ki": 9.0, "kd": 0.0, "tf": 0.0}), overwrite=True)
    assert load_gain_file(path).gains["kp"] == 9.0


def test_pi_may_omit_kd_and_tf(tmp_path: Path) -> None:
    path = tmp_path / "pi.json"
    path.write_text(
        json.dumps(
            {
                "schema": SCHEMA,
                "axis": "yaw",
                "controller": "pi",
                "sample_time": 0.01,
                "u_max": 50.0,
                "gains": {"kp": 10, "ki": 50},
            }
        )
    )
    assert load_gain_file(path).servo() == ServoGains(10.0, 10.0, 50.0, 0.0, 0.0, 50.0)


GOOD: dict[str, Any] = json.loads((EXAMPLES / "paper-lqr-ff-pitch.json").read_text())
_DROP = object()


def _edit(**changes: Any) -> str:
    data = json.loads(json.dumps(GOOD))
    for dotted, value in changes.items():
        keys = dotted.split("__")
        target = data
        for k in keys[:-1]:
            target = target[k]
        if value is _DROP:
            del target[keys[-1]]
        else:
            target[keys[-1]] = value
    return json.dumps(data)


BAD_GAIN_FILES = [
    ("malformed JSON", '{"schema": "quadtune.gains/1", "axis": ', "(syntax)"),
    ("not an object", "[1, 2]", "(top level)"),
    ("wrong schema", _edit(schema="quadtune.gains/0"), "schema"),
    ("missing axis", _edit(axis=_DROP), "axis"),
    ("unknown axis", _edit(axis="heave"), "axis"),
    ("unknown controller", _edit(controller="h-infinity"), "controller"),
    ("negative sample time", _edit(sample_time=-0.01), "sample_time"),
    ("missing gain", _edit(gains__ki=_DROP), "gains.ki"),
    ("negative gain", _edit(gains__kff=-1.0), "gains.kff"),
    ("gain of another law", _edit(gains__kp=1.0), "gains.kp"),
    ("K of the wrong size", _edit(gains__K=[33.1]), "gains.K"),
    ("K not numbers", _edit(gains__K=["a", 7.9]), "gains.K"),
    ("gains not an object", _edit(gains=[1, 2]), "gains"),
    ("PI with a derivative", json.dumps({**GOOD, "controller": "pi", "gains": {"kp": 1, "ki": 1, "kd": 2, "tf": 0}}), "gains.kd"),
    (
        "yaw PID with a derivative",
        json.dumps({**GOOD, "axis": "yaw", "controller": "pid", "gains": {"kp": 1, "ki": 1, "kd": 2, "tf": 0}}),
        "gains.kd",
    ),
    ("gain too large for a float", _edit(gains__ki=_DROP).replace('"K"', '"ki": ' + "9" * 400 + ', "K"'), "gains.ki"),
    ("state gain too large for a float", _edit(gains__K=[33.1, 7.9]).replace("33.1", "3" * 400), "gains.K"),
    ("sample time too large for a float", _edit(sample_time=0.01).replace("0.01", "1" * 400), "sample_time"),
    ("integer beyond Python's digit limit", _edit(u_max=50.0).replace("50.0", "5" * 5000), "(syntax)"),
    ("arrays nested too deeply", "[" * 100000, "(syntax)"),
    ("objects nested too deeply", '{"a": ' * 100000, "(syntax)"),
]


@pytest.mark.parametrize(("text", "field"), [(t, f) for _, t, f in BAD_GAIN_FILES], ids=[n for n, _, _ in BAD_GAIN_FILES])
def test_bad_gain_file_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    assert_names_file_and_field(load_gain_file, tmp_path / "bad-gains.json", text, field)


def test_a_pid_gain_too_large_for_a_float_is_named(tmp_path: Path) -> None:
    path = tmp_path / "kp.json"
    text = json.dumps({**GOOD, "controller": "pid", "gains": {"kp": 1.0, "ki": 1.0, "kd": 0.1, "tf": 0.01}})
    path.write_text(text.replace('"kp": 1.0', '"kp": ' + "9" * 400))
    with pytest.raises(InputError) as info:
        load_gain_file(path)
    assert (info.value.field, info.value.value) == ("gains.kp", "an integer of 400 digits")
    assert len(str(info.value)) < 200


def test_a_gain_file_that_is_not_utf8_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.json"
    path.write_bytes(b'{"schema": "\xc3\x28"}')  # 0xc3 must be followed by a continuation byte
    with pytest.raises(InputError) as info:
        load_gain_file(path)
    assert (info.value.source, info.value.field, info.value.value) == (str(path), "(file)", "byte 0xc3 at offset 12")
    assert "UTF-8" in info.value.expected and "\n" not in str(info.value)


def test_missing_gain_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        load_gain_file(tmp_path / "absent.json")
    assert info.value.source == str(tmp_path / "absent.json")


# ---------------------------------------------------------------------- the digest of what was judged (issue 9)

SPEC_RECORD = {"source": "paper", "axes": {"yaw": {"rise_time": 5.0, "overshoot": float("inf")}}, "robustness": {"delay": (0, 1)}}


def _judged_file(tmp_path: Path) -> Path:
    gf = GainFile("yaw", "pi", 0.01, 50.0, {"kp": 10.0, "ki": 50.0, "kd": 0.0, "tf": 0.0},
                  {"rig": {"name": "paper", "sha256": "ab" * 32}, "spec": SPEC_RECORD, "predicted": {"pass": True}})  # fmt: skip
    return write_gain_file(tmp_path / "yaw-pi.json", gf.with_digest())


def test_the_digest_is_the_sha256_of_the_canonical_json_of_what_was_judged(tmp_path: Path) -> None:
    from support import expected_digest

    doc = json.loads(_judged_file(tmp_path).read_text())
    assert doc["digest"]["sha256"] == expected_digest(doc)  # computed by the test from the issue's definition
    assert doc["schema"] == "quadtune.gains/1"  # an optional key: files of older versions still read
    assert load_gain_file(tmp_path / "yaw-pi.json").digest_status == "holds"


@pytest.mark.parametrize(
    "edit",
    [
        lambda d: d["gains"].update(ki=1e6),
        lambda d: d.update(axis="pitch"),
        lambda d: d.update(controller="pid"),
        lambda d: d.update(sample_time=0.02),
        lambda d: d.update(u_max=60.0),
        lambda d: d["spec"]["axes"]["yaw"].update(rise_time=50.0),
        lambda d: d["spec"]["robustness"].update(delay=[0]),
        lambda d: d["rig"].update(sha256="cd" * 32),
        lambda d: d["digest"].update(sha256="0" * 64),
        lambda d: d.update(digest="yes"),
    ],
    ids=["gains", "axis", "controller", "sample_time", "u_max", "spec", "robustness", "rig", "forged", "malformed"],
)
def test_an_edit_of_any_judged_field_breaks_the_digest(tmp_path: Path, edit: Any) -> None:
    path = _judged_file(tmp_path)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    assert load_gain_file(path).digest_status == "differs"


def test_respelling_numbers_or_editing_what_was_not_judged_keeps_the_digest(tmp_path: Path) -> None:
    path = _judged_file(tmp_path)
    doc = json.loads(path.read_text())
    doc["gains"] = {"kp": 10, "ki": 50}  # as jq writes 10.0; a PI's kd and tf may be left out (0)
    doc["created"], doc["design"] = "2030-01-01T00:00:00Z", {"note": "moved to the lab PC"}
    path.write_text(json.dumps(doc, indent=4))
    assert load_gain_file(path).digest_status == "holds"


def test_a_file_without_a_digest_is_unverified(tmp_path: Path) -> None:
    assert load_gain_file(EXAMPLES / "paper-pi-yaw.json").digest_status == "absent"
