"""The firmware's portable core on the host, against `tune deploy` over a real pty and pyserial.

The HIL program (firmware/host/hil.c) runs the same C core that the Due runs, on the paper rig's
models ported to C (plant/simulator.py's nonlinear 3-DoF dynamics, matched to Eq. 15 and Eq. 20,
with the actuator lag of Eq. 22-23 and seeded MPU-6050 noise), in real time. As in the virtual
rig's tests, the rig's watchdog and the PC's silence limit are relaxed to 0.5 s (this VM stalls for
up to 0.25 s at times) except where the watchdog is what is tested; nothing is asserted about timing
closer than a few ticks.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import control
import numpy as np
import pytest
from hil_support import DESIGNS, ROOT, Hil, missed_in_disagreeing_steps, real_time_priority

from plant.rig import Rig
from realtime_runs import HeldUp, until_scheduled
from runtime.loop import LoopConfig
from runtime.profile import Profile, write_profile
from runtime.protocol import Fault, RigState
from runtime.runlog import read_log
from runtime.safety import SafetyLimits
from tuner.deploy.session import deploy
from tuner.judge.spec import load_spec

StartHil = Callable[..., Hil]
IDLE = 10.0  # PWM, docs/protocol.md §7 (the firmware's default)
IDLE_HOLD = 0.5  # s
RELAXED = SafetyLimits(silence=0.5)
MOTORS = ("m1", "m2", "m3", "m4")


def tune(*args: str, cwd: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "tuner", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=cwd, env=env, preexec_fn=real_time_priority)  # fmt: skip


def test_the_c_unit_tests_pass_on_the_shared_vectors(firmware_build: Path) -> None:
    proc = subprocess.run([str(firmware_build / "test_core"), str(ROOT / "firmware" / "vectors.json")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert " 0 failed" in proc.stdout


# ---------------------------------------------------------------------- end to end


def test_tune_deploy_against_the_firmware_measures_what_the_gain_files_predicted(
    start_hil: StartHil, gains: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """Judged where the machine held the schedule: an attempt in which every step that disagrees had deadlines missed
    inside it cannot be judged for agreement and is run again, at most three in all (tests/realtime_runs.py)."""
    deg = math.radians(1.0)
    times = (0.0, 1.0, 6.0, 11.0, 16.0)  # pitch up, pitch down, roll up, yaw up: one horizon each (5, 5, 5, 15 s)
    profile = Profile(times, 31.0, references={
        "pitch": (0.0, 10 * deg, 0.0, 0.0, 0.0), "roll": (0.0, 0.0, 0.0, 10 * deg, 10 * deg),
        "yaw": (0.0, 0.0, 0.0, 0.0, 30 * deg)})  # fmt: skip
    write_profile(tmp_path / "steps.csv", profile)
    files = [str(gains / f"{name}.json") for name in DESIGNS.values()]

    def attempt(n: int) -> tuple[subprocess.Popen[str], str, str, Path, Hil]:
        # noise-free, as the prediction is: with the MPU-6050's noise, a yaw PI ringing at 39 % overshoot settles
        # when its noisy rate last leaves the band (2.4-3.0 s between runs), and the comparison would be a draw
        hil = start_hil("--watchdog-ms", "500", "--no-noise")
        log = tmp_path / f"run-{n}.csv"
        proc = tune("deploy", *files, "--port", hil.path, "--profile", "steps.csv", "--silence", "0.5", "--log", log.name,
                    cwd=tmp_path)  # fmt: skip
        out, err = proc.communicate(timeout=300)
        assert proc.returncode in (0, 1), err  # 1: a step disagrees (issue 23), which the machine may have caused
        if reason := missed_in_disagreeing_steps(out, log):
            raise HeldUp(reason)
        return proc, out, err, log, hil

    proc, out, err, log_path, hil = until_scheduled(request, attempt)
    assert proc.returncode == 0, out + err
    assert out.count("yes") == 4 and "NO" not in out, out  # every step within 10 % (or the floors) of its prediction
    log = read_log(log_path)
    run = log["phase"] == "run"
    t = log["t"] - log["t"][np.argmax(run)]
    spec = load_spec(None)
    for axis, column, start, size in (("pitch", "pitch", 1.0, 10 * deg), ("roll", "roll", 11.0, 10 * deg),
                                      ("yaw", "yaw_rate", 16.0, 30 * deg)):  # fmt: skip
        req = spec.requirements(axis)
        window = (t >= start - 1e-9) & (t <= start + req.horizon + 1e-9)
        info = control.step_info(log[column][window], T=t[window] - start, yfinal=size,
                                 SettlingTimeThreshold=req.settling_band)  # fmt: skip
        nominal = json.loads((gains / f"{DESIGNS[axis]}.json").read_text())["predicted"]["nominal"]
        # python-control's reading of the log against the tuner's prediction: the 10 %
        assert abs(info["RiseTime"] - nominal["rise_time"]) <= 0.1 * nominal["rise_time"], (axis, info)
        assert abs(info["SettlingTime"] - nominal["settling_time"]) <= 0.1 * nominal["settling_time"], (axis, info)
    rows = hil.rows()
    assert rows["state"][-1] == RigState.DISARMED and all(rows[m][-1] == 0.0 for m in MOTORS)
    assert rows["rx_crc_errors"].max() == 0


def test_the_default_steps_with_imu_noise_against_the_firmware_raise_no_runaway(
    start_hil: StartHil, gains: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """`tune deploy --port` with its default, the full steps profile (4 steps per axis, about 105 s), the HIL's seeded
    MPU-6050 noise on: every measured response stays inside its predicted tube, and the run ends as completed.

    A runaway stop that came after deadlines the loop missed in the half second before it (the rig held the last
    command meanwhile) measured the machine: that attempt is run again, at most three in all.
    """
    files = [str(gains / f"{name}.json") for name in DESIGNS.values()]

    def attempt(n: int) -> tuple[subprocess.Popen[str], str, str, dict[str, np.ndarray]]:
        hil = start_hil("--watchdog-ms", "500")
        name = f"run-{n}.csv"
        proc = tune("deploy", *files, "--port", hil.path, "--silence", "0.5", "--log", name, cwd=tmp_path)
        out, err = proc.communicate(timeout=600)
        log = read_log(tmp_path / name)
        runaway = np.nonzero(log["fault"] == "runaway")[0]
        if runaway.size:
            t = log["t"][: int(runaway[0]) + 1]
            gaps = np.diff(t[t > t[-1] - 0.5 - 1e-9])
            if (missed := int(np.sum(np.maximum(np.round(gaps / 0.01) - 1, 0)))) > 0:
                raise HeldUp(f"the loop missed {missed} deadlines in the 0.5 s before the runaway stop")
        return proc, out, err, log

    proc, out, err, log = until_scheduled(request, attempt)
    assert not (log["fault"] == "runaway").any(), out
    assert proc.returncode == 0, out + err
    assert out.count("yes") + out.count("NO") == 12  # all twelve steps flown (agreement with noise is not judged here)
    assert set(log["fault"]) == {""} and log["phase"][-1] == "disarmed"


# ---------------------------------------------------------------------- the fault matrix


def tripped_then_off(rows: dict[str, np.ndarray], fault: int) -> None:
    """The rig entered FAILSAFE with ``fault``, held every motor at or below idle, and switched off 0.5 s later."""
    failsafe = np.nonzero(rows["state"] == RigState.FAILSAFE)[0]
    assert failsafe.size, "the rig never entered FAILSAFE"
    i = int(failsafe[0])
    assert rows["fault"][i] == fault, f"fault {rows['fault'][i]:.0f}, expected {fault}"
    t = rows["t"] - rows["t"][i]
    after = slice(i, None)
    assert all(np.all(rows[m][after] <= IDLE) for m in MOTORS)
    late = t >= IDLE_HOLD + 0.02
    assert late.any() and all(np.all(rows[m][late] == 0.0) for m in MOTORS)


def pc_stopped(summary_kinds: list[str], log_path: Path, first: str, *, confirmed: bool = True) -> None:
    """The PC's first fault is ``first``, and its log ends with the motors off and the rig disarmed
    (not ``confirmed``: a stop the rig never acknowledged, said so in the log and a fault)."""
    assert summary_kinds and summary_kinds[0] == first, summary_kinds
    log = read_log(log_path)
    assert log["phase"][-1] == ("disarmed" if confirmed else "unconfirmed") and all(log[m][-1] == 0.0 for m in MOTORS)
    assert ("disarm_unconfirmed" in summary_kinds) != confirmed


@pytest.mark.parametrize(
    ("inject", "first_fault", "rig_state", "rig_fault"),
    [
        ("silence", "sensor_silence", RigState.FAILSAFE, Fault.WATCHDOG),  # the link dies: the rig stops itself
        ("corrupt", "crc_errors", RigState.DISARMED, Fault.NONE),  # the PC stops the run and the rig acknowledges
        ("imu", "rig_failsafe", RigState.FAILSAFE, Fault.IMU),  # the rig reports its IMU; it stays tripped
        ("reboot", "rig_disarmed", RigState.DISARMED, None),  # the rig restarted: DISARMED, motors off at once
        ("freeze", "rig_disarmed", RigState.DISARMED, None),  # the core hangs: the hardware watchdog resets it (0.25 s)
    ],
)
def test_a_fault_on_the_rig_side_ends_in_the_documented_safe_state(
    start_hil: StartHil,
    rig: Rig,
    gains: Path,
    tmp_path: Path,
    inject: str,
    first_fault: str,
    rig_state: int,
    rig_fault: int | None,
) -> None:
    hil = start_hil("--watchdog-ms", "500", "--inject", f"{inject}@1.0")
    config = LoopConfig(sample_time=rig.sample_time, preflight=0.2, ramp=0.2)
    result = deploy([gains / "paper-lqr-ff-pitch.json"], rig, port=hil.path, duration=3.0, log=tmp_path / "run.csv",
                    limits=RELAXED, config=config)  # fmt: skip
    time.sleep(IDLE_HOLD + 0.3)  # the rig's own idle-then-off sequence runs on
    summary = result.sessions[0].summary
    # a dead link carries no acknowledgement of the DISARM: the log must not say "disarmed"
    pc_stopped([f.kind for f in summary.faults], tmp_path / "run.csv", first_fault, confirmed=inject != "silence")
    rows = hil.rows()
    assert rows["state"][-1] == rig_state and (rig_fault is None or rows["fault"][-1] == rig_fault)
    assert all(rows[m][-1] == 0.0 for m in MOTORS)
    if inject == "silence":
        tripped_then_off(rows, Fault.WATCHDOG)
    if inject == "imu":
        assert "IMU" in summary.faults[0].detail
    if inject == "reboot":
        assert "BOOT" in summary.faults[0].detail
        i = int(np.nonzero(rows["event"] == "reboot")[0][0])
        assert all(np.all(rows[m][i:] == 0.0) for m in MOTORS)  # off from the restart on
    if inject == "freeze":
        i = int(np.nonzero(rows["event"] == "hardware-watchdog-reset")[0][0])
        assert all(np.all(rows[m][i:] == 0.0) for m in MOTORS)


@pytest.mark.parametrize("how", ["killed", "frozen"])
def test_the_pc_killed_or_frozen_leaves_the_rig_idle_then_off(start_hil: StartHil, gains: Path, tmp_path: Path, how: str) -> None:
    hil = start_hil("--watchdog-ms", "200")
    proc = tune("deploy", str(gains / "paper-lqr-ff-pitch.json"), "--port", hil.path, "--duration", "6", "--silence", "0.5",
                "--log", "run.csv", cwd=tmp_path)  # fmt: skip
    give_up = time.monotonic() + 30
    while time.monotonic() < give_up:  # spinning: armed and past the 1 s ramp
        rows = hil.rows() if hil.log.exists() and hil.log.stat().st_size else None
        if rows is not None and (armed := rows["t"][rows["state"] == RigState.ARMED]).size and rows["t"][-1] - armed[0] > 2.0:
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the deploy never armed the rig")
    if how == "killed":
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        time.sleep(IDLE_HOLD + 0.5)
        rows = hil.rows()
        tripped_then_off(rows, Fault.WATCHDOG)
        assert rows["state"][-1] == RigState.FAILSAFE  # until someone sends DISARM
        assert (tmp_path / "run.csv.partial").exists()
    else:
        proc.send_signal(signal.SIGSTOP)
        time.sleep(IDLE_HOLD + 0.5)
        proc.send_signal(signal.SIGCONT)
        out, err = proc.communicate(timeout=30)
        rows = hil.rows()
        failsafe = np.nonzero(rows["state"] == RigState.FAILSAFE)[0]
        assert failsafe.size and rows["fault"][failsafe[0]] == Fault.WATCHDOG
        tripped = rows["t"] - rows["t"][failsafe[0]]
        assert all(np.all(rows[m][failsafe[0] :] <= IDLE) for m in MOTORS)  # never above idle again
        assert all(np.all(rows[m][(tripped >= IDLE_HOLD + 0.02) & (tripped < IDLE_HOLD + 0.3)] == 0.0) for m in MOTORS)
        # the PC, resumed, reads the rig's FAILSAFE and ends the run with DISARM, which the rig acknowledges
        assert rows["state"][-1] == RigState.DISARMED and all(rows[m][-1] == 0.0 for m in MOTORS)
        assert proc.returncode == 1 and "rig_failsafe" in out and "WATCHDOG" in out, out + err
