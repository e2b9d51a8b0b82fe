"""Safety: each check on its own, and each fault in a lock-step run, stopping the motors within two ticks.

The runs use a simulated rig that misbehaves on cue (silence, a NaN sample, a push beyond the
envelope, a rig that trips or never arms, an exception, Ctrl-C); every run must end with the fault
reported, the log complete and parseable, and DISARM sent within two ticks of detection.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import pytest

from plant.rig import Rig, load_rig
from runtime.backends import Command, Reading
from runtime.backends.sim_rig import SimRig
from runtime.clock import LockstepClock
from runtime.estimator import Attitude
from runtime.laws import LQRGains
from runtime.loop import Loop, LoopConfig, Summary
from runtime.profile import multistep
from runtime.protocol import Arm, Fault, RigState, Sensor, Status
from runtime.runlog import RunLog, read_log
from runtime.safety import LinkMonitor, SafetyLimits, bad_sample, idle_commands, outside_envelope, silent

LIMITS = SafetyLimits()
LQR_FF = LQRGains((33.1, 7.9), 50.0, 20.0).servo(50.0)
CONFIG = LoopConfig(preflight=0.1, ramp=0.2)
LEVEL = Sensor(0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))

SafeStop = Callable[..., int]


# ---------------------------------------------------------------------- the checks


def test_bad_samples_are_non_finite_or_beyond_full_scale() -> None:
    assert bad_sample(LEVEL, LIMITS) is None
    assert "non-finite" in (bad_sample(dataclasses.replace(LEVEL, gyro=(0.0, math.nan, 0.0)), LIMITS) or "")
    assert "non-finite" in (bad_sample(dataclasses.replace(LEVEL, accel=(math.inf, 0.0, -9.81)), LIMITS) or "")
    assert "non-finite" in (bad_sample(dataclasses.replace(LEVEL, attitude=(0.0, math.nan, 0.0)), LIMITS) or "")
    assert "gyro" in (bad_sample(dataclasses.replace(LEVEL, gyro=(0.0, 0.0, math.radians(2001))), LIMITS) or "")
    assert "accelerometer" in (bad_sample(dataclasses.replace(LEVEL, accel=(0.0, 0.0, -17 * 9.81)), LIMITS) or "")


def test_envelope_is_35_degrees_in_pitch_and_roll() -> None:
    assert outside_envelope(Attitude(roll=math.radians(34.9), pitch=math.radians(-34.9)), LIMITS) is None
    assert "pitch -35.1 deg" in (outside_envelope(Attitude(roll=0.0, pitch=math.radians(-35.1)), LIMITS) or "")
    assert "roll 36.0 deg" in (outside_envelope(Attitude(roll=math.radians(36.0), pitch=0.0), LIMITS) or "")


def test_silence_is_more_than_50_ms() -> None:
    assert silent(1.05, 1.0, LIMITS) is None
    assert "60.0 ms" in (silent(1.06, 1.0, LIMITS) or "")


def test_link_errors_trip_only_when_repeated_within_the_window() -> None:
    monitor = LinkMonitor(LIMITS)
    assert monitor.update(0.0, 0, 0) is None
    assert monitor.update(0.5, 5, 5) is None  # five in the window: tolerated
    assert monitor.update(1.6, 10, 5) is None  # five more, but the first five are older than 1 s
    tripped = monitor.update(1.7, 16, 5)
    assert tripped is not None and tripped[0] == "crc_errors"
    again = LinkMonitor(LIMITS)
    again.update(0.0, 0, 0)
    tripped = again.update(0.2, 0, 6)
    assert tripped is not None and tripped[0] == "dropped_frames"


def test_the_first_tick_of_a_stop_takes_every_motor_down_to_idle() -> None:
    assert idle_commands((90.0, 5.0, 140.0, 10.0), LIMITS) == (10.0, 5.0, 10.0, 10.0)


# ---------------------------------------------------------------------- faults in a run


class _Misbehaving(SimRig):
    """A simulated rig that misbehaves from read number ``at`` on (``kind`` says how)."""

    def __init__(self, rig: Rig, clock: LockstepClock, kind: str, at: int) -> None:
        super().__init__(rig, clock)
        self.kind, self.at, self.reads = kind, at, 0

    def read(self) -> Reading:
        self.reads += 1
        out = super().read()
        if self.reads < self.at:
            return out
        if self.kind == "silence":
            return Reading((), out.status)
        if self.kind == "nan" and self.reads == self.at and out.sample is not None:
            return Reading((dataclasses.replace(out.sample, gyro=(math.nan, 0.0, 0.0)),), out.status)
        if self.kind == "failsafe" and self.reads == self.at:
            return Reading(out.samples, Status(RigState.FAILSAFE, Fault.WATCHDOG))
        if self.kind == "exception":
            raise RuntimeError("a bug in the backend")
        if self.kind == "interrupt" and self.reads == self.at:
            raise KeyboardInterrupt
        if self.kind == "push" and self.reads == self.at:
            self.params = dataclasses.replace(self.params, disturbance_pitch=2.0)  # N m, beyond what ±50 PWM can hold
        return out

    def send(self, command: Command) -> None:
        if self.kind == "never-arms" and isinstance(command, Arm):
            return
        super().send(command)


def _run(tmp_path: Path, kind: str, at: int = 60) -> tuple[Summary, Path]:
    rig, clock, path = load_rig("paper"), LockstepClock(), tmp_path / "log.csv"
    backend = _Misbehaving(rig, clock, kind, at)
    profile = multistep({"pitch": (math.radians(10.0), 1.0)}, quiet=0.1)
    return Loop(backend, clock, {"pitch": LQR_FF}, profile, log=RunLog(path), config=CONFIG).run(), path


@pytest.mark.parametrize(
    ("kind", "fault"),
    [
        ("silence", "sensor_silence"),
        ("nan", "bad_sample"),
        ("push", "envelope"),
        ("failsafe", "rig_failsafe"),
        ("exception", "exception"),
        ("interrupt", "interrupt"),
    ],
)
def test_a_fault_while_running_stops_the_motors_within_two_ticks(
    tmp_path: Path, check_safe_stop: SafeStop, kind: str, fault: str
) -> None:
    summary, path = _run(tmp_path, kind)
    assert [f.kind for f in summary.faults][:1] == [fault] and not summary.completed
    # a backend whose every read raises delivers no acknowledgement of the DISARM: the log must not claim one
    row = check_safe_stop(path, fault, lockstep=True, confirmed=kind != "exception")
    log = read_log(path)
    assert log["phase"][row] == "stopping" and log["m1"][row] == LIMITS.idle  # the motors were spinning at hover
    if kind == "silence":  # read 59 (tick 58) had the last sample; 60 ms later is the first gap beyond 50 ms
        assert log["tick"][row] == 58 + 6


@pytest.mark.parametrize(("kind", "fault"), [("never-arms", "arm_refused"), ("silence", "sensor_silence")])
def test_a_rig_that_never_arms_or_never_speaks_is_never_driven(
    tmp_path: Path, check_safe_stop: SafeStop, kind: str, fault: str
) -> None:
    summary, path = _run(tmp_path, kind, at=1)
    assert summary.faults[0].kind == fault and math.isnan(summary.run_start)
    check_safe_stop(path, fault, lockstep=True)
    log = read_log(path)
    assert set(log["phase"]) <= {"preflight", "arming", "disarming", "disarmed"}
    assert max(log["m1"].max(), log["m2"].max(), log["m3"].max(), log["m4"].max()) == 0.0
    if kind == "silence":  # the first sample may take a board's boot time to come
        assert summary.faults[0].time > CONFIG.connect_timeout
