"""Protocol v2 on the PC side against the firmware's host build over a real pty: HELLO and the three weak spots.

The second, independent rig (the C core of firmware/): what the PC reads from its HELLO; a core
that hangs for good (no hardware watchdog) is not logged as having acknowledged the safe stop; a
rig left in FAILSAFE by an earlier run is reported as such before anything is armed; a stop of
its periodic STATUS is a fault. Limits relaxed to 0.5 s (this VM stalls at times); states and
faults are asserted, not timings.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import serial
from hil_support import Hil

from plant.rig import Rig
from runtime.backends.serial_rig import SerialRig
from runtime.loop import LoopConfig
from runtime.protocol import Arm, Decoder, Encoder, Fault, RigState, Status
from runtime.runlog import read_log
from runtime.safety import SafetyLimits
from tuner.deploy.session import DeployResult, deploy

StartHil = Callable[..., Hil]
RELAXED = SafetyLimits(silence=0.5)


def _deploy(gains: Path, rig: Rig, hil: Hil, log: Path, duration: float = 3.0) -> DeployResult:
    config = LoopConfig(sample_time=rig.sample_time, preflight=0.2, ramp=0.2)
    notes: list[str] = []
    result = deploy([gains / "paper-lqr-ff-pitch.json"], rig, port=hil.path, duration=duration, log=log, limits=RELAXED,
                    config=config, notify=lambda kind, line: notes.append(line))  # fmt: skip
    return DeployResult(result.sessions, result.warnings, notes, result.interrupted)


def test_the_pc_reads_the_firmwares_hello_and_deploy_names_the_rig(start_hil: StartHil, rig: Rig, gains: Path,
                                                                   tmp_path: Path) -> None:  # fmt: skip
    hil = start_hil("--watchdog-ms", "500")
    link = SerialRig(hil.path)
    link.open()
    hello = link.hello
    link.close()
    assert hello is not None and hello.version == 2 and hello.name == "quadtune-hil"
    assert (hello.sample_period_us, hello.watchdog_ms, hello.idle_hold_ms, hello.status_period_ms) == (10000, 500, 500, 100)
    assert hello.idle == 10.0 and hello.attitude
    result = _deploy(gains, rig, hil, tmp_path / "run.csv", duration=1.0)
    assert any("'quadtune-hil', protocol version 2" in line for line in result.notes), result.notes
    assert result.sessions[0].summary.faults == ()


def test_a_core_hung_for_good_is_not_logged_as_one_that_acknowledged_the_safe_stop(
    start_hil: StartHil, rig: Rig, gains: Path, tmp_path: Path
) -> None:
    hil = start_hil("--watchdog-ms", "500", "--hw-watchdog-ms", "0", "--inject", "freeze@1.0")  # no hardware watchdog
    summary = _deploy(gains, rig, hil, tmp_path / "run.csv").sessions[0].summary
    assert [f.kind for f in summary.faults] == ["sensor_silence", "disarm_unconfirmed"], summary.faults
    log = read_log(tmp_path / "run.csv")
    assert "disarmed" not in set(log["phase"]) and log["phase"][-1] == "unconfirmed"
    assert hil.rows()["state"][-1] == RigState.ARMED  # it really never disarmed: its outputs are held


def test_a_rig_left_in_failsafe_by_an_earlier_run_is_reported_as_such(start_hil: StartHil, rig: Rig, gains: Path,
                                                                      tmp_path: Path) -> None:  # fmt: skip
    hil = start_hil("--watchdog-ms", "200")
    port = serial.serial_for_url(hil.path, timeout=0.05)  # an earlier run: ARM, then killed
    rx, tx = Decoder(), Encoder()
    port.write(tx.encode(Arm()))
    give_up = time.monotonic() + 10.0
    while time.monotonic() < give_up:
        if any(isinstance(m, Status) and m.state == RigState.FAILSAFE for m in rx.feed(port.read(256))):
            break
    port.close()
    rows = hil.rows()
    give_up = time.monotonic() + 10.0  # its log row of the trip may come after the STATUS on the wire (a loaded machine)
    while rows["state"][-1] != RigState.FAILSAFE and time.monotonic() < give_up:
        time.sleep(0.05)
        rows = hil.rows()
    assert rows["state"][-1] == RigState.FAILSAFE and rows["fault"][-1] == Fault.WATCHDOG
    result = _deploy(gains, rig, hil, tmp_path / "run.csv")
    summary = result.sessions[0].summary
    assert [f.kind for f in summary.faults] == ["rig_failsafe_at_start"], summary.faults
    assert "already in FAILSAFE (fault WATCHDOG)" in summary.faults[0].detail
    assert any("FAILSAFE (fault WATCHDOG)" in line for line in result.notes), result.notes  # its HELLO said so too
    log = read_log(tmp_path / "run.csv")
    assert set(log["phase"]) <= {"preflight", "disarming", "disarmed"} and math.isnan(summary.run_start)
    assert hil.rows()["state"][-1] == RigState.DISARMED  # the run's DISARM cleared it
    again = _deploy(gains, rig, hil, tmp_path / "again.csv", duration=1.0).sessions[0].summary
    assert again.faults == () and again.completed, again.faults


def test_a_stop_of_the_firmwares_periodic_status_is_a_fault(start_hil: StartHil, rig: Rig, gains: Path,
                                                            tmp_path: Path) -> None:  # fmt: skip
    hil = start_hil("--watchdog-ms", "500", "--inject", "nostatus@0.5")
    summary = _deploy(gains, rig, hil, tmp_path / "run.csv").sessions[0].summary
    assert summary.faults and summary.faults[0].kind == "status_silence", summary.faults
    assert read_log(tmp_path / "run.csv")["phase"][-1] == "disarmed"  # a change of state is still reported
    rows = hil.rows()
    assert rows["state"][-1] == RigState.DISARMED and rows["m1"][-1] == 0.0
