"""A job as a dask task: run the real `tune` command line in the job's own directory, its outputs written there.

The task gets the job's directory (``DATA/jobs/<id>/``, on a file system the worker shares with the
server: the same machine for a LocalCluster, a shared mount for a remote cluster) and runs the
command with ``inputs/`` as its working directory: the command reads its inputs (run logs of tens
of MB included) and writes ``out/`` itself, stdout goes to ``stdout.txt`` as it is printed, and
nothing travels back to the server but the exit code and the reason a limit stopped it. The
command's stderr is a pseudo-terminal, so that the progress bar it draws only on a terminal is
drawn; its frames are read back as the job's progress, sent on a dask queue, and the text of the
log is kept in ``stderr.txt``. Once the command has ended, :func:`tuner.serve.results.summarise`
reads what it wrote into ``results.json``.

Cancel is a dask event the task polls: the command then gets SIGTERM, its own Ctrl-C path (exit
143, outputs left whole), then SIGKILL if it has not stopped in :data:`GRACE` seconds. A command
that runs longer than its wall-time limit, or whose outputs grow past the output limit, is stopped
the same way and its job failed with the limit named.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tuner.serve.results import RESULTS

__all__ = ["CANCEL_PREFIX", "EVENTS_QUEUE", "STDERR", "STDOUT", "Limits", "dask_distributed", "parse_progress", "run_job"]

STDOUT, STDERR, STDERR_RAW = "stdout.txt", "stderr.txt", ".stderr.raw"
"""The command's output, in the job's directory beside ``out/``: its tables; its log as text; the terminal's bytes."""
MAX_LOG = 8 * 2**20
"""Most bytes of the command's stderr kept [bytes]; beyond it only the last frames are read, for progress."""

EVENTS_QUEUE = "quadtune-job-events"
"""Name prefix of the dask queue on which tasks report a job's start and progress to their server (one per server)."""
CANCEL_PREFIX = "quadtune-cancel-"
"""Name prefix of the dask event that asks a job's task to stop."""
GRACE = 10.0
"""Seconds a cancelled command has to stop after SIGTERM before SIGKILL."""
POLL = 0.5
"""Seconds between cancel checks and progress reports."""

_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\x1b[=>]")
_COUNT = re.compile(r"(\d[\d,]*)/(\d[\d,]*)")
_BAR = re.compile(r"[━╸╺─•]+")


def dask_distributed() -> Any:
    """The ``distributed`` module, untyped (its Queue, Event and Client have no annotations)."""
    import distributed

    return distributed


def parse_progress(frame: str) -> tuple[str, float | None] | None:
    """The text and completed share of one progress-bar frame (``tuning ━━━╸ 1/3 0:00:04``), or None if it is none."""
    text = _ANSI.sub("", frame).strip()
    match = _COUNT.search(text)
    if not text or match is None:
        return None
    done, total = (int(g.replace(",", "")) for g in match.groups())
    text = " ".join(_BAR.sub(" ", text).split())
    return text, (done / total if total else None)


@dataclass(frozen=True)
class Limits:
    """What one job may use: wall time [s] and bytes written (``out/`` and its logs together)."""

    wall_time: float = 3600.0
    output: int = 2 * 2**30


def run_job(job_id: str, where: str, argv: list[str], events_queue: str, limits: Limits | None = None) -> dict[str, Any]:
    """Run ``tune *argv`` in ``where/inputs``; its outputs go to ``where/out``, its logs and results beside them.

    Returns ``exit_code``, ``cancelled`` and ``limit`` (the sentence of the limit that stopped it, or "").
    """
    limits = limits or Limits()
    dd = dask_distributed()
    events, cancel = dd.Queue(events_queue), dd.Event(CANCEL_PREFIX + job_id)
    if cancel.is_set():
        return {"exit_code": None, "cancelled": True, "limit": ""}
    root = Path(where)
    out = root / "out"
    shutil.rmtree(out, ignore_errors=True)  # what a run its server did not see end left: this run starts afresh
    (root / RESULTS).unlink(missing_ok=True)
    out.mkdir()
    events.put({"job": job_id, "event": "started"})
    code, cancelled, limit = _run(job_id, argv, root, events, cancel, limits)
    if limit:
        shutil.rmtree(out, ignore_errors=True)  # a runaway output is not kept: the disk is the next job's too
        out.mkdir(exist_ok=True)
    elif code in (0, 1) and not cancelled:
        try:
            from tuner.serve.results import summarise

            _write_json(root / RESULTS, summarise(root, argv))
        except Exception as exc:  # the files are there all the same: say why the tables are not
            _write_json(root / RESULTS, {"error": f"the results could not be read back: {exc}"})
    return {"exit_code": code, "cancelled": cancelled, "limit": limit}


def _write_json(path: Path, value: dict[str, Any]) -> None:
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(json.dumps(value, allow_nan=False))
    os.replace(partial, path)


def _run(job_id: str, argv: list[str], root: Path, events: Any, cancel: Any, limits: Limits) -> tuple[int, bool, str]:
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns for the bar
    env = {k: v for k, v in os.environ.items() if k != "QUADTUNE_TOKEN"}  # the service's secret, not the job's
    env |= {"COLUMNS": "120", "TERM": "xterm", "NO_COLOR": "1"}
    with open(os.devnull, "rb") as stdin, open(root / STDOUT, "wb") as stdout:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tuner", *argv], cwd=root / "inputs", stdin=stdin, stdout=stdout, stderr=slave,
            env=env, start_new_session=True,  # its own process group: SIGTERM reaches it alone, not a Ctrl-C at the server
            preexec_fn=_end_with_parent,
        )  # fmt: skip
    os.close(slave)
    stderr = _Stderr(root / STDERR_RAW)
    err_reader = threading.Thread(target=_read_pty, args=(master, stderr), daemon=True)
    err_reader.start()
    started = time.monotonic()
    cancelled, limit, last_sent, sent_text = False, "", 0.0, ""
    while True:
        try:
            proc.wait(timeout=POLL)
            break
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if not cancelled and not limit:
            if cancel.is_set():
                cancelled = True
            elif now - started > limits.wall_time:
                limit = f"ran longer than the service's wall-time limit of {limits.wall_time:g} s (tune serve --max-wall-time)"
            elif _written(root) > limits.output:
                limit = _over(limits)
            if cancelled or limit:
                proc.send_signal(signal.SIGTERM)
                threading.Timer(GRACE, _kill_if_running, args=(proc,)).start()
        if now - last_sent >= POLL:
            latest = _latest_progress(stderr.tail())
            if latest is not None and latest[0] != sent_text:
                events.put({"job": job_id, "event": "progress", "text": latest[0], "fraction": latest[1]})
                sent_text, last_sent = latest[0], now
    if not cancelled and not limit and _written(root) > limits.output:  # a command that wrote it all between two looks
        limit = _over(limits)
    err_reader.join(timeout=5.0)
    with contextlib.suppress(OSError):
        os.close(master)
    stderr.close()
    (root / STDERR).write_text(_plain(stderr.text()))
    (root / STDERR_RAW).unlink(missing_ok=True)
    return proc.returncode, cancelled, limit


def _over(limits: Limits) -> str:
    return f"wrote more than the service's output limit of {limits.output} bytes (tune serve --max-output)"


class _Stderr:
    """The command's terminal output: written to ``path`` up to :data:`MAX_LOG` bytes, its last 64 kB kept for progress."""

    def __init__(self, path: Path) -> None:
        self.path, self.written = path, 0
        self._file = open(path, "wb")  # noqa: SIM115 (closed by close())
        self._tail = b""
        self._lock = threading.Lock()

    def append(self, data: bytes) -> None:
        with self._lock:
            if self.written < MAX_LOG:
                self._file.write(data[: MAX_LOG - self.written])
                self.written += min(len(data), MAX_LOG - self.written)
            self._tail = (self._tail + data)[-65536:]

    def tail(self) -> str:
        with self._lock:
            return self._tail.decode(errors="replace")

    def close(self) -> None:
        with self._lock:
            self._file.close()

    def text(self) -> str:
        return self.path.read_bytes().decode(errors="replace")


def _written(root: Path) -> int:
    """Bytes the job has written under ``root``: everything but its ``inputs/`` (the command's staging copies included)."""
    total = 0
    for dirpath, dirs, names in os.walk(root):
        if dirpath == str(root):
            dirs[:] = [d for d in dirs if d != "inputs"]
        for n in names:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(dirpath, n)).st_size
    return total


def _kill_if_running(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()


def _end_with_parent() -> None:
    """In the child, before exec: SIGTERM when the worker dies (Linux), so a killed server leaves no orphan running its job."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _read_pty(fd: int, sink: _Stderr) -> None:
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:  # EIO: the command closed its end
            return
        if not data:
            return
        sink.append(data)


def _latest_progress(text: str) -> tuple[str, float | None] | None:
    for frame in reversed(re.split(r"[\r\n]", text)[-50:]):
        found = parse_progress(frame)
        if found is not None:
            return found
    return None


def _plain(text: str) -> str:
    """The command's stderr as a log reads it: bar frames dropped, escapes stripped, CRLF as LF."""
    lines = []
    for line in text.replace("\r\n", "\n").split("\n"):
        last = _ANSI.sub("", line.rsplit("\r", 1)[-1])
        if last.strip() and parse_progress(last) is None:
            lines.append(last.rstrip())
    return "\n".join(lines) + ("\n" if lines else "")
