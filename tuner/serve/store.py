"""The job store: one SQLite table of jobs (WAL journal), artifacts on the file system beside it.

A job is its command, its options, the sha256 of each input file, its state, its progress and its
timings. The store is the service's only durable state: the dask cluster that runs the jobs keeps
none, so a restarted server reads this table and re-queues what was running when it died.
"""

from __future__ import annotations

import json
import secrets
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["ACTIVE", "FINISHED", "STATES", "Job", "JobStore", "QueueFull"]

STATES = ("queued", "running", "done", "failed", "cancelled")
"""A job's states, in the order a job passes them (done, failed and cancelled are final)."""
ACTIVE = ("queued", "running")
FINISHED = ("done", "failed", "cancelled")

MAX_ATTEMPTS = 3
"""Runs a job is given across server restarts before it is marked failed (a job that kills its server)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    command TEXT NOT NULL,
    options TEXT NOT NULL,
    argv TEXT NOT NULL,
    inputs TEXT NOT NULL,
    key TEXT NOT NULL,
    state TEXT NOT NULL,
    progress TEXT NOT NULL DEFAULT '',
    fraction REAL,
    error TEXT NOT NULL DEFAULT '',
    exit_code INTEGER,
    attempts INTEGER NOT NULL DEFAULT 0,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    note TEXT NOT NULL DEFAULT '',
    dedup TEXT,
    parent TEXT
);
"""
_ADDED = {"dedup": "TEXT", "parent": "TEXT"}
"""Columns a store written by an earlier version lacks, added when it is opened."""
_INDEXES = """
CREATE INDEX IF NOT EXISTS jobs_key ON jobs (key, state);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs (created);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_dedup ON jobs (dedup);
CREATE INDEX IF NOT EXISTS jobs_parent ON jobs (parent);
"""
_LIVE = "('queued', 'running', 'done')"


class QueueFull(Exception):
    """The queue holds as many jobs as the service takes (tune serve --max-queue)."""


@dataclass(frozen=True)
class Job:
    """One job as the store holds it; times are seconds since the epoch (UTC)."""

    id: str
    command: str
    options: dict[str, Any]
    argv: list[str]
    """The command line the job runs, ``[command, ...]``, paths relative to its ``inputs/``."""
    inputs: dict[str, str]
    """Input file name -> sha256 of its bytes (the files are in the job's ``inputs/`` directory)."""
    key: str
    state: str
    progress: str = ""
    fraction: float | None = None
    """Completed share of the work in [0, 1], when the command's output says it."""
    error: str = ""
    exit_code: int | None = None
    attempts: int = 0
    created: float = 0.0
    started: float | None = None
    finished: float | None = None
    note: str = ""
    """Why the job was re-queued or failed other than by its command (a server restart)."""
    dedup: str | None = None
    """The key while the job answers identical submissions (queued, running or done, and not superseded by a fresh run);
    unique in the table, so that a burst of identical submissions makes one job."""
    parent: str | None = None
    """The job whose gain files this one took (a sweep of a design's recommended files)."""

    def public(self) -> dict[str, Any]:
        """The job as the API shows it (JSON)."""
        wall = None
        if self.started is not None:
            wall = (self.finished or time.time()) - self.started
        return {
            "id": self.id, "command": self.command, "options": self.options, "argv": self.argv, "inputs": self.inputs,
            "key": self.key,
            "state": self.state, "progress": self.progress, "fraction": self.fraction, "error": self.error,
            "exit_code": self.exit_code, "attempts": self.attempts, "note": self.note, "parent": self.parent,
            "created": self.created, "started": self.started, "finished": self.finished,
            "queued_time": None if self.started is None else self.started - self.created, "wall_time": wall,
        }  # fmt: skip


class JobStore:
    """The jobs table of ``path`` (an SQLite file in WAL mode), safe to use from several threads."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None, timeout=30.0)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a committed job survives a killed process
        self._db.executescript(_SCHEMA)
        self._migrate()

    def _migrate(self) -> None:
        """Add the columns an earlier version's store lacks; its newest live job of each key answers that key."""
        have = {r[1] for r in self._db.execute("PRAGMA table_info(jobs)")}
        for name, kind in _ADDED.items():
            if name not in have:
                self._db.execute(f"ALTER TABLE jobs ADD COLUMN {name} {kind}")
        if "dedup" not in have:
            self._db.execute(
                f"UPDATE jobs SET dedup = key WHERE state IN {_LIVE} AND id = (SELECT j.id FROM jobs j WHERE j.key = "
                f"jobs.key AND j.state IN {_LIVE} ORDER BY j.created DESC LIMIT 1)"
            )
        self._db.executescript(_INDEXES)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def create(
        self, command: str, options: dict[str, Any], argv: list[str], inputs: dict[str, str], key: str, *,
        fresh: bool = False, parent: str | None = None, max_queue: int | None = None,
    ) -> tuple[Job, bool]:  # fmt: skip
        """A new queued job, or the live job of ``key`` (False: not created); ``fresh`` runs again all the same.

        One transaction: of identical submissions at once, one creates the job and the others get it. Raises
        :class:`QueueFull` when ``max_queue`` jobs are queued already.
        """
        job_id = time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + "-" + secrets.token_hex(4)
        with self._tx() as db:
            if fresh:
                db.execute("UPDATE jobs SET dedup = NULL WHERE dedup = ?", (key,))
            else:
                row = db.execute("SELECT * FROM jobs WHERE dedup = ?", (key,)).fetchone()
                if row is not None:
                    return _job(row), False
            if max_queue is not None:
                (queued,) = db.execute("SELECT COUNT(*) FROM jobs WHERE state = 'queued'").fetchone()
                if queued >= max_queue:
                    raise QueueFull(queued)
            db.execute(
                "INSERT INTO jobs (id, command, options, argv, inputs, key, state, created, dedup, parent) "
                "VALUES (?, ?, ?, ?, ?, ?, 'queued', ?, ?, ?)",
                (job_id, command, json.dumps(options, sort_keys=True), json.dumps(argv), json.dumps(inputs, sort_keys=True),
                 key, time.time(), key, parent),
            )  # fmt: skip
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(row), True

    def delete(self, job_id: str) -> bool:
        """Remove a finished job's row (its files are the caller's); False if it is queued or running, or not there."""
        with self._tx() as db:
            return db.execute("DELETE FROM jobs WHERE id = ? AND state IN ('done', 'failed', 'cancelled')",
                              (job_id,)).rowcount == 1  # fmt: skip

    def children(self, job_id: str) -> list[Job]:
        """The jobs that took their gain files from ``job_id`` (its sweeps), oldest first."""
        with self._lock:
            rows = self._db.execute("SELECT * FROM jobs WHERE parent = ? ORDER BY created", (job_id,)).fetchall()
        return [_job(r) for r in rows]

    def finished_before(self, when: float) -> list[str]:
        """Ids of the jobs that finished before ``when`` [s since the epoch]: what a retention of that age removes."""
        with self._lock:
            rows = self._db.execute("SELECT id FROM jobs WHERE state IN ('done', 'failed', 'cancelled') AND finished < ?",
                                    (when,)).fetchall()  # fmt: skip
        return [r[0] for r in rows]

    def durations(self) -> list[tuple[str, str, int, float]]:
        """Per command and final state: how many jobs and their total run time [s] (started to finished)."""
        with self._lock:
            rows = self._db.execute(
                "SELECT command, state, COUNT(*), COALESCE(SUM(finished - started), 0) FROM jobs "
                "WHERE state IN ('done', 'failed', 'cancelled') GROUP BY command, state ORDER BY command, state"
            ).fetchall()
        return [(r[0], r[1], int(r[2]), float(r[3])) for r in rows]

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return None if row is None else _job(row)

    def page(self, *, limit: int = 100, before: float | None = None, state: str | None = None) -> list[Job]:
        """The newest ``limit`` jobs created before ``before`` (a page of the job list), newest first."""
        sql = "SELECT * FROM jobs WHERE created < ?"
        args: list[object] = [before if before is not None else float("inf")]
        if state is not None:
            sql += " AND state = ?"
            args.append(state)
        sql += " ORDER BY created DESC LIMIT ?"
        args.append(limit)
        with self._lock:
            rows = self._db.execute(sql, args).fetchall()
        return [_job(r) for r in rows]

    def counts(self) -> dict[str, int]:
        with self._lock:
            rows = self._db.execute("SELECT state, COUNT(*) FROM jobs GROUP BY state").fetchall()
        return {s: 0 for s in STATES} | {r[0]: r[1] for r in rows}

    def find(self, key: str) -> Job | None:
        """The job that answers ``key``: queued, running or done, and not superseded by a fresh run."""
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE dedup = ?", (key,)).fetchone()
        return None if row is None else _job(row)

    def start(self, job_id: str) -> bool:
        """Mark a job running (again, when dask re-runs the task of a lost worker); False if it has finished (cancelled)."""
        with self._tx() as db:
            cur = db.execute(
                "UPDATE jobs SET state = 'running', started = ?, attempts = attempts + 1, progress = 'started' "
                "WHERE id = ? AND state IN ('queued', 'running')",
                (time.time(), job_id),
            )
            return cur.rowcount == 1

    def progress(self, job_id: str, text: str, fraction: float | None) -> None:
        with self._tx() as db:
            db.execute(
                "UPDATE jobs SET progress = ?, fraction = COALESCE(?, fraction) WHERE id = ? AND state = 'running'",
                (text, fraction, job_id),
            )

    def finish(self, job_id: str, state: str, *, exit_code: int | None, error: str = "") -> bool:
        """Mark an active job ``state`` (done, failed or cancelled); False if it had finished already."""
        assert state in FINISHED
        with self._tx() as db:
            cur = db.execute(
                "UPDATE jobs SET state = ?, exit_code = ?, error = ?, finished = ?, "
                "fraction = CASE WHEN ? = 'done' THEN 1.0 ELSE fraction END, "
                "dedup = CASE WHEN ? = 'done' THEN dedup ELSE NULL END WHERE id = ? AND state IN ('queued', 'running')",
                (state, exit_code, error, time.time(), state, state, job_id),
            )
            return cur.rowcount == 1

    def recover(self) -> list[Job]:
        """After a restart: running jobs back to the queue (failed after :data:`MAX_ATTEMPTS` runs); the queue, oldest first."""
        with self._tx() as db:
            db.execute(
                "UPDATE jobs SET state = 'failed', finished = ?, error = ?, note = ?, dedup = NULL "
                "WHERE state = 'running' AND attempts >= ?",
                (time.time(), f"the server stopped during each of its {MAX_ATTEMPTS} runs", "given up after restarts",
                 MAX_ATTEMPTS),
            )  # fmt: skip
            db.execute(
                "UPDATE jobs SET state = 'queued', started = NULL, fraction = NULL, progress = '', "
                "note = 're-queued: the server stopped during run ' || attempts || ' of it (attempts counts the runs started)' "
                "WHERE state = 'running'"
            )
            rows = db.execute("SELECT * FROM jobs WHERE state = 'queued' ORDER BY created").fetchall()
        return [_job(r) for r in rows]

    def interrupt(self) -> int:
        """At a graceful stop (SIGTERM, Ctrl-C): running jobs back to the queue, this run not counted toward
        :data:`MAX_ATTEMPTS` (the limit is for jobs that kill their server, not for a server stopped on purpose).
        Returns how many were re-queued."""
        with self._tx() as db:
            cur = db.execute(
                "UPDATE jobs SET state = 'queued', started = NULL, fraction = NULL, progress = '', "
                "attempts = MAX(attempts - 1, 0), note = 're-queued: the server was stopped while it ran (not counted "
                "as an attempt)' WHERE state = 'running'"
            )
            return cur.rowcount

    def integrity(self) -> str:
        """SQLite's own integrity check: ``ok`` for an intact store."""
        with self._lock:
            return str(self._db.execute("PRAGMA integrity_check").fetchone()[0])


def _job(row: sqlite3.Row) -> Job:
    d = dict(row)
    d["options"] = json.loads(d["options"])
    d["inputs"] = json.loads(d["inputs"])
    d["argv"] = json.loads(d["argv"])
    return Job(**d)
