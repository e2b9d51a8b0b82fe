"""Issue 23, as a user runs `tune` (a subprocess): a partial spec file, a time in ms, a misspelt field, a missing file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = Path(str(resources.files("tuner") / "examples"))
PAPER_SPEC = Path(str(resources.files("tuner") / "specs" / "paper.toml"))


def tune(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    script = Path(sys.executable).with_name("tune")
    command = [str(script)] if script.exists() else [sys.executable, "-c", "from tuner.cli import main; main()"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "250", "NO_COLOR": "1"}
    return subprocess.run([*command, *map(str, args)], capture_output=True, text=True, env=env, timeout=600, check=False,
                          cwd=cwd)  # fmt: skip


def _one_error_line(run: subprocess.CompletedProcess[str]) -> str:
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    return lines[0]


def test_a_partial_spec_is_judged_with_its_one_field_and_says_what_it_inherited(tmp_path: Path) -> None:
    spec = tmp_path / "partial.toml"
    spec.write_text("[pitch]\nrise_time = 0.01\n")  # one sample: no law within 50 PWM rises that fast
    run = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", "--spec", spec)
    assert run.returncode == 1, run.stderr  # judged against the file's 0.01 s, not the paper's 1.5 s
    notes = [line for line in run.stderr.splitlines() if line.startswith("tune: note:")]
    assert len(notes) == 1 and str(spec) in notes[0] and "tuner/specs/paper.toml" in notes[0]
    assert "[roll], [yaw], [robustness] whole" in notes[0] and "rise_time" not in notes[0].split("pitch.{")[1].split("}")[0]
    paper = tune("evaluate", EXAMPLES / "paper-lqr-ff-pitch.json", "--spec", PAPER_SPEC)
    assert "tune: note:" not in paper.stderr  # a whole spec inherits nothing


def test_the_gain_file_of_a_partial_spec_records_the_full_effective_spec(tmp_path: Path) -> None:
    spec = tmp_path / "partial.toml"
    spec.write_text("[yaw]\nsettling_time = 9.0\n")
    run = tune("design", "--axis", "yaw", "--controller", "pi", "--spec", spec, "--out", tmp_path / "out")
    assert run.returncode in (0, 1), run.stderr
    recorded = json.loads((tmp_path / "out" / "yaw-pi.json").read_text())["spec"]
    yaw = recorded["axes"]["yaw"]
    assert yaw["settling_time"] == 9.0 and yaw["rise_time"] == 5.0  # the file's, and the paper's requirement 5
    assert set(recorded["axes"]) == {"pitch", "roll", "yaw"} and recorded["robustness"]["delay"] == [0, 1]
    assert "yaw.rise_time" in recorded["inherited"] and "yaw.settling_time" not in recorded["inherited"]


def test_a_settling_time_in_ms_is_a_unit_slip_on_that_field_not_the_horizon(tmp_path: Path) -> None:
    spec = tmp_path / "ms.toml"
    spec.write_text("[pitch]\nsettling_time = 800\n")
    line = _one_error_line(tune("design", "--axis", "pitch", "--controller", "lqr-ff", "--spec", spec, "--out", tmp_path / "o"))
    assert line.startswith(f"tune: error: {spec}: pitch.settling_time = 800")
    assert "a unit slip? 800 ms would be 0.8 s" in line and "horizon" not in line
    assert not (tmp_path / "o").exists()


def test_a_misspelt_field_gets_the_nearest_name(tmp_path: Path) -> None:
    spec = tmp_path / "typo.toml"
    spec.write_text("[pitch]\nsetling_time = 1.0\n")
    line = _one_error_line(tune("design", "--axis", "pitch", "--spec", spec, "--out", tmp_path / "o"))
    assert f"{spec}: pitch.setling_time = 1.0: expected a known field (did you mean settling_time?)" in line


def test_a_missing_rig_or_spec_file_is_named_cleanly(tmp_path: Path) -> None:
    line = _one_error_line(tune("design", "--rig", "mine.toml", "--out", "o", cwd=tmp_path))
    assert line == "tune: error: mine.toml: no such file or directory: expected a readable rig file (TOML)"
    line = _one_error_line(tune("design", "--spec", "nothere.toml", "--out", "o", cwd=tmp_path))
    assert line == "tune: error: nothere.toml: no such file or directory: expected a readable spec file (TOML)"
