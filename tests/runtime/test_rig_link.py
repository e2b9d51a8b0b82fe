"""Protocol v2 on the PC side against the virtual rig over a real pty: HELLO, versions, and the three weak spots.

The weak spots of issue 12: a frozen rig must not be logged as one that acknowledged the safe stop;
a rig left in FAILSAFE by an earlier run must be reported as such before anything is armed; a stop
of the rig's periodic STATUS must be a fault. Real time on both sides: generous limits (a silence of 1 s,
rig watchdogs of 0.5 s or more, except where they are tested), and only states and faults are asserted,
never timings.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from plant.errors import InputError
from plant.rig import Rig, load_rig
from realtime_runs import HeldUp, RigProcess, until_scheduled, virtual_rig
from runtime.backends.serial_rig import SerialRig
from runtime.clock import RealtimeClock
from runtime.laws import LQRGains
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import multistep
from runtime.protocol import Arm, Decoder, Encoder, Fault, RigState, Status
from runtime.runlog import RunLog, read_log
from runtime.safety import SafetyLimits
from runtime.virtual_rig import NAME, VirtualRig

LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
CONFIG = LoopConfig(preflight=0.2, ramp=0.2, disarm_timeout=2.0)
"""The DISARM wait relaxed too (not what is tested; a frozen rig never confirms): at load 25 the rig thread answered late."""
RELAXED = SafetyLimits(silence=1.0, status_silence=2.0)
"""Limits where they are not what is tested: at load 30 the in-process rig went 0.5-0.6 s without a STATUS the PC read."""


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


def _run(port: str, path: Path, limits: SafetyLimits = RELAXED, seconds: float = 1.5) -> Summary:
    profile = multistep({"pitch": (math.radians(5.0), seconds)}, quiet=0.2).until(seconds)
    return Loop(SerialRig(port), RealtimeClock(), {"pitch": LQR_FF}, profile, log=RunLog(path), config=CONFIG,
                limits=limits).run()  # fmt: skip


def test_the_pc_reads_the_virtual_rigs_hello_on_opening_the_port(rig: Rig) -> None:
    vr = VirtualRig(rig, watchdog=0.5).start()
    try:
        link = SerialRig(vr.path)
        link.open()
        hello = link.hello
        link.close()
    finally:
        vr.stop()
    assert hello is not None and hello.version == 2 and hello.name == NAME
    assert hello.state == RigState.DISARMED and hello.sample_period_us == 10000  # the paper rig's Ts, 0.01 s
    assert (hello.watchdog_ms, hello.idle_hold_ms, hello.status_period_ms, hello.idle) == (500, 500, 100, 10.0)


def test_a_version_1_rig_is_still_served(rig: Rig, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    def attempt(n: int) -> tuple[object, Summary]:
        with virtual_rig(tmp_path, "--watchdog", "0.5", "--protocol-version", "1") as vr:  # ignores HELLO, as a reserved type
            link = SerialRig(vr.path)
            link.open()
            hello = link.hello
            link.close()
            summary = _run(vr.path, tmp_path / f"log-{n}.csv")
        _judge_only_what_was_scheduled(vr, summary)
        return hello, summary

    hello, summary = until_scheduled(request, attempt)
    assert hello is None
    assert summary.completed and summary.faults == (), summary.faults


def test_a_rig_of_a_version_the_pc_does_not_serve_is_refused_with_one_line(rig: Rig, tmp_path: Path) -> None:
    from tuner.deploy.session import deploy

    vr = VirtualRig(rig, watchdog=0.5, version=3).start()
    try:
        with pytest.raises(InputError) as caught:
            deploy([], rig, port=vr.path, profile=_open_loop(tmp_path), log=tmp_path / "run.csv")
        # the port was closed again: the next program can open it
        serial.serial_for_url(vr.path, exclusive=True).close()
    finally:
        vr.stop()
    assert str(caught.value) == (
        f"option: --port = {vr.path!r}: expected a rig this PC serves: the rig answers HELLO with protocol version 3; "
        "this PC serves versions 1 (no HELLO) to 2 (docs/protocol.md §10)"
    )
    assert not (tmp_path / "run.csv").exists() and not (tmp_path / "run.csv.partial").exists()  # nothing was started


def _open_loop(tmp_path: Path) -> Path:
    from runtime.profile import Profile, write_profile

    return write_profile(tmp_path / "quiet.csv", Profile((0.0,), 1.0, excitations={"pitch": (0.0,)}))


# ---------------------------------------------------------------------- the three weak spots


def _judge_only_what_was_scheduled(vr: RigProcess, *summaries: Summary) -> None:
    """:class:`HeldUp` for a run whose rig or loop the machine held up beyond the relaxed limits: it measured the machine."""
    held = float(vr.report["longest_contact_gap"]) + max(s.period.max for s in summaries)  # back to back, at worst
    if held >= RELAXED.silence:
        raise HeldUp(f"the machine held the rig or the loop up for {held * 1e3:.0f} ms")


def test_a_frozen_rig_is_not_logged_as_one_that_acknowledged_the_safe_stop(
    rig: Rig, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    # its watchdog well beyond the PC's silence limit and DISARM wait: the trip's STATUS must not come in time
    def attempt(n: int) -> tuple[Summary, Path]:
        path = tmp_path / f"log-{n}.csv"
        with virtual_rig(tmp_path, "--watchdog", "3.0", "--force", "--fault", "stall@0.4") as vr:
            summary = _run(vr.path, path)
        _judge_only_what_was_scheduled(vr, summary)
        return summary, path

    summary, path = until_scheduled(request, attempt)
    assert [f.kind for f in summary.faults] == ["sensor_silence", "disarm_unconfirmed"], summary.faults
    assert "may still be armed" in summary.faults[1].detail
    log = read_log(path)
    assert "disarmed" not in set(log["phase"]) and log["phase"][-1] == "unconfirmed"


def _leave_in_failsafe(path: str) -> None:
    """What a run killed while armed leaves: ARM, then nothing; the rig's watchdog trips (its STATUS says so)."""
    port = serial.serial_for_url(path, timeout=0.05)
    rx, tx = Decoder(), Encoder()
    port.write(tx.encode(Arm()))
    give_up = time.monotonic() + 20.0
    tripped: list[Status] = []
    while time.monotonic() < give_up and not tripped:
        tripped = [m for m in rx.feed(port.read(256)) if isinstance(m, Status) and m.state == RigState.FAILSAFE]
    port.close()
    assert tripped and tripped[0].fault == Fault.WATCHDOG, "the rig never tripped"


def test_a_rig_left_in_failsafe_by_an_earlier_run_is_reported_as_such_and_nothing_is_armed(
    rig: Rig, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    def attempt(n: int) -> tuple[Summary, Summary, Path]:
        path = tmp_path / f"log-{n}.csv"
        # a watchdog of 1 s: it trips after the ARM alone, and no scheduling hiccup of the runs that follow trips it
        with virtual_rig(tmp_path, "--watchdog", "1.0") as vr:
            _leave_in_failsafe(vr.path)
            summary = _run(vr.path, path)
            again = _run(vr.path, tmp_path / f"again-{n}.csv")  # the DISARM of the refused run cleared it: served
        _judge_only_what_was_scheduled(vr, summary, again)
        return summary, again, path

    summary, again, path = until_scheduled(request, attempt)
    assert [f.kind for f in summary.faults] == ["rig_failsafe_at_start"], summary.faults
    detail = summary.faults[0].detail
    assert "already in FAILSAFE (fault WATCHDOG)" in detail and "earlier run" in detail and "run again" in detail
    log = read_log(path)
    assert set(log["phase"]) <= {"preflight", "disarming", "disarmed"}  # never armed
    assert log["phase"][-1] == "disarmed"  # the rig confirmed the DISARM that cleared it
    assert again.completed and again.faults == (), again.faults  # armed again: a rig arms only from DISARMED


def test_a_stop_of_the_periodic_status_is_a_fault(rig: Rig, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    def attempt(n: int) -> tuple[Summary, Path]:
        path = tmp_path / f"log-{n}.csv"
        with virtual_rig(tmp_path, "--watchdog", "0.5", "--fault", "nostatus@0.3") as vr:
            # the STATUS timeout is what is tested: the protocol's 0.5 s
            summary = _run(vr.path, path, limits=SafetyLimits(silence=1.0), seconds=3.0)
        if not (summary.faults and summary.faults[0].kind == "status_silence"):
            _judge_only_what_was_scheduled(vr, summary)
        return summary, path

    summary, path = until_scheduled(request, attempt)
    assert summary.faults and summary.faults[0].kind == "status_silence", summary.faults
    assert "no STATUS" in summary.faults[0].detail and "SENSOR frames arrive" in summary.faults[0].detail
    log = read_log(path)
    assert log["phase"][-1] == "disarmed"  # the rig still reports its change of state: the stop is confirmed


# ---------------------------------------------------------------------- what a rig declares in HELLO (issue 20)


def test_a_hello_saying_version_0_is_refused_with_exit_2_and_one_line(tmp_path: Path) -> None:
    """A broken rig's answer, not a request the PC mistakes it for: before issue 20 it was served as version 1."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    env = {"PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--protocol-version", "0"]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as proc:
        try:
            assert proc.stdout is not None
            port = proc.stdout.readline().strip()
            deploy = [sys.executable, "-m", "tuner", "deploy", "--port", port, "--profile", str(_open_loop(tmp_path)),
                      "--log", str(tmp_path / "run.csv")]  # fmt: skip
            # a deadline, not a timing: at load 30 the deploy's start alone took over a minute
            run = subprocess.run(deploy, capture_output=True, text=True, env=env, timeout=300)
        finally:
            proc.send_signal(2)
            proc.wait(timeout=10)
    assert run.returncode == 2, run.stdout + run.stderr
    [line] = run.stderr.strip().splitlines()
    assert line.startswith(f"tune: error: option: --port = {port!r}: expected a rig this PC serves: the rig answers HELLO with "
                           "protocol version 0;")  # fmt: skip
    assert not (tmp_path / "run.csv").exists() and not (tmp_path / "run.csv.partial").exists()


@pytest.mark.parametrize("idle", [0.0, 20.0])
def test_the_safe_stop_sends_the_idle_the_rig_declares(rig: Rig, tmp_path: Path, idle: float) -> None:
    """The first tick of the stop is min(command, idle) with the rig's idle, not the PC's assumed 10 PWM."""
    import subprocess
    import sys

    from tuner.deploy.session import deploy

    notes: list[str] = []
    # the rig in a process of its own, as `tune virtual-rig` runs: a rig thread of this process was starved by the
    # deploy's own work (no sample within 2 s of the loop's start at load 25), which a rig on its own board never is
    env = {"PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    cmd = [sys.executable, "-m", "tuner", "virtual-rig", "--watchdog", "0.5", "--idle", repr(idle)]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as proc:
        try:
            assert proc.stdout is not None
            port = proc.stdout.readline().strip()
            result = deploy([], rig, port=port, profile=_open_loop(tmp_path), log=tmp_path / "run.csv",
                            limits=SafetyLimits(silence=1.0, status_silence=2.0), config=CONFIG, realtime=False,
                            notify=lambda kind, line: notes.append(line))  # fmt: skip
        finally:
            proc.send_signal(2)
            proc.wait(timeout=30)
    assert result.sessions[0].summary.completed, result.sessions[0].summary.faults
    assert any(f"adopted: idle {idle:g} PWM" in n for n in notes), notes
    log = read_log(tmp_path / "run.csv")
    [stop] = np.nonzero(log["phase"] == "stopping")[0]
    motors = [log[m][stop] for m in ("m1", "m2", "m3", "m4")]
    before = [log[m][stop - 1] for m in ("m1", "m2", "m3", "m4")]  # hover, 90 PWM each
    assert motors == [min(b, idle) for b in before]


def test_a_rig_watchdog_beyond_a_second_is_refused_naming_it(rig: Rig, tmp_path: Path) -> None:
    from tuner.deploy.session import deploy

    vr = VirtualRig(rig, watchdog=2.0).start()
    try:
        with pytest.raises(InputError) as caught:
            deploy([], rig, port=vr.path, profile=_open_loop(tmp_path), log=tmp_path / "run.csv")
    finally:
        vr.stop()
    assert "its HELLO watchdog_ms = 2000: expected 20..1000 ms" in str(caught.value)
    assert not (tmp_path / "run.csv").exists()


def test_a_rig_that_sends_nothing_is_reported_as_silent_not_as_version_1(rig: Rig, tmp_path: Path) -> None:
    from tuner.deploy.session import deploy

    notes: list[str] = []
    vr = VirtualRig(rig)  # a pty nobody serves
    try:
        result = deploy([], rig, port=vr.path, profile=_open_loop(tmp_path), log=tmp_path / "run.csv",
                        config=LoopConfig(connect_timeout=0.3), notify=lambda kind, line: notes.append(line))  # fmt: skip
    finally:
        vr.close()
    assert any("sent nothing" in n and "silent" in n for n in notes) and not any("version 1" in n for n in notes), notes
    assert [f.kind for f in result.sessions[0].summary.faults] == ["sensor_silence"]
