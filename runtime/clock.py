"""Clocks for the 100 Hz loop: real time with absolute deadlines for the rig, lock-step for the simulator and tests.

The loop never reads a clock of its own: it is given one. Deadlines are absolute (tick ``k`` is due
at ``k * period``), so the loop does not drift; a tick that overruns skips the deadlines it missed
rather than bursting to catch up (:func:`next_tick`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

__all__ = ["Clock", "LockstepClock", "RealtimeClock", "next_tick"]


class Clock(Protocol):
    """What the loop needs of a clock; times in s from the clock's start."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Return at ``deadline`` [s] (at once if it has passed)."""
        ...


class RealtimeClock:
    """Wall time (``time.monotonic``), sleeping until absolute deadlines."""

    def __init__(self) -> None:
        self._start = time.monotonic()

    def now(self) -> float:
        """Seconds since this clock was made."""
        return time.monotonic() - self._start

    def sleep_until(self, deadline: float) -> None:
        """Sleep until ``deadline`` [s]; a late wake-up is what the loop measures as jitter."""
        remaining = deadline - self.now()
        if remaining > 0.0:
            time.sleep(remaining)


class LockstepClock:
    """Simulated time: ``sleep_until`` jumps straight to the deadline, so a run takes no wall time.

    Whatever advances with time (a simulated rig) registers with :meth:`on_advance` and is moved
    to the new time while the loop "sleeps", outside the loop's own compute time.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = start
        self._listeners: list[Callable[[float], None]] = []

    def now(self) -> float:
        """The simulated time [s]."""
        return self._now

    def sleep_until(self, deadline: float) -> None:
        """Advance to ``deadline`` [s] and let every listener catch up."""
        if deadline > self._now:
            self._now = deadline
            for listener in self._listeners:
                listener(deadline)

    def on_advance(self, listener: Callable[[float], None]) -> None:
        """Call ``listener(t)`` every time the clock advances to ``t`` [s]."""
        self._listeners.append(listener)


def next_tick(tick: int, now: float, period: float) -> tuple[int, int]:
    """The tick to wake for after serving ``tick``, and how many deadlines were missed (overruns).

    tick: index of the tick just served (due at ``tick * period``); now: time [s] its work ended;
    period: loop period [s]. Normally ``(tick + 1, 0)``; after an overrun, the first tick still in
    the future, so the loop never runs two ticks back to back to catch up.
    """
    following = tick + 1
    if now < following * period:
        return following, 0
    due = math.floor(now / period) + 1
    return due, due - following
