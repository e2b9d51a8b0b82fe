"""A hostile rig played by a thread behind a real pty: the protocol of docs/protocol.md, bent where a test says.

Not the virtual rig (no physics, a level rig at rest): a rig written from the document, whose faults are
the ones a broken or hostile rig has (issue 20's hostile trial): a DISARM it does not act on, a boot in
ARMED, a self-DISARM, a declared STATUS period, time stamps and sequence numbers of the test's choosing.
It records every frame the PC sent, with the rig's state when it arrived, so a test judges what the PC
did (the frames), never how long anything took.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
import os
import pickle
import tempfile
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

from runtime.protocol import Arm, Decoder, Disarm, Encoder, Fault, Hello, Message, RigState, Sensor, Status, encode

SAMPLE = 0.01
"""The rig's sample period [s] (the paper rig's)."""
LEVEL = ((0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
"""A level rig at rest: accelerometer [m/s^2], gyro [rad/s]."""


@dataclass(frozen=True)
class Received:
    """A frame the PC sent, the rig's state when it arrived, and the rig's time since it armed [s] (nan before)."""

    message: Message
    state: int
    since_arm: float


@dataclass
class Script:
    """How the rig misbehaves; the defaults are a rig that keeps the protocol (version 2, STATUS every 100 ms)."""

    boot_state: int = RigState.DISARMED  #: the state it boots in (ARMED: a rig someone else armed)
    ignore_disarms: float = 0  #: DISARM frames it does not act on (lost on the wire), math.inf: never disarms
    disarm_after: float = math.inf  #: it disarms itself this long after ARM [s]
    close_after: float = math.inf  #: it closes the pty this long after ARM [s] (the cable pulled)
    status_period_ms: int = 100  #: declared in HELLO, and kept
    stamp: Callable[[int, float], int] = lambda k, since_arm: k * 10_000  #: SENSOR stamp of sample k [us]
    seq: Callable[[int], int] | None = None  #: the seq of the rig's frame n (None: 0, 1, 2, ...)
    hello_overrides: dict[str, object] = field(default_factory=dict)


class ScriptedRig:
    """The rig: ``start()``, point a :class:`runtime.backends.serial_rig.SerialRig` at :attr:`path`, ``stop()``."""

    def __init__(self, script: Script | None = None) -> None:
        self.script = script or Script()
        self.state = self.script.boot_state
        self.received: list[Received] = []
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._decoder = Decoder()
        self._encoder = Encoder()
        self._frames = 0
        self._started = time.monotonic()
        self._armed_at = math.nan
        self._ignored = 0
        self._stop = multiprocessing.get_context("fork").Event()
        self._closed = False
        self._out = tempfile.mktemp(prefix="scripted-rig-", suffix=".pickle")

    def start(self) -> ScriptedRig:
        """Serve in a process of its own (forked: the script's callables go with it), as a rig on its own board is:
        a thread of the test's process was starved by the loop's own work at load 25 (docs/decisions.md, issue 20)."""
        self._process = multiprocessing.get_context("fork").Process(target=self._serve, name="scripted-rig", daemon=True)
        self._process.start()
        os.close(self._master)  # the child's alone now: when it closes it, the PC's port fails, as a pulled cable does
        return self

    def stop(self) -> None:
        """Stop the rig and collect what it received (:attr:`received`) and its last state (:attr:`state`)."""
        self._stop.set()
        self._process.join(timeout=10.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        if os.path.exists(self._out):
            with open(self._out, "rb") as f:
                self.received, self.state = pickle.load(f)
            os.unlink(self._out)
        os.close(self._slave)

    def _serve(self) -> None:
        try:
            self._run()
        finally:
            self._close()
            with open(self._out, "wb") as f:
                pickle.dump((self.received, self.state), f)

    def sent(self, kind: type) -> list[Received]:
        """The frames of one type the PC sent."""
        return [r for r in self.received if isinstance(r.message, kind)]

    # ------------------------------------------------------------------ the rig's loop

    def _run(self) -> None:
        start = self._started = time.monotonic()
        k, status_at = 0, -math.inf
        while not self._stop.is_set() and not self._closed:
            now = time.monotonic() - start
            since_arm = now - self._armed_at
            self._receive(since_arm)
            if since_arm >= self.script.close_after:
                self._close()
                return
            if self.state == RigState.ARMED and since_arm >= self.script.disarm_after:
                self.state = RigState.DISARMED
                self._send(Status(RigState.DISARMED, Fault.NONE))
            if k == 0:
                self._send(self._hello())
            self._send(Sensor(self.script.stamp(k, since_arm) % (1 << 32), *LEVEL))
            if now - status_at >= self.script.status_period_ms * 1e-3 - 1e-3:
                self._send(Status(self.state, Fault.BOOT if self.state == RigState.DISARMED and k == 0 else Fault.NONE))
                status_at = now
            k += 1
            time.sleep(max(0.0, start + k * SAMPLE - time.monotonic()))

    def _hello(self) -> Hello:
        fields: dict[str, object] = dict(version=2, state=self.state, sample_period_us=10_000, watchdog_ms=50,
                                         idle_hold_ms=500, status_period_ms=self.script.status_period_ms, idle=10.0,
                                         name="scripted")  # fmt: skip
        fields.update(self.script.hello_overrides)
        return Hello(**fields)  # type: ignore[arg-type]

    def _receive(self, since_arm: float) -> None:
        data = bytearray()
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                break
            if not chunk:
                break
            data += chunk
        for message in self._decoder.feed(bytes(data)):
            self.received.append(Received(message, self.state, since_arm))
            self._handle(message)

    def _handle(self, message: Message) -> None:
        if isinstance(message, Hello) and message.request:
            self._send(self._hello())
        elif isinstance(message, Arm):
            if self.state == RigState.DISARMED:
                self.state = RigState.ARMED
                self._armed_at = time.monotonic() - self._started
            self._send(Status(self.state, Fault.NONE))
        elif isinstance(message, Disarm):
            if self._ignored < self.script.ignore_disarms:
                self._ignored += 1  # lost on the wire: no answer either
                return
            self.state = RigState.DISARMED
            self._send(Status(RigState.DISARMED, Fault.NONE))

    def _send(self, message: Message) -> None:
        if self._closed:
            return
        if self.script.seq is None:
            frame = self._encoder.encode(message)
        else:
            frame = encode(dataclasses.replace(message, seq=self.script.seq(self._frames) % (1 << 16)))  # type: ignore[type-var]
        self._frames += 1
        with contextlib.suppress(OSError):
            os.write(self._master, frame)

    def _close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)
