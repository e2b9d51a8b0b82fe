"""A design job's work on several processes: its searches, a front's independent designs, the claims and the plots.

`tune design` runs one search per (axis, family) of its plan (roll reuses pitch's on a symmetric rig), and a front
(`--front N`) runs N searches per family, of which the two ends, and every point of a family that is not warm-started,
are independent of each other. Every search is seeded on its own, so running them at once changes nothing in the
results, only the wall time (docs/benchmarks.md, "Design wall time (issue 11 part 7)").

:func:`pool` gives a ``submit(fn, *args, **kwargs) -> Future``: with one job it runs the call at once (the job runs
as before, one thing after the other); with more it hands the call to a pool of worker processes *forked* from the
job's, which start at once with every module and every numba function that process has loaded (a spawned worker
would pay the 2-3 s of imports again). The job's callers wait on the futures from threads of their own, so that the
pool's queue always holds the work that is ready.

A fork is only safe before the process has started numba's GNU OpenMP threads (the default threading layer here
aborts a child forked after that: "fork() called from a process already using GNU OpenMP"), outside a daemonic
process (a dask or multiprocessing worker may not start processes), and where the platform has fork.
:func:`serial_reason` says which of these rules out workers; then the job runs on one. Each worker's numba kernels
run on ``cpus // workers`` threads (at least one), so that two workers on two cores do not share them with four.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, Protocol, TypeVar

__all__ = ["Submit", "cpus", "inline", "pool", "serial_reason", "workers"]

T = TypeVar("T")


class Submit(Protocol):
    """Run ``fn(*args, **kwargs)``, now or on a worker; its future."""

    def __call__(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]: ...


def inline(fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
    """:class:`Submit` in this process: the call runs at once; its result (or its exception) in a done future."""
    f: Future[T] = Future()
    try:
        f.set_result(fn(*args, **kwargs))
    except Exception as e:  # handed to the caller through the future, as a pool does
        f.set_exception(e)
    return f


def cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def serial_reason() -> str | None:
    """Why this process cannot fork workers (module docstring), or None if it can."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return "the platform has no fork"
    if multiprocessing.current_process().daemon:
        return "a daemonic process (a dask or multiprocessing worker) cannot start processes"
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is not None and getattr(parallel, "_is_initialized", False):
        return "numba's threads already run in this process (its OpenMP layer does not survive a fork)"
    return None


def workers(requested: int | None, tasks: int) -> int:
    """Processes for at most ``tasks`` concurrent calls: ``requested`` (None: the CPUs), 1 where a fork is unsafe."""
    n = cpus() if requested is None else requested
    n = max(1, min(n, tasks))
    return 1 if n > 1 and serial_reason() is not None else n


def _worker(n: int, parent: int) -> None:
    """A worker's start: its numba threads, Ctrl-C left to the job's process (which ends the workers itself), and on
    Linux an end with that process however it ends (``kill -9`` too: a worker would otherwise finish its search)."""
    import numba

    if sys.platform == "linux":
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # it ended before prctl
            os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C reaches the whole group: no traceback per worker
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the CLI's handler (tuner.cli), inherited: the job ends it so
    numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]


@contextlib.contextmanager
def pool(jobs: int) -> Iterator[Submit]:
    """A :class:`Submit` on ``jobs`` forked worker processes (1: :func:`inline`); the workers end with the block.

    What is submitted, its arguments and its result must pickle (module-level functions, no lambdas)."""
    if jobs <= 1:
        yield inline
        return
    context = multiprocessing.get_context("fork")
    executor = ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker, initargs=(cpus() // jobs, os.getpid()))
    try:
        executor.submit(os.getpid).result()  # fork every worker now, before the caller starts threads of its own
        yield executor.submit
    except BaseException:
        # an error or an interrupt (Ctrl-C, SIGTERM): the job is over, so are the searches still running
        for process in list(getattr(executor, "_processes", {}).values()):
            process.terminate()
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    executor.shutdown(wait=True)
