"""What a real-time run adds to a tick (issue 10): the warm-up rehearsal, the alignment to the rig's samples, the priority.

Facts checked, none of them a timing figure: the clock's warm-up callback runs once before a deadline
still ahead and never for one passed; a rehearsed run commands exactly what an unrehearsed one does
(bit for bit, lock-step); the loop times its ticks from the instant :meth:`SerialRig.align` returns,
and ``align`` loses no byte of the rig's stream (a real pty, the virtual rig); the priority and the
frozen heap are undone when their block ends.
"""

from __future__ import annotations

import gc
import os
import time
from pathlib import Path

import numpy as np
import pytest

from plant.rig import Rig, load_rig
from runtime.backends import Reading
from runtime.backends.serial_rig import SerialRig
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock, RealtimeClock
from runtime.laws import LQRGains, PIDGains
from runtime.loop import Loop, LoopConfig
from runtime.model_following import ModelFollowingGains
from runtime.profile import multistep
from runtime.protocol import Sensor
from runtime.realtime import frozen_heap, raised_priority
from runtime.runlog import RunLog, read_log
from runtime.virtual_rig import VirtualRig
from tuner.judge.feedforward import nominal_model

LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)  # paper §4.3-4.4
PI_YAW = PIDGains(10.0, 50.0, 0.0).servo(50.0)  # paper Table 2
FAST = LoopConfig(preflight=0.1, ramp=0.2)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return load_rig("paper")


class WarmingLockstep(LockstepClock):
    """A lock-step clock that warms as a RealtimeClock with a lead does: its callbacks run before each advance."""

    lead = 1e-3

    def __init__(self) -> None:
        super().__init__()
        self._warmers: list[object] = []
        self.rehearsals = 0

    def on_warm(self, callback: object) -> None:
        self._warmers.append(callback)

    def sleep_until(self, deadline: float) -> None:
        for warm in self._warmers:
            warm()  # type: ignore[operator]
            self.rehearsals += 1
        super().sleep_until(deadline)


def test_the_realtime_clock_warms_once_before_a_deadline_ahead_and_never_for_one_passed() -> None:
    """At the loop's own real-time priority (as `tune deploy --port` runs it), judged only on what was scheduled.

    A deadline 0.2 s ahead with a 0.1 s lead is rehearsed for once, before it, unless the machine held this process
    past the deadline meanwhile (six busy processes on two cores, no real-time priority granted): such an attempt
    must then not be rehearsed for at all, and the next is tried (up to five). A deadline already passed, or a clock
    without a lead, is never rehearsed for: no scheduling enters those.
    """
    with raised_priority():
        rehearsed = 0
        for _ in range(5):
            calls: list[float] = []
            clock = RealtimeClock(lead=0.1)
            clock.on_warm(lambda clock=clock, calls=calls: calls.append(clock.now()))
            deadline = clock.now() + 0.2
            clock.sleep_until(deadline)
            returned = clock.now()
            assert deadline <= returned and len(calls) <= 1  # never early, never twice
            if calls:
                assert calls[0] < deadline  # rehearsed before the deadline, not after it
                rehearsed += 1
                break
        assert rehearsed == 1, "five deadlines 0.2 s ahead, and the machine held this process past every one"
        clock.sleep_until(clock.now() - 0.01)  # already passed: at once, no rehearsal
        assert len(calls) == 1
    plain = RealtimeClock()
    plain.on_warm(lambda: calls.append(-1.0))
    plain.sleep_until(plain.now() + 0.01)
    assert len(calls) == 1  # no lead: it only sleeps


def test_a_rehearsed_run_commands_exactly_what_an_unrehearsed_one_does(rig: Rig, tmp_path: Path) -> None:
    two_dof = ModelFollowingGains(PIDGains(20.0, 30.0, 4.0, 0.01).servo(50.0), 0.655, nominal_model(rig, "roll"))
    laws = {"pitch": LQR_FF, "roll": two_dof, "yaw": PI_YAW}
    profile = multistep({"pitch": (0.1, 1.0), "roll": (0.1, 1.0), "yaw": (0.3, 1.0)}, quiet=0.3)
    logs = []
    for name, clock in (("plain", LockstepClock()), ("warm", WarmingLockstep())):
        rig_backend = SimRig(rig, clock, noise=None, send_attitude=True)
        summary = Loop(rig_backend, clock, laws, profile, log=RunLog(tmp_path / f"{name}.csv"), config=FAST).run()
        assert summary.completed
        logs.append(read_log(tmp_path / f"{name}.csv"))
    assert isinstance(clock, WarmingLockstep) and clock.rehearsals > 0
    plain, warm = logs
    for column in ("u_pitch", "u_roll", "u_yaw", "demand_pitch", "demand_roll", "m1", "m2", "m3", "m4", "pitch", "roll"):
        np.testing.assert_array_equal(warm[column], plain[column], err_msg=column)


class AlignedSim(SimRig):
    """The simulator with a serial rig's ``align``: it records the instant it returned, and the first read's."""

    def __init__(self, rig: Rig, clock: LockstepClock) -> None:
        super().__init__(rig, clock, send_attitude=True)
        self._lockstep = clock
        self.aligned_at = float("nan")
        self.first_read_at = float("nan")

    def align(self, timeout: float) -> bool:
        self.aligned_at = self._lockstep.now()
        return True

    def read(self) -> Reading:
        if np.isnan(self.first_read_at):
            self.first_read_at = self._lockstep.now()
        return super().read()


def test_the_loop_times_its_ticks_from_the_rigs_sample_instant(rig: Rig, tmp_path: Path) -> None:
    clock = LockstepClock(start=0.0037)  # any phase
    backend = AlignedSim(rig, clock)
    config = LoopConfig(preflight=0.1, ramp=0.2, sample_offset=0.002)
    Loop(backend, clock, {"pitch": LQR_FF}, multistep({"pitch": (0.1, 0.5)}, quiet=0.2), config=config).run()
    assert backend.first_read_at == pytest.approx(backend.aligned_at + 0.002, abs=1e-12)


def test_align_returns_on_the_rigs_next_frame_and_loses_no_byte(rig: Rig) -> None:
    vr = VirtualRig(rig).start()
    port = SerialRig(vr.path)
    try:
        port.open()
        port.read()
        assert port.align(2.0)
        # what align saw is still there for read (a SENSOR frame, or the STATUS written just after one)
        reading = port.read()
        assert reading.samples or reading.statuses
        assert reading.dropped_frames == 0 and reading.crc_errors == 0
        time.sleep(0.1)
        later = port.read()  # and the stream goes on without a gap in the sequence numbers
        assert any(isinstance(s, Sensor) for s in later.samples) and later.dropped_frames == 0
    finally:
        port.close()
        vr.stop()


def test_align_on_a_silent_port_gives_up_after_its_timeout() -> None:
    port = SerialRig("loop://")
    port._serial = __import__("serial").serial_for_url("loop://", timeout=0)  # open without the HELLO handshake
    started = time.monotonic()
    assert not port.align(0.05)
    assert time.monotonic() - started >= 0.05
    port.close()


def test_raised_priority_and_frozen_heap_are_undone_when_their_block_ends() -> None:
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.nice(0)
    with raised_priority() as got:
        assert "scheduling" in got
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.nice(0)) == before
    frozen = gc.get_freeze_count()
    with frozen_heap():
        assert gc.get_freeze_count() > frozen
    assert gc.get_freeze_count() == 0
