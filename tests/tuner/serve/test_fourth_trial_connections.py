"""The fourth hostile trial of issue 22, finding 1, against a real `tune serve` over loopback: at the total cap, with every
connection busy with answers nobody reads, a new connection made room by closing the connection just accepted (the real
client's, its head not yet read), so /api/health got a 503 from every address for as long as the attack lasted.

Attackers connect from other loopback addresses (127.0.0.2 ...: Linux routes all of 127.0.0.0/8 to lo). No time is
judged: a connection that waits without its head stands for a real client whose head a busy event loop has not read.
"""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator

import httpx
import pytest
from serving import PIPELINED, free_port, start_server, stop_server, unread, wait_for

TOTAL = 300
PER_CLIENT = 100
HEALTH = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"


@pytest.fixture(scope="module")
def port(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    where = tmp_path_factory.mktemp("serve")
    port = free_port()
    proc = start_server(where / "store", port, "--workers", "1", "--head-timeout", "60", "--max-connections", str(TOTAL),
                        "--max-connections-per-client", str(PER_CLIENT), log=where / "serve.log")  # fmt: skip
    try:
        yield port
    finally:
        stop_server(proc)


@pytest.fixture(scope="module")
def big(port: int) -> bytes:
    """A request for an answer larger than what the kernel buffers for a client that reads none: an excitation profile."""
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0) as http:
        made = http.post("/api/jobs/excite", files=[("options", (None, '{"axis": "pitch", "signal": "chirp", "duration": 300}'))])
        done = wait_for(http, made.json()["job"]["id"])
        assert done["state"] == "done", done
        path = f"/api/jobs/{done['id']}/artifacts/excite-pitch-chirp.csv"
        assert len(http.get(path).content) > 300_000, len(http.get(path).content)
    return f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode()


def answer(s: socket.socket) -> bytes:
    """Everything ``s`` receives until the server closes it (b"(reset)" if it was reset)."""
    s.settimeout(60.0)
    got = b""
    with contextlib.suppress(ConnectionResetError):
        while chunk := s.recv(65536):
            got += chunk
        return got
    return got or b"(reset)"


def health(port: int, source: str = "127.0.0.1") -> int:
    with httpx.Client(transport=httpx.HTTPTransport(local_address=source), timeout=60.0) as c:
        return c.get(f"http://127.0.0.1:{port}/api/health").status_code


def test_at_the_total_cap_a_connection_not_yet_read_outlives_the_connections_that_read_no_answers(port: int, big: bytes) -> None:
    sources = ("127.0.0.2", "127.0.0.3", "127.0.0.4")
    held = [s for source in sources for s in unread(port, source, PER_CLIENT, big)]  # the total cap, all unread
    try:
        time.sleep(8.0)  # every one being answered (its answer left unread) inside the service
        real = socket.create_connection(("127.0.0.1", port))  # accepted; its head "not yet read"
        try:
            time.sleep(0.3)
            held += unread(port, "127.0.0.5", 20, big)  # each over the cap: each makes room
            time.sleep(2.0)
            real.sendall(HEALTH)
            reply = answer(real)
        finally:
            real.close()
        # the trial: 503 "1000 connections at once, ...: this one was waiting for its request head"
        assert reply.startswith(b"HTTP/1.1 200 "), reply[:300]
        assert health(port) == 200
    finally:
        for s in held:
            s.close()


@pytest.mark.parametrize("kind", ["pipelined", "one-get", "one-big-get"])
def test_health_answers_while_unread_connections_over_the_total_cap_are_reopened(port: int, big: bytes, kind: str) -> None:
    """The trial's pipe4.py scaled to this server: 8 connections over the cap from 4 addresses, reopened 3 times."""
    request_ = {"pipelined": PIPELINED, "one-get": PIPELINED[: len(PIPELINED) // 300], "one-big-get": big}[kind]
    sources = ("127.0.0.6", "127.0.0.7", "127.0.0.8", "127.0.0.9")
    per = (TOTAL + 8) // len(sources)
    held: list[socket.socket] = []
    try:
        for _ in range(3):
            for s in held:
                s.close()
            held = [s for source in sources for s in unread(port, source, per, request_)]
            for _ in range(3):
                assert health(port) == 200  # the trial: 503 or no answer, from every address
                assert health(port, "127.0.0.10") == 200
    finally:
        for s in held:
            s.close()
