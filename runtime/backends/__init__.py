"""Backends: one small interface for everything the loop drives, the serial rig and the simulator alike.

A backend speaks the messages of :mod:`runtime.protocol`: the loop sends MOTORS, ARM, DISARM and
HEARTBEAT, and reads the newest SENSOR and STATUS. :class:`~runtime.backends.serial_rig.SerialRig`
carries them over pyserial to a real (or virtual) rig; :class:`~runtime.backends.sim_rig.SimRig`
plays the rig's side in-process on the nonlinear simulator of :mod:`plant.simulator`. Import them
from their modules: this package imports neither pyserial nor the plant.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from runtime.protocol import Arm, Disarm, Heartbeat, Hello, Motors, Sensor, Status

__all__ = ["Backend", "Command", "LinkError", "PortError", "Reading", "RigRefused"]

Command = Motors | Arm | Disarm | Heartbeat | Hello
"""What the PC sends."""


class LinkError(Exception):
    """The link to the rig failed while running (disconnected, device gone, write refused)."""


class PortError(Exception):
    """The port could not be opened (it does not exist, or another program holds it)."""

    def __init__(self, port: str, reason: str) -> None:
        self.port = port
        self.reason = reason
        super().__init__(f"{port}: {reason}")


class RigRefused(Exception):
    """The rig answered HELLO with a protocol version the PC does not serve (docs/protocol.md §10)."""

    def __init__(self, port: str, reason: str) -> None:
        self.port = port
        self.reason = reason
        super().__init__(f"{port}: {reason}")


@dataclass(frozen=True)
class Reading:
    """What arrived since the last :meth:`Backend.read`."""

    samples: tuple[Sensor, ...]  #: every SENSOR, oldest first (the loop checks each, uses the newest)
    status: Status | None  #: the newest STATUS, or None
    crc_errors: int = 0  #: frames rejected for a bad CRC since the link opened
    dropped_frames: int = 0  #: frames missing from the rig's sequence numbers since the link opened
    sequence_resets: int = 0  #: backward or too-large jumps of the rig's sequence numbers since the link opened
    statuses: tuple[Status, ...] = ()  #: every STATUS, oldest first, where the backend keeps them all (``status`` is the newest)

    @property
    def sample(self) -> Sensor | None:
        """The newest SENSOR, or None if none arrived."""
        return self.samples[-1] if self.samples else None


class Backend(Protocol):
    """The rig, as the loop sees it. ``read`` never blocks; errors of a running link are :class:`LinkError`."""

    def open(self) -> None:
        """Connect (:class:`PortError` if the port cannot be opened)."""
        ...

    def read(self) -> Reading:
        """Everything received since the last call."""
        ...

    def send(self, command: Command) -> None:
        """Send one message to the rig."""
        ...

    def close(self) -> None:
        """Disconnect; safe to call twice."""
        ...
