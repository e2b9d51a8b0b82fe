"""A smoke HIL on the emulated Cortex-M3: the firmware's core and the simulated rig in one image on QEMU mps2-an385
(firmware/m3/hil_m3.c), its UART0 on a pty (``-serial pty``), and the PC's side over real pyserial (issue 21).

The same core as tests/firmware/test_hil.py's host build, compiled for the Due's CPU: it answers HELLO, ARMs and
DISARMs, and serves a short `tune deploy --port`. QEMU runs the guest in real time (SysTick on the host's clock),
so, as in the host HIL tests, the rig's watchdog and the PC's silence limit are relaxed to 0.5 s, and only what
was scheduled is judged: states, faults, frames, never a duration.
"""

from __future__ import annotations

import contextlib
import os
import re
import select
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial
from hil_support import ROOT, real_time_priority
from qemu_support import M3_BUILD, build, needs_m3, qemu_command, rig_priority

from conftest import plant_args
from plant.rig import Rig
from runtime.backends.serial_rig import SerialRig
from runtime.protocol import Arm, Decoder, Disarm, Encoder, Fault, Hello, RigState, Sensor, Status
from runtime.runlog import read_log

pytestmark = needs_m3
ELF = M3_BUILD / "hil_m3.elf"
StartM3 = Callable[..., str]


def _await_link(fd: int, limit: float = 60.0) -> None:
    """Until the rig answers a HELLO through the pty both ways. QEMU writes to a pty at once, but reads it only once
    it has seen the slave open at its once-a-second poll: the first second's requests wait unanswered."""
    rx, tx = Decoder(), Encoder()
    give_up, asked = time.monotonic() + limit, 0.0  # a bound on a QEMU that never connects, not a timing claim
    ticking = False  # the boot's HELLO comes before the first SENSOR: only one after it is an answer
    while time.monotonic() < give_up:
        if time.monotonic() - asked >= 0.1:
            os.write(fd, tx.encode(Hello()))
            asked = time.monotonic()
        select.select([fd], [], [], 0.01)
        with contextlib.suppress(BlockingIOError):
            for m in rx.feed(os.read(fd, 4096)):
                if isinstance(m, Hello) and not m.request and ticking:
                    return
                ticking = ticking or isinstance(m, Sensor)
    raise AssertionError(f"the emulated rig did not answer HELLO within {limit:g} s")


@pytest.fixture
def start_m3(rig: Rig) -> Iterator[StartM3]:
    """``start_m3(*options)`` boots the HIL image on QEMU and returns its pty; QEMU is stopped after the test.

    The pty's slave stays open here for QEMU's whole run: QEMU polls a pty nobody holds once a second, and would drop
    what the guest sends meanwhile; the link is up (a HELLO answered) before the test has the port."""
    build(str(ELF.relative_to(ROOT)))
    started: list[tuple[subprocess.Popen[str], int]] = []

    def start(*options: str) -> str:
        args = [a.replace(",", ",,") for a in [*plant_args(rig), *options]]  # QEMU's option syntax doubles commas
        cmd = qemu_command(ELF, *args, serial="pty")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                                preexec_fn=rig_priority)  # fmt: skip
        assert proc.stdout is not None
        line = proc.stdout.readline()  # "char device redirected to /dev/pts/N (label serial0)"
        match = re.search(r"(/dev/\S+)", line)
        assert match, line + (proc.stderr.read() if proc.stderr else "")
        held = os.open(match.group(1), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        started.append((proc, held))
        _await_link(held)
        return match.group(1)

    yield start
    for proc, held in started:
        proc.terminate()
        proc.wait(timeout=30)
        os.close(held)


def test_the_emulated_cortex_m3_rig_answers_hello(start_m3: StartM3) -> None:
    link = SerialRig(start_m3("--watchdog-ms", "500"))
    link.open()
    hello = link.hello
    link.close()
    assert hello is not None and hello.version == 2 and hello.name == "quadtune-m3"
    assert (hello.sample_period_us, hello.watchdog_ms, hello.idle_hold_ms, hello.status_period_ms) == (10000, 500, 500, 100)
    assert hello.idle == 10.0 and hello.attitude


def _await_status(port: serial.Serial, rx: Decoder, state: RigState, limit: float = 30.0) -> Status | None:
    give_up = time.monotonic() + limit  # a bound on a hung run, not a timing claim
    while time.monotonic() < give_up:
        for m in rx.feed(port.read(256)):
            if isinstance(m, Status) and m.state == state:
                return m
    return None


def test_the_emulated_rig_arms_and_disarms(start_m3: StartM3) -> None:
    port = serial.serial_for_url(start_m3("--watchdog-ms", "500"), timeout=0.05)
    rx, tx = Decoder(), Encoder()
    port.write(tx.encode(Arm()))
    armed = _await_status(port, rx, RigState.ARMED)
    port.write(tx.encode(Disarm()))
    disarmed = _await_status(port, rx, RigState.DISARMED)
    port.close()
    assert armed is not None and armed.fault == Fault.NONE  # ARM from DISARMED (fault BOOT) clears the fault
    assert disarmed is not None and disarmed.fault == Fault.NONE


def test_tune_deploy_runs_a_short_session_against_the_emulated_rig(start_m3: StartM3, gains: Path, tmp_path: Path) -> None:
    path = start_m3("--watchdog-ms", "500", "--no-noise")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "tuner", "deploy", str(gains / "paper-lqr-ff-pitch.json"), "--port", path,
                           "--duration", "3", "--silence", "0.5", "--log", "run.csv"],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300,
                          preexec_fn=real_time_priority)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "'quadtune-m3', protocol version 2" in proc.stdout + proc.stderr
    assert "completed the profile" in proc.stdout, proc.stdout
    assert re.search(r"link: 0 CRC errors", proc.stdout), proc.stdout  # a pty between two processes corrupts nothing
    log = read_log(tmp_path / "run.csv")
    phases = list(dict.fromkeys(log["phase"]))
    assert "run" in phases and phases[-1] == "disarmed", phases  # armed, ran, and the rig confirmed the stop
