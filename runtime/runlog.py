"""Run logs: one CSV row per tick, flushed as it is written, so a crash loses at most the row being written.

Columns (SI; :data:`COLUMNS` is the order)::

    tick            tick index; the tick is due at tick * Ts
    t               its deadline [s from the loop's start]
    wake            when the loop actually woke for it [s]
    phase           preflight | arming | ramp | run | stopping | disarming | disarmed (the rig confirmed) | unconfirmed | lost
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
    qp_status_pitch, qp_status_roll                 an MPC law's solver outcome this tick (OSQP's status text, or
                                                    "interior": the unconstrained minimiser was in the box, no solve)
    qp_iter_pitch, qp_iter_roll                     OSQP iterations (0 without a solve)
    qp_us_pitch, qp_us_roll [us]                    OSQP's own run time of the solve
    fallback_pitch, fallback_roll                   where the command came from (runtime.mpc.FALLBACKS); all four
                                                    empty or nan on an axis without an MPC law
    rig_stamp [us]                                  the rig's time stamp of the sample used (docs/protocol.md §4.1;
                                                    a repeated or backward one is the fault bad_stamps)

:func:`read_log` parses a log back into arrays, dropping a last row cut short by a crash.

While the run goes on, the rows go to ``<name>.partial`` beside the log; when the run ends (it
completed, or stopped safely after a fault or an interrupt: :meth:`RunLog.close`) that file is
renamed to ``<name>``. So a file under the log's name is always the whole record of a run that
ended, and a process killed outright (SIGKILL, a crash, power lost) leaves its rows up to the kill
in ``<name>.partial``: data worth keeping (:func:`read_log` reads it, dropping a last row cut
short), which no later run overwrites (it is opened exclusively).

Replacing an existing log (``overwrite``) leaves it as it was until the new run ends. A run that
never started (no row whose motors were commanded to turn or whose phase is ramp or run: no
sample from the rig, ARM refused, the link lost in preflight), nor one the spin check refused before
its profile (:meth:`RunLog.refused`), does not replace it: the old log is kept and the partial file
deleted (:attr:`RunLog.written` says which happened).
"""

from __future__ import annotations

import csv
import errno
import math
import os
import stat
from dataclasses import dataclass, fields
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["COLUMNS", "TEXT_COLUMNS", "RunLog", "TickRecord", "partial_path", "read_log"]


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
    qp_status_pitch: str = ""
    qp_status_roll: str = ""
    qp_iter_pitch: float = math.nan
    qp_iter_roll: float = math.nan
    qp_us_pitch: float = math.nan
    qp_us_roll: float = math.nan
    fallback_pitch: str = ""
    fallback_roll: str = ""
    rig_stamp: float = math.nan


COLUMNS = tuple(f.name for f in fields(TickRecord))
TEXT_COLUMNS = ("phase", "fault", "qp_status_pitch", "qp_status_roll", "fallback_pitch", "fallback_roll")


def _cell(value: object) -> str:
    if isinstance(value, float):
        return format(value, ".9g") if math.isfinite(value) else str(value)
    return str(value)


def partial_path(path: str | Path) -> Path:
    """Where the rows of a run that has not ended go: ``<name>.partial`` beside the log."""
    p = Path(path)
    return p.with_name(p.name + ".partial")


class RunLog:
    """A CSV run log, line-buffered: each row reaches the disk when it is written, in :attr:`partial` until :meth:`close`.

    Parameters
    ----------
    path : the log's name once the run has ended; its parent directory is created
    overwrite : replace an existing log when the run ends, if it started (module docstring; otherwise FileExistsError)
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self.partial = partial_path(self.path)  #: the file the rows go to until the run ends
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and not overwrite:
            raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(self.path))
        self._replacing = self.path.exists()
        self._started = False
        self._refused = False
        self._written = False
        # "x": the partial log of a run that was killed is never overwritten
        self._file: IO[str] = self.partial.open("x", buffering=1, newline="")
        if self._replacing:
            os.chmod(self.partial, stat.S_IMODE(self.path.stat().st_mode))  # the replacement keeps the log's permissions
        self._file.write(",".join(COLUMNS) + "\n")

    @property
    def written(self) -> bool:
        """Whether the log at :attr:`path` holds this run: not until :meth:`close`, nor when an existing log was kept."""
        return self._written

    @property
    def replaced(self) -> bool:
        """Whether an existing log was replaced by this run's (the run started and ended)."""
        return self._written and self._replacing

    def refused(self) -> None:
        """The run was refused before its profile (the spin check): it does not replace an existing log, whatever it spun."""
        self._refused = True

    def write(self, record: TickRecord) -> None:
        """Append one row (flushed with its newline)."""
        self._started = self._started or _started(record)
        self._file.write(",".join(_cell(getattr(record, c)) for c in COLUMNS) + "\n")

    def close(self) -> None:
        """End the log: it takes its name, unless the run never started and an existing log is kept."""
        if self._file.closed:
            return
        self._file.close()
        if self._replacing and (not self._started or self._refused):
            self.partial.unlink(missing_ok=True)
            return
        os.replace(self.partial, self.path)
        self._written = True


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
