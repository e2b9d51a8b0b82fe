"""`tune excite` and `tune identify` through their files: profiles out, run logs in, rig files out (paper §3.1.1, §3.2.1).

The "rig" is outside the code under test: python-control's exact ZOH response of the paper's
actuator and identified models (Eq. 22-23 then Eq. 15 or 20), one sample of computational delay as
the runtime has it, written as run logs by the runtime's own :class:`runtime.runlog.RunLog`. IMU-like
noise reaches the pitch output through the runtime's complementary filter (Eq. 1-2); the yaw output
is the gyro rate itself.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
from numpy.typing import NDArray

from plant import excitation
from plant.errors import InputError
from plant.rig import load_rig, rig_from_text
from plant.uncertainty import Robustness, robustness_for
from runtime.estimator import TIME_CONSTANT, blend
from runtime.profile import read_profile
from runtime.runlog import COLUMNS, RunLog, TickRecord
from tuner.identify.excitation_profile import excitation_profile
from tuner.identify.identification import Identification, identify_logs
from tuner.identify.identified_rig import identified_rig_text, write_identified_rig

FloatArray = NDArray[np.float64]

ROOT = Path(__file__).resolve().parents[3]
TS = 0.01  # s, the paper rig's loop
DELAY = 1  # samples: the paper rig file's computational delay
PITCH = ([60.0], [1.0, 3.3, 13.6])  # theta(s)/F(s), Eq. 15
YAW = ([306.0], [1.0, 1.196])  # r(s)/tau(s), Eq. 20
THRUST = control.tf([0.03], [0.1, 1.0])  # F/u, Eq. 22
TORQUE = control.tf([0.0006], [0.1, 1.0])  # tau/u, Eq. 23
ACCEL_NOISE = math.radians(2.0)  # rad: accelerometer tilt noise of a rig with its motors running
GYRO_NOISE = math.radians(1.0)  # rad/s
GYRO_BIAS = math.radians(0.2)  # rad/s, uncalibrated
YAW_GYRO_NOISE = math.radians(3.0)  # rad/s: vibration on the yaw gyro, which the yaw loop uses unfiltered
PAPER = load_rig("paper")


def tune(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """The `tune` CLI as a user runs it, in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "NO_COLOR": "1"}
    command = [sys.executable, "-m", "tuner", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=120, check=False)


def response(plant: control.TransferFunction, t: FloatArray, u: FloatArray) -> FloatArray:
    """Exact ZOH response of ``plant`` to the command ``u`` applied ``DELAY`` samples late, by python-control."""
    late = np.r_[np.zeros(DELAY), u[: u.size - DELAY]]
    return np.asarray(control.forced_response(control.c2d(plant, TS, "zoh"), t, late).outputs, dtype=float)


def pitch_output(t: FloatArray, u: FloatArray, rng: np.random.Generator | None = None) -> FloatArray:
    """theta, exact (``rng`` None) or as the runtime estimates it from a noisy, biased IMU (Eq. 1-2)."""
    theta = response(THRUST * control.tf(*PITCH), t, u)
    if rng is None:
        return theta
    rate = response(THRUST * control.tf([PITCH[0][0], 0.0], PITCH[1]), t, u)
    accel = theta + ACCEL_NOISE * rng.standard_normal(t.size)
    gyro = rate + GYRO_NOISE * rng.standard_normal(t.size) + GYRO_BIAS
    out = np.empty_like(theta)
    estimate = accel[0]
    for k in range(t.size):
        estimate = blend(estimate, gyro[k], accel[k], TIME_CONSTANT, TS)
        out[k] = estimate
    return out


def yaw_output(t: FloatArray, u: FloatArray, rng: np.random.Generator | None = None) -> FloatArray:
    """The yaw rate, exact or as the gyro reads it."""
    rate = response(TORQUE * control.tf(*YAW), t, u)
    return rate if rng is None else rate + YAW_GYRO_NOISE * rng.standard_normal(t.size) + GYRO_BIAS


def write_log(path: Path, t: FloatArray, u: FloatArray, y: FloatArray, axis: str) -> Path:
    """A run log as the runtime writes it: a spin-up without attitude first, then the run rows."""
    blank: dict[str, Any] = {c: math.nan for c in COLUMNS} | {"fault": ""}
    log = RunLog(path)
    output = "yaw_rate" if axis == "yaw" else axis
    for k in range(20):
        log.write(TickRecord(**blank | {"tick": k, "t": k * TS, "phase": "ramp", f"u_{axis}": 0.0}))
    for k, (tk, uk, yk) in enumerate(zip(t, u, y, strict=True)):
        log.write(TickRecord(**blank | {"tick": 20 + k, "t": 0.2 + tk, "phase": "run", f"u_{axis}": uk, output: yk}))
    log.close()
    return path


def errors(ident: Identification, model: tuple[list[float], list[float]]) -> FloatArray:
    """Relative errors of the identified coefficients against the model's."""
    true = np.array([*model[0], *model[1][1:]])
    found = np.array([*ident.model.num, *ident.model.den[1:]])
    return np.asarray(np.abs(found - true) / true, dtype=float)


# ---------------------------------------------------------------------- pitch/roll, Eq. 15


def test_pitch_noise_free_recovers_eq15(tmp_path: Path) -> None:
    t, u = excitation.prbs(60.0, TS, 2.0, seed=1, min_hold=0.1)
    ident = identify_logs(write_log(tmp_path / "run.csv", t, u, pitch_output(t, u), "pitch"), "pitch", PAPER)
    assert ident.estimation.record.t.size == t.size  # the spin-up rows are not part of the record
    assert ident.estimation.fit >= 95.0
    assert np.all(errors(ident, PITCH) < 0.02)
    assert max(ident.model.poles, key=lambda p: p.imag) == pytest.approx(complex(-1.65, 3.2981), abs=2e-3)  # §3.1.1


def test_pitch_through_the_complementary_filter_cross_validates(tmp_path: Path) -> None:
    rng = np.random.default_rng(21)
    t, u = excitation.prbs(60.0, TS, 2.0, seed=2, min_hold=0.1)
    tv, uv = excitation.multistep(60.0, TS, 2.0, seed=3, hold=(1.0, 4.0))
    est = write_log(tmp_path / "est.csv", t, u, pitch_output(t, u, rng), "pitch")
    val = write_log(tmp_path / "val.csv", tv, uv, pitch_output(tv, uv, rng), "pitch")
    ident = identify_logs(est, "pitch", PAPER, validate=val)
    assert ident.validation is not None
    assert ident.validation.fit >= 70.0
    assert np.all(errors(ident, PITCH) < 0.10)
    assert ident.model.offset == pytest.approx(GYRO_BIAS * TIME_CONSTANT, abs=1e-3)  # the filter's steady error


# ---------------------------------------------------------------------- yaw rate, Eq. 20


def test_yaw_noise_free_recovers_eq20(tmp_path: Path) -> None:
    t, u = excitation.prbs(60.0, TS, 10.0, seed=4, min_hold=0.5)
    ident = identify_logs(write_log(tmp_path / "run.csv", t, u, yaw_output(t, u), "yaw"), "yaw", PAPER)
    assert ident.model.order == 1
    assert ident.estimation.fit >= 95.0
    assert np.all(errors(ident, YAW) < 0.02)
    assert ident.model.poles == pytest.approx((-1.196,), abs=1e-3)


def test_yaw_with_gyro_noise_cross_validates(tmp_path: Path) -> None:
    rng = np.random.default_rng(22)
    t, u = excitation.prbs(60.0, TS, 10.0, seed=5, min_hold=0.5)
    tv, uv = excitation.multistep(60.0, TS, 10.0, seed=6, hold=(2.0, 8.0))
    est = write_log(tmp_path / "est.csv", t, u, yaw_output(t, u, rng), "yaw")
    val = write_log(tmp_path / "val.csv", tv, uv, yaw_output(tv, uv, rng), "yaw")
    ident = identify_logs(est, "yaw", PAPER, validate=val)
    assert ident.validation is not None
    assert ident.validation.fit >= 70.0
    assert np.all(errors(ident, YAW) < 0.10)


# ---------------------------------------------------------------------- uncertainty


def test_uncertainty_range_matches_the_spread_of_repeated_experiments(tmp_path: Path) -> None:
    """The std behind ``[uncertainty.pitch]`` is the spread of the estimate over repeated runs, coloured noise and all."""
    rng = np.random.default_rng(23)
    found, reported = [], []
    for run in range(20):
        t, u = excitation.prbs(20.0, TS, 2.0, seed=100 + run, min_hold=0.1)
        ident = identify_logs(write_log(tmp_path / f"{run}.csv", t, u, pitch_output(t, u, rng), "pitch"), "pitch", PAPER)
        found.append(ident.model.parameters[:3])
        reported.append(ident.model.std[:3])
        values = dict(zip(ident.model.parameter_names, ident.model.parameters, strict=True))
        std = dict(zip(ident.model.parameter_names, ident.model.std, strict=True))
        assert ident.spreads == pytest.approx(
            {
                "gain": max(3 * std["b0"] / values["b0"], 0.05),
                "damping": max(3 * std["a1"] / values["a1"], 0.05),
                "stiffness": max(3 * std["a0"] / values["a0"], 0.05),
            }
        )
    ratio = np.std(found, axis=0, ddof=1) / np.mean(reported, axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio


def test_uncertainty_range_has_a_floor_for_the_bias_the_noise_does_not_show(tmp_path: Path) -> None:
    """±3 std misses the true stiffness (the complementary filter biases it); the ±5 % floor covers it."""
    rng = np.random.default_rng(31)
    t, u = excitation.prbs(60.0, TS, 2.0, seed=9, min_hold=0.1)
    log = write_log(tmp_path / "est.csv", t, u, pitch_output(t, u, rng), "pitch")
    bare = identify_logs(log, "pitch", PAPER, min_spread=0.0)
    values = dict(zip(bare.model.parameter_names, bare.model.parameters, strict=True))
    stiffness_error = abs(values["a0"] / PITCH[1][2] - 1.0)
    assert bare.spreads["stiffness"] < stiffness_error < 0.05  # the noise's range alone does not hold the truth
    floored = identify_logs(log, "pitch", PAPER)
    assert floored.spreads == {k: max(v, 0.05) for k, v in bare.spreads.items()}
    assert min(floored.spreads.values()) == 0.05
    for bad in ("-0.1", "1", "nan"):
        run = tune("identify", log, "--axis", "pitch", "--min-spread", bad, "--plot", tmp_path / "fit.png")
        assert run.returncode == 2
        [line] = run.stderr.strip().splitlines()
        assert line.startswith(f"tune: error: option: --min-spread = {float(bad)!r}: expected a fraction in [0, 1)"), line


# ---------------------------------------------------------------------- the CLI and the rig file


@pytest.fixture(scope="module")
def pitch_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """An estimation (PRBS) and a validation (multistep) log of the pitch axis with IMU noise."""
    out = tmp_path_factory.mktemp("logs")
    rng = np.random.default_rng(24)
    t, u = excitation.prbs(60.0, TS, 2.0, seed=7, min_hold=0.1)
    tv, uv = excitation.multistep(60.0, TS, 2.0, seed=8)
    return (
        write_log(out / "est.csv", t, u, pitch_output(t, u, rng), "pitch"),
        write_log(out / "val.csv", tv, uv, pitch_output(tv, uv, rng), "pitch"),
    )


def test_identify_prints_fits_and_writes_a_rig_file_that_round_trips(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    est, val = pitch_logs
    out, png = tmp_path / "identified.toml", tmp_path / "fit.png"
    run = tune("identify", est, "--axis", "pitch", "--validate", val, "--rig", "paper", "--write", out, "--plot", png)
    assert run.returncode == 0, run.stderr
    for word in ("estimation", "validation", "poles", "b0", "a1", "a0", "[models.pitch]", "[uncertainty.pitch]"):
        assert word in run.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    ident = identify_logs(est, "pitch", PAPER, validate=val)
    rig = load_rig(out)
    assert rig.name == "paper-identified"
    assert rig.nominal_model("pitch") == ("identified", ident.model.model)  # exactly: the floats round-trip
    assert rig.models["roll"]["identified"] == ident.model.model  # roll follows pitch, as in the paper's file
    assert rig.models["yaw"] == PAPER.models["yaw"] and rig.thrust == PAPER.thrust and rig.delay == PAPER.delay
    data = tomllib.loads(out.read_text())
    assert data["uncertainty"]["pitch"] == pytest.approx(ident.spreads)
    assert data["identification"]["pitch"]["min_spread"] == 0.05 and min(ident.spreads.values()) >= 0.05
    assert data["identification"]["pitch"]["fit_validation"] >= 70.0
    assert data["identification"]["pitch"]["log"] == str(est)
    robust = robustness_for(rig, "pitch", Robustness())
    assert (robust.gain, robust.damping, robust.stiffness) == (0.2, 0.2, 0.2)  # the data's ±5 % do not narrow the spec's ±20 %
    alone = robustness_for(rig, "pitch", Robustness(gain=0.0, damping=0.0, stiffness=0.0))  # a spec that asks for the data's
    assert (alone.gain, alone.damping, alone.stiffness) == pytest.approx(tuple(ident.spreads.values()))
    assert robust.actuator_tau == Robustness().actuator_tau  # what the data do not say stays the spec's

    again = tune("identify", est, "--axis", "pitch", "--rig", "paper", "--write", out, "--plot", tmp_path / "other.png")
    assert again.returncode == 2
    assert str(out) in again.stderr and "--force" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    before = out.read_text()
    forced = tune("identify", val, "--axis", "pitch", "--rig", "paper", "--write", out, "--plot", png, "--force")
    assert forced.returncode == 0, forced.stderr
    assert out.read_text() != before


def test_identified_rig_keeps_what_the_base_file_adds(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    """A rig file may add keys (DESIGN.md): writing an identified axis keeps them and the other axes' ranges."""
    paper = (ROOT / "plant" / "rigs" / "paper.toml").read_text()
    base = tmp_path / "base.toml"
    base.write_text(paper.replace("[params]", 'site = "lab 2"\n\n[params]') + "\n[uncertainty.yaw]\ngain = 0.05\npole = 0.04\n")
    ident = identify_logs(pitch_logs[0], "pitch", load_rig(base))
    data = tomllib.loads(identified_rig_text(ident))
    assert data["site"] == "lab 2"
    assert data["uncertainty"]["yaw"] == {"gain": 0.05, "pole": 0.04}
    assert set(data["uncertainty"]["pitch"]) == {"gain", "damping", "stiffness"}
    original = tomllib.loads(base.read_text())
    for key in ("params", "actuator", "sample_time", "u_max", "delay"):
        assert data[key] == original[key]


def test_robustness_for_reads_and_checks_the_rig_files_range(tmp_path: Path) -> None:
    paper = (ROOT / "plant" / "rigs" / "paper.toml").read_text()
    path = tmp_path / "rig.toml"
    path.write_text(paper + "\n[uncertainty.pitch]\ngain = 0.03\nstiffness = 0.01\n")
    rig = load_rig(path)
    spec = Robustness(gain=0.02, damping=0.15, stiffness=0.2)
    assert robustness_for(rig, "pitch", spec) == Robustness(gain=0.03, damping=0.15, stiffness=0.2)  # the wider of each
    assert robustness_for(rig, "roll", spec) == robustness_for(rig, "pitch", spec)  # roll's model is pitch's here
    assert robustness_for(rig, "yaw", spec) == spec
    assert robustness_for(PAPER, "pitch", spec) == spec  # the embedded rig has no identified range

    path.write_text(paper + "\n[uncertainty.pitch]\ngain = 1.5\n")
    with pytest.raises(InputError) as err:
        load_rig(path)  # checked when the rig file is loaded
    assert (err.value.source, err.value.field) == (str(path), "uncertainty.pitch.gain")
    path.write_text(paper + "\n[uncertainty.yaw]\ndamping = 0.1\n")
    with pytest.raises(InputError) as err:
        load_rig(path)
    assert err.value.field == "uncertainty.yaw.damping"  # a first-order model has gain and pole
    assert rig_from_text(paper, "text").models == PAPER.models


def test_identify_rejects_a_wrong_order_for_a_rig_file(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    run = tune("identify", pitch_logs[0], "--axis", "pitch", "--order", "1", "--write", tmp_path / "r.toml")
    assert run.returncode == 2 and "--order" in run.stderr
    assert not (tmp_path / "r.toml").exists()


# ---------------------------------------------------------------------- bad data


def _bad_log(tmp_path: Path, case: str) -> Path:
    t, u = excitation.prbs(10.0, TS, 2.0, seed=9)
    y = pitch_output(t, u)
    if case == "too short":
        t, u, y = t[:120], u[:120], y[:120]
    elif case == "constant input":
        u = np.full_like(u, 2.0)
    elif case == "nan in the output":
        y[300] = math.nan
    elif case == "time going back":
        t = t.copy()
        t[400] = t[398]
    path = write_log(tmp_path / "bad.csv", t, u, y, "pitch")
    if case == "missing column":
        lines = path.read_text().splitlines()
        drop = lines[0].split(",").index("u_pitch")
        path.write_text("\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != drop) for line in lines) + "\n")
    return path


@pytest.mark.parametrize(
    ("case", "column"),
    [
        ("too short", "t"),
        ("constant input", "u_pitch"),
        ("nan in the output", "pitch"),
        ("time going back", "t"),
        ("missing column", "u_pitch"),
    ],
)
def test_bad_data_is_one_line_naming_file_and_column(tmp_path: Path, case: str, column: str) -> None:
    log = _bad_log(tmp_path, case)
    run = tune("identify", log, "--axis", "pitch", "--plot", tmp_path / "fit.png")
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith(f"tune: error: {log}: {column} = ")
    assert "Traceback" not in run.stderr and not (tmp_path / "fit.png").exists()


# ---------------------------------------------------------------------- tune excite


def test_excite_writes_the_profile_deploy_plays(tmp_path: Path) -> None:
    out = tmp_path / "prbs.csv"
    run = tune("excite", "--axis", "pitch", "--signal", "prbs", "--seed", "3", "--out", out)
    assert run.returncode == 0, run.stderr
    profile = read_profile(out)
    _, u = excitation.prbs(60.0, TS, 2.0, seed=3, min_hold=0.1)
    ticks = np.arange(round(profile.end / TS))
    played = np.array([profile.excitation("pitch", profile.index(k * TS)) for k in ticks])
    assert profile.end == pytest.approx(61.0)
    assert np.all(played[:100] == 0.0)  # 1 s at rest, so the record starts from rest
    assert np.array_equal(played[100:], u[:-1])
    assert profile.references == {} and set(profile.excitations) == {"pitch"}

    again = tune("excite", "--axis", "pitch", "--out", out)
    assert again.returncode == 2 and "--force" in again.stderr
    assert tune("excite", "--axis", "pitch", "--out", out, "--force", "--signal", "chirp").returncode == 0
    assert max(abs(v) for v in read_profile(out).excitations["pitch"]) <= 2.0


def test_excite_refuses_an_amplitude_beyond_the_safety_envelope(tmp_path: Path) -> None:
    run = tune("excite", "--axis", "pitch", "--signal", "multistep", "--amplitude", "8", "--out", tmp_path / "big.csv")
    assert run.returncode == 2
    assert "--amplitude" in run.stderr and "35 deg" in run.stderr
    assert not (tmp_path / "big.csv").exists()


def test_excite_scales_the_default_amplitude_to_the_rig(tmp_path: Path) -> None:
    """On a rig whose pitch responds more, the default level shrinks until the predicted peak is 2/3 of ±35 deg."""
    light = ROOT / "examples" / "rigs" / "light.toml"
    out = tmp_path / "light.csv"
    assert tune("excite", "--axis", "pitch", "--rig", light, "--out", out).returncode == 0
    profile = read_profile(out)
    u = np.array([profile.excitation("pitch", profile.index(k * TS)) for k in range(round(profile.end / TS))])
    assert 0.0 < np.max(np.abs(u)) < 2.0
    rig = load_rig(light)
    model = rig.nominal_model("pitch")[1]
    plant = control.tf([rig.thrust.gain], [rig.thrust.tau, 1.0]) * control.tf(list(model.num), list(model.den))
    peak = np.max(np.abs(response(plant, np.arange(u.size) * TS, u)))
    assert peak == pytest.approx(math.radians(35.0) * 2 / 3, rel=1e-3)


@pytest.mark.parametrize("signal", ["prbs", "chirp", "multistep"])
def test_excitation_profiles_change_only_on_ticks_and_start_at_rest(signal: str) -> None:
    profile = excitation_profile("yaw", signal, TS, seed=1)
    assert profile.times[0] == 0.0 and profile.excitation("yaw", 0) == 0.0
    assert np.allclose(np.round(np.array(profile.times) / TS), np.array(profile.times) / TS)
    assert 0.0 < max(abs(v) for v in profile.excitations["yaw"]) <= 10.0  # the yaw default


def test_written_rig_file_is_checked_before_it_is_written(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    ident = identify_logs(pitch_logs[0], "pitch", PAPER, order=1)
    with pytest.raises(InputError) as err:
        write_identified_rig(tmp_path / "r.toml", ident)
    assert err.value.field == "models.pitch.identified.den"
    assert not (tmp_path / "r.toml").exists()


# ---------------------------------------------------------------------- bad options


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--seed", "-3"], "option: --seed = -3: expected an integer >= 0"),
        (["--duration", "1e9"], "option: --duration = 1000000000.0: expected a length in (0, 3600] s"),
        (["--out", "{dir}", "--force"], "{dir}: expected a profile file to write, not a directory"),
        (["--amplitude", "1,2"], "option: --amplitude = '1,2': expected a valid number"),
        (["--hold", "-1"], "option: --hold = -1.0: expected a hold time between one sample (0.01 s)"),
    ],
    ids=["negative-seed", "endless-duration", "directory-out", "amplitude-not-a-number", "negative-hold"],
)
def test_excite_bad_options_are_one_line(tmp_path: Path, args: list[str], says: str) -> None:
    run = tune("excite", "--axis", "pitch", *(a.format(dir=tmp_path) for a in args))
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith("tune: error: " + says.format(dir=tmp_path)), line
    assert list(tmp_path.iterdir()) == []


def test_excite_without_an_axis_is_one_line_naming_it(tmp_path: Path) -> None:
    run = tune("excite", "--out", tmp_path / "x.csv")
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith("tune: error: option: --axis = (missing): expected pitch, roll or yaw")


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--order", "3"], "option: order = 3"),
        (["--input", "u_foo"], "u_foo = (missing)"),
        (["--output", "foo"], "foo = (missing)"),
        (["--validate", "{dir}/nope.csv"], "{dir}/nope.csv: expected a readable run log"),
    ],
    ids=["order", "input", "output", "validate"],
)
def test_identify_checks_its_arguments_before_the_png_it_would_overwrite(
    pitch_logs: tuple[Path, Path], tmp_path: Path, args: list[str], says: str
) -> None:
    png = tmp_path / "fit.png"
    png.write_bytes(b"mine")
    run = tune("identify", pitch_logs[0], "--axis", "pitch", "--plot", png, *(a.format(dir=tmp_path) for a in args))
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert says.format(dir=tmp_path) in line and str(png) not in line
    assert png.read_bytes() == b"mine"


def test_identify_writes_no_rig_file_from_a_log_at_another_sample_time(tmp_path: Path) -> None:
    slow = 2 * TS  # a 50 Hz log against the paper rig's 100 Hz loop
    t, u = excitation.prbs(30.0, slow, 2.0, seed=5, min_hold=0.1)
    y = np.asarray(control.forced_response(control.c2d(THRUST * control.tf(*PITCH), slow, "zoh"), t, u).outputs, dtype=float)
    log = write_log(tmp_path / "slow.csv", t, u, y, "pitch")
    rig_file, png = tmp_path / "r.toml", tmp_path / "fit.png"
    run = tune("identify", log, "--axis", "pitch", "--write", rig_file, "--plot", png)
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: {log}: t = '0.02 s sample time': expected the 0.01 s of rig 'paper'"), line
    assert not rig_file.exists() and not png.exists()
    assert tune("identify", log, "--axis", "pitch", "--plot", png).returncode == 0  # a fit alone writes no rig file


@pytest.mark.parametrize("name", ["fit", "fit.txt"])
def test_identify_plot_must_be_a_png_and_the_one_written_is_the_one_checked(
    pitch_logs: tuple[Path, Path], tmp_path: Path, name: str
) -> None:
    (tmp_path / "fit.png").write_bytes(b"mine")  # matplotlib would write fit.png for --plot fit
    run = tune("identify", pitch_logs[0], "--axis", "pitch", "--plot", tmp_path / name)
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: option: --plot = '{tmp_path / name}': expected a .png file name"), line
    assert (tmp_path / "fit.png").read_bytes() == b"mine" and sorted(p.name for p in tmp_path.iterdir()) == ["fit.png"]


def test_identify_writes_no_rig_file_for_another_delay_than_the_rigs(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    run = tune("identify", pitch_logs[0], "--axis", "pitch", "--delay", "3", "--write", tmp_path / "r.toml")
    assert run.returncode == 2 and "--delay = 3: expected the rig's computational delay (1 samples)" in run.stderr
    assert not (tmp_path / "r.toml").exists()


def test_a_log_with_a_column_twice_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "twice.csv"
    log.write_text("t,u_pitch,pitch,pitch\n" + "".join(f"{k / 100},{k % 7},{k % 3},{k % 5}\n" for k in range(500)))
    run = tune("identify", log, "--axis", "pitch", "--plot", tmp_path / "fit.png")
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    expected = f"tune: error: {log}: (header) = 't,u_pitch,pitch,pitch': expected each column named once (twice: pitch)"
    assert line.startswith(expected), line


def test_a_range_the_data_do_not_pin_down_writes_no_rig_file(pitch_logs: tuple[Path, Path], tmp_path: Path) -> None:
    run = tune("identify", pitch_logs[0], "--axis", "pitch", "--k-sigma", "1e300", "--write", tmp_path / "r.toml")
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: {pitch_logs[0]}: gain spread = "), line
    assert "a smaller --k-sigma" in line and not (tmp_path / "r.toml").exists()


def test_excite_force_replaces_only_a_regular_file(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    run = tune("excite", "--axis", "pitch", "--out", fifo, "--force")
    assert run.returncode == 2 and "a regular file to replace" in run.stderr
    assert fifo.is_fifo()  # still the user's pipe
    old = tmp_path / "old.csv"
    old.write_text("mine")
    assert tune("excite", "--axis", "pitch", "--out", old, "--force").returncode == 0
    assert read_profile(old).excitations["pitch"] and sorted(p.name for p in tmp_path.iterdir()) == ["old.csv", "pipe.csv"]
