"""Connections a real `tune serve` holds (issue 22, the third trial's finding 1): half request heads are closed by the head
deadline, a client address over its cap and a server at its total cap make room, and /api/health answers throughout.

The attack of the trial, scaled down: each connection sends half a request head and nothing more. Attackers connect from
other loopback addresses (127.0.0.2 ...: Linux routes all of 127.0.0.0/8 to lo) so that a cap per address can be seen.
Times are judged only from below (no timer fires early); from above a generous bound only says "it was closed at all".
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from serving import PIPELINED, free_port, start_server, stop_server, unread

HEAD_TIMEOUT = 20.0
TOTAL = 300
PER_CLIENT = 100
RESET = b"(reset)"
HALF_HEAD = b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n"  # no blank line: the head never ends
NO_BODY = (b"POST /api/jobs/design HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=XX\r\n"
           b"Content-Length: 1000\r\n\r\n")  # a whole head, a small body declared and never sent (the second trial)
NO_CHUNKS = NO_BODY.replace(b"Content-Length: 1000", b"Transfer-Encoding: chunked")


@pytest.fixture(scope="module")
def port(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    where = tmp_path_factory.mktemp("serve")
    port = free_port()
    proc = start_server(where / "store", port, "--workers", "1", "--head-timeout", str(HEAD_TIMEOUT),
                        "--max-connections", str(TOTAL), "--max-connections-per-client", str(PER_CLIENT),
                        log=where / "serve.log")  # fmt: skip
    try:
        yield port
    finally:
        stop_server(proc)


def half_head(port: int, source: str) -> tuple[socket.socket, float]:
    """A connection from ``source`` that sends half a request head: it and when it was opened (monotonic, before connect)."""
    s = socket.socket()
    s.bind((source, 0))
    opened = time.monotonic()
    s.connect(("127.0.0.1", port))
    s.sendall(HALF_HEAD)
    return s, opened


def answers(socks: list[socket.socket], within: float) -> dict[socket.socket, tuple[bytes, float]]:
    """What each socket received until the server closed it, and when the close was seen (monotonic)."""
    got: dict[socket.socket, bytearray] = {s: bytearray() for s in socks}
    closed: dict[socket.socket, tuple[bytes, float]] = {}
    deadline = time.monotonic() + within
    while len(closed) < len(socks) and time.monotonic() < deadline:
        readable, _, _ = select.select([s for s in socks if s not in closed], [], [], 1.0)
        for s in readable:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:  # closed before the server read what it sent: the answer is lost
                closed[s] = (bytes(got[s]) or RESET, time.monotonic())
                continue
            if chunk:
                got[s] += chunk
            else:
                closed[s] = (bytes(got[s]), time.monotonic())
    return closed


def one_response(s: socket.socket) -> bytes:
    """One whole response (head and its Content-Length of body) read from ``s``."""
    got = b""
    while b"\r\n\r\n" not in got:
        got += s.recv(65536)
    head, _, body = got.partition(b"\r\n\r\n")
    length = int(next(ln for ln in head.lower().split(b"\r\n") if ln.startswith(b"content-length:")).split(b":")[1])
    while len(body) < length:
        body += s.recv(65536)
    return head + b"\r\n\r\n" + body


def health(port: int, source: str = "127.0.0.1") -> int:
    with httpx.Client(transport=httpx.HTTPTransport(local_address=source), timeout=30.0) as c:
        return c.get(f"http://127.0.0.1:{port}/api/health").status_code


def test_a_client_over_its_cap_loses_its_oldest_waiting_connections_and_its_real_request_is_served(port: int) -> None:
    held = [half_head(port, "127.0.0.5")[0] for _ in range(PER_CLIENT + 20)]
    try:
        first = answers(held[:20], within=HEAD_TIMEOUT * 3)  # made room for the 20 after them
        assert len(first) == 20
        for reply, _ in first.values():
            if reply == RESET:  # closed by the server before it had read their half head: no deadline could be that
                continue
            assert reply.startswith(b"HTTP/1.1 503 "), reply
            assert f"{PER_CLIENT} connections from 127.0.0.5 at once".encode() in reply
            assert b"x-content-type-options: nosniff" in reply
        assert health(port, "127.0.0.5") == 200  # the attacker's own address, at its cap: a real request still answers
        assert health(port) == 200
    finally:
        for s in held:
            s.close()


def test_connections_withholding_their_body_make_room_for_a_real_request_from_the_same_address(port: int) -> None:
    held = []
    for i in range(PER_CLIENT):
        s = socket.socket()
        s.bind(("127.0.0.6", 0))
        s.connect(("127.0.0.1", port))
        s.sendall(NO_CHUNKS if i % 4 == 0 else NO_BODY)
        held.append(s)
    try:
        assert health(port) == 200  # another address: the server has read the heads before (one event loop, in order)
        time.sleep(0.5)
        assert health(port, "127.0.0.6") == 200  # the address at its cap, every connection past its head
        first = answers(held[:1], within=60.0)
        assert held[0] in first
        reply = first[held[0]][0]
        assert reply == RESET or (reply.startswith(b"HTTP/1.1 503 ") and b"waiting for its request body" in reply), reply
        assert health(port, "127.0.0.6") == 200
    finally:
        for s in held:
            s.close()


def pipelining(port: int, source: str, n: int) -> list[socket.socket]:
    """``n`` connections from ``source`` that each pipeline 300 requests and read nothing (a tiny receive buffer)."""
    return unread(port, source, n, PIPELINED, rcvbuf=1024)


def test_connections_that_pipeline_requests_and_read_no_answers_leave_health_to_their_address(port: int) -> None:
    held = pipelining(port, "127.0.0.7", PER_CLIENT)  # the address's cap, every connection busy with unread answers
    try:
        for _ in range(5):  # the third trial: a 503 (the cap held by connections counted busy) until the write deadline
            assert health(port, "127.0.0.7") == 200
            assert health(port) == 200
    finally:
        for s in held:
            s.close()


def test_connections_that_pipeline_requests_from_many_addresses_leave_health_to_everyone(port: int) -> None:
    sources = ("127.0.0.8", "127.0.0.9", "127.0.0.10")
    held = [s for source in sources for s in pipelining(port, source, PER_CLIENT)]  # the total cap, all unread
    try:
        for _ in range(5):  # the third trial: no answer at all (the event loop writing 300 answers per connection)
            assert health(port) == 200
            assert health(port, "127.0.0.8") == 200
    finally:
        for s in held:
            s.close()


def test_a_pipelining_client_gets_one_answer_and_the_connection_closes(port: int) -> None:
    with socket.create_connection(("127.0.0.1", port)) as s:
        s.sendall(PIPELINED)
        ((reply, _),) = answers([s], within=HEAD_TIMEOUT * 3).values()
    assert reply.count(b"HTTP/1.1 ") == 1, reply.count(b"HTTP/1.1 ")  # not 300: the requests behind it are not served
    head = reply.partition(b"\r\n\r\n")[0].lower()
    assert head.startswith(b"http/1.1 200 ") and b"\r\nconnection: close" in head, head


def test_half_heads_are_closed_by_the_head_deadline_and_health_answers_meanwhile(port: int) -> None:
    sources = ("127.0.0.2", "127.0.0.3", "127.0.0.4")
    opened = dict(half_head(port, source) for source in sources for _ in range(PER_CLIENT))  # the total cap reached
    keep_alive = socket.create_connection(("127.0.0.1", port))  # a full request first, then half of the next head
    keep_alive.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    assert one_response(keep_alive).startswith(b"HTTP/1.1 200 ")
    opened[keep_alive] = time.monotonic()
    keep_alive.sendall(HALF_HEAD)
    held = list(opened)
    try:
        assert len(held) == TOTAL + 1
        for _ in range(3):
            assert health(port) == 200
        answered = dict(answers(held, within=HEAD_TIMEOUT + 120.0))
        assert len(answered) == len(held), f"{len(held) - len(answered)} half heads still open"
        made_room = [s for s, (reply, _) in answered.items() if reply.startswith(b"HTTP/1.1 503 ") or reply == RESET]
        late = [s for s, (reply, _) in answered.items() if reply.startswith(b"HTTP/1.1 408 ")]
        assert len(made_room) + len(late) == len(held), {r[:40] for r, _ in answered.values()}
        assert 1 <= len(made_room) <= 4  # the total was reached: room made by the oldest waiting, no more
        assert keep_alive in late
        for s in late:
            reply, seen = answered[s]
            assert f"request head not received in {HEAD_TIMEOUT:g} s".encode() in reply
            assert b"x-content-type-options: nosniff" in reply
            assert seen - opened[s] >= HEAD_TIMEOUT - 0.05  # the deadline, never before it
        for s in made_room:
            assert answered[s][0] == RESET or f"{TOTAL} connections at once".encode() in answered[s][0]
        assert health(port) == 200
    finally:
        for s in held:
            s.close()


def test_a_request_uvicorn_cannot_parse_is_a_400_with_the_security_headers(port: int) -> None:
    with socket.create_connection(("127.0.0.1", port)) as s:
        s.sendall(b"NOT HTTP AT ALL\r\n\r\n")
        reply = answers([s], within=60.0)[s][0]
    assert reply.startswith(b"HTTP/1.1 400 "), reply
    assert b"x-content-type-options: nosniff" in reply and b"content-security-policy:" in reply


def test_a_cap_beyond_what_the_process_may_open_is_refused(tmp_path: Path) -> None:
    from serving import cli_error

    line = cli_error("serve", "--data", str(tmp_path / "s"), "--max-connections", "100000000")
    assert line.startswith("option: --max-connections = 100000000: expected from 1 to "), line
