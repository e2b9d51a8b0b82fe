"""`tune identify` on logs that are not what they claim: angles in degrees, a validation log with no excitation, its own PNG.

The logs are made by hand, outside the code under test: python-control's exact ZOH response of the
paper's actuator and identified pitch model (Eq. 22, Eq. 15), one sample of delay, written as
CSV by the csv module; a "degrees" log is the same response multiplied by 180/pi, what a logger
configured in degrees writes.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from numpy.typing import NDArray

from plant import excitation

FloatArray = NDArray[np.float64]

ROOT = Path(__file__).resolve().parents[3]
TS = 0.01  # s, the paper rig's loop
PLANT = control.tf([0.03], [0.1, 1.0]) * control.tf([60.0], [1.0, 3.3, 13.6])  # u [PWM] -> theta [rad], Eq. 22 then Eq. 15
ENVELOPE = math.radians(35.0)  # rad, the safety envelope tune deploy stops the rig at (runtime.safety)


def tune(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """The `tune` CLI as a user runs it, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "NO_COLOR": "1"}
    return subprocess.run([sys.executable, "-m", "tuner", *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=120, check=False)  # fmt: skip


def theta(t: FloatArray, u: FloatArray) -> FloatArray:
    """Pitch [rad] for the command ``u`` [PWM] applied one sample late (the runtime's computational delay)."""
    late = np.r_[0.0, u[:-1]]
    return np.asarray(control.forced_response(control.c2d(PLANT, TS, "zoh"), t, late).outputs, dtype=float)


def write_log(path: Path, t: FloatArray, u: FloatArray, y: FloatArray) -> Path:
    """A minimal run log: t, u_pitch, pitch, one row a sample."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "u_pitch", "pitch"])
        w.writerows(zip(t, u, y, strict=True))
    return path


def prbs_log(path: Path, *, amplitude: float = 2.0, scale: float = 1.0, seed: int = 1) -> Path:
    t, u = excitation.prbs(30.0, TS, amplitude, seed=seed, min_hold=0.1)
    return write_log(path, t, u, scale * theta(t, u))


def peak_line(path: Path, bound: float) -> tuple[int, float, int]:
    """(line number, value) of the row whose pitch is largest in size, and how many rows are at least ``bound`` in size."""
    with path.open() as f:
        rows = [(n, float(row[2])) for n, row in enumerate(csv.reader(f), start=1) if n > 1]
    n, value = max(rows, key=lambda r: abs(r[1]))
    beyond = sum(abs(v) >= bound for _, v in rows)
    assert beyond, "no row beyond the bound"
    return n, value, beyond


def one_line(run: subprocess.CompletedProcess[str]) -> str:
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    return lines[0]


def test_a_log_in_degrees_beyond_the_envelope_is_refused_naming_its_peak(tmp_path: Path) -> None:
    """The error quotes the log's peak (issue 23: it quoted the first sample past the bound, 0.65 for a 20.5 peak)."""
    log = prbs_log(tmp_path / "deg.csv", scale=180.0 / math.pi)
    rig = tmp_path / "rig.toml"
    line = one_line(tune("identify", log, "--axis", "pitch", "--write", rig))
    n, value, beyond = peak_line(log, ENVELOPE)
    assert abs(value) > 5.0  # a degrees-sized peak, not a sample just past 0.611
    assert line.startswith(
        f"tune: error: {log}: pitch = {value!r}: expected a rad log whose peak |value| is inside ±0.611 rad "
        f"(peak at line {n}, {beyond} samples beyond; "
    ), line
    assert "degrees" in line and "--force" in line
    assert not rig.exists() and list(tmp_path.iterdir()) == [log]


def test_a_small_log_in_degrees_is_refused_by_its_gain(tmp_path: Path) -> None:
    """Inside the envelope even in degrees (under 0.6 deg true), the gain still comes out 57.3 x Eq. 15's 60."""
    log = prbs_log(tmp_path / "deg.csv", amplitude=0.02, scale=180.0 / math.pi)
    assert np.max(np.abs(np.loadtxt(log, delimiter=",", skiprows=1)[:, 2])) < ENVELOPE
    rig = tmp_path / "rig.toml"
    line = one_line(tune("identify", log, "--axis", "pitch", "--write", rig))
    prefix = f"tune: error: {log}: b0 = "
    assert line.startswith(prefix), line
    b0 = float(line[len(prefix) :].split(":")[0])
    assert b0 == pytest.approx(60.0 * 180.0 / math.pi, rel=0.02)
    assert "within 10x of the identified pitch model of rig 'paper' (60)" in line
    assert "57.3x larger" in line and "--force" in line
    assert not rig.exists()

    forced = tune("identify", log, "--axis", "pitch", "--write", rig, "--force")
    assert forced.returncode == 0, forced.stderr
    assert "warning" in forced.stderr and "b0 = " in forced.stderr  # accepted knowingly, still said
    assert tomllib.loads(rig.read_text())["models"]["pitch"]["identified"]["num"][0] == pytest.approx(b0, rel=1e-4)


def test_a_log_in_rad_is_identified_without_a_word(tmp_path: Path) -> None:
    log = prbs_log(tmp_path / "rad.csv")
    run = tune("identify", log, "--axis", "pitch", "--write", tmp_path / "rig.toml")
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""


def test_a_validation_log_without_excitation_is_refused(tmp_path: Path) -> None:
    est = prbs_log(tmp_path / "est.csv")
    t = np.arange(3000) * TS
    rng = np.random.default_rng(5)
    quiet = write_log(tmp_path / "quiet.csv", t, np.zeros_like(t), 1e-4 * rng.standard_normal(t.size))  # the rig at rest
    line = one_line(tune("identify", est, "--axis", "pitch", "--validate", quiet, "--plot", tmp_path / "fit.png"))
    assert line.startswith(f"tune: error: {quiet}: u_pitch = 'constant 0': expected a validation log that excites pitch"), line
    assert "%" not in line and not (tmp_path / "fit.png").exists()


def test_the_fit_plot_of_an_earlier_run_on_the_same_log_is_replaced_without_force(tmp_path: Path) -> None:
    log = prbs_log(tmp_path / "run.csv")
    png = tmp_path / "run-pitch-fit.png"  # the default name
    assert tune("identify", log, "--axis", "pitch").returncode == 0  # an exploratory first look
    first = png.read_bytes()
    rig = tmp_path / "rig.toml"
    val = prbs_log(tmp_path / "val.csv", seed=2)
    run = tune("identify", log, "--axis", "pitch", "--validate", val, "--write", rig)  # the second, writing the rig file
    assert run.returncode == 0, run.stderr
    assert rig.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.read_bytes() != first  # replaced: now with the validation column
    again = tune("identify", log, "--axis", "pitch", "--write", rig)  # the rig file is the user's now: --force
    assert str(rig) in one_line(again) and "--force" in again.stderr


def test_a_png_tune_did_not_write_for_this_log_still_needs_force(tmp_path: Path) -> None:
    log = prbs_log(tmp_path / "run.csv")
    other = prbs_log(tmp_path / "other.csv", seed=2)
    png = tmp_path / "run-pitch-fit.png"
    png.write_bytes(b"my own figure")
    line = one_line(tune("identify", log, "--axis", "pitch"))
    assert str(png) in line and "--force" in line and png.read_bytes() == b"my own figure"
    assert tune("identify", other, "--axis", "pitch", "--plot", png, "--force").returncode == 0  # now the fit of another log
    made_for_other = png.read_bytes()
    assert str(png) in one_line(tune("identify", log, "--axis", "pitch"))
    assert png.read_bytes() == made_for_other


def test_deploy_names_the_first_line_of_a_profile_whose_time_goes_back(tmp_path: Path) -> None:
    profile = tmp_path / "back.csv"
    rows = [f"{k / 100:g},{(k // 50) % 2}" for k in range(3000)]
    rows[1200] = "11.5,0"  # line 1202: not after line 1201's 11.99
    profile.write_text("t,u_pitch\n" + "\n".join(rows) + "\n")
    line = one_line(tune("deploy", "--sim", "--profile", profile, "--log", tmp_path / "run.csv"))
    assert line == f"tune: error: {profile}: t = 11.5: expected strictly increasing times (line 1202 is not after line 1201)"
    assert not (tmp_path / "run.csv").exists()


def test_a_piped_identify_table_is_plain_and_says_what_it_cannot_tell_from_zero(tmp_path: Path) -> None:
    """The log is made without an offset: its estimate is noise, and a relative spread of thousands of % says nothing."""
    t, u = excitation.prbs(30.0, TS, 2.0, seed=1, min_hold=0.1)
    noisy = theta(t, u) + np.random.default_rng(3).normal(0.0, 0.002, t.size)  # rad, seeded
    run = tune("identify", write_log(tmp_path / "run.csv", t, u, noisy), "--axis", "pitch")
    assert run.returncode == 0, run.stderr
    assert not any("\u2500" <= ch <= "\u257f" for ch in run.stdout)  # no box lines in a pipe
    offset = next(line for line in run.stdout.splitlines() if line.startswith("offset "))
    assert offset.rstrip().endswith("> 100 %")
    assert "offset: not distinguishable from 0 (±3 std includes 0)" in run.stdout
    b0 = next(line for line in run.stdout.splitlines() if line.startswith("b0 "))
    assert "> 100 %" not in b0  # the model's coefficients are resolved
