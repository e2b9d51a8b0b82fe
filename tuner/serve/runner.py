"""The server's side of running jobs: hand queued jobs to dask, follow their progress, file their results.

The web process never runs a command itself (FastAPI's background tasks die with it): each job is
a dask task (:func:`tuner.serve.worker.run_job`) that writes the command's files into the job's
directory itself; what comes back is its exit code, filed here in the store. A job whose server died is re-queued by the store
on restart (:meth:`tuner.serve.store.JobStore.recover`) and submitted again here.
"""

from __future__ import annotations

import logging
import queue
import secrets
import threading
from pathlib import Path
from typing import Any

from tuner.serve.store import Job, JobStore
from tuner.serve.worker import CANCEL_PREFIX, EVENTS_QUEUE, STDERR, Limits, dask_distributed, run_job

__all__ = ["Runner", "job_dir", "outcome"]

log = logging.getLogger("quadtune.serve")

EVENT_POLL = 0.25
"""Seconds between reads of the tasks' event queue when it was empty."""


def job_dir(data: Path, job_id: str) -> Path:
    """Where a job's files live: ``inputs/`` (as uploaded), ``out/`` (the command's outputs), stdout.txt, stderr.txt,
    results.json."""
    return data / "jobs" / job_id


def outcome(result: dict[str, Any]) -> tuple[str, str]:
    """The job's final state and error line from the command's exit code.

    0 and 1 are done (1: the command ran and says a design or file fails the spec, its outputs
    written); 2 is bad input, failed with the command's one line; 130/143 or a cancel, cancelled;
    anything else failed with the last line the command printed.
    """
    code = result["exit_code"]
    lines = [ln for ln in result["stderr"].splitlines() if ln.strip()]
    errors = [ln.removeprefix("tune: error: ") for ln in lines if ln.startswith("tune: error: ")]
    if result.get("limit"):
        return "failed", result["limit"]
    if result["cancelled"]:
        return "cancelled", ""
    if code in (0, 1):
        return "done", ""
    if code == 2 and errors:
        return "failed", errors[-1]
    return "failed", f"tune exited with code {code}" + (f": {lines[-1]}" if lines else "")


class Runner:
    """Submits jobs of ``store`` to the dask ``client`` and files their results under ``data``."""

    def __init__(self, store: JobStore, data: Path, client: Any, limits: Limits | None = None) -> None:
        self.store, self.data, self.client, self.limits = store, data, client, limits or Limits()
        self._futures: dict[str, Any] = {}
        self._results: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._stop = threading.Event()
        self._events = f"{EVENTS_QUEUE}-{secrets.token_hex(6)}"  # this server's own: servers may share a scheduler
        self._threads = [
            threading.Thread(target=self._follow_events, name="quadtune-events", daemon=True),
            threading.Thread(target=self._file_results, name="quadtune-results", daemon=True),
        ]
        for t in self._threads:
            t.start()

    def close(self) -> None:
        self._stop.set()
        self._results.put(("", None))
        for t in self._threads:
            t.join(timeout=5.0)

    def submit(self, job: Job, argv: list[str]) -> None:
        """Hand ``job`` to the cluster: the path of its directory, not its files (the worker reads and writes them)."""
        where = str(job_dir(self.data, job.id).resolve())
        future = self.client.submit(run_job, job.id, where, argv, self._events, self.limits,
                                    key=f"quadtune-job-{job.id}-{job.attempts}", pure=False)  # fmt: skip
        self._futures[job.id] = future
        future.add_done_callback(lambda f, job_id=job.id: self._results.put((job_id, f)))

    def cancel(self, job_id: str) -> Job | None:
        """Ask a job to stop: a queued one is cancelled at once, a running one when its command has stopped."""
        job = self.store.get(job_id)
        if job is None or job.state not in ("queued", "running"):
            return job
        dask_distributed().Event(CANCEL_PREFIX + job_id, client=self.client).set()
        if job.state == "queued":
            future = self._futures.get(job_id)
            if future is not None:
                future.cancel()
            self.store.finish(job_id, "cancelled", exit_code=None, error="cancelled while queued")
        return self.store.get(job_id)

    def _follow_events(self) -> None:
        dd = dask_distributed()
        events = dd.Queue(self._events, client=self.client)
        while not self._stop.is_set():
            # what is waiting, at once (a get with a timeout logs an error at the scheduler each time it expires)
            try:
                batch = events.get(batch=True)
            except Exception:  # the cluster going away at shutdown
                batch = []
            if not batch:
                self._stop.wait(EVENT_POLL)
            for event in batch:
                job_id = event["job"]
                if event["event"] == "started":
                    if not self.store.start(job_id):  # cancelled while it waited for a worker
                        dd.Event(CANCEL_PREFIX + job_id, client=self.client).set()
                elif event["event"] == "progress":
                    self.store.progress(job_id, event["text"], event["fraction"])

    def _file_results(self) -> None:
        while True:
            job_id, future = self._results.get()
            if future is None:
                return
            try:
                self._file(job_id, future)
            except Exception:  # one job's bad result must not stop the filing of the others
                log.exception("filing job %s", job_id)
                self.store.finish(job_id, "failed", exit_code=None, error="the service could not file the job's result")

    def _file(self, job_id: str, future: Any) -> None:
        self._futures.pop(job_id, None)
        if future.cancelled():
            self.store.finish(job_id, "cancelled", exit_code=None)
            return
        if future.status == "error":
            self.store.finish(job_id, "failed", exit_code=None, error=f"the job's task failed: {future.exception()}")
            return
        result = future.result()
        stderr = job_dir(self.data, job_id) / STDERR
        result["stderr"] = _tail(stderr) if stderr.is_file() else ""
        state, error = outcome(result)
        self.store.finish(job_id, state, exit_code=result["exit_code"], error=error)


def _tail(path: Path, size: int = 65536) -> str:
    """The last ``size`` bytes of ``path`` as text: the error line is at the end of a log that may be megabytes long."""
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - size))
        return f.read().decode(errors="replace")
