"""Run logs: one CSV row per tick, flushed as it is written, so a crash loses at most the row being written.

Columns (SI; :data:`COLUMNS` is the order)::

    tick            tick index; the tick is due at tick * Ts
    t               its deadline [s from the loop's start]
    wake            when the loop actually woke for it [s]
    phase           preflight | arming | ramp | run | stopping | disarmed
    ref_pitch, ref_roll [rad], ref_yaw [rad/s]      references of the profile
    pitch, roll [rad]                               estimated attitude (the laws' y)
    pitch_rate, roll_rate, yaw_rate [rad/s]         gyro rates (the laws' ydot; yaw's y)
    accel_x, accel_y, accel_z [m/s^2], gyro_x, gyro_y, gyro_z [rad/s]   the sample used
    rig_roll, rig_pitch, rig_yaw [rad]              the rig's own attitude, if it sends one (else nan)
    u_pitch, u_roll, u_yaw [PWM]                    per-axis commands sent (law output + excitation)
    demand_pitch, demand_roll, demand_yaw [PWM]     the laws' demands before the ±u_max clamp
    m1, m2, m3, m4 [PWM]                            motor commands sent, 0..180
    sample_age [s]                                  time since the newest sample arrived
    compute_us [us]                                 wake to command sent
    fault                                           the fault kind on the tick it was detected, else empty

:func:`read_log` parses a log back into arrays, dropping a last row cut short by a crash.

Replacing an existing log (``overwrite``) does not touch it until the run has started (the first row
whose motors were commanded to turn, or whose phase is ramp or run): until then the rows go to a
hidden temporary file beside it, which then takes its place (the open file is renamed, so the rows go
on being written to the log). A run that fails before it starts (no sample from the rig, ARM
refused, the link lost in preflight) leaves the old log as it was and deletes the temporary file
(:attr:`RunLog.replaced` says which happened).
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["COLUMNS", "TEXT_COLUMNS", "RunLog", "TickRecord", "read_log"]


@dataclass(slots=True)
class TickRecord:
    """One row of the log (see the module docstring for units)."""

    tick: int
    t: float
    wake: float
    phase: str
    ref_pitch: float
    ref_roll: float
    ref_yaw: float
    pitch: float
    roll: float
    pitch_rate: float
    roll_rate: float
    yaw_rate: float
    accel_x: float
    accel_y: float
    accel_z: float
    gyro_x: float
    gyro_y: float
    gyro_z: float
    rig_roll: float
    rig_pitch: float
    rig_yaw: float
    u_pitch: float
    u_roll: float
    u_yaw: float
    demand_pitch: float
    demand_roll: float
    demand_yaw: float
    m1: float
    m2: float
    m3: float
    m4: float
    sample_age: float
    compute_us: float
    fault: str


COLUMNS = tuple(f.name for f in fields(TickRecord))
TEXT_COLUMNS = ("phase", "fault")


def _cell(value: object) -> str:
    if isinstance(value, float):
        return format(value, ".9g") if math.isfinite(value) else str(value)
    return str(value)


class RunLog:
    """A CSV run log, line-buffered: each row reaches the file when it is written.

    Parameters
    ----------
    path : where to write; its parent directory is created
    overwrite : replace an existing file once the run has started (module docstring; otherwise FileExistsError)
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._pending: Path | None = None  # the temporary file while an existing log waits to be replaced
        self.replaced = False  #: an existing log was replaced (the run started)
        if overwrite and self.path.exists():
            fd, name = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent)
            os.fchmod(fd, self.path.stat().st_mode & 0o7777)  # the replacement keeps the log's permissions, not mkstemp's 0600
            self._pending = Path(name)
            self._file: IO[str] = os.fdopen(fd, "w", buffering=1, newline="")
        else:
            self._file = self.path.open("w" if overwrite else "x", buffering=1, newline="")
        self._file.write(",".join(COLUMNS) + "\n")

    @property
    def written(self) -> bool:
        """Whether the log at :attr:`path` holds this run (False while, or after, an existing log was kept)."""
        return self._pending is None

    def write(self, record: TickRecord) -> None:
        """Append one row (flushed with its newline)."""
        if self._pending is not None and _started(record):
            os.replace(self._pending, self.path)  # the open file goes with its name
            self._pending, self.replaced = None, True
        self._file.write(",".join(_cell(getattr(record, c)) for c in COLUMNS) + "\n")

    def close(self) -> None:
        """Close the file; a run that never started leaves an existing log as it was."""
        self._file.close()
        if self._pending is not None:
            with contextlib.suppress(FileNotFoundError):
                self._pending.unlink()


def _started(record: TickRecord) -> bool:
    """Whether the run has started on this row: the motors were commanded to turn (nan, a lost link, is not)."""
    return record.phase in ("ramp", "run") or any(m > 0 for m in (record.m1, record.m2, record.m3, record.m4))


def read_log(path: str | Path) -> dict[str, NDArray[Any]]:
    """The log's columns as arrays: numbers as float64, ``phase`` and ``fault`` as strings.

    A last line without its newline (the row a crash interrupted) is dropped.
    """
    text = Path(path).read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(text.splitlines()))
    header, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    out: dict[str, NDArray[Any]] = {}
    for i, name in enumerate(header):
        column = [r[i] for r in body]
        out[name] = np.array(column, dtype=np.str_) if name in TEXT_COLUMNS else np.array(column, dtype=np.float64)
    return out
