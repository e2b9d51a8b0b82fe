"""A job as a dask task: run the real `tune` command line in a fresh directory and hand back what it wrote.

The task runs anywhere the cluster has a worker with quadtune installed: it gets the input files
as bytes and returns the output files as bytes, so the worker needs no file system shared with the
server. The command's stderr is a pseudo-terminal, so that the progress bar it draws only on a
terminal is drawn; its frames are read back as the job's progress, sent on a dask queue. Cancel is
a dask event the task polls: the command then gets SIGTERM, its own Ctrl-C path (exit 143, outputs
left whole), then SIGKILL if it has not stopped in :data:`GRACE` seconds.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import termios
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["CANCEL_PREFIX", "EVENTS_QUEUE", "dask_distributed", "parse_progress", "run_job"]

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


def run_job(job_id: str, argv: list[str], inputs: dict[str, bytes], events_queue: str) -> dict[str, Any]:
    """Run ``tune *argv`` in ``inputs/`` of a fresh directory; its outputs go to ``out/`` beside it.

    Returns ``exit_code``, ``cancelled``, ``stdout``, ``stderr`` (text) and ``files`` (path relative
    to ``out/`` -> bytes).
    """
    dd = dask_distributed()
    events, cancel = dd.Queue(events_queue), dd.Event(CANCEL_PREFIX + job_id)
    if cancel.is_set():
        return {"exit_code": None, "cancelled": True, "stdout": "", "stderr": "", "files": {}}
    with tempfile.TemporaryDirectory(prefix="quadtune-job-") as tmp:
        root = Path(tmp)
        (root / "inputs").mkdir()
        (root / "out").mkdir()
        for name, data in inputs.items():
            (root / "inputs" / name).write_bytes(data)
        events.put({"job": job_id, "event": "started"})
        code, cancelled, stdout, stderr = _run(job_id, argv, root / "inputs", events, cancel)
        files = {
            str(p.relative_to(root / "out")): p.read_bytes()
            for p in sorted((root / "out").rglob("*"))
            if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root / "out").parts)
        }
    return {"exit_code": code, "cancelled": cancelled, "stdout": stdout, "stderr": stderr, "files": files}


def _run(job_id: str, argv: list[str], cwd: Path, events: Any, cancel: Any) -> tuple[int, bool, str, str]:
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns for the bar
    env = os.environ | {"COLUMNS": "120", "TERM": "xterm", "NO_COLOR": "1"}
    with open(os.devnull, "rb") as stdin:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tuner", *argv], cwd=cwd, stdin=stdin, stdout=subprocess.PIPE, stderr=slave, env=env,
            start_new_session=True,  # its own process group: SIGTERM reaches it alone, and a Ctrl-C at the server does not
            preexec_fn=_end_with_parent,
        )  # fmt: skip
    os.close(slave)
    stdout_chunks: list[bytes] = []
    stderr_chunks: list[bytes] = []
    out_reader = threading.Thread(target=lambda: stdout_chunks.append(proc.stdout.read() if proc.stdout else b""), daemon=True)
    err_reader = threading.Thread(target=_read_pty, args=(master, stderr_chunks), daemon=True)
    out_reader.start()
    err_reader.start()
    cancelled, last_sent, sent_text = False, 0.0, ""
    while True:
        try:
            proc.wait(timeout=POLL)
            break
        except subprocess.TimeoutExpired:
            pass
        if not cancelled and cancel.is_set():
            cancelled = True
            proc.send_signal(signal.SIGTERM)
            threading.Timer(GRACE, _kill_if_running, args=(proc,)).start()
        now = time.monotonic()
        if now - last_sent >= POLL:
            latest = _latest_progress(b"".join(stderr_chunks).decode(errors="replace"))
            if latest is not None and latest[0] != sent_text:
                events.put({"job": job_id, "event": "progress", "text": latest[0], "fraction": latest[1]})
                sent_text, last_sent = latest[0], now
    out_reader.join()
    err_reader.join(timeout=5.0)
    with contextlib.suppress(OSError):
        os.close(master)
    stderr = _plain(b"".join(stderr_chunks).decode(errors="replace"))
    return proc.returncode, cancelled, b"".join(stdout_chunks).decode(errors="replace"), stderr


def _kill_if_running(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.kill()


def _end_with_parent() -> None:
    """In the child, before exec: SIGTERM when the worker dies (Linux), so a killed server leaves no orphan running its job."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _read_pty(fd: int, chunks: list[bytes]) -> None:
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:  # EIO: the command closed its end
            return
        if not data:
            return
        chunks.append(data)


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
