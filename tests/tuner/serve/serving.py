"""Helpers of the service tests: a job followed to its end, a free port, a `tune serve` subprocess."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import httpx

FINAL = ("done", "failed", "cancelled")


class Served(NamedTuple):
    """A `tune serve` of the module: its URL, its store (``--data``) and its log (stdout and stderr)."""

    url: str
    store: Path
    log: Path


def wait_for(client: Any, job_id: str, states: tuple[str, ...] = FINAL, timeout: float = 400.0,
             headers: dict[str, str] | None = None) -> dict[str, Any]:  # fmt: skip
    """Poll ``GET /api/jobs/<id>`` until the job is in one of ``states``."""
    deadline = time.monotonic() + timeout
    while True:
        job: dict[str, Any] = client.get(f"/api/jobs/{job_id}", headers=headers).json()
        if job["state"] in states:
            return job
        assert time.monotonic() < deadline, f"job {job_id} still {job['state']} after {timeout} s: {job}"
        time.sleep(0.3)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(data: Path, port: int, *extra: str, log: Path) -> subprocess.Popen[bytes]:
    """`tune serve` in a subprocess, returned once /api/health answers (a 401 with --token)."""
    with open(log, "ab") as sink:
        proc = subprocess.Popen([sys.executable, "-m", "tuner", "serve", "--data", str(data), "--port", str(port), *extra],
                                stdout=sink, stderr=sink, env=os.environ | {"PYTHONUNBUFFERED": "1"})  # fmt: skip
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"tune serve exited with {proc.returncode}: {log.read_text()}"
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2.0).status_code in (200, 401):  # 401: a --token
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.3)
    proc.kill()
    raise AssertionError(f"tune serve did not answer in 90 s: {log.read_text()}")


@contextlib.contextmanager
def serving(where: Path, workers: int) -> Iterator[str]:
    """A `tune serve` of ``workers`` on a free port with its store in ``where/store`` (log ``where/serve.log``): its URL.

    Stopped as a user stops it, by SIGTERM (killed if it has not stopped in 60 s).
    """
    port = free_port()
    proc = start_server(where / "store", port, "--workers", str(workers), log=where / "serve.log")
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_server(proc)


def stop_server(proc: subprocess.Popen[bytes]) -> None:
    """Stop a `tune serve` as a user stops it, by SIGTERM; killed if it has not stopped in 60 s."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()



PIPELINED = b"GET /openapi.json HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n" * 300  # some MB of answers if all were answered


def unread(port: int, source: str, n: int, request: bytes = PIPELINED, rcvbuf: int = 256) -> list[socket.socket]:
    """``n`` connections from ``source`` that each send ``request`` and read nothing (a ``rcvbuf``-byte receive buffer)."""
    held = []
    for _ in range(n):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        s.bind((source, 0))
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        with contextlib.suppress(BlockingIOError):  # what the kernel takes at once: the rest is never sent
            s.send(request)
        held.append(s)
    return held


def run_main(*args: str, cwd: Path | None = None) -> tuple[int, str, str]:
    """`tune` run in this process by its own entry point (``tuner.cli.main``): exit code, stdout, stderr.

    The CLI's reference answers without a second interpreter's start-up: its messages are the same.
    """
    import contextlib
    import io
    import signal

    import tuner.cli

    saved = sys.argv, os.getcwd(), signal.getsignal(signal.SIGTERM)
    out, err = io.StringIO(), io.StringIO()
    sys.argv = ["tune", *args]
    if cwd is not None:
        os.chdir(cwd)
    code: Any = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            tuner.cli.main()
    except SystemExit as exc:
        code = exc.code
    finally:
        sys.argv = saved[0]
        os.chdir(saved[1])
        signal.signal(signal.SIGTERM, saved[2])
    return int(code or 0), out.getvalue(), err.getvalue()


def cli_error(*args: str, cwd: Path | None = None) -> str:
    """The one line `tune` prints for bad input (exit code 2), without its ``tune: error:`` prefix."""
    code, _, err = run_main(*args, cwd=cwd)
    assert code == 2, err
    (line,) = err.splitlines()
    return line.removeprefix("tune: error: ")
