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

__all__ = ["WARM_LEAD", "Clock", "LockstepClock", "RealtimeClock", "next_tick"]


class Clock(Protocol):
    """What the loop needs of a clock; times in s from the clock's start."""

    def now(self) -> float:
        """Current time [s]."""
        ...

    def sleep_until(self, deadline: float) -> None:
        """Return at ``deadline`` [s] (at once if it has passed)."""
        ...


WARM_LEAD = 1e-3
"""How long before a deadline a warming :class:`RealtimeClock` wakes to rehearse the tick [s] (docs/decisions.md, issue 10)."""


class RealtimeClock:
    """Wall time (``time.monotonic``), sleeping until absolute deadlines.

    With a ``lead`` [s] it wakes that long before each deadline, runs the callbacks registered with
    :meth:`on_warm` (the loop rehearses its tick on shadow copies, so that its code and data are in
    the caches when the real tick runs: after 10 ms asleep on a virtual machine a tick runs several
    times slower than back to back) and then spins to the deadline. Without one it only sleeps.
    """

    def __init__(self, lead: float = 0.0) -> None:
        self._start = time.monotonic()
        self.lead = lead
        self._warmers: list[Callable[[], None]] = []

    def now(self) -> float:
        """Seconds since this clock was made."""
        return time.monotonic() - self._start

    def sleep_until(self, deadline: float) -> None:
        """Sleep until ``deadline`` [s]; a late wake-up is what the loop measures as jitter."""
        if self.lead > 0.0 and self._warmers:
            early = deadline - self.lead - self.now()
            if early > 0.0:  # a deadline already close (or passed) is not rehearsed for
                time.sleep(early)
                # nor one that passed while this process slept (held up by a busy machine): the rehearsal would
                # only delay the late tick further
                if self.now() < deadline:
                    for warm in self._warmers:
                        warm()
            while self.now() < deadline:  # spin the rest: a sleep would wake some 0.1 ms late, cold again
                pass
            return
        remaining = deadline - self.now()
        if remaining > 0.0:
            time.sleep(remaining)

    def on_warm(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` ``lead`` s before every deadline (nothing without a lead)."""
        self._warmers.append(callback)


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
