"""The virtual rig: the rig's firmware (docs/protocol.md) played on the nonlinear simulator behind a pseudo-terminal.

It opens a pty, and anything that speaks serial (pyserial, the runtime's :class:`SerialRig`) can open
the slave path as if it were the rig's USB port. Every sample period, in real time, it:

1. reads and acts on the PC's frames (ARM, DISARM, MOTORS, HEARTBEAT, §7 of the protocol; HELLO, §4.6:
   it speaks version 2, or the ``version`` it is given: 1 ignores HELLO as a version-1 rig does);
2. runs its watchdog: armed and no MOTORS or HEARTBEAT for more than 50 ms: FAILSAFE, every motor
   to min(command, idle) at once, off after 0.5 s;
3. sends a SENSOR frame of the simulated IMU at this instant (and a STATUS when 100 ms have passed by its
   own clock since the last one, so a period it was not scheduled for does not skip one);
4. steps the simulator one period with the motor commands latched now. A command computed from
   the sample of tick k arrives before tick k + 1 and acts from then on: one sample of delay, the
   paper rig's ``delay = 1``; a rig file with a longer delay adds the rest as a queue.

Faults can be injected, each at a time after the rig was armed (:class:`Injection`): corrupted
bytes, dropped frames, a stall, a disconnect, a NaN sample, a push that tips the rig, or the periodic
STATUS stopped. And the rig can be built wrong (:data:`MISBUILT`): its motors spinning the other way
(``spin_reversed``: raising the pair 1, 3 yaws it negative), which the PC's spin check (:mod:`runtime.spin_check`)
must refuse and its runaway check (:mod:`runtime.runaway`) must stop; or its IMU board turned 180° about z
(``imu_rotated``: pitch and roll read with the wrong sign), which the spin check must refuse on those axes.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import tty
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from plant.rig import Rig
from plant.simulator import ImuNoise, SimParams, advance, attitude, imu, rest_state, sim_params
from runtime.clock import RealtimeClock, next_tick
from runtime.mixer import HOVER_PWM, Motors4, clamp
from runtime.protocol import (
    WATCHDOG_TIMEOUT,
    Arm,
    Decoder,
    Disarm,
    Encoder,
    Fault,
    Heartbeat,
    Hello,
    Message,
    Motors,
    RigState,
    Sensor,
    Status,
)

__all__ = ["FAILSAFE_IDLE_TIME", "INJECTIONS", "MISBUILT", "NAME", "STATUS_PERIOD", "Injection", "VirtualRig", "parse_injection"]

NAME = "virtual-rig"
"""The identity the virtual rig states in HELLO."""

INJECTIONS = {
    "corrupt": "flip a byte in every other frame of the next 50 sent, some 0.5 s of them (CRC failures)",
    "drop": "send only every other SENSOR frame from then on (dropped frames)",
    "stall": "stop sending and acting on frames from then on (a hung rig)",
    "disconnect": "close the pseudo-terminal (the cable pulled); the rig runs on until its watchdog stops the motors",
    "nan": "send one SENSOR frame with a NaN gyro rate",
    "push": "a pitch torque of 2 N m for 0.5 s (the rig knocked beyond its envelope)",
    "nostatus": "stop the periodic STATUS from then on (SENSOR frames go on; a change of state is still reported)",
}
"""Fault kinds and what each does."""

MISBUILT = {
    "spin-reversed": "every motor spins the other way from docs/protocol.md §4: raising the pair 1, 3 yaws the rig negative",
    "imu-rotated": "the IMU board mounted turned 180 deg about its z axis: its x and y read the other way, so pitch and "
    "roll are measured with the wrong sign",
}
"""Faults of the rig's build, there from boot (no time), and what each does."""

STATUS_PERIOD = 0.1
"""The longest interval between STATUS frames [s] (protocol §4.5), by the rig's own clock."""

FAILSAFE_IDLE_TIME = 0.5
"""How long a tripped rig holds its motors at idle before switching them off [s] (protocol §7)."""

_OFF: Motors4 = (0.0, 0.0, 0.0, 0.0)
_CORRUPT_FRAMES = 50  # counted, not timed: a period the machine did not schedule corrupts nothing less
_PUSH = (2.0, 0.5)  # N m, s


@dataclass(frozen=True)
class Injection:
    """A fault to inject ``at`` seconds after the rig was armed."""

    kind: str  #: one of :data:`INJECTIONS`
    at: float  #: [s after ARM]


def parse_injection(text: str) -> Injection:
    """``"KIND@SECONDS"``, e.g. ``"nan@2.5"``; ValueError naming what is wrong."""
    kind, sep, at = text.partition("@")
    if kind not in INJECTIONS or not sep:
        raise ValueError(f"{text!r}: expected KIND@SECONDS with KIND one of {', '.join(INJECTIONS)}, or {', '.join(MISBUILT)}")
    try:
        seconds = float(at)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds >= 0.0):
        raise ValueError(f"{text!r}: expected a time >= 0 s after '@'")
    return Injection(kind, seconds)


class VirtualRig:
    """A simulated rig on a pseudo-terminal; :attr:`path` is the port to open.

    Parameters
    ----------
    rig : the rig to simulate (its nominal models, actuators, sample time and delay)
    noise : IMU noise, or None
    seed : seed of the noise
    watchdog : the rig's command timeout [s]
    idle : the rig's idle command [PWM]
    injections : faults to inject
    send_attitude : send the true attitude as the rig's own estimate
    params : simulator parameters (default :func:`plant.simulator.sim_params` of ``rig``)
    version : the protocol version it speaks: 2 answers HELLO; 1 ignores it (a version-1 rig); any other
        answers HELLO with that number (a rig newer than the PC, or a broken one: 0)
    spin_reversed : every motor spins the other way (:data:`MISBUILT`): the yaw torque has the opposite sign
    imu_rotated : the IMU turned 180 deg about z (:data:`MISBUILT`): accelerometer and gyro x and y negated
    """

    def __init__(
        self,
        rig: Rig,
        *,
        noise: ImuNoise | None = None,
        seed: int = 0,
        watchdog: float = WATCHDOG_TIMEOUT,
        idle: float = 10.0,
        injections: tuple[Injection, ...] = (),
        send_attitude: bool = False,
        params: SimParams | None = None,
        version: int = 2,
        spin_reversed: bool = False,
        imu_rotated: bool = False,
    ) -> None:
        self.version = version
        self.params = params if params is not None else sim_params(rig, hover=HOVER_PWM)
        if spin_reversed:  # each reaction torque the other way: the yaw torque per PWM of yaw command changes sign
            self.params = replace(self.params, torque_gain=-self.params.torque_gain)
        self.sample_time = rig.sample_time
        self.watchdog = watchdog
        self.idle = idle
        self.injections = injections
        self.state = rest_state(self.params)
        self.rig_state = RigState.DISARMED
        self.fault = Fault.BOOT
        self.outputs: Motors4 = _OFF
        self._command: Motors4 = _OFF
        self._queue: deque[Motors4] = deque([_OFF] * max(0, rig.delay - 1))
        self._applied: Motors4 = _OFF
        self._served: int | None = None
        self._status_at = -math.inf  # when the last STATUS was sent, by the rig's clock
        self.imu_rotated = imu_rotated
        self.longest_gap = 0.0
        """The longest interval between two periods this rig was scheduled for [s] (a test judges only what ran)."""
        self.longest_contact_gap = 0.0
        """The same, from the first frame the PC sent on: what a run could have seen (not the hold-ups before it) [s]."""
        self._contact = False
        self.peak_yaw_rate = 0.0
        """The largest |yaw rate| the simulated rig has turned at, at its sample instants [rad/s]."""
        self.peak_tilt_armed = 0.0
        """The largest |pitch| or |roll| the simulated rig reached while armed, at its sample instants [rad]."""
        self._noise = noise
        self._rng = np.random.default_rng(seed)
        self._send_attitude = send_attitude
        self._decoder = Decoder()
        self._encoder = Encoder()
        self._clock = RealtimeClock()
        self._last_feed = 0.0
        self._armed_at = math.nan
        self._tripped_at = math.nan
        self._since_arm = math.nan
        self._fired: set[Injection] = set()
        self._written = 0
        self._corrupt_left = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: a byte pipe like a USB CDC port
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.closed = False

    def record(self) -> dict[str, object]:
        """What the rig did, for a report (`tune virtual-rig --report`): hold-ups [s], peaks [rad/s, rad], its state now."""
        return {"longest_gap": self.longest_gap, "longest_contact_gap": self.longest_contact_gap,
                "peak_yaw_rate": self.peak_yaw_rate, "peak_tilt_armed": self.peak_tilt_armed,
                "state": self.rig_state.name, "fault": self.fault.name, "outputs": list(self.outputs)}  # fmt: skip

    # ------------------------------------------------------------------ running

    def run(self, duration: float | None = None) -> None:
        """Serve in real time until :meth:`stop`, ``duration`` [s], or an injected disconnect."""
        tick = 0
        start = self._clock.now()
        while not self._stop.is_set() and not (self.closed and self.outputs == _OFF):
            self._clock.sleep_until(start + tick * self.sample_time)
            now = self._clock.now()
            if duration is not None and now - start >= duration:
                break
            self._serve(now, tick)
            tick, _ = next_tick(tick, self._clock.now() - start, self.sample_time)
        self.close()

    def start(self) -> VirtualRig:
        """Run in a background thread (for tests); returns self."""
        self._thread = threading.Thread(target=self.run, name="virtual-rig", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout: float) -> None:
        """Wait up to ``timeout`` [s] for the background thread to end by itself (after a disconnect)."""
        if self._thread is not None:
            self._thread.join(timeout)

    def stop(self) -> None:
        """Stop the background thread and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.close()

    def close(self) -> None:
        """Close the pseudo-terminal: the other side sees the port vanish."""
        if not self.closed:
            self.closed = True
            os.close(self._master)
            os.close(self._slave)

    # ------------------------------------------------------------------ one period

    def _serve(self, now: float, tick: int) -> None:
        # the motors ran with the commands latched last time for every period since (more than one
        # if this process was held up: the physics keeps to real time)
        periods = tick - self._served if self._served is not None else 0
        self.longest_gap = max(self.longest_gap, periods * self.sample_time)
        if self._contact:
            self.longest_contact_gap = max(self.longest_contact_gap, periods * self.sample_time)
        armed = self.rig_state == RigState.ARMED
        if periods:
            self.state = advance(self.state, np.asarray(self._applied), self.params, periods * self.sample_time)
            self.peak_yaw_rate = max(self.peak_yaw_rate, abs(float(self.state[5])))
            if armed:
                self.peak_tilt_armed = max(self.peak_tilt_armed, abs(float(self.state[0])), abs(float(self.state[1])))
        self._served = tick
        self._since_arm = now - self._armed_at
        if self._active("disconnect"):
            self.close()
        stalled = self._active("stall")
        for message in self._receive():
            if not stalled:
                self._handle(message, now)
        self._run_watchdog(now)
        self._apply_push()
        if self._once("corrupt"):
            self._corrupt_left = _CORRUPT_FRAMES
        if not stalled and not self.closed:
            if tick == 0:
                self._hello()  # one at boot
            self._send_sample(tick)
            if now - self._status_at >= STATUS_PERIOD - 1e-3 and not self._active("nostatus"):
                self._report()
        self._queue.append(self.outputs)
        self._applied = self._queue.popleft()

    def _receive(self) -> list[Message]:
        if self.closed:
            return []
        data = bytearray()
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except OSError:  # nothing to read (EAGAIN), or nobody has opened the other side yet
                break
            if not chunk:
                break
            data += chunk
        return self._decoder.feed(bytes(data))

    def _handle(self, message: Message, now: float) -> None:
        self._contact = True
        if isinstance(message, Arm):
            if self.rig_state == RigState.DISARMED:
                self._enter(RigState.ARMED, Fault.NONE)
                self._command, self.outputs = _OFF, _OFF
                self._armed_at = self._last_feed = now
            self._report()
        elif isinstance(message, Disarm):
            self._enter(RigState.DISARMED, Fault.NONE)
            self._command, self.outputs = _OFF, _OFF
            self._report()
        elif isinstance(message, Motors):
            if self.rig_state != RigState.ARMED:
                return  # ignored, never stored for later
            self._last_feed = now
            if not all(math.isfinite(m) for m in message.commands):
                self._trip(Fault.BAD_COMMAND, now)
                return
            self._command = clamp(message.commands)
            self.outputs = self._command
        elif isinstance(message, Heartbeat):
            self._last_feed = now
            self._send(Heartbeat(message.counter))
        elif isinstance(message, Hello) and message.request:
            self._hello()

    def _hello(self) -> None:
        if self.version == 1:
            return  # a reserved type to a version-1 rig: ignored
        ms = round(self.watchdog * 1e3), round(FAILSAFE_IDLE_TIME * 1e3), round(STATUS_PERIOD * 1e3)
        self._send(Hello(self.version, self.rig_state, self.fault, self._send_attitude, round(self.sample_time * 1e6),
                         *ms, self.idle, NAME))  # fmt: skip

    def _run_watchdog(self, now: float) -> None:
        if self.rig_state == RigState.ARMED and now - self._last_feed > self.watchdog:
            self._trip(Fault.WATCHDOG, now)
        if self.rig_state == RigState.FAILSAFE and now - self._tripped_at >= FAILSAFE_IDLE_TIME:
            self.outputs = _OFF

    def _trip(self, fault: Fault, now: float) -> None:
        self._enter(RigState.FAILSAFE, fault)
        self._tripped_at = now
        # the command the motors are driven with now, not one stored and not yet applied (protocol §7)
        m1, m2, m3, m4 = (min(m, self.idle) for m in self._applied)
        self.outputs = (m1, m2, m3, m4)
        self._report()

    def _enter(self, state: RigState, fault: Fault) -> None:
        self.rig_state, self.fault = state, fault

    def _report(self) -> None:
        self._status_at = self._clock.now()
        self._send(Status(self.rig_state, self.fault, self._decoder.crc_errors % (1 << 16)))

    # ------------------------------------------------------------------ injections and output

    def _active(self, kind: str) -> bool:
        """An injection of ``kind`` has started (NaN before the rig was first armed: never)."""
        return any(i.kind == kind and self._since_arm >= i.at for i in self.injections)

    def _within(self, kind: str, length: float) -> bool:
        return any(i.kind == kind and i.at <= self._since_arm < i.at + length for i in self.injections)

    def _once(self, kind: str) -> bool:
        """True on the first period at or after each injection of ``kind``."""
        due = {i for i in self.injections if i.kind == kind and self._since_arm >= i.at} - self._fired
        self._fired |= due
        return bool(due)

    def _apply_push(self) -> None:
        torque = _PUSH[0] if self._within("push", _PUSH[1]) else 0.0
        if torque != self.params.disturbance_pitch:
            self.params = replace(self.params, disturbance_pitch=torque)

    def _send_sample(self, tick: int) -> None:
        accel, gyro = imu(self.state, self.params, self._noise, self._rng)
        ax, ay, az = (float(v) for v in accel)
        gx, gy, gz = (float(v) for v in gyro)
        if self.imu_rotated:  # the board turned about z: its x and y axes point the other way
            ax, ay, gx, gy = -ax, -ay, -gx, -gy
        if self._once("nan"):
            gy = math.nan
        truth = None
        if self._send_attitude:
            roll, pitch, yaw = (float(v) for v in attitude(self.state))
            truth = (-roll, -pitch, yaw) if self.imu_rotated else (roll, pitch, yaw)  # its estimate, from its board
        stamp = round(tick * self.sample_time * 1e6) % (1 << 32)
        frame = self._encoder.encode(Sensor(stamp, (ax, ay, az), (gx, gy, gz), truth))
        if self._active("drop") and tick % 2:
            return  # the frame's sequence number is spent: the PC sees it missing
        self._write(frame)

    def _send(self, message: Message) -> None:
        self._write(self._encoder.encode(message))

    def _write(self, frame: bytes) -> None:
        if self._active("stall"):
            return  # a hung rig sends nothing, not even the STATUS of its own watchdog's trip
        self._written += 1
        corrupt = self._corrupt_left > 0 and self._corrupt_left % 2 == 0
        self._corrupt_left = max(0, self._corrupt_left - 1)
        if corrupt:
            corrupted = bytearray(frame)
            corrupted[len(frame) // 2] ^= 0xFF
            frame = bytes(corrupted)
        # nobody reading and the pty buffer full: the bytes are lost, as on a real line
        with contextlib.suppress(OSError):
            os.write(self._master, frame)
