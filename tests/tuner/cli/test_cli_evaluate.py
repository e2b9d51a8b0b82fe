"""`tune evaluate` as a user runs it (a subprocess): the Table-3-style table of the examples; bad input is one line, exit 2."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
PAPER_RIG = (resources.files("plant") / "rigs" / "paper.toml").read_text()
PAPER_SPEC = (resources.files("tuner") / "specs" / "paper.toml").read_text()
GOOD_GAINS = EXAMPLES / "paper-pid-pitch.json"


def tune(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """Run the `tune` console script (or, where it is not installed, its entry point) in a fresh process."""
    script = Path(sys.executable).with_name("tune")
    command = [str(script)] if script.exists() else [sys.executable, "-c", "from tuner.cli import main; main()"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "250", "NO_COLOR": "1"}
    return subprocess.run([*command, *map(str, args)], capture_output=True, text=True, env=env, timeout=120, check=False)


def test_evaluate_prints_the_examples_table() -> None:
    run = tune("evaluate", EXAMPLES)
    assert run.returncode == 1, run.stderr  # the paper's PID and LQR fail, as its Table 3 found on the rig
    names = sorted(p.name for p in EXAMPLES.glob("*.json"))
    # The paper's designs: LQR and LQR-FF (§4.3-4.4) and Table 2's PID for pitch and roll, Table 2's yaw PI.
    paper = {f"paper-{c}-{a}.json" for c in ("lqr", "lqr-ff", "pid") for a in ("pitch", "roll")} | {"paper-pi-yaw.json"}
    assert paper <= set(names)
    for name in names:
        assert name in run.stdout
    assert run.stdout.count("nominal") >= len(names)
    assert run.stdout.count("worst") >= len(names)
    for word in ("rise s", "settle s", "OS %", "|u| PWM", "pass", "worst of 66", "worst of 17", "overshoot", "peak demand"):
        assert word in run.stdout


def test_evaluate_takes_files_and_an_explicit_rig_and_spec(tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text(PAPER_RIG)
    spec = tmp_path / "spec.toml"
    spec.write_text(PAPER_SPEC)
    run = tune("evaluate", GOOD_GAINS, EXAMPLES / "paper-pi-yaw.json", "--rig", rig, "--spec", spec)
    assert run.returncode == 1, run.stderr  # the paper's PID fails the set (Table 3: 17 % overshoot on the rig)
    assert "paper-pid-pitch.json" in run.stdout and "paper-pi-yaw.json" in run.stdout
    assert "paper-lqr-pitch.json" not in run.stdout


def _gains(tmp_path: Path, text: str) -> list[str | Path]:
    path = tmp_path / "bad.json"
    path.write_text(text)
    return ["evaluate", path]


def _with(**changes: object) -> str:
    return json.dumps({**json.loads(GOOD_GAINS.read_text()), **changes})


def _rig(tmp_path: Path, old: str, new: str) -> list[str | Path]:
    assert old in PAPER_RIG
    path = tmp_path / "bad.toml"
    path.write_text(PAPER_RIG.replace(old, new, 1))
    return ["evaluate", GOOD_GAINS, "--rig", path]


def _spec(tmp_path: Path, old: str, new: str) -> list[str | Path]:
    assert old in PAPER_SPEC
    path = tmp_path / "bad.toml"
    path.write_text(PAPER_SPEC.replace(old, new, 1))
    return ["evaluate", GOOD_GAINS, "--spec", path]


BAD = [
    ("malformed gain file", lambda p: _gains(p, '{"schema": "quadtune.gains/1", '), "bad.json", "(syntax)"),
    ("missing gain field", lambda p: _gains(p, _with(gains={"kp": 1.0, "kd": 0.0})), "bad.json", "gains.ki"),
    ("unknown axis", lambda p: _gains(p, _with(axis="heave")), "bad.json", "axis"),
    ("unknown controller", lambda p: _gains(p, _with(controller="h-infinity")), "bad.json", "controller"),
    ("gain file for another rate", lambda p: _gains(p, _with(sample_time=0.02)), "bad.json", "sample_time"),
    ("missing gain file", lambda p: ["evaluate", p / "absent.json"], "absent.json", "expected an existing gain file"),
    ("negative inertia", lambda p: _rig(p, "inertia = 0.01", "inertia = -0.01"), "bad.toml", "params.inertia"),
    ("negative actuator tau", lambda p: _rig(p, "tau = 0.1 }    #", "tau = -0.1 }    #"), "bad.toml", "actuator.thrust.tau"),
    (
        "improper transfer function",
        lambda p: _rig(p, "num = [306.0]", "num = [1.0, 306.0]"),
        "bad.toml",
        "models.yaw.identified.num",
    ),
    ("malformed spec", lambda p: _spec(p, "[yaw]", "[yaw"), "bad.toml", "(syntax)"),
    ("spec time in ms", lambda p: _spec(p, "settling_time = 2.0 ", "settling_time = 800 "), "bad.toml", "pitch.settling_time"),
    ("unknown rig name", lambda p: ["evaluate", GOOD_GAINS, "--rig", "nonesuch"], "option", "rig"),
]


@pytest.mark.parametrize(("args", "source", "field"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: object, source: str, field: str) -> None:
    run = tune(*args(tmp_path))  # type: ignore[operator]
    assert run.returncode == 2
    assert "Traceback" not in run.stderr + run.stdout
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert source in lines[0] and field in lines[0] and "expected" in lines[0]
    assert run.stdout == ""


def test_a_gain_file_for_another_rig_is_scored_with_a_warning(tmp_path: Path) -> None:
    """Analysis may score a design on any rig (only deploy refuses it), but says so, once per file."""
    other = tmp_path / "bench-pid-pitch.json"
    other.write_text(_with(rig={"name": "bench", "sha256": "0" * 64}))
    paper_sha = hashlib.sha256(PAPER_RIG.encode()).hexdigest()
    run = tune("evaluate", other, EXAMPLES / "paper-pi-yaw.json")
    assert run.returncode == 1, run.stderr  # scored, and the paper's PID fails the set
    assert run.stderr.splitlines() == [
        f"tune: warning: {other}: designed for rig 'bench' (sha256 000000000000...), "
        f"scored on rig 'paper' (paper, sha256 {paper_sha[:12]}...)"
    ]
    assert "bench-pid-pitch.json" in run.stdout and "paper-pi-yaw.json" in run.stdout


# ---------------------------------------------------------------------- issue 9: exit 1 on a failing file, edited files said


def test_evaluate_exits_1_when_a_file_fails_the_spec_and_says_so_in_its_help() -> None:
    # the paper's Table 3: LQR-FF and the yaw PI acceptable, PID not (17 % overshoot against the 10 % requirement)
    passing = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pi-yaw.json")
    assert passing.returncode == 0, passing.stderr
    failing = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pid-pitch.json")
    assert failing.returncode == 1, failing.stderr
    assert "paper-pid-pitch.json" in failing.stdout and failing.stderr == ""
    helped = tune("evaluate", "--help")
    assert helped.returncode == 0 and "1 when one does not" in " ".join(helped.stdout.split()), helped.stdout


def test_evaluate_says_when_a_file_was_edited_since_it_was_judged(tmp_path: Path) -> None:
    from tuner.gainfile import load_gain_file, write_gain_file

    judged = write_gain_file(tmp_path / "judged.json", load_gain_file(EXAMPLES / "paper-pi-yaw.json").with_digest())
    doc = json.loads(judged.read_text())
    doc["gains"]["ki"] = 1e6  # by hand
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(doc))
    run = tune("evaluate", judged, edited)
    assert run.returncode == 1  # judged afresh: the edited law fails
    assert run.stderr.splitlines() == [f"tune: warning: {edited}: its content differs from its digest (edited since it was "
                                       "judged): judged afresh"]  # fmt: skip


def test_a_list_of_gain_files_is_read_relative_to_its_own_directory(tmp_path: Path) -> None:
    """A list file (tune design's recommended.txt) names files beside it: it works from any directory, and in a copy."""
    shutil.copytree(EXAMPLES, tmp_path / "copy" / "gains")
    listed = tmp_path / "copy" / "gains" / "recommended.txt"
    listed.write_text(f"# the recommended designs\npaper-lqr-ff-pitch.json\n\n{EXAMPLES / 'paper-pi-yaw.json'}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    run = tune_in(elsewhere, "evaluate", "../copy/gains/recommended.txt")
    assert run.returncode == 0, run.stderr
    assert "paper-lqr-ff-pitch.json" in run.stdout and "paper-pi-yaw.json" in run.stdout
    assert "paper-pid-pitch.json" not in run.stdout  # only what the list names


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("paper-pi-yaw.json\nnope.json\n", "list.txt: line 2 = 'nope.json': expected a gain file in or relative to the list's"),
        ("# nothing\n\n", "list.txt: no gain file named: expected a list naming at least one gain file"),
    ],
    ids=["missing-file", "empty-list"],
)
def test_a_bad_list_of_gain_files_is_one_line_naming_the_list_and_line(tmp_path: Path, text: str, says: str) -> None:
    shutil.copy(EXAMPLES / "paper-pi-yaw.json", tmp_path)
    (tmp_path / "list.txt").write_text(text)
    run = tune("evaluate", tmp_path / "list.txt")
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: {tmp_path}/{says}"), line


def tune_in(cwd: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    """`tune` run from ``cwd``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "250", "NO_COLOR": "1"}
    return subprocess.run([sys.executable, "-m", "tuner", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=120, check=False)  # fmt: skip


def test_a_spec_step_in_degrees_is_warned_about_by_evaluate(tmp_path: Path) -> None:
    # evaluate writes nothing and moves nothing, so it warns where design and sweep refuse: 10 rad is 573 deg
    paper = (ROOT / "tuner" / "specs" / "paper.toml").read_text()
    spec = tmp_path / "deg.toml"
    spec.write_text(paper.replace("step = 0.17453292519943295", "step = 10", 1))
    assert spec.read_text() != paper
    run = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", "--spec", spec)
    assert run.returncode == 1  # a 573 deg step saturates: the design fails it
    [line] = run.stderr.splitlines()
    assert line.startswith(f"tune: warning: {spec}: pitch.step = 10.0: expected a step (rad) below the ±35 deg"), line
    assert "573 deg" in line and "--force" not in line


TABLE_3 = {  # the paper's Table 3, measured on the rig: rise s, settling s, overshoot %
    "paper-pid-pitch.json": (2.0, 3.0, 17.0), "paper-lqr-pitch.json": (2.5, 3.0, 2.0), "paper-lqr-ff-pitch.json": (0.3, 1.0, 2.0),
    "paper-pid-roll.json": (2.0, 3.0, 5.0), "paper-lqr-roll.json": (3.5, 4.0, 2.0), "paper-lqr-ff-roll.json": (0.2, 1.0, 5.0),
    "paper-pi-yaw.json": (4.0, 8.0, 5.0),
}  # fmt: skip


def test_evaluate_shows_the_papers_measured_values_beside_the_predictions_and_flags_the_gaps() -> None:
    """Issue 23: the paper's Table 3 beside the model's prediction; a gap beyond the stated 4x flagged (the yaw PI:
    0.36 s rise and 38.7 % overshoot predicted, 4 s and 5 % measured)."""
    run = tune("evaluate", EXAMPLES)
    assert run.returncode == 1, run.stderr
    text = run.stdout.split("measured on the rig, the paper's Table 3", 1)[1]
    assert "more than 4x off the rig's" in text
    number = r"(\d+\.\d+) \((\d+(?:\.\d+)?)\)"
    for name, measured in TABLE_3.items():
        line = next(ln for ln in text.splitlines() if ln.startswith(name + " "))
        pairs = [(float(p), float(m)) for p, m in re.findall(number, line)]
        assert [m for _, m in pairs] == list(measured), line  # the paper's figures, in order
        floor = (0.0, 0.0, 1.0)  # overshoots compared from 1 % up
        beyond = [max(p, f) / max(m, f) > 4 or max(p, f) / max(m, f) < 0.25 for (p, m), f in zip(pairs, floor, strict=True)]
        assert ("GAP:" in line) == any(beyond), line
    yaw = next(ln for ln in text.splitlines() if ln.startswith("paper-pi-yaw.json "))
    assert "rise" in yaw.split("GAP:")[1] and "overshoot" in yaw.split("GAP:")[1] and "settling" not in yaw.split("GAP:")[1]
    assert "GAP" not in next(ln for ln in text.splitlines() if ln.startswith("paper-lqr-ff-pitch.json "))


def test_a_file_whose_gains_are_not_the_papers_gets_no_measured_values(tmp_path: Path) -> None:
    doc = json.loads((EXAMPLES / "paper-pi-yaw.json").read_text())
    doc["gains"]["kp"] *= 1.01
    path = tmp_path / "my-yaw.json"
    path.write_text(json.dumps(doc))
    run = tune("evaluate", path)
    assert "my-yaw.json" in run.stdout and "Table 3" not in run.stdout


# ---------------------------------------------------------------------- issue 23: every failing requirement named


def test_evaluate_names_every_requirement_a_file_fails_not_only_the_binding_one(tmp_path: Path) -> None:
    """Two requirements no sampled loop of this file can meet, each by a hand argument from the file's own gains.

    Settling within 0.005 s: y = 0 at t = 0 and at t = Ts (the one-sample compute delay), outside any band, so the
    settling time is at least Ts = 0.01 s. Peak |u| at most 1 PWM: the first demand of an LQR-FF law from rest is
    kff r + kI Ts r (Fig. 17, y = 0, the integrator advanced once), above 1 PWM for the paper's 10 deg step.
    """
    gains = json.loads((EXAMPLES / "paper-lqr-ff-pitch.json").read_text())["gains"]
    step = 10 * 3.141592653589793 / 180
    assert (gains["kff"] + gains["ki"] * 0.01) * step > 1.0
    spec = tmp_path / "two.toml"
    spec.write_text("[pitch]\nsettling_time = 0.005\nu_max = 1.0\n")
    run = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", "--spec", spec)
    assert run.returncode == 1, run.stderr  # a file that fails the spec: exit 1, as --help documents
    note = " ".join(line for line in " ".join(run.stdout.split()).split("paper-lqr-ff-pitch.json (pitch lqr-ff): ")[1:])
    found = re.search(r"fails (\d+) requirements: (.*)", note)
    assert found is not None, run.stdout
    assert int(found.group(1)) >= 2
    assert "settling time" in found.group(2) and "required below 0.005 s" in found.group(2)
    assert "peak |u|" in found.group(2) and "required at most 1 PWM" in found.group(2)
    helped = tune("evaluate", "--help")
    assert "names every requirement it fails" in " ".join(helped.stdout.split()), helped.stdout
