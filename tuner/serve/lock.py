"""One server per job store: an exclusive lock on the data directory, held for the server's life.

Two servers on one store would each re-queue and run the other's jobs, and the one that stops would
put the other's running jobs back in the queue. ``flock`` on ``DATA/serve.lock`` is released by the
kernel when its holder exits, however it exits (SIGKILL included), so a crashed server never leaves
a stale lock behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from plant.errors import InputError

__all__ = ["LOCK", "DataLock", "lock_data"]

LOCK = "serve.lock"
"""The lock file in the data directory; it holds the PID of the server that holds it."""


class DataLock:
    """A held lock on a data directory; :meth:`release` (or the process's exit) lets it go."""

    def __init__(self, fd: int, path: Path) -> None:
        self.fd, self.path = fd, path

    def release(self) -> None:
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = -1


def lock_data(data: Path) -> DataLock:
    """Take the data directory ``data`` for this process; :class:`InputError` (one line) if another server holds it."""
    if not data.exists():  # the jobs' inputs and outputs are the service user's: no other local user reads them
        data.mkdir(parents=True, mode=0o700)
    path = data / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise InputError("option", "--data", str(data),
                         f"a data directory no other tune serve uses (process {holder} serves it)") from None  # fmt: skip
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return DataLock(fd, path)
