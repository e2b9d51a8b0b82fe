"""`tune deploy` does not trust a gain file's own ``"pass": true`` (issue 9, section 1).

Every case starts from the gain files that `tune design` writes (the session fixture), edited as a
user would edit them by hand, and runs the real CLI in a subprocess. The facts asserted are the
spec's (its requirement names and limits, from the spec file itself) and the edits made here.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[3]
SPEC = tomllib.loads((resources.files("tuner") / "specs" / "paper.toml").read_text(encoding="utf-8"))
REQUIREMENTS = ("rise_time", "settling_time", "overshoot", "steady_state_error", "peak_u")


def tune(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, env={"PYTHONPATH": str(ROOT)},
        timeout=600,
    )  # fmt: skip


@pytest.fixture(scope="module")
def designed(default_design: tuple[Path, subprocess.CompletedProcess[str]]) -> Path:
    """The directory of gain files the default `tune design` wrote."""
    out, proc = default_design
    assert proc.returncode == 0, proc.stderr
    return out


def hand_edit(designed: Path, name: str, to: Path, edit: Any) -> Path:
    """A copy of ``name`` (a file tune design wrote) with ``edit(data)`` applied, as a user edits it in an editor."""
    data = json.loads((designed / name).read_text())
    assert data["predicted"]["pass"] is True  # the claim the edit leaves in place
    edit(data)
    path = to / f"edited-{name}"
    path.write_text(json.dumps(data, indent=2))
    return path


def one_line(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith("tune: error: ") and "Traceback" not in proc.stderr
    return line


def test_ki_edited_to_1e6_is_refused_naming_the_file_and_a_failing_requirement(designed: Path, tmp_path: Path) -> None:
    # the ghuge.json: before, all four steps ran with 269 % overshoot and the command exited 0
    path = hand_edit(designed, "pitch-pid.json", tmp_path, lambda d: d["gains"].update(ki=1e6))
    refused = tune("deploy", path.name, "--sim", "--log", "run.csv", cwd=tmp_path)
    line = one_line(refused)
    assert path.name in line and "judged afresh" in line and "digest" in line, line
    assert "scenarios of rig 'paper' it fails" in line and "''s" not in line, line  # a quoted name takes no possessive
    assert any(f"{r} on " in line for r in REQUIREMENTS), line
    assert not (tmp_path / "run.csv").exists() and not (tmp_path / "runs").exists()  # refused before anything ran


def test_a_yaw_pi_file_with_its_axis_changed_to_pitch_is_refused(designed: Path, tmp_path: Path) -> None:
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d.update(axis="pitch"))
    line = one_line(tune("deploy", path.name, "--sim", "--log", "run.csv", cwd=tmp_path))
    assert path.name in line and "judged afresh" in line, line
    # judged on pitch's requirements (the spec it records), not on yaw's
    assert "(spec 'paper', pitch)" in line, line
    assert not (tmp_path / "run.csv").exists()


def test_force_still_runs_a_refused_file_loudly_before_the_run(designed: Path, tmp_path: Path) -> None:
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d.update(axis="pitch"))
    forced = tune("deploy", path.name, "--sim", "--force", "--duration", "3", "--log", "run.csv", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    warning = forced.stdout.index("WARNING (--force)")
    assert "judged afresh" in forced.stdout[warning:] and warning < forced.stdout.index("ticks in")  # said before the run
    assert (tmp_path / "run.csv").exists()


def test_a_file_as_tune_design_wrote_it_deploys_without_a_digest_note(designed: Path, tmp_path: Path) -> None:
    run = tune("deploy", str(designed / "yaw-pi.json"), "--sim", "--duration", "3", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "digest" not in run.stdout + run.stderr


def test_a_hand_edit_that_still_passes_is_said_and_judged_afresh(designed: Path, tmp_path: Path) -> None:
    # a 1 % change of kp: the law still meets the spec, but the file is no longer the one that was judged
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d["gains"].update(kp=d["gains"]["kp"] * 1.01))
    run = tune("deploy", path.name, "--sim", "--duration", "3", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert f"note: {path.name}: its content differs from its digest" in run.stdout, run.stdout
    assert "judged afresh on rig 'paper': passes (17 scenarios)" in run.stdout, run.stdout


def test_a_file_without_a_digest_is_unverified_and_judged_afresh(designed: Path, tmp_path: Path) -> None:
    # as a file written before gain files carried a digest
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d.pop("digest"))
    run = tune("deploy", path.name, "--sim", "--duration", "3", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert f"note: {path.name}: it has no digest" in run.stdout and "unverified" in run.stdout, run.stdout
    failing = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: (d.pop("digest"), d["gains"].update(ki=1e6)))
    line = one_line(tune("deploy", failing.name, "--sim", cwd=tmp_path))
    assert "no digest" in line and "judged afresh" in line, line


def test_a_recorded_spec_that_is_not_a_spec_is_one_line_naming_the_field(designed: Path, tmp_path: Path) -> None:
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d["spec"]["axes"]["yaw"].update(rise_time="fast"))
    line = one_line(tune("deploy", path.name, "--sim", "--force", cwd=tmp_path))  # bad input: --force does not override it
    assert f"{path.name}: spec.axes.yaw.rise_time = 'fast'" in line, line


def test_the_limit_named_is_the_spec_files(designed: Path, tmp_path: Path) -> None:
    # a PI with its integral gain cut to nearly nothing: it never rises to 90 % of the yaw step in the horizon
    path = hand_edit(designed, "yaw-pi.json", tmp_path, lambda d: d["gains"].update(ki=1e-6, kp=1e-3))
    line = one_line(tune("deploy", path.name, "--sim", cwd=tmp_path))
    assert "rise_time on " in line and "never" in line, line
    assert f"below {SPEC['yaw']['rise_time']:g} s" in line, line


def test_a_file_that_claims_nothing_stands_on_the_fresh_judgement(tmp_path: Path) -> None:
    # the paper's examples carry no "predicted" block: its LQR-FF meets the spec (Table 3), its PID overshoots 17 % > 10 %
    examples = Path(__file__).resolve().parents[3] / "tuner" / "examples"
    lqr_ff = tune("deploy", str(examples / "paper-lqr-ff-pitch.json"), "--sim", "--duration", "3", "--log", "r.csv", cwd=tmp_path)
    assert lqr_ff.returncode == 0, lqr_ff.stderr
    assert "judged afresh on rig 'paper': passes" in lqr_ff.stdout and "WARNING" not in lqr_ff.stdout, lqr_ff.stdout
    line = one_line(tune("deploy", str(examples / "paper-pid-pitch.json"), "--sim", cwd=tmp_path))
    assert "overshoot" in line and "for a file that claims nothing to be deployed" in line, line
