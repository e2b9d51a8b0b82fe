"""`tune deploy`: validation before arming, the tuner's prediction holding on the simulator, and bad input.

The acceptance run deploys gain files written exactly as the tuner writes them (``predicted`` from
:func:`tuner.judge.assess.assess`) and scores the logged steps with ``control.step_info``, independently
of :mod:`tuner.judge.metrics`, against the gain files' predicted nominal metrics.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from plant.errors import InputError
from plant.rig import Rig, load_rig
from runtime.backends.serial_rig import SerialRig
from runtime.loop import LoopConfig
from runtime.profile import Profile, write_profile
from runtime.runlog import read_log
from runtime.safety import SafetyLimits
from runtime.virtual_rig import VirtualRig
from support import PAPER_DESIGNS, write_paper_designs
from tuner.deploy.session import MAX_RUN, agrees, deploy
from tuner.gainfile import load_gain_file, write_gain_file
from tuner.judge.spec import load_spec

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "tuner" / "examples"
DESIGNS = PAPER_DESIGNS


def tune(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tuner", *args], capture_output=True, text=True, cwd=cwd, env={"PYTHONPATH": str(ROOT)}
    )


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


@pytest.fixture(scope="module")
def gains(rig: Rig, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's passing designs as the tuner writes gain files: predicted block, rig name and hash, spec."""
    return write_paper_designs(tmp_path_factory.mktemp("gains"), rig)


def test_tune_deploy_sim_measures_what_the_gain_files_predicted(gains: Path, tmp_path: Path) -> None:
    proc = tune("deploy", str(gains), "--sim", "--log", "run.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("yes") == 12 and "NO" not in proc.stdout  # 4 steps on each of 3 axes agree
    # lock-step: the simulated clock's period and jitter are not measurements, and are not printed as if they were
    assert "jitter" not in proc.stdout and "s of simulated time; lock-step" in " ".join(proc.stdout.split())
    log = read_log(tmp_path / "run.csv")
    run = log["phase"] == "run"
    t = log["t"] - log["t"][np.argmax(run)]
    spec = load_spec(None)
    for axis, column, start in (("pitch", "pitch", 1.0), ("roll", "roll", 21.0), ("yaw", "yaw_rate", 41.0)):
        req = spec.requirements(axis)
        window = (t >= start - 1e-9) & (t <= start + req.horizon + 1e-9)
        info = control.step_info(
            log[column][window], T=t[window] - start, yfinal=req.step, SettlingTimeThreshold=req.settling_band
        )
        nominal = json.loads((gains / f"{DESIGNS[axis]}.json").read_text())["predicted"]["nominal"]
        # the 10 %, on python-control's reading of the log (the 10 deg step is not small for the
        # nonlinear simulator: its overshoot comes out some 8 % above the linear prediction)
        assert abs(info["RiseTime"] - nominal["rise_time"]) <= 0.1 * nominal["rise_time"], axis
        assert abs(info["SettlingTime"] - nominal["settling_time"]) <= 0.1 * nominal["settling_time"], axis
        assert abs(info["Overshoot"] - nominal["overshoot"]) <= 0.1 * nominal["overshoot"], axis
        peak_u = np.abs(log[f"demand_{axis}"][window]).max()  # the law's demand before the clamp, as predicted
        assert abs(peak_u - nominal["peak_u"]) <= 0.1 * nominal["peak_u"], axis


def test_a_gain_file_for_another_rig_is_refused_with_exit_2_unless_forced(gains: Path, tmp_path: Path) -> None:
    other = json.loads((gains / "paper-lqr-ff-pitch.json").read_text())
    other["rig"]["sha256"] = "0" * 64
    (tmp_path / "other.json").write_text(json.dumps(other))
    refused = tune("deploy", "other.json", "--sim", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "rig.sha256" in refused.stderr and "'paper'" in refused.stderr and "Traceback" not in refused.stderr
    assert not (tmp_path / "runs").exists()  # refused before anything ran
    forced = tune("deploy", "other.json", "--sim", "--force", "--duration", "3", "--log", "forced.csv", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert "WARNING" in forced.stdout and "rig.sha256" in forced.stdout
    assert (tmp_path / "forced.csv").exists()
    log = (tmp_path / "forced.csv").read_text()
    again = tune("deploy", "other.json", "--sim", "--force", "--duration", "3", "--log", "forced.csv", cwd=tmp_path)
    assert again.returncode == 2 and "--overwrite" in again.stderr  # overriding validation is not consent to lose a log
    assert (tmp_path / "forced.csv").read_text() == log
    replaced = tune("deploy", "other.json", "--sim", "--force", "--overwrite", "--duration", "2", "--log", "forced.csv",
                    cwd=tmp_path)  # fmt: skip
    assert replaced.returncode == 0, replaced.stderr
    assert len((tmp_path / "forced.csv").read_text()) < len(log)  # a 2 s run in place of the 3 s one


def test_a_missing_port_and_a_busy_port_exit_2_with_one_line(rig: Rig, gains: Path, tmp_path: Path) -> None:
    gain_file = str(gains / "paper-lqr-ff-pitch.json")
    missing = tune("deploy", gain_file, "--port", "/dev/quadtune-no-such-port", cwd=tmp_path)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1
    assert "--port" in missing.stderr and "/dev/quadtune-no-such-port" in missing.stderr
    vr = VirtualRig(rig)  # a pty nobody serves: what matters is that another program holds it
    holder = SerialRig(vr.path)
    holder.open()
    try:
        busy = tune("deploy", gain_file, "--port", vr.path, "--log", "busy.csv", cwd=tmp_path)
    finally:
        holder.close()
        vr.close()
    assert busy.returncode == 2 and busy.stderr.count("\n") == 1
    assert "exclusively lock" in busy.stderr and vr.path in busy.stderr
    assert not (tmp_path / "busy.csv").exists()
    both = tune("deploy", gain_file, "--sim", "--port", vr.path, cwd=tmp_path)
    assert both.returncode == 2 and "exactly one of --sim or --port" in both.stderr


def test_validation_names_the_sample_time_and_the_pass_claim(rig: Rig, gains: Path, tmp_path: Path) -> None:
    gf = load_gain_file(gains / "paper-lqr-ff-pitch.json")
    slow = write_gain_file(tmp_path / "slow.json", dataclasses.replace(gf, sample_time=0.02))
    with pytest.raises(InputError) as err:
        deploy([slow], rig)
    assert err.value.field == "sample_time" and err.value.value == 0.02
    failing = {**gf.extra, "predicted": {**gf.extra["predicted"], "pass": False}}
    no_pass = write_gain_file(tmp_path / "fails.json", dataclasses.replace(gf, extra=failing))
    with pytest.raises(InputError) as err:
        deploy([no_pass], rig)
    assert err.value.field == "predicted.pass"
    forced = deploy([no_pass], rig, force=True, duration=7.0, log=tmp_path / "f.csv")
    assert any("predicted.pass" in w for w in forced.warnings)
    assert [s.agree is not None for s in forced.sessions[0].steps] == [True, False]  # the 2nd window is cut at 7 s


def test_several_files_per_axis_run_as_sessions_with_one_log_each(rig: Rig, gains: Path, tmp_path: Path) -> None:
    pitch = gains / "paper-lqr-ff-pitch.json"
    result = deploy([pitch, pitch, gains / "paper-pi-yaw.json"], rig, duration=2.0, log=tmp_path / "run.csv")
    assert [sorted(s.files) for s in result.sessions] == [["pitch", "yaw"], ["pitch"]]
    assert (tmp_path / "run-1.csv").exists() and (tmp_path / "run-2.csv").exists()
    with pytest.raises(InputError, match="does not exist yet"):
        deploy([pitch], rig, duration=2.0, log=tmp_path / "run-1.csv")


def test_profile_files_are_checked_against_the_gain_files_and_the_envelope(rig: Rig, gains: Path, tmp_path: Path) -> None:
    pitch = gains / "paper-lqr-ff-pitch.json"
    yaw_only = write_profile(tmp_path / "yaw.csv", Profile((0.0, 1.0), 3.0, references={"yaw": (0.0, 0.5)}))
    with pytest.raises(InputError, match="references only for axes with a gain file"):
        deploy([pitch], rig, profile=yaw_only)
    steep = write_profile(tmp_path / "steep.csv", Profile((0.0, 1.0), 3.0, references={"pitch": (0.0, math.radians(40.0))}))
    with pytest.raises(InputError, match="envelope"):
        deploy([pitch], rig, profile=steep)
    open_loop = write_profile(tmp_path / "excite.csv", Profile((0.0, 1.0, 1.5), 3.0, excitations={"roll": (0.0, 2.0, 0.0)}))
    result = deploy([pitch], rig, profile=open_loop, log=tmp_path / "excite-run.csv")
    log = read_log(tmp_path / "excite-run.csv")
    assert result.sessions[0].summary.completed and log["u_roll"].max() == 2.0  # an excitation on an axis without a law


def test_agreement_is_ten_percent_or_a_floor_near_zero() -> None:
    assert agrees("rise_time", 0.65, 0.60, 0.01) and not agrees("rise_time", 0.67, 0.60, 0.01)
    assert agrees("overshoot", 0.4, 0.0, 0.01) and not agrees("overshoot", 0.6, 0.0, 0.01)
    assert agrees("settling_time", math.inf, math.inf, 0.01) and not agrees("settling_time", 2.0, math.inf, 0.01)
    # near zero, a tenth of the requirement's limit when that is above the 0.5-point floor (10 % overshoot: 1 point)
    assert agrees("overshoot", 0.8, 0.0, 0.01, 10.0) and not agrees("overshoot", 1.1, 0.0, 0.01, 10.0)
    assert not agrees("overshoot", 0.6, 0.0, 0.01, math.inf)  # yaw: no overshoot limit, the floor stays 0.5
    assert not agrees("steady_state_error", 0.6, 0.0, 0.01, 0.5)  # a tenth of 0.5 % is below the floor: 0.5 stays
    assert not agrees("overshoot", 12.0, 10.0, 0.01, 10.0)  # away from zero it is 10 % of the prediction


def test_an_open_loop_excitation_plays_without_gain_files(tmp_path: Path) -> None:
    # Issue 6: `tune excite` writes a profile that `tune deploy --profile FILE` plays open loop.
    proc = tune("excite", "--axis", "pitch", "--signal", "multistep", "--duration", "8", "--out", "ex.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = tune("deploy", "--sim", "--profile", "ex.csv", "--log", "run.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    log = read_log(tmp_path / "run.csv")
    running = log["phase"] == "run"
    u = np.asarray(log["u_pitch"], dtype=float)[running]
    assert np.abs(u).max() > 0  # the excitation reached the motors
    assert np.all(np.isnan(np.asarray(log["demand_pitch"], dtype=float)[running]))  # no law ran
    assert np.abs(np.asarray(log["pitch"], dtype=float)[running]).max() > np.radians(1)  # and the rig moved
    proc = tune("deploy", "--sim", cwd=tmp_path)  # the default steps need gain files
    assert proc.returncode == 2 and "open-loop" in proc.stderr


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--sim", "--log", "logs", "--overwrite"], "logs: expected a log file path, not a directory"),
        (["--port", "loop://", "--baud", "0"], "option: --baud = 0: expected a positive baud rate"),
        (["--sim", "--duration", "abc"], "option: --duration = 'abc': expected a valid number"),
    ],
    ids=["log-is-a-directory", "zero-baud", "duration-not-a-number"],
)
def test_bad_log_baud_and_duration_are_one_line_naming_them(gains: Path, tmp_path: Path, args: list[str], says: str) -> None:
    (tmp_path / "logs").mkdir()
    run = tune("deploy", str(gains / "paper-lqr-ff-pitch.json"), *args, cwd=tmp_path)
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: {says}") and "--port" not in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"] and not any((tmp_path / "logs").iterdir())


# ---------------------------------------------------------------------- review: what deploy refuses, and what it keeps


def edited(gains: Path, out: Path, name: str, edit: dict[str, object]) -> Path:
    """A copy of one of the paper's passing gain files with top-level fields replaced (as a user might edit it)."""
    data = json.loads((gains / f"{DESIGNS[name]}.json").read_text())
    data.update(edit)
    path = out / f"{name}-edited.json"
    path.write_text(json.dumps(data))
    return path


def spec_with(axis: str, **fields: float) -> dict[str, object]:
    """The default spec as the tuner records it in a gain file, with some of ``axis``'s requirements replaced."""
    spec = load_spec(None).as_dict()
    spec["axes"][axis].update(fields)
    return {"spec": spec}


def test_a_port_that_fails_leaves_the_log_it_was_to_replace(rig: Rig, gains: Path, tmp_path: Path) -> None:
    (tmp_path / "keep.csv").write_text("data\n")
    yaw = str(gains / "paper-pi-yaw.json")
    missing = tune("deploy", yaw, "--port", "/nonexistent", "--duration", "2", "--log", "keep.csv", "--overwrite", cwd=tmp_path)
    assert missing.returncode == 2 and "--port" in missing.stderr and "Traceback" not in missing.stderr
    assert (tmp_path / "keep.csv").read_text() == "data\n"
    vr = VirtualRig(rig)  # a pty that opens, but no rig answers on it
    holder = SerialRig(vr.path)
    holder.open()
    try:
        busy = tune("deploy", yaw, "--port", vr.path, "--duration", "2", "--log", "keep.csv", "--overwrite", cwd=tmp_path)
        assert busy.returncode == 2 and "exclusively lock" in busy.stderr
        assert (tmp_path / "keep.csv").read_text() == "data\n"
        holder.close()
        # the port opens, but the run never starts (no sample arrives): a fault, and the old log is kept
        silent = deploy([yaw], rig, port=vr.path, duration=2.0, log=tmp_path / "keep.csv", overwrite=True,
                        config=LoopConfig(sample_time=rig.sample_time, connect_timeout=0.3))  # fmt: skip
    finally:
        holder.close()
        vr.close()
    [session] = silent.sessions
    assert [f.kind for f in session.summary.faults] == ["sensor_silence"] and session.summary.log is None
    assert (tmp_path / "keep.csv").read_text() == "data\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]  # no temporary file left beside it


def test_a_run_that_starts_over_serial_replaces_the_log(rig: Rig, gains: Path, tmp_path: Path) -> None:
    (tmp_path / "keep.csv").write_text("data\n")
    (tmp_path / "keep.csv").chmod(0o640)  # shared with a group: the replacement keeps that
    vr = VirtualRig(rig, send_attitude=True).start()
    try:
        # this VM stalls for up to 0.25 s at times: the silence limit relaxed as in the runtime's real-time tests
        result = deploy([gains / "paper-pi-yaw.json"], rig, port=vr.path, duration=1.0, log=tmp_path / "keep.csv",
                        overwrite=True, limits=SafetyLimits(silence=0.5))  # fmt: skip
    finally:
        vr.stop()
    assert result.sessions[0].summary.completed and result.sessions[0].summary.log == str(tmp_path / "keep.csv")
    log = read_log(tmp_path / "keep.csv")
    assert log["phase"][0] == "preflight" and "run" in set(log["phase"])  # the whole run, from its first tick
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]
    assert (tmp_path / "keep.csv").stat().st_mode & 0o777 == 0o640


def test_a_gain_file_whose_u_max_exceeds_the_rigs_is_refused(rig: Rig, gains: Path, tmp_path: Path) -> None:
    for u_max in (1e300, rig.u_max + 1.0):
        path = edited(gains, tmp_path, "pitch", {"u_max": u_max})
        with pytest.raises(InputError) as err:
            deploy([path], rig, duration=2.0, log=tmp_path / "never.csv")
        assert err.value.source == str(path) and err.value.field == "u_max" and err.value.value == u_max
        assert str(rig.u_max) in err.value.expected or f"{rig.u_max:g}" in err.value.expected
    assert not (tmp_path / "never.csv").exists()
    refused = tune("deploy", "pitch-edited.json", "--sim", "--duration", "2", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "u_max" in refused.stderr
    forced = deploy([path], rig, duration=2.0, log=tmp_path / "forced.csv", force=True)
    assert any("u_max" in w for w in forced.warnings)  # --force overrides it, loudly, like the other checks
    # ... but not the rig's limit: a feedforward that demands ~1,700 PWM at the step is clamped at the rig's u_max
    gains_of = json.loads(path.read_text())["gains"]
    greedy = edited(gains, tmp_path, "pitch", {"u_max": 1e300, "gains": {**gains_of, "kff": 1e4}})
    deploy([greedy], rig, duration=2.0, log=tmp_path / "greedy.csv", force=True)
    log = read_log(tmp_path / "greedy.csv")
    assert np.nanmax(np.abs(log["demand_pitch"])) > 1000.0 and np.nanmax(np.abs(log["u_pitch"])) == pytest.approx(rig.u_max)


@pytest.mark.parametrize(
    ("axis", "fields", "field"),
    [
        ("pitch", {"step": 1.0}, "spec.axes.pitch.step"),  # 57 deg: the multistep's ±1 rad leaves the ±35 deg envelope
        ("roll", {"step": -math.radians(35.0)}, "spec.axes.roll.step"),  # its -step level reaches the envelope
        ("pitch", {"step": 0.0}, "spec.axes.pitch.step"),
        ("yaw", {"step": 0.0}, "spec.axes.yaw.step"),
        ("pitch", {"horizon": -5.0}, "spec.axes.pitch.horizon"),
        ("yaw", {"horizon": 0.0}, "spec.axes.yaw.horizon"),
        ("pitch", {"horizon": 1e6}, "spec.axes.pitch.horizon"),  # a step profile of 46 days
        ("pitch", {"step": 10**400}, "spec.axes.pitch.step"),  # an integer too large for a float
    ],
    ids=[
        "step-1-rad",
        "step-at-envelope",
        "step-0",
        "yaw-step-0",
        "horizon-negative",
        "horizon-0",
        "horizon-beyond-an-hour",
        "step-too-large-for-a-float",
    ],
)
def test_the_step_profile_refuses_a_spec_it_could_not_play_safely(
    rig: Rig, gains: Path, tmp_path: Path, axis: str, fields: dict[str, float], field: str
) -> None:
    path = edited(gains, tmp_path, axis, spec_with(axis, **fields))
    with pytest.raises(InputError) as err:
        deploy([path], rig, log=tmp_path / "never.csv")
    assert err.value.source == str(path) and err.value.field == field
    assert not (tmp_path / "never.csv").exists()


def test_a_spec_step_inside_the_envelope_plays_that_step(rig: Rig, gains: Path, tmp_path: Path) -> None:
    path = edited(gains, tmp_path, "pitch", spec_with("pitch", step=math.radians(5.0)))
    result = deploy([path], rig, duration=3.0, log=tmp_path / "run.csv")
    log = read_log(tmp_path / "run.csv")
    assert np.abs(log["ref_pitch"]).max() == pytest.approx(math.radians(5.0))
    assert [f.kind for f in result.sessions[0].summary.faults] == []
    cli = tune("deploy", str(path), "--sim", "--duration", "2", "--log", "cli.csv", cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    big = edited(gains, tmp_path, "pitch", spec_with("pitch", step=1.0))
    refused = tune("deploy", str(big), "--sim", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "spec.axes.pitch.step" in refused.stderr and "envelope" in refused.stderr and "Traceback" not in refused.stderr


def test_profile_excitations_beyond_the_rigs_u_max_are_refused(rig: Rig, gains: Path, tmp_path: Path) -> None:
    pitch = gains / "paper-lqr-ff-pitch.json"
    for axis, u in (("pitch", 1e6), ("yaw", 1e300), ("roll", -(rig.u_max + 1.0))):
        path = write_profile(tmp_path / f"{axis}.csv", Profile((0.0, 1.0), 3.0, excitations={axis: (0.0, u)}))
        with pytest.raises(InputError) as err:
            deploy([pitch], rig, profile=path, log=tmp_path / "never.csv")
        assert (err.value.source, err.value.field, err.value.value) == (str(path), f"u_{axis}", u)
        with pytest.raises(InputError):
            deploy([], rig, profile=path, log=tmp_path / "never.csv")  # open loop too
    assert not (tmp_path / "never.csv").exists()
    refused = tune("deploy", "--sim", "--profile", "yaw.csv", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "u_yaw" in refused.stderr
    limit = write_profile(tmp_path / "limit.csv", Profile((0.0, 0.5), 1.0, excitations={"yaw": (0.0, rig.u_max)}))
    # u_max on yaw for half a second turns the rig at about 200 deg/s, past the PC's default yaw-rate ceiling (the
    # runaway check, issue 20): this rig's file states a ceiling above it, so the profile runs to its end
    fast = dataclasses.replace(rig, yaw_rate_ceiling=math.radians(720.0))
    result = deploy([], fast, profile=limit, log=tmp_path / "limit-run.csv")
    assert result.sessions[0].summary.completed and read_log(tmp_path / "limit-run.csv")["u_yaw"].max() == rig.u_max


def test_a_run_is_capped_at_an_hour(rig: Rig, gains: Path, tmp_path: Path) -> None:
    pitch = str(gains / "paper-lqr-ff-pitch.json")
    refused = tune("deploy", pitch, "--sim", "--duration", "1e7", "--log", "long.csv", cwd=tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "--duration" in refused.stderr and "3600" in refused.stderr and "Traceback" not in refused.stderr
    with pytest.raises(InputError) as err:
        deploy([pitch], rig, duration=MAX_RUN + 1.0, log=tmp_path / "long.csv")
    assert err.value.field == "--duration"
    (tmp_path / "forever.csv").write_text("t,pitch\n0,0\n1,5\n1e12,0\n")
    with pytest.raises(InputError) as err:
        deploy([pitch], rig, profile=tmp_path / "forever.csv", log=tmp_path / "long.csv")
    assert (err.value.source, err.value.field, err.value.value) == (str(tmp_path / "forever.csv"), "t", 1e12)
    assert not (tmp_path / "long.csv").exists()
    cut = deploy([pitch], rig, profile=tmp_path / "forever.csv", duration=2.0, log=tmp_path / "cut.csv")
    assert cut.sessions[0].summary.completed  # the cap is on the run: such a profile cut to 2 s plays


@pytest.mark.parametrize("silence", ["1e300", "inf", "0", "-0.05", "1.5"])
def test_a_silence_timeout_beyond_a_second_is_refused(gains: Path, tmp_path: Path, silence: str) -> None:
    run = tune("deploy", str(gains / "paper-pi-yaw.json"), "--sim", "--silence", silence, "--log", "run.csv", cwd=tmp_path)
    assert run.returncode == 2
    [line] = run.stderr.strip().splitlines()
    assert "--silence" in line and "watchdog" in line and "<= 1" in line, line
    assert not (tmp_path / "run.csv").exists()


def test_a_silence_timeout_of_a_second_is_accepted(rig: Rig, gains: Path, tmp_path: Path) -> None:
    result = deploy([gains / "paper-pi-yaw.json"], rig, duration=2.0, log=tmp_path / "run.csv", limits=SafetyLimits(silence=1.0))
    assert result.sessions[0].summary.completed
