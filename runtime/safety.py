"""Safety: the checks that trip a safe stop, and what a safe stop sends (motors to idle, then off).

The loop runs every check on every tick; the first that trips is the run's fault, and the loop then
sends ``min(command, idle)`` to every motor on that same tick and DISARM (motors off) on the next,
so the motors are off within two ticks of detection. The rig's own watchdog (docs/protocol.md §7)
does the same on its side if the commands stop coming.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from runtime.estimator import Attitude
from runtime.mixer import Motors4
from runtime.protocol import Fault as ProtocolFault
from runtime.protocol import Sensor, Status

__all__ = [
    "FAULTS",
    "SEQUENCE_RESETS",
    "Fault",
    "LinkMonitor",
    "SafetyLimits",
    "armed_at_start",
    "bad_sample",
    "failsafe_at_start",
    "idle_commands",
    "may_still_be_armed",
    "outside_envelope",
    "silent",
    "status_silent",
]

FAULTS = (
    "sensor_silence",  # no SENSOR frame for longer than SafetyLimits.silence
    "bad_sample",  # a non-finite or out-of-range IMU sample
    "envelope",  # estimated pitch or roll outside SafetyLimits.envelope
    "crc_errors",  # more than SafetyLimits.link_errors CRC failures within link_window
    "dropped_frames",  # more than SafetyLimits.link_errors frames missing within link_window
    "sequence_resets",  # the rig's sequence numbers reset more than SEQUENCE_RESETS times in the run
    "bad_stamps",  # a SENSOR time stamp that did not advance, or a rate far from the declared one (runtime.stamps)
    "disconnect",  # the link failed (port closed, device gone, write refused)
    "rig_failsafe",  # the rig reported FAILSAFE (its watchdog or its own fault)
    "rig_disarmed",  # the rig reported DISARMED by itself while the motors spun (it restarted, or disarmed itself)
    "rig_failsafe_at_start",  # the rig was in FAILSAFE before this run armed it (an earlier run's, or its own)
    "rig_armed_at_start",  # the rig was ARMED before this run armed it (another program drives it, or its watchdog is broken)
    "status_silence",  # no STATUS for longer than SafetyLimits.status_silence while SENSOR frames came
    "disarm_unconfirmed",  # ARM was sent, and no STATUS DISARMED came within LoopConfig.disarm_timeout of DISARM
    "arm_refused",  # the rig did not confirm ARM in time
    "runaway",  # a response far outside its prediction, or the yaw rate beyond the rig's ceiling (runtime.runaway)
    "spin_check",  # a pulse before the run turned the rig the wrong way, or hardly at all (runtime.spin_check)
    "bad_output",  # a law produced a non-finite command
    "interrupt",  # Ctrl-C
    "exception",  # anything else raised inside a tick
)
"""Fault kinds a run can end with."""

SEQUENCE_RESETS = 1
"""Sequence resets tolerated in one run (docs/protocol.md §5): one restart of the rig."""


@dataclass(frozen=True)
class SafetyLimits:
    """Where a safe stop trips; the defaults are the issue's (50 ms, ±35°) and an MPU-6050's full scale."""

    silence: float = 0.050  #: longest tolerated gap between SENSOR frames [s]
    status_silence: float = 0.5  #: longest tolerated gap between STATUS frames [s] (five of ``status_period``)
    status_period: float = 0.1  #: the rig's STATUS period [s]: §4.5's, or the rig's from HELLO (runtime.rig_constants)
    envelope: float = math.radians(35.0)  #: largest |pitch| and |roll| [rad]
    max_rate: float = math.radians(2000.0)  #: gyro full scale [rad/s]
    max_accel: float = 16.0 * 9.81  #: accelerometer full scale [m/s^2]
    link_errors: int = 5  #: CRC failures, or dropped frames, tolerated within ``link_window``
    link_window: float = 1.0  #: [s]
    idle: float = 10.0  #: lowest command at which the motors still turn [PWM]; §7's, or the rig's own from HELLO
    rig_watchdog: float = 0.050  #: the rig's own command timeout [s]: §7's, or the rig's from HELLO (runtime.rig_constants)
    yaw_rate_ceiling: float = math.radians(120.0)  #: largest |yaw rate| while the motors spin [rad/s] (runtime.runaway)


@dataclass(frozen=True)
class Fault:
    """Why and when a run stopped."""

    kind: str  #: one of :data:`FAULTS`
    tick: int  #: tick of detection
    time: float  #: time of detection [s from the loop's start]
    detail: str  #: in words, with the offending value


def bad_sample(sample: Sensor, limits: SafetyLimits) -> str | None:
    """What is wrong with an IMU sample, or None if it is finite and within full scale."""
    values = (*sample.accel, *sample.gyro, *(sample.attitude or ()))
    if not all(math.isfinite(v) for v in values):
        return f"non-finite sample accel={sample.accel} gyro={sample.gyro} attitude={sample.attitude}"
    if max(abs(v) for v in sample.gyro) > limits.max_rate:
        return f"gyro {sample.gyro} rad/s beyond full scale {limits.max_rate:.1f} rad/s"
    if max(abs(v) for v in sample.accel) > limits.max_accel:
        return f"accelerometer {sample.accel} m/s^2 beyond full scale {limits.max_accel:.1f} m/s^2"
    return None


def outside_envelope(attitude: Attitude, limits: SafetyLimits) -> str | None:
    """Which angle left the envelope, or None."""
    for name, value in (("pitch", attitude.pitch), ("roll", attitude.roll)):
        if abs(value) > limits.envelope:
            return f"{name} {math.degrees(value):.1f} deg outside ±{math.degrees(limits.envelope):.0f} deg"
    return None


def silent(now: float, last_sample: float, limits: SafetyLimits) -> str | None:
    """A complaint if no sample arrived for more than ``limits.silence``; times in s."""
    gap = now - last_sample
    if gap > limits.silence + 1e-9:
        return f"no sensor sample for {gap * 1e3:.1f} ms (limit {limits.silence * 1e3:.0f} ms)"  # 50.4, not "50 (limit 50)"
    return None


def status_silent(last_sample: float, last_status: float, limits: SafetyLimits) -> str | None:
    """A complaint if SENSOR frames went on arriving for more than ``limits.status_silence`` after the last STATUS.

    Times in s: ``last_sample`` is the newest SENSOR's arrival, ``last_status`` the newest STATUS's (or
    the first sample's while there has been none). A rig that stops sending altogether is no concern
    of this check but of :func:`silent`.
    """
    gap = last_sample - last_status
    if gap > limits.status_silence + 1e-9:
        return (f"no STATUS from the rig for {gap * 1e3:.0f} ms while its SENSOR frames arrive "
                f"(limit {limits.status_silence * 1e3:.0f} ms; it must send one every {limits.status_period * 1e3:.0f} ms): "
                "its state is unknown")  # fmt: skip
    return None


def failsafe_at_start(status: Status) -> str:
    """What a rig found in FAILSAFE before ARM means, and what to do (the run's safe stop sends DISARM, which clears it)."""
    fault = getattr(status.fault, "name", status.fault)  # a bare int if unknown
    why = (
        "left so by an earlier run that ended without DISARM (killed, or the cable pulled)"
        if status.fault == ProtocolFault.WATCHDOG
        else "tripped by the rig's own fault"
    )
    return (f"the rig was already in FAILSAFE (fault {fault}) before this run armed it, {why}; "
            "nothing was armed, and DISARM was sent, which clears it: check the rig, then run again")  # fmt: skip


def armed_at_start(status: Status) -> str:
    """What a rig found ARMED before this run armed it means, and what was done (DISARM sent, nothing armed)."""
    fault = getattr(status.fault, "name", status.fault)
    return (f"the rig was already ARMED (fault {fault}) before this run armed it: another program drives it, or it "
            "kept an earlier run's ARM (its watchdog did not trip); nothing was fed or armed, and DISARM was sent: "
            "check the rig, then run again")  # fmt: skip


def may_still_be_armed(limits: SafetyLimits) -> str:
    """What a run that armed the rig and lost the link says of the rig (docs/protocol.md §7)."""
    return (
        f"; the rig may still be armed: no DISARM could be sent, and only its own watchdog "
        f"({limits.rig_watchdog * 1e3:.0f} ms) stops its motors (check the rig before going near it)"
    )


class LinkMonitor:
    """Counts CRC failures and dropped frames over a sliding window (the decoder's totals go in)."""

    def __init__(self, limits: SafetyLimits) -> None:
        self._limits = limits
        self._history: deque[tuple[float, int, int]] = deque()

    def update(self, now: float, crc_errors: int, dropped_frames: int, resets: int = 0) -> tuple[str, str] | None:
        """``(kind, detail)`` if either count grew by more than ``link_errors`` within the window, or the rig's
        sequence numbers were reset more than :data:`SEQUENCE_RESETS` times in the run (a rig restarts once, and says
        so with STATUS BOOT: a rig that "restarts" again and again is replaying or forging frames)."""
        history = self._history
        history.append((now, crc_errors, dropped_frames))
        while history[0][0] < now - self._limits.link_window:
            history.popleft()
        if resets > SEQUENCE_RESETS:
            return "sequence_resets", (f"the rig's sequence numbers jumped back or far ahead {resets} times "
                                       f"(limit {SEQUENCE_RESETS})")  # fmt: skip
        _, crc0, dropped0 = history[0]
        window = f"within {self._limits.link_window:g} s (limit {self._limits.link_errors})"
        if crc_errors - crc0 > self._limits.link_errors:
            return "crc_errors", f"{crc_errors - crc0} CRC failures {window}"
        if dropped_frames - dropped0 > self._limits.link_errors:
            return "dropped_frames", f"{dropped_frames - dropped0} frames dropped {window}"
        return None


def idle_commands(motors: Motors4, limits: SafetyLimits) -> Motors4:
    """The first tick of a safe stop: every motor at ``min(command, idle)``."""
    m1, m2, m3, m4 = (min(m, limits.idle) for m in motors)
    return m1, m2, m3, m4
