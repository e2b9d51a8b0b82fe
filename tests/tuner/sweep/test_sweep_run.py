"""`tune sweep` end to end: its outputs agree with each other and the spec, it finds a planted weakness, bad input exits 2."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from plant.errors import InputError
from tuner.judge.spec import load_spec
from tuner.judge.verdict import limits
from tuner.sweep.histogram import RELATIVE_RESOLUTION
from tuner.sweep.run import SweepOptions, run_sweep

EXAMPLES = Path(str(resources.files("tuner") / "examples"))
SPEC = load_spec()
METRIC_COLUMNS = ("rise_time", "settling_time", "overshoot", "steady_state_error", "peak_u")


def gain_file(path: Path, **changes: object) -> Path:
    """A copy of the paper's LQR-FF pitch design with top-level or gain changes."""
    data = json.loads((EXAMPLES / "paper-lqr-ff-pitch.json").read_text())
    data["gains"].update(changes.pop("gains", {}))  # type: ignore[call-overload]
    data.update(changes)
    path.write_text(json.dumps(data))
    return path


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def column(table: list[dict[str, str]], name: str) -> np.ndarray:
    return np.array([float(r[name]) for r in table])


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    tmp = tmp_path_factory.mktemp("sweep")
    # kff over-tuned (the paper's is 24.1): the feedforward kick overshoots on a high-gain plant
    bad = gain_file(tmp / "hot-kff-pitch.json", gains={"kff": 30.0})
    files = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pi-yaw.json", bad]
    result = run_sweep(files, tmp / "out", options=SweepOptions(samples=3000, spread=0.3, seed=9, progress=False))
    return tmp / "out", result.summary


def test_it_writes_every_promised_file(swept: tuple[Path, dict[str, object]]) -> None:
    out, summary = swept
    names = {p.name for p in out.iterdir()}
    for stem in ("paper-lqr-ff-pitch", "paper-pi-yaw", "hot-kff-pitch"):
        assert {f"histograms-{stem}.png", f"worst-{stem}.png"} <= names
    assert {"samples.csv", "summary.json", "yield-vs-spread.png"} <= names
    assert (out / "histograms-hot-kff-pitch.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "summary.json").read_text())["designs"] == json.loads(json.dumps(summary["designs"]))


def test_samples_csv_has_a_row_per_scenario_and_file_in_scenario_order(swept: tuple[Path, dict[str, object]]) -> None:
    out, _ = swept
    table = rows(out / "samples.csv")
    assert len(table) == 3 * 3000
    assert [r["file"] for r in table[:3]] == ["paper-lqr-ff-pitch.json", "paper-pi-yaw.json", "hot-kff-pitch.json"]
    assert [int(r["scenario"]) for r in table[::3]] == list(range(3000))
    pitch, yaw = table[0], table[1]
    assert pitch["gain"] == yaw["gain"] and pitch["pole"] == "" and yaw["damping"] == "" and yaw["pole"] == pitch["stiffness"]


def test_yield_and_quantiles_are_those_of_the_csv(swept: tuple[Path, dict[str, object]]) -> None:
    out, summary = swept
    table = rows(out / "samples.csv")
    for design in summary["designs"]:  # type: ignore[attr-defined]
        mine = [r for r in table if r["file"] == design["file"]]
        req = SPEC.requirements(design["axis"])
        lim = limits(req)
        metrics = np.column_stack([column(mine, m) for m in METRIC_COLUMNS])
        strict = metrics[:, :2] < lim[:2]
        ok = np.column_stack([strict, metrics[:, 2:] <= lim[2:]])
        robust = column(mine, "pass_robustness") == 1  # the stability margins and command noise (test_sweep_robustness.py)
        assert design["yield"] == pytest.approx((ok.all(axis=1) & robust).mean(), abs=1e-12)
        assert design["yield"] == pytest.approx(column(mine, "pass").mean(), abs=1e-12)
        for j, m in enumerate(METRIC_COLUMNS):
            assert design["yield_per_requirement"][m] == pytest.approx(ok[:, j].mean(), abs=1e-12)
            for level in (0.01, 0.5, 0.99):
                want = np.quantile(metrics[:, j], level, method="inverted_cdf")
                got = design["quantiles"][m][f"p{round(level * 100):02d}"]
                assert got == pytest.approx(want, rel=RELATIVE_RESOLUTION, abs=1e-9)
            assert design["quantiles"][m]["max"] == pytest.approx(metrics[:, j].max(), rel=1e-9)


def test_the_worst_case_is_the_csv_row_of_smallest_margin(swept: tuple[Path, dict[str, object]]) -> None:
    out, summary = swept
    table = rows(out / "samples.csv")
    for design in summary["designs"]:  # type: ignore[attr-defined]
        mine = [r for r in table if r["file"] == design["file"]]
        lim = limits(SPEC.requirements(design["axis"]))
        metrics = np.column_stack([column(mine, m) for m in METRIC_COLUMNS])
        with np.errstate(invalid="ignore"):
            margin = np.where(np.isinf(lim), 1.0, (lim - metrics) / lim).min(axis=1)
        worst = design["worst"]
        if worst["binding"] not in METRIC_COLUMNS:  # a stability margin binds (its value is in the summary, not the csv)
            floor = getattr(SPEC.requirements(design["axis"]), worst["binding"])
            assert worst["margin"] <= margin.min()
            assert worst["margin"] == pytest.approx((worst["robustness"][worst["binding"]] - floor) / floor, rel=1e-12)
            continue
        k = int(np.argmin(margin))
        assert worst["scenario"] == k
        assert worst["margin"] == pytest.approx(margin[k], rel=1e-8)
        assert worst["label"].startswith(f"scenario {k}: gain x{float(mine[k]['gain']):.3f}")


def test_the_sweep_names_the_planted_high_gain_weakness(swept: tuple[Path, dict[str, object]]) -> None:
    """kff = 30 overshoots when the plant gain is high: the worst case sits near the top of the drawn gain range."""
    out, summary = swept
    hot = next(d for d in summary["designs"] if d["file"] == "hot-kff-pitch.json")  # type: ignore[attr-defined]
    paper = next(d for d in summary["designs"] if d["file"] == "paper-lqr-ff-pitch.json")  # type: ignore[attr-defined]
    assert hot["worst"]["binding"] == "overshoot" and hot["yield"] < 0.99 < paper["yield"] + 0.01
    assert hot["worst"]["parameters"]["gain"] > 1.0 + 0.8 * 0.3
    mine = [r for r in rows(out / "samples.csv") if r["file"] == "hot-kff-pitch.json"]
    gain, passed = column(mine, "gain"), column(mine, "pass_overshoot")
    assert passed[gain < 0.85].mean() > 0.97 > 0.85 > passed[gain > 1.15].mean()


def test_it_refuses_to_overwrite_and_force_replaces_the_whole_set(tmp_path: Path) -> None:
    files = [EXAMPLES / "paper-pi-yaw.json"]
    out = tmp_path / "out"
    run_sweep(files, out, options=SweepOptions(samples=50, progress=False))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(InputError, match=r"--force"):
        run_sweep(files, out, options=SweepOptions(samples=50, seed=1, progress=False))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing touched
    (out / "worst-old-design.png").write_bytes(b"from an earlier sweep of another file")
    run_sweep(files, out, options=SweepOptions(samples=50, seed=1, progress=False, force=True))
    assert (out / "samples.csv").read_bytes() != before["samples.csv"]  # other draws: the file was replaced
    assert sorted(p.name for p in out.iterdir()) == sorted(before)  # the new set alone, no plot of the old one beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # and nothing staged left beside it


def test_a_directory_holding_other_files_is_refused_even_with_force(tmp_path: Path) -> None:
    # the sweep replaces --out whole: a file of the user's in it would go with the old set
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"notes\.txt.*expected only files tune sweep writes"):
        run_sweep([EXAMPLES / "paper-pi-yaw.json"], tmp_path, options=SweepOptions(samples=50, progress=False, force=True))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"] and (tmp_path / "notes.txt").read_text() == "mine"


def test_spread_auto_reports_the_margin_at_the_threshold(tmp_path: Path) -> None:
    bad = gain_file(tmp_path / "hot-kff-pitch.json", gains={"kff": 30.0})
    result = run_sweep([bad], tmp_path / "out", options=SweepOptions(samples=800, spread=None, threshold=0.95, progress=False))
    design = result.summary["designs"][0]
    m = design["margin"]
    assert m["bounded"] and 0.0 < m["spread"] < 0.3 and m["yield"] >= 0.95
    assert design["spread"] == m["spread"] and design["yield"] == pytest.approx(m["yield"])
    above = [y for s, y in m["trace"] if s > m["spread"]]
    assert above and min(s for s, _ in m["trace"] if s > m["spread"]) - m["spread"] <= 0.005 + 1e-12
    assert max(y for s, y in m["trace"] if s == min(s for s, _ in m["trace"] if s > m["spread"])) < 0.95


def tune(*args: str) -> subprocess.CompletedProcess[str]:
    """`tune sweep ...` in a subprocess, as a user runs it."""
    src = str(Path(__file__).parents[3])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p)}
    return subprocess.run([sys.executable, "-m", "tuner", "sweep", *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["missing.json"], "missing.json: expected an existing gain file, directory or list of gain files (*.txt)"),
        (["{other}"], "sample_time = 0.02: expected the rig's sample time 0.01 s"),
        (["{good}", "--spread", "-0.1"], "option: --spread = -0.1"),
        (["{good}", "--spread", "wide"], "option: --spread = 'wide'"),
        (
            ["{good}", "--scheduler", "tcp://127.0.0.1:9"],
            "option: --scheduler = 'tcp://127.0.0.1:9': expected a reachable dask scheduler",
        ),
    ],
    ids=["no-such-file", "other-sample-time", "negative-spread", "spread-not-a-number", "unreachable-scheduler"],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], says: str) -> None:
    other = gain_file(tmp_path / "other.json", sample_time=0.02)
    good = EXAMPLES / "paper-pi-yaw.json"
    done = tune(*(a.format(other=other, good=good) for a in args), "--out", str(tmp_path / "out"), "--samples", "10")
    assert done.returncode == 2, done.stderr
    assert says in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "samples.csv").exists()


def test_the_cli_prints_the_yield_table(tmp_path: Path) -> None:
    done = tune(str(EXAMPLES / "paper-pi-yaw.json"), "--samples", "100", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    assert "paper-pi-yaw.json" in done.stdout and "yield" in done.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["samples"] == 100 and math.isclose(summary["designs"][0]["yield"], 1.0)
    # every top-level key names a field of the sweep; what a JSON null stands for is said under a key that says so
    assert "null" not in summary and "never" in summary["null_means"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["{good}", "--scheduler", "notanaddress"], "option: --scheduler = 'notanaddress': expected a reachable dask scheduler"),
        (["{good}", "--threshold", "1.5"], "option: --threshold = 1.5: expected a yield in (0, 1]"),
        ([], "option: GAIN_FILE = (missing): expected gain files"),
    ],
    ids=["malformed-scheduler", "threshold-above-1", "no-gain-files"],
)
def test_bad_options_are_one_line_with_nothing_after_it(tmp_path: Path, args: list[str], says: str) -> None:
    good = EXAMPLES / "paper-pi-yaw.json"
    done = tune(*(a.format(good=good) for a in args), "--out", str(tmp_path / "out"), "--samples", "10")
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()  # and no "Exception ignored in Client.__del__" traceback after it
    assert line.startswith(f"tune: error: {says}"), done.stderr
    assert not (tmp_path / "out").exists()


def test_a_gain_file_for_another_rig_is_swept_with_a_warning(tmp_path: Path) -> None:
    other = gain_file(tmp_path / "bench-lqr-ff-pitch.json", rig={"name": "bench", "sha256": "0" * 64})
    paper_sha = hashlib.sha256((resources.files("plant") / "rigs" / "paper.toml").read_bytes()).hexdigest()
    done = tune(str(other), str(EXAMPLES / "paper-pi-yaw.json"), "--samples", "10", "--out", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    assert warnings == [
        f"tune: warning: {other}: designed for rig 'bench' (sha256 000000000000...), "
        f"scored on rig 'paper' (paper, sha256 {paper_sha[:12]}...)"
    ]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["samples"] == 10


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--samples", "1000000000000"], "option: --samples = 1000000000000: expected a number of scenarios in [1, 1e+08]"),
        (["--out", "{mine}/sub"], "{mine}/sub: (directory) = '{mine}': expected a directory for the outputs"),
    ],
    ids=["endless-samples", "out-under-a-file"],
)
def test_a_sweep_that_cannot_be_written_is_refused_before_it_starts(tmp_path: Path, args: list[str], says: str) -> None:
    mine = tmp_path / "notes.txt"
    mine.write_text("mine")
    good = str(EXAMPLES / "paper-pi-yaw.json")
    done = tune(good, *(a.format(mine=mine) for a in args), *([] if "--out" in args else ["--out", str(tmp_path / "o")]))
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith("tune: error: " + says.format(mine=mine)), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"] and mine.read_text() == "mine"


# ---------------------------------------------------------------------- issue 9: a file that fails the sweep exits 1


def test_a_file_whose_yield_is_below_the_threshold_exits_1_and_is_named(tmp_path: Path) -> None:
    # kff over-tuned (the paper's is 24.1): above +15 % plant gain it overshoots the spec's 10 % in most scenarios
    hot = gain_file(tmp_path / "hot-kff-pitch.json", gains={"kff": 30.0})
    good = str(EXAMPLES / "paper-pi-yaw.json")
    done = tune(str(hot), good, "--samples", "400", "--spread", "0.3", "--out", str(tmp_path / "out"))
    assert done.returncode == 1, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    by_file = {d["file"]: d for d in summary["designs"]}
    assert by_file["hot-kff-pitch.json"]["yield"] < 0.99 and by_file["hot-kff-pitch.json"]["pass"] is False
    assert by_file["paper-pi-yaw.json"]["pass"] is True
    assert "hot-kff-pitch.json: yield below the 99 % threshold: fails the sweep" in done.stdout
    assert "paper-pi-yaw.json: yield below" not in done.stdout
    # the threshold is the user's: at 50 % the same sweep passes
    lenient = tune(str(hot), "--samples", "400", "--spread", "0.3", "--threshold", "0.5", "--out", str(tmp_path / "o2"))
    assert lenient.returncode == 0, lenient.stderr
    helped = tune("--help")
    assert "fails (exit 1)" in " ".join(helped.stdout.split()), helped.stdout


def test_the_samples_csv_size_estimate_is_within_15_percent_of_the_file_written(swept: tuple[Path, dict[str, object]]) -> None:
    from plant.rig import load_rig
    from tuner.sweep.run import plan_sweep
    from tuner.sweep.samples import estimated_size

    out, _ = swept
    files = [EXAMPLES / "paper-lqr-ff-pitch.json", EXAMPLES / "paper-pi-yaw.json", out.parent / "hot-kff-pitch.json"]
    plan = plan_sweep(files, load_rig("paper"), SPEC, SweepOptions(samples=3000, spread=0.3, seed=9))
    written = (out / "samples.csv").stat().st_size
    assert abs(estimated_size(plan.designs, 3000) - written) <= 0.15 * written


def test_a_samples_csv_over_a_gigabyte_is_refused_up_front_unless_asked_for(tmp_path: Path) -> None:
    done = tune(str(EXAMPLES / "paper-pi-yaw.json"), "--samples", "100000000", "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(
        "tune: error: option: --samples = 100000000: expected a sweep whose samples.csv stays under 1 GB (this one: about "
    ), line
    size = re.search(r"about ([0-9.]+) GB", line)
    assert size is not None and 15 < float(size.group(1)) < 25  # 10⁸ rows of some 180 bytes (a yaw row of a real sweep)
    assert "--samples-csv" in line and "--no-samples-csv" in line and not (tmp_path / "out").exists()


def test_samples_csv_asked_for_is_written_however_large(tmp_path: Path) -> None:
    # the same 20 GB sweep with --samples-csv starts and writes rows; stopped with Ctrl-C, it leaves nothing
    cmd = [sys.executable, "-m", "tuner", "sweep", str(EXAMPLES / "paper-pi-yaw.json"), "--samples", "100000000",
           "--samples-csv", "--out", "out"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[3])}
    with subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        give_up = time.monotonic() + 300
        while not any(p.stat().st_size > 0 for p in tmp_path.glob(".out.*.partial/samples.csv")):
            assert proc.poll() is None and time.monotonic() < give_up, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and err.splitlines()[-1] == "tune: interrupted: nothing written; out/ not created"
    assert list(tmp_path.iterdir()) == []


def test_no_samples_csv_writes_the_summary_and_plots_alone(tmp_path: Path) -> None:
    result = run_sweep(
        [EXAMPLES / "paper-pi-yaw.json"], tmp_path / "out", options=SweepOptions(samples=50, progress=False, samples_csv=False)
    )
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "samples.csv" not in names and "summary.json" in names and sorted(p.name for p in result.written) == names
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["samples_csv"] is None
