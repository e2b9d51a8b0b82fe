"""What a real-time run asks of the host: a real-time scheduling priority, and a garbage collector kept out of the ticks.

Measured on the 2-core VM of docs/benchmarks.md ("Real-time run: where the time went"): under normal
scheduling the loop's compute tail (p99 5-6 ms against a 0.9 ms median) is the loop preempted in
the middle of a tick, most often inside the serial write (the pty wakes the kernel's tty worker and
the rig's process); with ``SCHED_FIFO`` it goes to 2 ms and the overruns to 0, whatever else runs on
the machine. The garbage collector was not a cause there (generation-0 collections only, under
1 ms in all per 30 s), but a generation-2 collection of a heap holding numpy, scipy and numba takes
milliseconds, so the set-up's objects are frozen out of it for the run (:func:`frozen_heap`).

- :func:`raised_priority`: for the length of a block, ``SCHED_FIFO`` at ``priority`` where the
  process may ask for it (root, or ``CAP_SYS_NICE``/an rtprio limit), else ``nice -10`` where
  permitted, else nothing; it says which it got, and puts back what the process had on exit (a
  library caller, a test process, is not left real-time). Linux's real-time throttling (95 % of
  each second by default) still leaves the rest of the system 5 %, and the loop sleeps most of
  every period.
- :func:`frozen_heap`: ``gc.collect(); gc.freeze()`` on entry (everything allocated so far is
  never scanned again), ``gc.unfreeze()`` on exit. Collection itself stays on: what a tick leaves
  behind in cycles is still collected, young and cheap.
"""

from __future__ import annotations

import contextlib
import gc
import os
from collections.abc import Iterator

__all__ = ["PRIORITY", "frozen_heap", "raised_priority"]

PRIORITY = 50
"""The loop's SCHED_FIFO priority (1-99; the virtual rig takes one less, so the loop wins a core)."""


@contextlib.contextmanager
def raised_priority(priority: int = PRIORITY) -> Iterator[str]:
    """Run the block at ``SCHED_FIFO`` ``priority``, else ``nice -10``; yields what it got, in words; restores on exit."""
    if hasattr(os, "sched_setscheduler"):
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:  # PermissionError included
            pass
        else:
            try:
                yield f"real-time scheduling (SCHED_FIFO, priority {priority})"
            finally:
                os.sched_setscheduler(0, policy, param)
            return
    try:
        os.nice(-10)
    except OSError:
        yield "normal scheduling (neither SCHED_FIFO nor a raised nice permitted): expect missed deadlines on a busy machine"
        return
    try:
        yield "normal scheduling at nice -10 (SCHED_FIFO not permitted)"
    finally:
        with contextlib.suppress(OSError):
            os.nice(10)


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Collect once, then keep every object alive so far out of the garbage collector's scans until the block ends."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
