"""The connections `tune serve` holds: a deadline for each request head, and caps on connections in total and per client.

uvicorn (h11) has no timeout for a request head: a client that sends half a head and nothing more holds its
connection, and its file descriptor, for ever; ``timeout_keep_alive`` is unset by any byte received, and
``limit_concurrency`` answers 503 only once a head is complete. Some 20,000 such connections exhaust the process's
descriptors (``accept()`` fails with EMFILE, the dask nanny cannot read /proc, /api/health does not answer).

:func:`protocol` makes uvicorn's :class:`~uvicorn.protocols.http.h11_impl.H11Protocol` hold its connections to this:

- **Head deadline**: a connection waiting for a request head (a new one, or a kept-alive one after its response) must
  complete the head within ``head_timeout`` [s], else it gets a 408 (a silent close if it sent nothing) and is
  closed: one event-loop timer per connection, no thread. A body's pace is :class:`tuner.serve.guard.Guard`'s.
- **Caps**: at most ``total`` connections at once, and at most ``per_client`` from one client address. A connection over
  a cap makes room by closing another (of that address, or of any, for the total), chosen by
  :meth:`_Table.oldest_waiting`: first one whose client reads no answers (below), then one that has waited for a head
  for :data:`HEAD_GRACE` or longer (an attacker's, or an idle kept-alive one, which a client re-opens; it gets a 503),
  then one whose answer is not all taken by the kernel yet (a slow reader), and only when none of these is left one that
  has waited for less than :data:`HEAD_GRACE`, oldest first in each. A connection just accepted has its head in the
  kernel's buffer, not yet read by a busy event loop: at the cap, with every connection busy with answers nobody reads,
  the fourth trial saw each new connection close the one accepted just before it (the real client's), so /api/health was
  a 503 from everywhere. Only when every connection is busy with a request being answered is the new one refused, with a
  503. Either way a cap costs a descriptor for the time of one write, and /api/health keeps answering, even from the
  attacker's own address.
- **Bodies and answers**: a connection past its head whose body has come slower than
  :data:`~tuner.serve.guard.BODY_RATE` since the head counts as waiting too (in its place in the order), so bodies
  declared and never sent cannot hold a cap. A connection that is not reading its answers counts as *unread*: its
  transport is paused for writing (what was written is not being read), it is closing with answers still unwritten,
  or it has sent a request more than it has been answered (pipelined). When a cap needs room and no connection is
  waiting, the oldest unread one is aborted at once (no answer can reach a client that reads none). One whose client
  has read none of a response for ``head_timeout`` is aborted anyway.
- **Pipelining**: a request that arrives before the answer to the one before it has begun (pipelined: browsers,
  curl, httpx and `tune submit` never do) is not answered: that answer carries ``Connection: close`` and the
  connection ends with it (RFC 9112 section 9.3.2: a pipelining client sends again what a closed connection left
  unanswered). One that arrives once the answer has begun is served (a HEAD's answer is whole with its head, and its
  client's next request may come before the server has finished with it). So a connection that sends its requests
  at once makes the server write one answer: 1000 connections each pipelining 300 requests and reading none cost
  the event loop 1000 answers, as many as 1000 plain requests, not 300,000.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from typing import Any, ClassVar

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from tuner.serve.guard import BODY_RATE

__all__ = ["HEAD_GRACE", "HEAD_TIMEOUT", "MAX_CONNECTIONS", "MAX_PER_CLIENT", "ConnectionLimits", "protocol"]

HEAD_TIMEOUT = 10.0
"""[s] Default time a request head (request line and headers) may take from when the connection waits for one."""
MAX_CONNECTIONS = 1000
"""Default most connections held at once (each is a file descriptor)."""
MAX_PER_CLIENT = 64
"""Default most connections held at once from one client address (a browser opens 6 per origin)."""
HEAD_GRACE = 1.0
"""[s] A connection waiting for a head for less than this is closed to make room only when no other can be: a connection
just accepted has its head in the kernel's buffer, not yet read by a busy event loop."""


@dataclass(frozen=True)
class ConnectionLimits:
    """How long a head may take [s] and how many connections are held, in total and from one address."""

    head_timeout: float = HEAD_TIMEOUT
    total: int = MAX_CONNECTIONS
    per_client: int = MAX_PER_CLIENT


def _response(status: int, reason: str, detail: str, security: list[tuple[bytes, bytes]]) -> bytes:
    body = json.dumps({"detail": detail}).encode()
    head = [f"HTTP/1.1 {status} {reason}".encode(), b"content-type: application/json", b"connection: close",
            f"content-length: {len(body)}".encode(), *(k + b": " + v for k, v in security)]  # fmt: skip
    return b"\r\n".join(head) + b"\r\n\r\n" + body


class _Table:
    """The connections one server holds: all of them by client address, and those waiting for a head (oldest first)."""

    def __init__(self, limits: ConnectionLimits) -> None:
        self.limits = limits
        self.by_client: dict[str, dict[HeadDeadline, None]] = {}
        self.waiting: dict[HeadDeadline, None] = {}
        self.held: dict[HeadDeadline, None] = {}  # oldest first

    def oldest_waiting(self, client: str | None = None) -> HeadDeadline | None:
        """The connection to close to make room (of ``client``, or of any), in this order, oldest first in each: one
        whose client is not reading its answers (:meth:`HeadDeadline.unread`); one waiting for a head (or for a body
        slower than :data:`BODY_RATE`) for :data:`HEAD_GRACE` or longer; one with an answer not yet taken by the kernel
        (its client reads slowly); only then one that has waited for less than :data:`HEAD_GRACE`. None if every
        connection is busy with a request being answered."""
        pool = self.held if client is None else self.by_client.get(client, {})
        now = asyncio.get_running_loop().time()
        stale = unwritten = young = None
        for c in pool:  # oldest first
            if c.unread():
                return c
            if unwritten is None and c.transport is not None and c.transport.get_write_buffer_size() > 0:
                unwritten = c
            elif c in self.waiting:
                if c.body_on_pace():
                    continue
                if now - c.waiting_since >= HEAD_GRACE:
                    stale = stale or c
                else:
                    young = young or c
        return stale or unwritten or young

    def greediest(self, client: str) -> HeadDeadline | None:
        """With every connection busy, the youngest connection of the address holding the most, if that is more than
        ``client`` holds plus one: its request is aborted (an address with 63 requests in flight gives up one of them
        before a client with none is refused)."""
        most = max(self.by_client.values(), key=len, default={})
        if len(most) <= len(self.by_client.get(client, {})) + 1:
            return None
        return next(reversed(most))


class HeadDeadline(H11Protocol):
    """uvicorn's h11 protocol with a deadline for each request head and the caps of a :class:`_Table`."""

    table: ClassVar[_Table]
    security: ClassVar[list[tuple[bytes, bytes]]] = []

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._timer: asyncio.TimerHandle | None = None
        self._address = ""
        self._partial = False
        self._counted = False
        self._body_since: float | None = None  # [s] event-loop time the head of a request with a body came in
        self._body_seen = 0  # [bytes] received since then
        self._stuck: asyncio.TimerHandle | None = None
        self.waiting_since = 0.0  # [s] event-loop time it began to wait for its head

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        table, limits = self.table, self.table.limits
        self._address = self.client[0] if self.client else ""
        mine = table.by_client.get(self._address, {})
        if len(mine) >= limits.per_client:
            victim = table.oldest_waiting(self._address)
            detail = (f"{limits.per_client} connections from {self._address} at once, the service's limit "
                      "(tune serve --max-connections-per-client)")  # fmt: skip
            if victim is None:
                self._shed(503, "Service Unavailable", detail)
                return
            victim._evict(503, "Service Unavailable", detail)
        if len(table.held) >= limits.total:
            victim = table.oldest_waiting()
            detail = f"{limits.total} connections at once, the service's limit (tune serve --max-connections)"
            if victim is None and (victim := table.greediest(self._address)) is not None:
                victim._forget()  # busy with a request: no answer of ours may go before (or into) its own
                victim.transport.abort()
            elif victim is None:
                self._shed(503, "Service Unavailable", detail)
                return
            else:
                victim._evict(503, "Service Unavailable", detail)
        table.by_client.setdefault(self._address, {})[self] = None
        table.held[self] = None
        self._counted = True
        self._wait_for_head()

    def data_received(self, data: bytes) -> None:
        if self in self.table.waiting:
            self._partial = True
        if self._body_since is not None:
            self._body_seen += len(data)
        super().data_received(data)
        if self._pipelined() and not self.cycle.response_started:
            self.cycle.keep_alive = False  # its answer is the connection's last: the requests behind it are not answered
        if self.cycle is None or self.cycle.response_complete or self.transport.is_closing():
            return
        if self.conn.their_state is not h11.SEND_BODY:  # the head (and body) is in: a request runs
            self._stop_waiting()
        elif self._body_since is None:  # the head is in, its body is not: waiting still, now for the body
            self._cancel_timer()
            self._body_since, self._body_seen = self.loop.time(), 0

    def body_on_pace(self) -> bool:
        """Whether this connection is receiving a request body at :data:`BODY_RATE` or faster (False while it waits
        for a head: a head is sent at once)."""
        if self._body_since is None:
            return False
        return self._body_seen >= (self.loop.time() - self._body_since) * BODY_RATE

    def unread(self) -> bool:
        """Whether this connection's client is not reading its answers: the transport is paused for writing, or closing
        with answers unwritten, or a request is buffered behind the one being answered (pipelined)."""
        if self.flow is None or self.transport is None:
            return False
        if self.flow.write_paused or (self.transport.is_closing() and self.transport.get_write_buffer_size() > 0):
            return True
        return self._pipelined()

    def _pipelined(self) -> bool:
        """Whether a request is being answered and bytes of another are in already (sent before its answer was read)."""
        return (self.cycle is not None and not self.cycle.response_complete and self.conn.their_state is h11.DONE
                and bool(self.conn.trailing_data[0]))  # fmt: skip

    def pause_writing(self) -> None:
        """The client reads no more of a response: if it has read nothing in ``head_timeout``, the connection is
        closed (a client that pipelines requests and reads no answers would hold its slot for ever)."""
        super().pause_writing()
        if self._stuck is None:
            self._stuck = self.loop.call_later(self.table.limits.head_timeout, self._unread)

    def resume_writing(self) -> None:
        super().resume_writing()
        if self._stuck is not None:
            self._stuck.cancel()
            self._stuck = None

    def _unread(self) -> None:
        self._stuck = None
        self._forget()
        self.transport.abort()  # what is buffered will not be read: no answer can be written either

    def _evict(self, status: int, reason: str, detail: str) -> None:
        """Make room: a connection waiting gets ``status`` and is closed; one whose client reads no answers is aborted
        (an answer would stay in its buffer, and the descriptor with it)."""
        if self.unread():
            self._forget()
            self.transport.abort()
        else:
            self._shed(status, reason, detail + self.waiting_for())

    def waiting_for(self) -> str:
        if self._body_since is None:
            return ": this one was waiting for its request head"
        return f": this one was waiting for its request body (slower than {BODY_RATE} bytes/s)"

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.transport.is_closing():
            if self.transport.get_write_buffer_size() > 0 and self._stuck is None:  # an answer still to be read
                self._stuck = self.loop.call_later(self.table.limits.head_timeout, self._unread)
        elif self.cycle is None or self.cycle.response_complete:
            self._wait_for_head()  # kept alive: the next head has its own deadline

    def connection_lost(self, exc: Exception | None) -> None:
        self._forget()
        super().connection_lost(exc)

    def send_400_response(self, msg: str) -> None:
        """uvicorn's 400 for a request h11 cannot parse, with the service's security headers."""
        self.transport.write(_response(400, "Bad Request", msg, self.security))
        self.transport.close()

    def _wait_for_head(self) -> None:
        self._stop_waiting()
        self._partial = False
        self.table.waiting[self] = None
        self.waiting_since = self.loop.time()
        self._timer = self.loop.call_later(self.table.limits.head_timeout, self._late)

    def _stop_waiting(self) -> None:
        self.table.waiting.pop(self, None)
        self._body_since = None
        self._cancel_timer()

    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _late(self) -> None:
        self._timer = None
        if self._partial:
            self._shed(408, "Request Timeout", f"request head not received in {self.table.limits.head_timeout:g} s "
                       "(tune serve --head-timeout)")  # fmt: skip
        else:
            self._forget()
            self._close()

    def _close(self) -> None:
        """Close, or abort if an answer is still unwritten (its client is not reading: the close would wait for it)."""
        if self.transport.get_write_buffer_size() > 0:
            self.transport.abort()
        else:
            self.transport.close()

    def _forget(self) -> None:
        self._stop_waiting()
        if self._stuck is not None:
            self._stuck.cancel()
            self._stuck = None
        if self._counted:
            self._counted = False
            self.table.held.pop(self, None)
            mine = self.table.by_client.get(self._address, {})
            mine.pop(self, None)
            if not mine:
                self.table.by_client.pop(self._address, None)

    def _shed(self, status: int, reason: str, detail: str) -> None:
        """Answer ``status`` and close: the connection is no longer counted from here on (its descriptor is closed as
        soon as the answer is written)."""
        self._forget()
        if self.transport.get_write_buffer_size() > 0:  # an answer unread before this one: this one would wait too
            self.transport.abort()
        elif not self.transport.is_closing():
            self.transport.write(_response(status, reason, detail, self.security))
            self.transport.close()


def protocol(limits: ConnectionLimits, security: list[tuple[bytes, bytes]]) -> type[HeadDeadline]:
    """The protocol class to give uvicorn (``http=``): one table of connections per server; ``security``: the headers
    every response carries (:mod:`tuner.serve.guard`)."""
    return type("GuardedH11Protocol", (HeadDeadline,), {"table": _Table(limits), "security": list(security)})
