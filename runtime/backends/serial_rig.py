"""SerialRig: the rig over a serial line, through pyserial (any port name or URL: /dev/ttyACM0, loop://, socket://).

Reads never block: each :meth:`SerialRig.read` takes whatever bytes have arrived and decodes them
with :class:`runtime.protocol.Decoder`. The port is opened exclusively, so a second program on the
same port is refused rather than sharing the rig's commands.

On opening the port it asks the rig for its HELLO (docs/protocol.md §4.6), re-asking every
:data:`HELLO_RETRY`: a rig that answers states its protocol version and identity (:attr:`SerialRig.hello`),
and one whose version the PC does not serve is refused (:class:`RigRefused`); a rig that sends frames for
:data:`HELLO_WAIT` of its own clock without answering is a version-1 rig, still served (``hello`` None, §10). A rig that
sends nothing at all is waited for up to :data:`CONNECT_WAIT` (a board that resets on open boots
meanwhile, and sends a HELLO at boot), then left to the loop's own connect timeout.
"""

from __future__ import annotations

import contextlib
import select
import time

import serial

from runtime.backends import Command, LinkError, PortError, Reading, RigRefused
from runtime.protocol import PROTOCOL_VERSION, Decoder, Encoder, Hello, Sensor, Status

__all__ = ["CONNECT_WAIT", "HELLO_BACKSTOP", "HELLO_RETRY", "HELLO_WAIT", "SERVED_VERSIONS", "SerialRig"]

HELLO_WAIT = 0.5
"""How long a rig may send frames without answering HELLO before it counts as version 1 [s], by its own SENSOR stamps."""
HELLO_BACKSTOP = 5.0
"""Longest wait for a HELLO answer once frames arrive, by this PC's clock [s]: a rig whose stamps do not advance."""
HELLO_RETRY = 0.1
"""Interval between HELLO requests while waiting for the answer [s]."""
CONNECT_WAIT = 2.0
"""Longest wait for any frame after opening the port, the loop's connect timeout [s]."""
DRAIN_QUIET = 2e-3
"""How long the port must stay empty for the stale bytes before a run to count as drained [s]: a fifth of a period."""
SERVED_VERSIONS = range(1, PROTOCOL_VERSION + 1)
"""The protocol versions the PC serves: 1 (no HELLO) and 2; a HELLO answer with any other (0, or above 2) is refused."""


class SerialRig:
    """A rig on a serial port, behind the :class:`runtime.backends.Backend` interface.

    Parameters
    ----------
    port : a device path or a pyserial URL
    baudrate : line speed [baud]; ignored by USB CDC devices and by URL handlers
    backlog : most bytes the port may hold unsent [B] before the link counts as failed (the rig
        has stopped reading): 1 KiB is 40 MOTORS frames, 0.4 s of commands
    """

    def __init__(self, port: str, baudrate: int = 115200, backlog: int = 1024) -> None:
        self.port = port
        self.baudrate = baudrate
        self.backlog = backlog
        self._serial: serial.SerialBase | None = None
        self._decoder = Decoder()
        self._encoder = Encoder()
        self._pending = b""  # bytes received by align(), for the next read()
        self.hello: Hello | None = None
        """The rig's HELLO answer, or None for a version-1 rig or a silent one (set by :meth:`open`)."""
        self.heard = False
        """Whether any valid frame arrived while :meth:`open` asked for HELLO: False is a silent rig, not a version-1 one."""

    def open(self) -> None:
        """Open the port exclusively and drop what it buffered; :class:`PortError` names the port and why it failed.

        A port already open is left as it is, so a caller can open it before handing the rig to the
        loop (which opens it again): `tune deploy` knows the port works before it touches a log.
        """
        if self._serial is not None:
            return
        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=0, write_timeout=None, exclusive=True)
            # frames the rig sent before anyone listened are stale, and their sequence numbers would
            # count everything since as dropped
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortError(self.port, _reason(exc)) from None
        try:
            self.hello = self._handshake()
        except LinkError as exc:
            self.close()
            raise PortError(self.port, str(exc)) from None
        if self.hello is not None and self.hello.version not in SERVED_VERSIONS:
            version = self.hello.version
            self.close()
            raise RigRefused(self.port, f"the rig answers HELLO with protocol version {version}; this PC serves versions "
                             f"{SERVED_VERSIONS[0]} (no HELLO) to {SERVED_VERSIONS[-1]} (docs/protocol.md §10)")  # fmt: skip

    def _handshake(self) -> Hello | None:
        """Ask for the rig's HELLO until it answers, or it has talked for HELLO_WAIT without one (version 1).

        The wait is judged on the rig's own clock, the time stamps of the SENSOR frames heard since the first: a
        rig answers a request in the period it reads it, before the frames it sends after, so 0.5 s of its stamps
        without an answer means it did not answer, however long this process itself was held up between reads (a
        loaded machine: the answer is then in what has arrived, read before anything is judged). A rig whose stamps
        do not advance is given up on after :data:`HELLO_BACKSTOP` of this PC's time.
        """
        opened = time.monotonic()
        heard: float | None = None  # when the first frame arrived
        first_stamp: int | None = None  # the rig's clock at the first SENSOR frame heard [us]
        waited = 0.0  # the rig's time since then [s]
        asked: float | None = None
        while True:
            now = time.monotonic()  # everything that arrived by now is read before the wait is judged
            if asked is None or now - asked >= HELLO_RETRY:
                self.send(Hello())
                asked = now
            for message in self._decoder.feed(self._receive()):
                heard = now if heard is None else heard
                self.heard = True
                if isinstance(message, Hello) and not message.request:
                    return message
                if isinstance(message, Sensor):
                    first_stamp = message.timestamp_us if first_stamp is None else first_stamp
                    waited = ((message.timestamp_us - first_stamp) % (1 << 32)) * 1e-6
            if heard is None and now - opened >= CONNECT_WAIT:
                return None
            if heard is not None and (waited >= HELLO_WAIT or now - heard >= HELLO_BACKSTOP):
                return None
            time.sleep(0.005)

    def align(self, timeout: float) -> bool:
        """Return as soon as the rig sends anything after what has arrived so far (False: nothing within ``timeout`` [s]).

        The rig writes only at its sample instants (its SENSOR frame, and STATUS or answers with it), so
        the arrival of new bytes marks one: the loop times its ticks from it (:meth:`runtime.loop.Loop.run`).
        What had arrived before is dropped, with the sequence check (frames the port could not hold while nobody
        read are not the link's loss); the new bytes are kept for the next :meth:`read`.
        """
        port = self._port()
        # what arrived between the handshake and the run is stale, and the frames the port could not hold meanwhile
        # (a loaded machine: a second or more) are no loss of the link's: the run starts its sequence check afresh.
        # A pty holds more than one read returns (the kernel refills its line buffer from the queue behind it after
        # each read), so it is read until it stays empty for DRAIN_QUIET: one read left stale frames and their gap
        # behind (73 frames "dropped" at tick 2 at load 30)
        self._drain()
        self._decoder = Decoder()
        self._pending = b""
        give_up = time.monotonic() + timeout
        fileno = getattr(port, "fileno", None)
        while time.monotonic() < give_up:
            if fileno is not None:  # a device or a pty: wait in select, woken by the first byte
                with contextlib.suppress(OSError, ValueError, serial.SerialException):
                    select.select([fileno()], [], [], max(0.0, give_up - time.monotonic()))
            else:  # a URL handler (loop://, socket://): poll
                time.sleep(2e-4)
            data = self._receive()
            if data:
                self._pending += data
                return True
        return False

    def _drain(self, longest: float = 0.5) -> None:
        """Read and drop until nothing arrives for :data:`DRAIN_QUIET` (at most ``longest`` [s]: a rig that never pauses)."""
        give_up = time.monotonic() + longest
        quiet_since = time.monotonic()
        while time.monotonic() < give_up:
            if self._receive():
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since >= DRAIN_QUIET:
                return
            time.sleep(5e-4)

    def read(self) -> Reading:
        """Decode every byte received since the last call; :class:`LinkError` if the port failed."""
        data, self._pending = self._pending + self._receive(), b""
        messages = self._decoder.feed(data)
        samples = tuple(m for m in messages if isinstance(m, Sensor))
        statuses = tuple(m for m in messages if isinstance(m, Status))
        newest = statuses[-1] if statuses else None
        decoder = self._decoder
        return Reading(samples, newest, decoder.crc_errors, decoder.dropped_frames, decoder.sequence_resets, statuses)

    def _receive(self) -> bytes:
        port = self._port()
        try:
            # read(1) on an empty port returns b"" at once (timeout 0), but on a port that hung up
            # it raises, which in_waiting alone would never show.
            data = port.read(max(1, port.in_waiting))
            if data:
                data += port.read(port.in_waiting)
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"{self.port}: read failed ({_reason(exc)})") from None
        return bytes(data)

    def send(self, command: Command) -> None:
        """Frame and write one message; :class:`LinkError` if the port failed or the rig stopped reading.

        The write itself blocks (pyserial's write timeout fires on any scheduling delay of the
        writer, even when the bytes went out), so the backlog is checked first: a port with room
        takes a frame at once.
        """
        port = self._port()
        try:
            unsent = _unsent(port)
            if unsent > self.backlog:
                raise LinkError(f"{self.port}: the rig is not reading ({unsent} bytes unsent)")
            port.write(self._encoder.encode(command))
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"{self.port}: write failed ({_reason(exc)})") from None

    def close(self) -> None:
        """Close the port (errors of a port already gone are ignored)."""
        if self._serial is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._serial.close()
            self._serial = None

    def _port(self) -> serial.SerialBase:
        if self._serial is None:
            raise LinkError(f"{self.port}: not open")
        return self._serial


def _unsent(port: serial.SerialBase) -> int:
    """Bytes written but not yet sent, where the port can tell (a pty or socket:// cannot: 0)."""
    try:
        return int(port.out_waiting)
    except (AttributeError, NotImplementedError):
        return 0


def _reason(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text.splitlines()[0]
