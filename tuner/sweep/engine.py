"""Where chunks run: in this process, in local worker processes, or on a dask.distributed cluster.

Every engine runs the same :func:`tuner.sweep.simulate.simulate_chunk` on the same chunks and
hands the results back in chunk order, a bounded number in flight, so the samples and results
do not depend on the engine and memory stays flat however many scenarios there are.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from types import TracebackType
from typing import Any, Protocol

from plant.errors import InputError
from tuner.sweep.plan import Plan
from tuner.sweep.simulate import ChunkResult, simulate_chunk

__all__ = ["CONNECT_TIMEOUT", "DaskCluster", "Engine", "InProcess", "LocalProcesses", "open_engine"]

CONNECT_TIMEOUT = 5.0
"""Seconds to wait for a dask scheduler before reporting it unreachable."""


class Engine(Protocol):
    """Runs chunks of a plan and yields their results in order."""

    name: str

    def map(self, plan: Plan, chunks: Sequence[tuple[int, int]]) -> Iterator[ChunkResult]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Engine: ...

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None: ...


class _Closing:
    """Context-manager plumbing shared by the engines."""

    def close(self) -> None:
        """Release the engine's workers or connection."""

    def __enter__(self) -> Any:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _in_order(
    submit: Callable[[int, int], Any], wait: Callable[[Any], ChunkResult], chunks: Sequence[tuple[int, int]], window: int
) -> Iterator[ChunkResult]:
    """Keep ``window`` chunks in flight and yield results in chunk order."""
    pending: deque[Any] = deque()
    todo = iter(chunks)
    for start, stop in todo:
        pending.append(submit(start, stop))
        if len(pending) >= window:
            break
    while pending:
        result = wait(pending.popleft())
        nxt = next(todo, None)
        if nxt is not None:
            pending.append(submit(*nxt))
        yield result


class InProcess(_Closing):
    """Chunks one after another in this process (the compiled kernels use every core)."""

    name = "in-process"

    def map(self, plan: Plan, chunks: Sequence[tuple[int, int]]) -> Iterator[ChunkResult]:
        """Results of ``chunks`` in order."""
        for start, stop in chunks:
            yield simulate_chunk(plan, start, stop)


def _share_cores(workers: int) -> None:
    """Worker initialiser: split the machine's cores between the workers' kernel threads."""
    import numba

    numba.set_num_threads(max(1, min(numba.get_num_threads(), (os.cpu_count() or 1) // workers)))


class LocalProcesses(_Closing):
    """``workers`` local processes (spawned, so no compiled-kernel thread pool is forked)."""

    def __init__(self, workers: int) -> None:
        self.name = f"{workers} local processes"
        self.workers = workers
        context = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_share_cores, initargs=(workers,))

    def map(self, plan: Plan, chunks: Sequence[tuple[int, int]]) -> Iterator[ChunkResult]:
        """Results of ``chunks`` in order, two per worker in flight."""

        def submit(start: int, stop: int) -> Future[ChunkResult]:
            return self._pool.submit(simulate_chunk, plan, start, stop)

        return _in_order(submit, lambda f: f.result(), chunks, 2 * self.workers)

    def close(self) -> None:
        """Stop the worker processes."""
        self._pool.shutdown(cancel_futures=True)


class DaskCluster(_Closing):
    """A dask.distributed scheduler at ``address`` (``tcp://host:port``); its workers need quadtune importable."""

    def __init__(self, address: str, timeout: float = CONNECT_TIMEOUT) -> None:
        from distributed import Client

        self.name = f"dask scheduler {address}"
        # Made in two steps to keep hold of a Client whose __init__ fails half-way (a malformed
        # address): left to its __del__, it would wait two timeouts at exit and print a traceback.
        client = Client.__new__(Client)
        try:
            client.__init__(address, timeout=timeout, set_as_default=False)  # type: ignore[misc]
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            with contextlib.suppress(AttributeError):  # it failed before it had an event loop: nothing to close
                client.close()  # type: ignore[no-untyped-call]
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(
                "option", "--scheduler", address, f"a reachable dask scheduler, e.g. tcp://host:8786 ({reason})"
            ) from None
        self._client = client

    def map(self, plan: Plan, chunks: Sequence[tuple[int, int]]) -> Iterator[ChunkResult]:
        """Results of ``chunks`` in order, two per worker thread in flight."""
        client = self._client
        threads = sum(client.nthreads().values())  # type: ignore[no-untyped-call]
        [shared] = client.scatter([plan], broadcast=True)  # type: ignore[no-untyped-call]

        def submit(start: int, stop: int) -> Any:
            return client.submit(simulate_chunk, shared, start, stop, pure=False)

        return _in_order(submit, lambda f: f.result(), chunks, 2 * max(1, threads))

    def close(self) -> None:
        """Disconnect (the cluster itself keeps running)."""
        self._client.close()  # type: ignore[no-untyped-call]


def open_engine(workers: int = 1, scheduler: str | None = None) -> Engine:
    """The engine the options ask for: a dask scheduler, ``workers`` > 1 local processes, or this process."""
    if workers < 1:
        raise InputError("option", "--workers", workers, "a number of worker processes >= 1")
    if scheduler is not None:
        if workers != 1:
            raise InputError("option", "--workers", workers, "--workers or --scheduler, not both (a cluster has its own workers)")
        return DaskCluster(scheduler)
    return LocalProcesses(workers) if workers > 1 else InProcess()
