"""The wire protocol between the PC runtime and the rig's microcontroller (framed binary, CRC-16).

Every frame on the serial line, in both directions, is::

    offset  size  field
    0       2     sync            0xA5 0x5A
    2       1     type            message type (MessageType)
    3       2     seq             uint16 LE, +1 per frame sent by this side, wraps 65535 -> 0
    5       1     length          payload length N in bytes, 0..MAX_PAYLOAD
    6       N     payload         little-endian, IEEE-754 float32 for reals
    6+N     2     crc             uint16 LE, CRC-16/CCITT-FALSE over bytes 2 .. 5+N

CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final xor; its
check value for ``b"123456789"`` is 0x29B1. ``docs/protocol.md`` is the full specification (payload
layouts, arming and the 50 ms watchdog, test vectors) from which the rig firmware is written.

This module is pure Python and ``struct``: it runs inside the 100 Hz loop and in the virtual rig.

Example
-------
>>> frame = encode(Heartbeat(counter=7, seq=3))
>>> frame.hex(" ")
'a5 5a 05 03 00 04 07 00 00 00 29 79'
>>> Decoder().feed(b"\\x00garbage" + frame)
[Heartbeat(counter=7, seq=3)]
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, TypeAlias

__all__ = [
    "CRC_SIZE",
    "HEADER_SIZE",
    "MAX_FRAME_SIZE",
    "MAX_PAYLOAD",
    "PROTOCOL_VERSION",
    "PWM_MAX",
    "PWM_MIN",
    "SYNC",
    "WATCHDOG_TIMEOUT",
    "Arm",
    "Decoder",
    "Disarm",
    "Encoder",
    "Fault",
    "Heartbeat",
    "Hello",
    "Message",
    "MessageType",
    "Motors",
    "RigState",
    "Sensor",
    "Status",
    "crc16",
    "encode",
]

PROTOCOL_VERSION = 2
"""The version of docs/protocol.md this module speaks (a rig states its own in :class:`Hello`)."""

SYNC = b"\xa5\x5a"
HEADER_SIZE = 6
CRC_SIZE = 2
MAX_PAYLOAD = 64
MAX_FRAME_SIZE = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE
PWM_MIN = 0.0
PWM_MAX = 180.0
WATCHDOG_TIMEOUT = 0.050  # s; the rig stops the motors after this long without MOTORS/HEARTBEAT

_HEADER = struct.Struct("<2sBHB")
_CRC = struct.Struct("<H")
_SEQ_MODULO = 1 << 16


def _crc16_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC16_TABLE = _crc16_table()


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of `data` (poly 0x1021, init 0xFFFF, not reflected, no final xor).

    Parameters
    ----------
    data : bytes-like
        The bytes covered: a frame's type, seq, length and payload fields.

    Returns
    -------
    int
        The CRC, 0..0xFFFF.

    Examples
    --------
    >>> hex(crc16(b"123456789"))
    '0x29b1'
    """
    crc = 0xFFFF
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ _CRC16_TABLE[(crc >> 8) ^ byte]
    return crc


class MessageType(IntEnum):
    """The type byte of a frame."""

    SENSOR = 0x01
    MOTORS = 0x02
    ARM = 0x03
    DISARM = 0x04
    HEARTBEAT = 0x05
    STATUS = 0x06
    HELLO = 0x07


class RigState(IntEnum):
    """What the rig's motors are allowed to do, as reported in :class:`Status`."""

    DISARMED = 0  #: motors off; MOTORS frames are ignored
    ARMED = 1  #: motors follow the latest MOTORS frame
    FAILSAFE = 2  #: watchdog or fault tripped: motors idle, then off, until DISARM


class Fault(IntEnum):
    """Why the rig is in its current state, as reported in :class:`Status`."""

    NONE = 0
    WATCHDOG = 1  #: no MOTORS or HEARTBEAT for more than WATCHDOG_TIMEOUT while armed
    IMU = 2  #: the IMU could not be read
    BAD_COMMAND = 3  #: a MOTORS frame held a non-finite command
    BOOT = 4  #: the rig has just (re)started


def _pack(fmt: str, *values: object) -> bytes:
    try:
        return struct.pack(fmt, *values)
    except (struct.error, OverflowError) as exc:
        raise ValueError(f"cannot encode {values!r} as {fmt!r}: {exc}") from exc


def _enum_or_int(enum: type[IntEnum], value: int) -> int:
    """The enum member for `value`, or the bare int for a code this version does not know."""
    try:
        return enum(value)
    except ValueError:
        return value


Vector3: TypeAlias = tuple[float, float, float]


@dataclass(frozen=True)
class Sensor:
    """One IMU sample, rig -> PC, sent every sample period (10 ms at 100 Hz).

    Axes are body FRD (x forward, y right, z down), right-handed.

    Attributes
    ----------
    timestamp_us : int
        Rig clock when the sample was taken [us], uint32, wraps after 2**32 us (71.6 min).
    accel : tuple of 3 float
        Specific force along x, y, z [m/s^2]; at rest and level it reads (0, 0, -9.81).
    gyro : tuple of 3 float
        Angular rate about x, y, z [rad/s]: roll rate, pitch rate, yaw rate.
    attitude : tuple of 3 float or None
        Roll, pitch, yaw estimated on the rig [rad], or None when the rig sends raw data only.
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.SENSOR
    _RAW: ClassVar[struct.Struct] = struct.Struct("<I3f3f")
    _FULL: ClassVar[struct.Struct] = struct.Struct("<I3f3f3f")

    timestamp_us: int
    accel: Vector3
    gyro: Vector3
    attitude: Vector3 | None = None
    seq: int = 0

    def payload(self) -> bytes:
        """The payload bytes (28 without attitude, 40 with)."""
        if self.attitude is None:
            return _pack(self._RAW.format, self.timestamp_us, *self.accel, *self.gyro)
        return _pack(self._FULL.format, self.timestamp_us, *self.accel, *self.gyro, *self.attitude)

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Sensor | None:
        """Parse a payload, or None if its length fits neither layout."""
        if len(payload) == cls._RAW.size:
            t, ax, ay, az, gx, gy, gz = cls._RAW.unpack(payload)
            return cls(t, (ax, ay, az), (gx, gy, gz), None, seq)
        if len(payload) == cls._FULL.size:
            t, ax, ay, az, gx, gy, gz, roll, pitch, yaw = cls._FULL.unpack(payload)
            return cls(t, (ax, ay, az), (gx, gy, gz), (roll, pitch, yaw), seq)
        return None


@dataclass(frozen=True)
class Motors:
    """Motor commands, PC -> rig, sent every control period while armed.

    Attributes
    ----------
    commands : tuple of 4 float
        Commands to motors 1..4 [servo PWM, 0..180]; motor 1 front right, 2 front left,
        3 rear left, 4 rear right (paper Fig. 2).
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.MOTORS
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<4f")

    commands: tuple[float, float, float, float]
    seq: int = 0

    def payload(self) -> bytes:
        """The 16 payload bytes; raises ValueError for a command that is not finite and in 0..180."""
        for value in self.commands:
            if not (math.isfinite(value) and PWM_MIN <= value <= PWM_MAX):
                raise ValueError(f"motor command {value!r} is outside {PWM_MIN}..{PWM_MAX} PWM")
        return _pack(self._LAYOUT.format, *self.commands)

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Motors | None:
        """Parse a payload, or None if its length is wrong."""
        if len(payload) != cls._LAYOUT.size:
            return None
        m1, m2, m3, m4 = cls._LAYOUT.unpack(payload)
        return cls((m1, m2, m3, m4), seq)


@dataclass(frozen=True)
class Arm:
    """Allow the motors to spin, PC -> rig; empty payload. The rig answers with :class:`Status`.

    Attributes
    ----------
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.ARM

    seq: int = 0

    def payload(self) -> bytes:
        """The (empty) payload."""
        return b""

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Arm | None:
        """Parse a payload, or None if it is not empty."""
        return cls(seq) if not payload else None


@dataclass(frozen=True)
class Disarm:
    """Stop the motors now, PC -> rig; empty payload. The rig answers with :class:`Status`.

    Attributes
    ----------
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.DISARM

    seq: int = 0

    def payload(self) -> bytes:
        """The (empty) payload."""
        return b""

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Disarm | None:
        """Parse a payload, or None if it is not empty."""
        return cls(seq) if not payload else None


@dataclass(frozen=True)
class Heartbeat:
    """Link keep-alive, both ways: the PC sends its counter, the rig echoes it back at once.

    Attributes
    ----------
    counter : int
        Free-running counter of the PC's heartbeats [-], uint32, wraps; echoed unchanged by the
        rig, so the PC can measure the round-trip time.
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.HEARTBEAT
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<I")

    counter: int
    seq: int = 0

    def payload(self) -> bytes:
        """The 4 payload bytes."""
        return _pack(self._LAYOUT.format, self.counter)

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Heartbeat | None:
        """Parse a payload, or None if its length is wrong."""
        if len(payload) != cls._LAYOUT.size:
            return None
        (counter,) = cls._LAYOUT.unpack(payload)
        return cls(counter, seq)


@dataclass(frozen=True)
class Status:
    """Rig state, rig -> PC: on every state change (the ARM/DISARM/safe-stop acknowledgement)
    and at least every 100 ms.

    Attributes
    ----------
    state : int
        A :class:`RigState` value (a bare int if this version does not know the code).
    fault : int
        A :class:`Fault` value, the reason for the state (a bare int if unknown).
    rx_crc_errors : int
        Frames the rig has rejected for a bad CRC since boot [-], uint16, wraps.
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.STATUS
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBH")

    state: int
    fault: int = Fault.NONE
    rx_crc_errors: int = 0
    seq: int = 0

    def payload(self) -> bytes:
        """The 4 payload bytes."""
        return _pack(self._LAYOUT.format, self.state, self.fault, self.rx_crc_errors)

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Status | None:
        """Parse a payload, or None if its length is wrong."""
        if len(payload) != cls._LAYOUT.size:
            return None
        state, fault, rx_crc_errors = cls._LAYOUT.unpack(payload)
        return cls(_enum_or_int(RigState, state), _enum_or_int(Fault, fault), rx_crc_errors, seq)


@dataclass(frozen=True)
class Hello:
    """Protocol version and rig identity (version 2): empty from the PC (a request), 28 bytes from the rig.

    The rig answers every request at once, in any state, and also sends one at boot.

    Attributes
    ----------
    version : int or None
        The protocol version the rig speaks; None in the PC's request (an empty payload). A rig's
        answer is told from a request by its payload alone, so an answer saying version 0 is an
        answer (which the PC refuses, docs/protocol.md §10), never mistaken for a request.
    state, fault : int
        The rig's :class:`RigState` and :class:`Fault` when it answered.
    attitude : bool
        Whether the rig's SENSOR frames carry its attitude (40 bytes).
    sample_period_us : int
        The rig's SENSOR period [us].
    watchdog_ms, idle_hold_ms, status_period_ms : int
        The rig's command timeout, FAILSAFE idle hold and longest STATUS interval [ms].
    idle : float
        The rig's idle command [servo PWM].
    name : str
        Rig identity, ASCII, at most 12 characters.
    seq : int
        Frame sequence number, uint16.
    """

    TYPE: ClassVar[MessageType] = MessageType.HELLO
    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<BBBBHHHHf12s")

    version: int | None = None
    state: int = RigState.DISARMED
    fault: int = Fault.NONE
    attitude: bool = False
    sample_period_us: int = 0
    watchdog_ms: int = 0
    idle_hold_ms: int = 0
    status_period_ms: int = 0
    idle: float = 0.0
    name: str = ""
    seq: int = 0

    @property
    def request(self) -> bool:
        """Whether this is the PC's request (empty payload) rather than a rig's answer."""
        return self.version is None

    def payload(self) -> bytes:
        """Empty for a request, else the 28 payload bytes."""
        if self.version is None:
            return b""
        name = self.name.encode("ascii", "replace")
        if len(name) > 12:
            raise ValueError(f"rig name {self.name!r} is longer than 12 characters")
        fields = (self.state, self.fault, int(self.attitude), self.sample_period_us, self.watchdog_ms)
        return _pack(self._LAYOUT.format, self.version, *fields, self.idle_hold_ms, self.status_period_ms, self.idle, name)

    @classmethod
    def from_payload(cls, payload: bytes, seq: int) -> Hello | None:
        """Parse a payload (empty: a request), or None if its length is wrong."""
        if not payload:
            return cls(seq=seq)
        if len(payload) != cls._LAYOUT.size:
            return None
        version, state, fault, flags, period, watchdog, hold, status, idle, name = cls._LAYOUT.unpack(payload)
        text = name.rstrip(b"\0").decode("ascii", "replace")
        return cls(version, _enum_or_int(RigState, state), _enum_or_int(Fault, fault), bool(flags & 1), period,
                   watchdog, hold, status, idle, text, seq)  # fmt: skip


Message: TypeAlias = Sensor | Motors | Arm | Disarm | Heartbeat | Status | Hello

_MESSAGE_CLASSES: dict[int, type[Message]] = {cls.TYPE: cls for cls in (Sensor, Motors, Arm, Disarm, Heartbeat, Status, Hello)}


def encode(msg: Message) -> bytes:
    """The complete frame for `msg`, with its own ``msg.seq`` as the sequence number.

    Parameters
    ----------
    msg : Message
        Any message; its fields must fit their wire types.

    Returns
    -------
    bytes
        Sync, header, payload and CRC, ready to write to the serial port.

    Raises
    ------
    ValueError
        If a field does not fit its wire type (an integer out of range, a real too large for
        float32, a vector of the wrong length) or a motor command is not finite and in 0..180.
    """
    payload = msg.payload()
    if not 0 <= msg.seq < _SEQ_MODULO:
        raise ValueError(f"seq {msg.seq!r} is outside 0..{_SEQ_MODULO - 1}")
    header = _HEADER.pack(SYNC, msg.TYPE, msg.seq, len(payload))
    body = header[len(SYNC) :] + payload
    return header + payload + _CRC.pack(crc16(body))


class Encoder:
    """Stamps consecutive sequence numbers on outgoing messages, one Encoder per link direction.

    Parameters
    ----------
    seq : int
        Sequence number of the next frame, 0..65535.

    Examples
    --------
    >>> tx = Encoder()
    >>> [Decoder().feed(tx.encode(Arm()))[0].seq, Decoder().feed(tx.encode(Disarm()))[0].seq]
    [0, 1]
    """

    def __init__(self, seq: int = 0) -> None:
        self.seq = seq % _SEQ_MODULO

    def encode(self, msg: Message) -> bytes:
        """Encode `msg` with the next sequence number (its own ``seq`` is ignored)."""
        frame = encode(dataclasses.replace(msg, seq=self.seq))
        self.seq = (self.seq + 1) % _SEQ_MODULO
        return frame


def _crc_matches(buf: bytearray, start: int, end: int) -> bool:
    """Whether the candidate frame ``buf[start:end]`` carries the right CRC."""
    crc: int = _CRC.unpack_from(buf, end - CRC_SIZE)[0]
    return crc16(buf[start + len(SYNC) : end - CRC_SIZE]) == crc


def _find_valid_frame(buf: bytearray, pos: int) -> int | None:
    """Offset of the first complete frame with a valid CRC at or after `pos`, or None."""
    while (start := buf.find(SYNC, pos)) >= 0:
        if start + HEADER_SIZE <= len(buf) and (length := buf[start + HEADER_SIZE - 1]) <= MAX_PAYLOAD:
            end = start + HEADER_SIZE + length + CRC_SIZE
            if end <= len(buf) and _crc_matches(buf, start, end):
                return start
        pos = start + 1
    return None


class Decoder:
    """Streaming frame decoder for one direction of the link.

    Feed it whatever the serial port returned; it returns the messages completed so far, keeps
    at most one partial frame (fewer than MAX_FRAME_SIZE bytes) between calls, and never raises
    on bad wire data: bytes that are not part of a valid frame are skipped and counted. After a
    CRC failure it resumes the search one byte after the failed sync, so a good frame hidden in
    the bytes of a corrupted one is still found; and a complete valid frame is returned at once
    even when an earlier false sync claims a payload that has not arrived (yet).

    Parameters
    ----------
    max_gap : int
        Largest forward jump of the sequence number counted as dropped frames; a larger jump
        or a backward one is counted as a sequence reset (the sender restarted).

    Attributes
    ----------
    frames : int
        Frames with a valid CRC, including malformed ones.
    crc_errors : int
        Candidate frames (sync, plausible length, complete) whose CRC did not match.
    malformed_frames : int
        Frames with a valid CRC but an unknown type or a payload length wrong for the type.
    dropped_frames : int
        Frames missing from the sequence numbers: lost on the wire or rejected here.
    sequence_resets : int
        Sequence jumps too large, or backwards, to be counted as drops.
    discarded_bytes : int
        Bytes skipped while searching for a valid frame.
    """

    def __init__(self, max_gap: int = 1024) -> None:
        self.max_gap = max_gap
        self.frames = 0
        self.crc_errors = 0
        self.malformed_frames = 0
        self.dropped_frames = 0
        self.sequence_resets = 0
        self.discarded_bytes = 0
        self._last_seq: int | None = None
        self._buffer = bytearray()

    @property
    def buffered(self) -> int:
        """Bytes held back as the start of a frame not yet complete (< MAX_FRAME_SIZE)."""
        return len(self._buffer)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """Append received bytes and return every message they complete, in order.

        Parameters
        ----------
        data : bytes-like
            Bytes as read from the link, in any chunking (one byte at a time is fine).

        Returns
        -------
        list of Message
            The messages of the frames completed by `data`; empty if none.
        """
        buf = self._buffer
        buf += data
        messages: list[Message] = []
        pos = 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # Keep a trailing first sync byte: its partner may be in the next chunk.
                partial = len(buf) - 1 if buf.endswith(SYNC[:1]) else len(buf)
                pos = self._skip(pos, max(pos, partial))
                break
            pos = self._skip(pos, start)
            if len(buf) - pos < HEADER_SIZE:
                break
            _, type_id, seq, length = _HEADER.unpack_from(buf, pos)
            if length > MAX_PAYLOAD:
                pos = self._skip(pos, pos + 1)
                continue
            end = pos + HEADER_SIZE + length + CRC_SIZE
            if end > len(buf):
                # A false sync (garbage, a corrupted length) must not hold back a complete
                # frame behind it until more bytes arrive: one period late is one sample lost.
                later = _find_valid_frame(buf, pos + 1)
                if later is None:
                    break
                pos = self._skip(pos, later)
                continue
            if not _crc_matches(buf, pos, end):
                self.crc_errors += 1
                pos = self._skip(pos, pos + 1)
                continue
            self.frames += 1
            self._track(seq)
            message = self._parse(type_id, seq, bytes(buf[pos + HEADER_SIZE : end - CRC_SIZE]))
            if message is None:
                self.malformed_frames += 1
            else:
                messages.append(message)
            pos = end
        del buf[:pos]
        return messages

    def _skip(self, pos: int, to: int) -> int:
        self.discarded_bytes += to - pos
        return to

    def _track(self, seq: int) -> None:
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) % _SEQ_MODULO
            if gap <= self.max_gap:
                self.dropped_frames += gap
            else:
                self.sequence_resets += 1
        self._last_seq = seq

    @staticmethod
    def _parse(type_id: int, seq: int, payload: bytes) -> Message | None:
        cls = _MESSAGE_CLASSES.get(type_id)
        return None if cls is None else cls.from_payload(payload, seq)
