"""What every fault test asserts of a run log: complete, the fault on one row, motors off within two ticks."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from runtime.runlog import read_log
from runtime.safety import SafetyLimits

MOTORS = ("m1", "m2", "m3", "m4")


def safe_stop(path: Path, kind: str, *, lockstep: bool = False, confirmed: bool = True) -> int:
    """Check the log at ``path`` after a ``kind`` fault; returns the row of detection.

    The log parses, its ticks increase, the fault is reported on exactly one row, and on that tick
    or the next one served the PC sent DISARM (motors 0), with every motor at or below idle in
    between. In real time a stall of the machine may skip deadlines between two served ticks; in
    ``lockstep`` none may be skipped. The log then waits ("disarming") and ends on one row that says
    "disarmed" (the rig confirmed it) or, not ``confirmed``, "unconfirmed" with the fault saying so.
    """
    log = read_log(path)
    ticks = log["tick"]
    assert ticks.size > 0 and np.all(np.diff(ticks) == 1 if lockstep else np.diff(ticks) >= 1)
    rows = np.nonzero(log["fault"] == kind)[0]
    assert rows.size == 1, f"fault {kind!r} reported on rows {rows.tolist()}; faults: {set(log['fault'].tolist())}"
    i = int(rows[0])
    off = [j for j in range(i, min(i + 2, ticks.size)) if log["phase"][j] == "disarming"]
    assert off, f"no DISARM within two ticks of tick {ticks[i]:.0f}: phases {log['phase'][i : i + 3].tolist()}"
    j = off[0]
    assert all(log[m][j] == 0.0 for m in MOTORS)
    idle = SafetyLimits().idle
    assert all(log[m][k] <= idle for m in MOTORS for k in range(i, j))
    *waiting, last = log["phase"][j + 1 :]
    assert all(p == "disarming" for p in waiting) and all(log[m][k] == 0.0 for m in MOTORS for k in range(j, ticks.size))
    assert last == ("disarmed" if confirmed else "unconfirmed"), log["phase"][j:].tolist()
    assert (log["fault"][-1] == "disarm_unconfirmed") != confirmed
    return i


@pytest.fixture
def check_safe_stop() -> Callable[..., int]:
    """:func:`safe_stop` as a fixture."""
    return safe_stop
