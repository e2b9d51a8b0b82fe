"""`tune design`: the default job on the paper rig, other rigs, honest failure, determinism, bad options."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from plant.rig import load_rig
from support import EXAMPLE_RIGS, REPO, expected_digest, recheck, run_tune, step_only_spec
from tuner.design.axis import design
from tuner.gainfile import load_gain_file
from tuner.judge.assess import assess
from tuner.judge.robust_verdict import ROBUST_REQUIREMENTS
from tuner.judge.spec import load_spec, spec_from_text

Job = tuple[Path, subprocess.CompletedProcess[str]]


def _doc(out: Path, name: str) -> dict:
    return json.loads((out / name).read_text())


def test_default_job_writes_passing_designs_for_every_axis(default_design: Job) -> None:
    out, proc = default_design
    assert proc.returncode == 0, proc.stderr
    # with the spec's stability margins (issue 11), which the searches see (tuner.design.margin_goal), every family's
    # design passes them on every scenario, as it passes the step, the interior plants and the command noise
    for name in ("pitch-pid", "roll-pid", "yaw-pi", "pitch-lqr", "roll-lqr", "pitch-lqr-ff", "roll-lqr-ff",
                 "pitch-2dof", "roll-2dof", "pitch-mpc", "roll-mpc", "pitch-robust-ff", "roll-robust-ff"):  # fmt: skip
        p = _doc(out, f"{name}.json")["predicted"]
        assert p["pass"] is True and p["margin"] >= 0, (name, p["binding"], p["margin"])
        assert p["scenarios"] == (17 if name.startswith("yaw") else 66)
        assert {"margins", "disturbance"} <= set(p)
        floors = load_spec().requirements(name.split("-")[0])
        worst = p["margins"]["worst"]
        gm = min(v if v is not None else math.inf for v in (worst["gain_margin_upper_db"]["value"],
                                                             worst["gain_margin_lower_db"]["value"]))  # fmt: skip
        assert gm >= floors.gain_margin_db and worst["disk_margin"]["value"] >= floors.disk_margin, name
    assert (out / "pitch-lqr.json").exists() and (out / "roll-lqr.json").exists()
    for axis in ("pitch", "roll", "yaw"):  # the steps, the loop in frequency, the torque step (issue 23)
        for png in (f"{axis}.png", f"{axis}-loop.png", f"{axis}-disturbance.png"):
            assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
            assert str(out / png) in proc.stdout  # named on screen
    summary = (out / "summary.md").read_text()
    assert "## Recommended" in summary and "yaw-pi.json" in summary
    recommended = [Path(p) for p in (out / "recommended.txt").read_text().split()]
    assert sorted(p.name.split("-")[0] for p in recommended) == ["pitch", "roll", "yaw"]
    assert all(_doc(out, p.name)["predicted"]["pass"] for p in recommended)


def test_default_job_recommends_the_robust_feedforward_on_pitch_and_roll(default_design: Job) -> None:
    # issue 19's acceptance: worst-case settling <= 0.40 s, passing every requirement on every scenario, the interior
    # plants and the command noise, and eligible under the recommendation rule (spec margin >= 10 %, disk >= 0.5)
    out, _ = default_design
    recommended = [Path(p).name for p in (out / "recommended.txt").read_text().split()]
    for axis in ("pitch", "roll"):
        assert f"{axis}-robust-ff.json" in recommended, recommended
        p = _doc(out, f"{axis}-robust-ff.json")["predicted"]
        assert p["pass"] is True and p["interior"]["pass"] is True and p["command_noise"]["pass"] is True
        assert p["worst"]["settling_time"] <= 0.40
        assert p["margin"] >= 0.10 and p["margins"]["worst"]["disk_margin"]["value"] >= 0.5


def test_recommended_txt_names_files_beside_it_and_works_in_a_copy_from_anywhere(default_design: Job, tmp_path: Path) -> None:
    out, _ = default_design
    names = (out / "recommended.txt").read_text().splitlines()
    assert names and all("/" not in n and (out / n).is_file() for n in names)  # names, relative to the file's own directory
    shutil.copytree(out, tmp_path / "copied")
    (tmp_path / "elsewhere").mkdir()
    proc = run_tune("sweep", "../copied/recommended.txt", "--samples", "20", "--out", "s", cwd=tmp_path / "elsewhere")
    assert proc.returncode == 0, proc.stderr
    swept = json.loads((tmp_path / "elsewhere" / "s" / "summary.json").read_text())
    assert sorted(Path(d["file"]).name for d in swept["designs"]) == sorted(names)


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
    every = all(load_gain_file(p).extra["predicted"]["pass"] for p in out.glob("*.json"))
    assert proc.returncode == (0 if every else 1), proc.stderr
    assert "pitch-lqr-ff.json" in proc.stdout and "worst of 66" in proc.stdout and "margins (worst of 66)" in proc.stdout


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
    assert doc["predicted"]["margin"] >= 0 if doc["predicted"]["pass"] else doc["predicted"]["margin"] <= 0
    roll = _doc(out, "roll-lqr-ff.json")
    assert roll["design"]["reused_from"] == "pitch" and roll["gains"] == doc["gains"]  # the paper's symmetry, §3.1
    assert "reused_from" not in doc["design"]
    # issue 9: the digest of what was judged, recomputed by the test from its definition
    assert doc["digest"]["sha256"] == expected_digest(doc) and roll["digest"]["sha256"] == expected_digest(roll)


def test_beats_the_crude_random_search_of_the_issue(default_design: Job, tmp_path: Path) -> None:
    # Issue 3: 200,000 random candidates on 66 scenarios found PID with worst-case settling ≈ 1.98 s and
    # LQR-FF with worst-case settling ≈ 1.1 s at ≈ 4.5 % overshoot, judged on the step's requirements alone.
    # PID must beat 1.98 s outright (the default job's, stability margins included). For LQR-FF the
    # comparison is the issue's own, on the step alone: the default job's LQR-FF also meets the stability
    # margin floors (issue 11), which costs it settling time. The tuner keeps its peaks 0.5 % inside the
    # ±5 % band (next test), which is the issue's 4.5 %; at that overshoot it must settle within what
    # "≈ 1.1 s" rounds from (below 1.15 s). That is a tie on the issue's two significant figures, not a
    # clear win (docs/decisions.md).
    out, _ = default_design
    assert _doc(out, "pitch-pid.json")["predicted"]["worst"]["settling_time"] < 1.98
    step_only = design(load_rig(), load_spec(step_only_spec(tmp_path)), "pitch", "lqr-ff")
    lqr_ff = step_only.assessment.worst
    assert lqr_ff["settling_time"] < 1.15 and lqr_ff["overshoot"] <= 4.5 + 1e-6


@pytest.mark.parametrize("spread", [0.195, 0.205])
def test_worst_case_settling_does_not_hang_on_the_band_edge(default_design: Job, spread: float, tmp_path: Path) -> None:
    # Settling time jumps where a peak touches the ±5 % band. A design whose vertex peaks sat on that
    # edge would settle much later on a box a fraction of a per cent smaller or larger than the one
    # it was tuned on; the tuner's state-feedback designs must not.
    out, _ = default_design
    # the step's spec: these searched designs fail the stability margins (issue 11), which is not this test's matter
    text = step_only_spec(tmp_path).read_text().replace("\ngain = 0.2 ", f"\ngain = {spread} ")
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    rig = load_rig()
    for name in ("pitch-lqr.json", "pitch-lqr-ff.json"):
        gf = load_gain_file(out / name)
        tuned = gf.extra["predicted"]["worst"]["settling_time"]
        again = assess(gf.servo(), rig, "pitch", load_spec(spec))
        assert again.passed and abs(again.worst["settling_time"] - tuned) < 0.05, (name, spread, again.worst)


@pytest.mark.parametrize(("axis", "controller", "nominal_only"), [("yaw", "pi", True), ("pitch", "lqr-ff", False)])
def test_same_seed_same_gains(axis: str, controller: str, nominal_only: bool) -> None:
    # the robust LQR-FF path runs every default stage: Sobol screening, Nelder-Mead through the Riccati map
    rig, spec = load_rig(), load_spec()
    a = design(rig, spec, axis, controller, seed=7, nominal_only=nominal_only)
    b = design(rig, spec, axis, controller, seed=7, nominal_only=nominal_only)
    assert a.gains == b.gains and a.simulations == b.simulations
    assert [s["stage"] for s in a.stages] == [s["stage"] for s in b.stages]
    if nominal_only:  # the seed reaches the search: once is enough, on the cheap case (the same screen() takes it)
        other = design(rig, spec, axis, controller, seed=8, nominal_only=nominal_only)
        assert other.gains != a.gains


def test_inverted_rig_gets_a_stabilising_design_or_an_honest_failure(tmp_path: Path) -> None:
    rig = load_rig(EXAMPLE_RIGS / "inverted.toml")
    assert max(np.roots(rig.nominal_model("pitch")[1].den).real) > 0  # open-loop unstable
    proc = run_tune(
        "design", "--rig", str(EXAMPLE_RIGS / "inverted.toml"), "--axis", "pitch", "--controller", "lqr", "--out", str(tmp_path)
    )
    doc = _doc(tmp_path, "pitch-lqr.json")
    if doc["predicted"]["pass"]:
        assert proc.returncode == 0
        assert recheck(tmp_path / "pitch-lqr.json") == 33  # the spec, by python-control, on every scenario
    else:
        assert proc.returncode == 1
        assert doc["predicted"]["binding"]["requirement"] and doc["predicted"]["binding"]["scenario"]


def test_heavier_rig_is_tuned_too(tmp_path: Path) -> None:
    proc = run_tune(
        "design", "--rig", str(EXAMPLE_RIGS / "heavy.toml"), "--axis", "pitch", "--controller", "lqr-ff", "--out", str(tmp_path)
    )
    doc = _doc(tmp_path, "pitch-lqr-ff.json")
    assert doc["rig"]["name"] == "heavy"
    assert doc["predicted"]["scenarios"] == 33  # first-principles model only: 32 vertices + nominal
    assert proc.returncode == (0 if doc["predicted"]["pass"] else 1)
    if doc["predicted"]["pass"]:
        assert recheck(tmp_path / "pitch-lqr-ff.json") == 33
    else:
        assert doc["predicted"]["binding"]["requirement"] in (*doc["predicted"]["worst"], "peak_u", *ROBUST_REQUIREMENTS)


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


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--seed", "-1"], "option: --seed = -1: expected an integer >= 0"),  # scipy's Sobol takes no negative seed
        (["--seed", "abc"], "option: --seed = 'abc': expected a valid integer"),  # typer's own usage error, in one line
    ],
)
def test_a_bad_seed_is_one_line_before_any_tuning(args: list[str], says: str, tmp_path: Path) -> None:
    proc = run_tune("design", "--axis", "yaw", *args, "--out", str(tmp_path / "g"))
    assert proc.returncode == 2
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: {says}")
    assert not (tmp_path / "g").exists()


def test_an_out_that_is_a_file_is_refused_before_any_tuning(tmp_path: Path) -> None:
    mine = tmp_path / "notes.txt"
    mine.write_text("my notes")
    for out in (mine, mine / "gains"):
        proc = run_tune("design", "--axis", "yaw", "--out", str(out))
        assert proc.returncode == 2
        [line] = proc.stderr.strip().splitlines()
        assert line.startswith(f"tune: error: {out}: (directory) = '{mine}': expected a directory")
    assert mine.read_text() == "my notes"


def test_help_still_prints_and_exits_0() -> None:
    proc = run_tune("design", "--help")
    assert proc.returncode == 0 and "--seed" in proc.stdout and proc.stderr == ""


def test_a_nominal_design_is_judged_on_the_whole_uncertainty_set(tmp_path: Path) -> None:
    # --nominal tunes as the paper did, on one model; the gain file must still say how the design fares on
    # the 66 scenarios, so that "pass" means the same in every gain file (and tune deploy's check holds).
    proc = run_tune("design", "--axis", "pitch", "--controller", "pid", "--nominal", "--out", str(tmp_path / "g"))
    doc = _doc(tmp_path / "g", "pitch-pid.json")
    assert doc["predicted"]["scenarios"] == 66 and doc["design"]["searched_on"].startswith("the nominal model only")
    rig, spec = load_rig(), load_spec()
    again = assess(load_gain_file(tmp_path / "g" / "pitch-pid.json").servo(), rig, "pitch", spec)
    assert doc["predicted"]["pass"] is again.passed and doc["predicted"]["nominal_pass"] is True
    # the design only had to pass the nominal model: tuned to its edge, it misses somewhere on the 66 scenarios
    assert proc.returncode == (0 if again.passed else 1), proc.stderr


def test_a_spec_without_rise_or_settling_limits_is_tuned(tmp_path: Path) -> None:
    # the spec format allows inf for a requirement without limit; the envelope problem must not choke on it
    text = (REPO / "tuner" / "specs" / "paper.toml").read_text()
    text = text.replace("\nrise_time = 5.0 ", "\nrise_time = inf ").replace("\nsettling_time = 8.0 ", "\nsettling_time = inf ")
    spec = tmp_path / "open.toml"
    spec.write_text(text)
    assert math.isinf(load_spec(spec).requirements("yaw").rise_time)
    proc = run_tune("design", "--axis", "yaw", "--nominal", "--spec", str(spec), "--out", str(tmp_path / "g"))
    assert proc.returncode == 0, proc.stderr
    doc = _doc(tmp_path / "g", "yaw-pi.json")
    assert doc["predicted"]["pass"] is True and doc["spec"]["axes"]["yaw"]["rise_time"] is None  # JSON null for inf


@pytest.mark.parametrize("mine", ["yaw-pi.json/", "notes.txt", "pitch-pid-handtuned.json"])
def test_an_out_holding_anything_design_does_not_write_is_refused_even_with_force(tmp_path: Path, mine: str) -> None:
    # --out is replaced whole (tuner.outputs): what is not one of its files would be deleted with the old set
    where = tmp_path / "g" / mine.rstrip("/")
    where.parent.mkdir()
    where.mkdir() if mine.endswith("/") else where.write_text("mine")
    proc = run_tune("design", "--axis", "yaw", "--nominal", "--out", str(tmp_path / "g"), "--force")
    assert proc.returncode == 2
    [line] = proc.stderr.strip().splitlines()
    assert line.startswith(
        f"tune: error: {where}: expected only files tune design writes in its output directory"
    ), line
    assert where.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["g"]
    assert "Traceback" not in proc.stderr


def test_summary_is_markdown_and_says_what_a_missing_certificate_means(default_design: Job) -> None:
    from markdown_it import MarkdownIt

    out, _ = default_design
    summary = (out / "summary.md").read_text()
    tokens = MarkdownIt("commonmark").enable("table").parse(summary)
    rows: list[int] = []
    for t in tokens:
        if t.type == "tr_open":
            rows.append(0)
        elif t.type in ("th_open", "td_open"):
            rows[-1] += 1
    assert rows and len(set(rows[: 1 + 2 * len(list(out.glob("*.json")))])) == 1  # main table: rows as wide as the head
    assert "nothing is certified" not in summary
    section = summary.split("## Certificates", 1)[1].split("\n## ", 1)[0]
    for path in sorted(out.glob("*.json")):
        cert = _doc(out, path.name)["certificate"]
        # a line per design (designs with the same words share one); a remainder several share is said once (issue 23)
        line = next(x for x in section.splitlines() if x.startswith("- ") and f"`{path.stem}`" in x.split(": ", 1)[0])
        said = [x for x in section.splitlines() if x.startswith("Of ") and f"`{path.stem}`" in x.split(": ", 1)[0]]
        if cert["max_vertex_radius"] is None:  # the MPC: a piecewise-affine law with an observer, not certified
            assert "no certificate: no quadratic-stability certificate" in line, line
        elif not cert["holds"] and cert["max_vertex_radius"] < 1.0:  # every vertex loop stable: said, with what is not shown
            assert "no certificate: no stability proof beyond the vertices" in line, line
            assert f"{cert['max_vertex_radius']:.6g}" in line  # its own number on its own line
            stable = f"Each of the {cert['vertices']} vertex closed loops is stable"
            assert stable in line or any(stable in x for x in said), line
    for x in section.splitlines():
        if x.startswith("Of "):
            assert section.count(x.split(": ", 1)[1]) == 1  # each shared explanation once
