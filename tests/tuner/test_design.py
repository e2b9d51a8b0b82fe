"""`tune design`: the default job on the paper rig, other rigs, honest failure, determinism, bad options."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from plant.rig import load_rig
from support import EXAMPLE_RIGS, run_tune
from tuner.assess import assess
from tuner.design import design
from tuner.gainfile import load_gain_file
from tuner.spec import load_spec, spec_from_text

Job = tuple[Path, subprocess.CompletedProcess[str]]


def _doc(out: Path, name: str) -> dict:
    return json.loads((out / name).read_text())


def test_default_job_writes_passing_designs_for_every_axis(default_design: Job) -> None:
    out, proc = default_design
    assert proc.returncode == 0, proc.stderr
    for name in ("pitch-pid", "pitch-lqr-ff", "roll-pid", "roll-lqr-ff", "yaw-pi"):
        doc = _doc(out, f"{name}.json")
        assert doc["predicted"]["pass"] is True, name
        assert doc["predicted"]["scenarios"] == (17 if name.startswith("yaw") else 66)
    assert (out / "pitch-lqr.json").exists() and (out / "roll-lqr.json").exists()
    for axis in ("pitch", "roll", "yaw"):
        assert (out / f"{axis}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = (out / "summary.md").read_text()
    assert "## Recommended" in summary and "yaw-pi.json" in summary


def test_gain_file_predictions_are_reproduced_by_tune_evaluate(default_design: Job) -> None:
    out, _ = default_design
    rig, spec = load_rig(), load_spec()
    for path in sorted(out.glob("*.json")):
        gf = load_gain_file(path)
        again = assess(gf.servo(), rig, gf.axis, spec).predicted()
        recorded = gf.extra["predicted"]
        for case in ("nominal", "worst"):
            for metric, value in recorded[case].items():
                expect = again[case][metric]
                assert (value is None and math.isinf(expect)) or value == pytest.approx(expect, rel=1e-9, abs=1e-12), (
                    path.name,
                    metric,
                )
        assert recorded["pass"] == again["pass"]
    proc = run_tune("evaluate", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "pitch-lqr-ff.json" in proc.stdout and "worst of 66" in proc.stdout


def test_gain_file_records_what_was_checked(default_design: Job) -> None:
    out, _ = default_design
    rig = load_rig()
    doc = _doc(out, "pitch-lqr-ff.json")
    assert set(doc["gains"]) == {"K", "ki", "kff"}
    assert len(doc["design"]["Q"]) == 3 and len(doc["design"]["R"]) == 1
    assert doc["rig"] == {"name": "paper", "sha256": rig.sha256, "source": "paper"}
    assert doc["spec"]["axes"]["pitch"]["settling_time"] == 2.0
    for key in ("seed", "evaluations", "wall_time", "method", "objective"):
        assert key in doc["design"]
    assert doc["design"]["evaluations"] > 10_000
    assert set(doc["predicted"]["nominal"]) == {"rise_time", "settling_time", "overshoot", "steady_state_error", "peak_u"}
    assert isinstance(doc["certificate"]["holds"], bool) and "covers" in doc["certificate"]
    assert doc["predicted"]["margin"] > 0
    roll = _doc(out, "roll-lqr-ff.json")
    assert roll["design"]["reused_from"] == "pitch" and roll["gains"] == doc["gains"]  # the paper's symmetry, §3.1
    assert "reused_from" not in doc["design"]


def test_beats_the_crude_random_search_of_the_issue(default_design: Job) -> None:
    # Issue 3: 200,000 random candidates on 66 scenarios found LQR-FF with worst-case settling ~1.1 s
    # and PID with worst-case settling ~1.98 s.
    out, _ = default_design
    assert _doc(out, "pitch-lqr-ff.json")["predicted"]["worst"]["settling_time"] < 1.1
    assert _doc(out, "pitch-pid.json")["predicted"]["worst"]["settling_time"] < 1.98


def test_same_seed_same_gains() -> None:
    rig, spec = load_rig(), load_spec()
    a = design(rig, spec, "yaw", "pi", seed=7, nominal_only=True)
    b = design(rig, spec, "yaw", "pi", seed=7, nominal_only=True)
    assert a.gains == b.gains


def test_inverted_rig_gets_a_stabilising_design_or_an_honest_failure(tmp_path: Path) -> None:
    rig = load_rig(EXAMPLE_RIGS / "inverted.toml")
    assert max(np.roots(rig.nominal_model("pitch")[1].den).real) > 0  # open-loop unstable
    proc = run_tune(
        "design", "--rig", str(EXAMPLE_RIGS / "inverted.toml"), "--axis", "pitch", "--controller", "lqr", "--out", str(tmp_path)
    )
    doc = _doc(tmp_path, "pitch-lqr.json")
    if doc["predicted"]["pass"]:
        assert proc.returncode == 0
        gf = load_gain_file(tmp_path / "pitch-lqr.json")
        a = assess(gf.servo(), rig, "pitch", load_spec(), trajectories=True)
        assert a.evaluation.y is not None
        y = a.evaluation.y[0]
        assert np.all(np.abs(y[:, -1] - load_spec().requirements("pitch").step) < 0.01)  # every scenario converges
    else:
        assert proc.returncode == 1
        assert doc["predicted"]["binding"]["requirement"] and doc["predicted"]["binding"]["scenario"]


def test_heavier_rig_is_tuned_too(tmp_path: Path) -> None:
    proc = run_tune(
        "design", "--rig", str(EXAMPLE_RIGS / "heavy.toml"), "--axis", "pitch", "--controller", "lqr-ff", "--out", str(tmp_path)
    )
    doc = _doc(tmp_path, "pitch-lqr-ff.json")
    assert doc["rig"]["name"] == "heavy"
    assert proc.returncode == (0 if doc["predicted"]["pass"] else 1)
    assert doc["predicted"]["scenarios"] == 33  # first-principles model only: 32 vertices + nominal


def test_impossible_spec_is_an_honest_failure(tmp_path: Path) -> None:
    spec = tmp_path / "tight.toml"
    spec.write_text(
        "[yaw]\nrise_time = 0.05\nsettling_time = 0.1\nsettling_band = 0.05\novershoot = 10.0\n"
        "steady_state_error = 0.5\nu_max = 50.0\nstep = 0.5\nhorizon = 3.0\n"
    )
    spec_from_text(spec.read_text(), str(spec))
    proc = run_tune("design", "--axis", "yaw", "--spec", str(spec), "--nominal", "--out", str(tmp_path / "g"))
    assert proc.returncode == 1, proc.stderr
    doc = _doc(tmp_path / "g", "yaw-pi.json")
    assert doc["predicted"]["pass"] is False
    assert doc["predicted"]["binding"]["requirement"] in ("rise_time", "settling_time")
    assert "no design meets the spec" in (tmp_path / "g" / "summary.md").read_text()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--axis", "sideways"], "--axis"),
        (["--axis", "yaw", "--controller", "pid"], "controller"),
        (["--controller", "mpc"], "--controller"),
        (["--rig", "no-such-rig"], "rig"),
    ],
)
def test_bad_options_exit_2_with_one_line(args: list[str], needle: str, tmp_path: Path) -> None:
    proc = run_tune("design", *args, "--out", str(tmp_path))
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_existing_output_is_not_overwritten(tmp_path: Path) -> None:
    mine = tmp_path / "yaw-pi.json"
    mine.write_text("my notes")
    proc = run_tune("design", "--axis", "yaw", "--nominal", "--out", str(tmp_path))
    assert proc.returncode == 2 and "--force" in proc.stderr
    assert mine.read_text() == "my notes"
