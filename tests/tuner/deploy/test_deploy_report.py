"""Issue 23: what `tune deploy` says before and after flying, as a user runs it (a subprocess, --sim).

- before the motors spin: how long the run takes (the paper's multistep: 1 s at rest, then +step, 0, -step, 0 per
  axis, each held a horizon: 1 + 4 x (5 + 5 + 15) = 101 s for the paper spec) and that the spin check is flown;
- after: the spin check's outcome, a step whose demand reached the clamp marked SATURATED (checked against the run
  log's own demand column), and how many steps disagree with the prediction, which makes the exit code 1.
"""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from plant.rig import Rig, load_rig
from support import write_paper_designs

ROOT = Path(__file__).resolve().parents[3]


def tune(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {"PYTHONPATH": str(ROOT), "COLUMNS": "250", "NO_COLOR": "1"}
    return subprocess.run([sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, env=env,
                          check=False, timeout=900)  # fmt: skip


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


@pytest.fixture(scope="module")
def gains(rig: Rig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_paper_designs(tmp_path_factory.mktemp("gains"), rig)


def test_deploy_says_how_long_it_flies_and_the_spin_checks_outcome(gains: Path, tmp_path: Path) -> None:
    run = tune("deploy", str(gains / "paper-lqr-ff-pitch.json"), "--sim", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    out = run.stdout
    plan = next(line for line in out.splitlines() if line.startswith("note: run 1:"))
    # pitch alone: 1 s at rest, then 4 levels held the paper's 5 s horizon each
    assert "the profile: 21.0 s" in plan and "the spin check (pitch" in plan
    assert out.index(plan) < out.index("run 1 on simulator")  # said before the table, i.e. before flying
    assert "24.8 s in all" in plan  # 0.5 s of samples before ARM, 1 s of spin-up, the 0.3 s doublet + 2 s quiet
    assert "spin check: pitch OK" in out
    assert "all 4 compared steps agree with the prediction" in out and "SATURATED" not in out


def test_deploy_of_the_three_paper_axes_names_the_101_s_profile(gains: Path, tmp_path: Path) -> None:
    files = [str(gains / f"{n}.json") for n in ("paper-lqr-ff-pitch", "paper-lqr-ff-roll", "paper-pi-yaw")]
    run = tune("deploy", *files, "--sim", "--skip-spin-check", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "the profile: 101.0 s" in run.stdout and "no spin check (--skip-spin-check)" in run.stdout
    assert "spin check: skipped (--skip-spin-check)" in run.stdout


def test_a_demand_at_the_clamp_is_marked_saturated_and_a_disagreement_is_exit_1(gains: Path, tmp_path: Path) -> None:
    data = json.loads((gains / "paper-lqr-ff-pitch.json").read_text())
    data["u_max"] = 3.0  # a clamp below what the paper's LQR-FF demands on a 10 deg step
    path = tmp_path / "clamped.json"
    path.write_text(json.dumps(data))
    run = tune("deploy", str(path), "--sim", "--force", "--skip-spin-check", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode in (0, 1), run.stderr
    with (tmp_path / "run.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] == "run"]
    # each step's window: the rows from the reference's change to the next one (the log's own ref_pitch column)
    groups: list[list[float]] = []
    level = None
    for r in rows:
        if r["ref_pitch"] != level:
            level = r["ref_pitch"]
            groups.append([])
        groups[-1].append(abs(float(r["demand_pitch"])))
    assert len(groups) == 5  # the quiet second, then +10, 0, -10, 0 deg
    clamped = [max(g) >= 3.0 - 1e-9 for g in groups[1:]]
    assert any(clamped), "the fixture is meant to reach the clamp"
    step_lines = [line for line in run.stdout.splitlines() if re.match(r"pitch +[0-9.]+ .* measured ", line)]
    assert len(step_lines) == 4
    assert ["SATURATED" in line for line in step_lines] == clamped
    assert f"SATURATED: {sum(clamped)} of 4 steps drove the demand to the clamp" in run.stdout
    disagree = sum(" NO" in line for line in step_lines)
    assert disagree > 0  # the lock-step simulator is deterministic: the clamped loop's steps back to 0 differ
    assert f"DISAGREES: {disagree} of 4 compared steps" in run.stdout and run.returncode == 1


@pytest.mark.filterwarnings("ignore:Badly conditioned")
@pytest.mark.filterwarnings("ignore:stability_margins")
def test_a_refusal_names_every_failing_requirement_not_only_the_binding_one(
    gains: Path, rig: Rig, tmp_path: Path
) -> None:
    """The paper's LQR-FF against a spec asking a 0.3 s settling time and a 20 dB gain margin: it fails both."""
    import control as ct
    import numpy as np

    from plant.uncertainty import scenarios
    from reference_loop import attitude_loop
    from tuner.judge.spec import load_spec

    data = json.loads((gains / "paper-lqr-ff-pitch.json").read_text())
    spec = load_spec().as_dict()
    spec["axes"]["pitch"].update(settling_time=0.3, gain_margin_db=20.0)
    data["spec"] = json.loads(json.dumps(spec, default=list).replace("Infinity", "null"))
    path = tmp_path / "tight.json"
    path.write_text(json.dumps(data))
    # outside the code: the nominal loop's gain margin (python-control) is below 20 dB, the settling above 0.3 s
    nominal = scenarios(rig, "pitch")[0]
    (k0, k1), ki = data["gains"]["K"], data["gains"]["ki"]
    loop = attitude_loop(nominal.plant.num, nominal.plant.den, nominal.actuator.gain, nominal.actuator.tau, nominal.delay,
                         k0, ki, k1, rig.sample_time)  # fmt: skip
    gm, *_ = ct.stability_margins(loop)
    assert 20 * np.log10(gm) < 20.0
    run = tune("deploy", str(path), "--sim", "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    [line] = [ln for ln in run.stderr.strip().splitlines() if ln.startswith("tune: error:")]
    assert "settling_time on " in line and "it also fails gain margin on " in line and "required at least 20 dB" in line
    assert not (tmp_path / "run.csv").exists()
