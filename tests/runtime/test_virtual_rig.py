"""The virtual rig over a real pseudo-terminal and pyserial: end to end, the rig's watchdog, and injected faults.

Real time on both sides (a few seconds in all); nothing is asserted about timing. The fault runs
relax the PC's silence limit and the rig's watchdog to 1 s and the STATUS timeout to 2 s, so that a
busy machine's scheduling hiccup is not mistaken for the fault under test; they run `tune virtual-rig`
as a process of its own (a thread of this process shared its GIL with the loop), and judge only what
the machine scheduled: an attempt in which the rig or the loop was held up for longer than those limits
(the rig's own record of its periods, the loop's longest period) says nothing of the fault and is run
again, at most three in all (tests/realtime_runs.py; issue 20: six busy processes on two cores held a
rig up for 662 ms).
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import serial

from plant.rig import Rig, load_rig
from realtime_runs import HeldUp, until_scheduled, virtual_rig
from runtime.backends.serial_rig import SerialRig
from runtime.clock import RealtimeClock
from runtime.laws import LQRGains
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import multistep, write_profile
from runtime.protocol import Arm, Decoder, Disarm, Encoder, Fault, Heartbeat, Message, Motors, RigState, Status
from runtime.runlog import RunLog, read_log
from runtime.safety import SafetyLimits
from runtime.virtual_rig import Injection, VirtualRig, parse_injection

ROOT = Path(__file__).resolve().parents[2]
LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
CONFIG = LoopConfig(preflight=0.2, ramp=0.2)
FAULT_CONFIG = LoopConfig(preflight=0.2, ramp=0.2, disarm_timeout=2.0)
"""The fault runs' DISARM wait relaxed too (not what they test): at load 26-29 a rig process confirmed after 0.5 s."""
RELAXED = SafetyLimits(silence=1.0, status_silence=2.0)

SafeStop = Callable[..., int]


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


def _until(port: serial.SerialBase, decoder: Decoder, wanted: Callable[[Message], bool], timeout: float = 3.0) -> Message:
    """Read frames until one is ``wanted``; fail after ``timeout`` s without it."""
    give_up = time.monotonic() + timeout
    while time.monotonic() < give_up:
        for message in decoder.feed(port.read(64)):
            if wanted(message):
                return message
    raise AssertionError("the rig never sent the frame waited for")


def test_end_to_end_tune_virtual_rig_and_deploys_over_its_pseudo_terminal(
    rig: Rig, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    from tuner.deploy.session import DeployResult, deploy
    from tuner.gainfile import GainFile, write_gain_file
    from tuner.judge.assess import assess
    from tuner.judge.spec import load_spec

    gains = tmp_path / "pitch.json"
    predicted = assess(LQR_FF, rig, "pitch", load_spec(None)).predicted()
    extra = {"rig": {"name": rig.name, "sha256": rig.sha256}, "predicted": predicted}
    write_gain_file(gains, GainFile("pitch", "lqr-ff", 0.01, 50.0, {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, extra))
    profile = write_profile(tmp_path / "steps.csv", multistep({"pitch": (math.radians(10.0), 1.5)}, quiet=0.3).until(1.8))

    def attempt(n: int) -> tuple[DeployResult, DeployResult, Path]:
        with virtual_rig(tmp_path, "--watchdog", "0.5") as vr:  # stopped by Ctrl-C: it must exit 130, as every command
            log = tmp_path / f"run-{n}.csv"
            result = deploy([gains], rig, port=vr.path, profile=profile, log=log, limits=RELAXED, config=CONFIG)
            # the rig runs on: a second deploy re-arms it, ignoring what it sent while nobody listened
            again = deploy([gains], rig, port=vr.path, profile=profile, log=tmp_path / f"again-{n}.csv", limits=RELAXED,
                           config=CONFIG)  # fmt: skip
        summaries = [r.sessions[0].summary for r in (result, again)]
        held = float(vr.report["longest_contact_gap"]) + max(s.period.max for s in summaries)  # back to back, at worst
        if not all(s.completed for s in summaries) and held >= 0.5:  # the ARM and DISARM waits, not relaxed here
            raise HeldUp(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms")
        return result, again, log

    result, again, path = until_scheduled(request, attempt)
    (session,) = result.sessions
    summary = session.summary
    assert summary.completed and summary.faults == () and summary.crc_errors == 0, summary.faults
    log = read_log(path)
    assert log["phase"][0] == "preflight" and log["phase"][-1] == "disarmed"
    assert set(log["fault"]) == {""}
    running = log["phase"] == "run"
    assert abs(log["pitch"][running][-1] - math.radians(10.0)) < math.radians(0.5)  # it tracked the step
    assert again.sessions[0].summary.completed, again.sessions[0].summary.faults
    (step,) = session.steps
    assert step.axis == "pitch" and math.isfinite(step.measured["rise_time"]) and step.measured["overshoot"] < 10.0


def test_the_rig_arms_on_request_echoes_heartbeats_and_its_watchdog_stops_the_motors(rig: Rig) -> None:
    vr = VirtualRig(rig).start()  # the protocol's 50 ms watchdog
    try:
        port = serial.serial_for_url(vr.path, timeout=0.05)
        rx, tx = Decoder(), Encoder()
        port.write(tx.encode(Motors((120.0, 120.0, 120.0, 120.0))))  # disarmed: ignored, never stored
        port.write(tx.encode(Heartbeat(0xC0FFEE)))
        echo = _until(port, rx, lambda m: isinstance(m, Heartbeat))
        assert isinstance(echo, Heartbeat) and echo.counter == 0xC0FFEE
        assert vr.outputs == (0.0, 0.0, 0.0, 0.0)
        port.write(tx.encode(Arm()))
        _until(port, rx, lambda m: isinstance(m, Status) and m.state == RigState.ARMED)
        port.write(tx.encode(Motors((100.0, 100.0, 100.0, 100.0))))
        tripped = _until(port, rx, lambda m: isinstance(m, Status) and m.state == RigState.FAILSAFE)
        assert isinstance(tripped, Status) and tripped.fault == Fault.WATCHDOG
        assert vr.outputs in ((10.0, 10.0, 10.0, 10.0), (0.0, 0.0, 0.0, 0.0))  # idle, then off
        port.write(tx.encode(Arm()))  # refused in FAILSAFE
        refused = _until(port, rx, lambda m: isinstance(m, Status))
        assert isinstance(refused, Status) and refused.state == RigState.FAILSAFE
        give_up = time.monotonic() + 3.0
        while vr.outputs != (0.0, 0.0, 0.0, 0.0) and time.monotonic() < give_up:
            port.read(64)
        assert vr.outputs == (0.0, 0.0, 0.0, 0.0)
        port.write(tx.encode(Disarm()))  # the only way out of FAILSAFE
        _until(port, rx, lambda m: isinstance(m, Status) and m.state == RigState.DISARMED)
        port.close()
    finally:
        vr.stop()


@pytest.mark.parametrize(
    ("kind", "fault"),
    [
        ("corrupt", "crc_errors"),
        ("drop", "dropped_frames"),
        ("stall", "sensor_silence"),
        ("nan", "bad_sample"),
        ("push", "envelope"),
    ],
)
def test_an_injected_fault_stops_the_run_safely(
    rig: Rig, tmp_path: Path, check_safe_stop: SafeStop, request: pytest.FixtureRequest, kind: str, fault: str
) -> None:
    summary, path, _ = until_scheduled(request, lambda n: _faulty_run(rig, tmp_path, kind, n))
    assert summary.faults and summary.faults[0].kind == fault, summary.faults
    check_safe_stop(path, fault, confirmed=kind != "stall")  # a hung rig confirms nothing


def test_a_disconnect_is_reported_and_the_rigs_watchdog_stops_the_motors(
    rig: Rig, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    summary, path, report = until_scheduled(request, lambda n: _faulty_run(rig, tmp_path, "disconnect", n))
    assert [f.kind for f in summary.faults] == ["disconnect"]
    log = read_log(path)  # complete up to the tick that found the port gone
    assert list(log["fault"]).count("disconnect") == 1 and log["phase"][-1] == "lost"
    assert log["fault"][-1] == "disconnect"
    assert (report["state"], report["fault"]) == ("FAILSAFE", "WATCHDOG")  # the rig's own record, from its --report
    assert report["outputs"] == [0.0, 0.0, 0.0, 0.0]


def _faulty_run(rig: Rig, tmp_path: Path, kind: str, n: int) -> tuple[Summary, Path, dict[str, Any]]:
    """One attempt against `tune virtual-rig --fault KIND@0.4` in a process of its own; :class:`HeldUp` if the machine
    held the rig or the loop up beyond the relaxed limits (it measured the machine, not the fault)."""
    path = tmp_path / f"log-{n}.csv"
    profile = multistep({"pitch": (math.radians(5.0), 2.0)}, quiet=0.2)
    with virtual_rig(tmp_path, "--fault", f"{kind}@0.4", "--watchdog", repr(RELAXED.silence)) as vr:
        summary = Loop(
            SerialRig(vr.path),
            RealtimeClock(),
            {"pitch": LQR_FF},
            profile,
            log=RunLog(path),
            config=FAULT_CONFIG,
            limits=RELAXED,
        ).run()
        if kind == "disconnect":
            vr.wait(timeout=10.0)  # cable pulled: the rig runs on until its watchdog has switched the motors off, then ends
    held = float(vr.report["longest_contact_gap"]) + summary.period.max  # the two back to back, at worst
    unconfirmed = kind != "stall" and "disarm_unconfirmed" in {f.kind for f in summary.faults}
    if held >= RELAXED.silence or (unconfirmed and held >= FAULT_CONFIG.disarm_timeout):
        raise HeldUp(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms")
    return summary, path, vr.report


def test_injections_parse_from_kind_at_seconds() -> None:
    assert parse_injection("nan@2.5") == Injection("nan", 2.5)
    for bad in ("nan", "fire@1", "nan@-1", "nan@soon"):
        with pytest.raises(ValueError, match="expected"):
            parse_injection(bad)


@pytest.mark.parametrize("duration", ["-1", "0", "nan"])
def test_a_duration_that_is_not_positive_is_one_line_and_exit_2(duration: str) -> None:
    cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--duration", duration]
    run = subprocess.run(cmd, capture_output=True, text=True, env={"PYTHONPATH": str(ROOT)}, timeout=60, check=False)
    assert run.returncode == 2 and run.stdout == ""  # refused before a pseudo-terminal was opened
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: option: --duration = {float(duration)!r}: expected a positive number of seconds")


def test_sigterm_stops_tune_deploy_safely_as_ctrl_c_does(rig: Rig, tmp_path: Path) -> None:
    """`kill` on a running deploy: a safe stop with the fault reported and the log complete, not a dead process."""
    from tuner.gainfile import GainFile, write_gain_file
    from tuner.judge.assess import assess
    from tuner.judge.spec import load_spec

    gains = tmp_path / "pitch.json"
    predicted = assess(LQR_FF, rig, "pitch", load_spec(None)).predicted()
    extra = {"rig": {"name": rig.name, "sha256": rig.sha256}, "predicted": predicted}
    write_gain_file(gains, GainFile("pitch", "lqr-ff", 0.01, 50.0, {"K": [33.1, 7.9], "ki": 50.0, "kff": 20.0}, extra))
    env = {"PYTHONPATH": str(ROOT)}
    rig_cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--watchdog", "0.5"]
    with subprocess.Popen(rig_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as rig_proc:
        try:
            assert rig_proc.stdout is not None
            port = rig_proc.stdout.readline().strip()
            log = tmp_path / "run.csv"
            deploy_cmd = [sys.executable, "-m", "tuner", "deploy", str(gains), "--port", port, "--duration", "60",
                          "--log", str(log), "--silence", "0.5"]  # fmt: skip
            with subprocess.Popen(deploy_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as run:
                # a deadline, not a timing: at load 30 the deploy's start (imports, the fresh judgement) took over a minute
                give_up = time.monotonic() + 300
                partial = log.with_name(log.name + ".partial")  # the log's name while the run goes on
                while time.monotonic() < give_up and not (partial.exists() and ",run," in partial.read_text()):
                    time.sleep(0.1)
                assert partial.exists() and ",run," in partial.read_text(), "the deploy never reached its run"
                run.terminate()  # SIGTERM
                out, err = run.communicate(timeout=30)
        finally:
            rig_proc.send_signal(2)
            rig_proc.wait(timeout=10)
    assert run.returncode == 143, err  # 128 + SIGTERM, after the safe stop: not killed by the signal (-15)
    assert "FAULT" in out and "interrupt" in out and "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"tune: interrupted: wrote {log}; run 1 was stopped safely (motors to idle, then off)"
    rows = read_log(log)
    phases = list(dict.fromkeys(rows["phase"]))  # in order of first appearance
    assert phases[phases.index("run") :] == ["run", "stopping", "disarming", "disarmed"]
    assert rows["m1"][-1] <= 10.0 + 1e-9  # the motors were brought to idle or off, not left where the law had them
