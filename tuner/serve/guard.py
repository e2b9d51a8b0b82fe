"""Who may talk to `tune serve` and how: the Host it answers to, the origin of a write, the token, the size of a body.

- **Host**: a request whose ``Host`` is not a name the server is bound to is refused (400) before any
  route runs, so a page on ``attacker.example`` that DNS-rebinds its name to 127.0.0.1 reads nothing.
  An IP literal cannot be rebound, but must be the bind's own (any on a wildcard bind), spelt as a browser spells it;
  a DNS name must be one the server was given (``--allow-host``), ``localhost`` on a loopback or wildcard bind, or, on
  a wildcard bind, this machine's own host name: exactly, without a trailing dot, with at most a numeric port.
- **Writes** (submit, cancel, delete) from a browser must come from the service's own page: a
  ``Sec-Fetch-Site`` other than ``same-origin`` (``none`` with the token), or an ``Origin`` other than the one the
  ``Host`` names, is a 403, even on loopback (a page on another origin can post a multipart form
  without any CORS preflight). Clients that are not browsers send neither header.
- **The token**, when one is set, is needed by every request but the page (``/``, ``/static/``) and the schema
  (``/openapi.json``), reads included, checked here before any route is looked up (so a redirect, a 404 or a 405
  tells nothing of the routes); off loopback it is needed, and without one no write is allowed.
- **Bodies**: larger than the limit is a 413; more uploads at once than the limit is a 429 (a body of at most
  :data:`SMALL_BODY` is no upload), unless one of them has come slower than :data:`ROOM_RATE` on average since
  :data:`ROOM_AFTER` after it began, young or old: the slowest such is stopped with a 408 and its slot goes to the
  new upload (so holding every slot costs an attacker :data:`ROOM_RATE` per slot, and a slot held that fast is free
  again within a minute at the 32 MiB limit); a body slower than ``--body-timeout`` plus a second per
  :data:`BODY_RATE` is a 408.
- **Headers** on every response: ``nosniff``, no framing, no referrer, and a CSP that lets the page
  run only its own script; an artifact carries its own (``sandbox``). The jobs' data (``/api``, ``/metrics``) is
  ``Cache-Control: no-store``, ``Vary: Authorization``. A request that repeats a header of :data:`ONCE` is a 400; a
  ``HEAD`` is answered as its ``GET`` without the body.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import re
import secrets
import socket
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

from fastapi import HTTPException, Request
from starlette.requests import ClientDisconnect

__all__ = [
    "BODY_RATE", "PAGE_CSP", "ROOM_RATE", "SECURITY_HEADERS", "SMALL_BODY", "Guard", "allowed_hosts", "check_token",
    "check_write_origin", "host_name",
    "is_loopback",
]  # fmt: skip

PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
"""The page's Content-Security-Policy: its own script and style only, images from the API (as blobs)."""
_HEADERS = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"), (b"referrer-policy", b"no-referrer"),
            (b"cross-origin-resource-policy", b"same-origin")]  # fmt: skip
SECURITY_HEADERS = [*_HEADERS, (b"content-security-policy", PAGE_CSP.encode())]
"""What every response carries unless it sets its own (an artifact's CSP)."""

SMALL_BODY = 64 * 1024
"""A request whose Content-Length is at most this [bytes] (a form of options, a rig or spec file) is no upload: not counted
against ``--max-uploads``."""
BODY_RATE = 64 * 1024
"""[bytes/s] Each of these received gives a body one more second past ``--body-timeout``: a body sent slower than this
(a client that sends a byte a second) is cut off with a 408, one at this rate or faster never is."""

ROOM_RATE = 1024 * 1024
"""[bytes/s] With every ``--max-uploads`` slot taken, a new upload stops the slowest upload whose average rate since it
began is below this (a 26 MB run log over a 2 MB/s Wi-Fi link is never stopped; one over a slower link only when
every slot is taken and another upload comes)."""

ASGIApp = Callable[[MutableMapping[str, Any], Callable[[], Awaitable[Any]], Callable[[Any], Awaitable[None]]], Awaitable[None]]


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def allowed_hosts(bound: str, extra: tuple[str, ...] = ()) -> frozenset[str] | None:
    """The DNS names a server bound to ``bound`` answers to (lower case), besides the IP literals of
    :func:`host_allowed`: the ``--allow-host`` names, ``localhost`` on a loopback or wildcard bind, the machine's own
    names on a wildcard bind."""
    names = {n.lower().rstrip(".") for n in extra}
    if is_loopback(bound) or bound in _WILDCARD:
        names.add("localhost")
    if not _is_ip(bound) and bound:
        names.add(bound.lower())
    if bound in _WILDCARD:
        names |= {socket.gethostname().lower(), socket.getfqdn().lower()}
    return frozenset(names)


_WILDCARD = ("0.0.0.0", "::", "")
_PORT = re.compile(r"(:[0-9]{1,5})?")


def host_name(host_header: str) -> str | None:
    """The name of a ``Host`` header without its port (``[::1]:8765`` -> ``::1``), lower case; None unless it is a
    name or IP literal (an IPv6 one in brackets) with at most a numeric port (RFC 9110 section 7.2)."""
    h = host_header.lower()
    if h.startswith("["):
        name, bracket, port = h[1:].partition("]")
        if not bracket or ":" not in name or not _is_ip(name):
            return None
    else:
        name, colon, port = h.partition(":")
        port = colon + port
    return name if name and _PORT.fullmatch(port) else None


def host_allowed(host_header: str, bound: str, names: frozenset[str] | None) -> bool:
    """Whether a request with ``Host: host_header`` is addressed to this server: an IP literal must be the bind's own
    (in its canonical spelling; any on a wildcard bind, ``127.0.0.1`` or ``::1`` on a ``localhost`` bind), a DNS name
    one of ``names`` exactly (no trailing dot). IP literals cannot be rebound; a DNS name is the operator's."""
    name = host_name(host_header)
    if name is None:
        return False
    if _is_ip(name):
        if str(ipaddress.ip_address(name)) != name:  # 127.000.0.1, ::0:1: not the spelling a browser sends
            return False
        if bound in _WILDCARD:
            return True
        if bound == "localhost":
            return name in ("127.0.0.1", "::1")
        return _is_ip(bound) and name == str(ipaddress.ip_address(bound))
    return names is not None and name in names


def check_write_origin(request: Request, token: str | None = None) -> None:
    """A write from a browser page on another origin is a 403 (Sec-Fetch-Site, else Origin against the Host).

    ``Sec-Fetch-Site: none`` (a request the user started, not a page: the service's page sends ``same-origin``)
    passes only with the service's ``token``.
    """
    site = request.headers.get("sec-fetch-site")
    if site == "none" and token is not None and _bearer_is(request, token):
        pass
    elif site is not None and site != "same-origin":
        raise HTTPException(403, f"a write from another site (Sec-Fetch-Site: {site}) is refused: use the service's own page"
                            + (" or send the token" if site == "none" else ""))  # fmt: skip
    origin = request.headers.get("origin")
    if origin is not None:
        own = f"{request.url.scheme}://{request.headers.get('host', '')}"
        if origin.lower() != own.lower():
            raise HTTPException(403, f"a write from the origin {origin[:80]} is refused: use the service's own page ({own})")


def check_token(request: Request, token: str | None) -> None:
    """``Authorization: Bearer <token>`` (the scheme in any case, RFC 7235) or a 401."""
    if token is None or not _bearer_is(request, token):
        raise HTTPException(401, "this needs 'Authorization: Bearer <token>' (tune serve --token)",
                            headers={"WWW-Authenticate": "Bearer"})  # fmt: skip


def _bearer_is(request: Request, token: str) -> bool:
    scheme, _, credentials = request.headers.get("authorization", "").strip().partition(" ")
    given = credentials.strip() if scheme.lower() == "bearer" else ""
    return secrets.compare_digest(given.encode(), token.encode())


class _TooLarge(BaseException):
    """A body over the limit: a BaseException, which FastAPI's body parsing (any Exception: a 400) lets through."""


class _TooSlow(BaseException):
    """A body that has not arrived in its time (:data:`BODY_RATE`)."""


_log = logging.getLogger("quadtune.serve")

ONCE = (b"host", b"origin", b"sec-fetch-site", b"authorization", b"content-length", b"content-type")
"""Headers a request may carry once: with two, the checks here would judge the first and another reader the second."""
_PRIVATE = [(b"cache-control", b"no-store"), (b"vary", b"Authorization")]

ROOM_AFTER = 0.25
"""[s] The head grace of an upload: with every slot taken, an upload is stopped to make room if fewer than
:data:`ROOM_RATE` bytes per second since ``ROOM_AFTER`` after it began have come (so none younger than this is, its
first bytes may still be on their way; an upload reopened every 0.9 s was never stopped at 1 s)."""


class _Receiving:
    """An upload being received: when it started (event-loop time [s]), the bytes in so far, whether it was stopped,
    whether its body is all in (then it is never stopped: what is left is the service's work)."""

    def __init__(self, start: float) -> None:
        self.start, self.seen, self.counted, self.whole = start, 0, True, False
        self.evicted = asyncio.Event()


class Guard:
    """ASGI middleware: the Host check, the security headers, the body limit and the cap on uploads at once."""

    def __init__(self, app: ASGIApp, *, bound: str, names: frozenset[str] | None, limit: int, uploads: int,
                 body_timeout: float = 30.0, token: str | None = None) -> None:  # fmt: skip
        self.app, self.bound, self.names, self.limit, self.token = app, bound, names, limit, token
        self.uploads, self.receiving, self.body_timeout = uploads, 0, body_timeout
        self.active: set[_Receiving] = set()

    async def __call__(self, scope: MutableMapping[str, Any], receive: Callable[[], Awaitable[Any]],
                       send: Callable[[Any], Awaitable[None]]) -> None:  # fmt: skip
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        names = [k.lower() for k, _ in scope["headers"]]
        twice = next((n for n in ONCE if names.count(n) > 1), None)
        if twice is not None:  # which one counts would be this parser's choice, not necessarily a proxy's or a browser's
            await _refuse(send, 400, f"the header {twice.decode()} more than once: send it once")
            return
        headers = dict(scope["headers"])
        if scope["method"] == "HEAD":  # a GET whose body uvicorn leaves out (RFC 9110 section 9.3.2)
            scope = {**scope, "method": "GET"}
        private = scope["path"].startswith("/api/") or scope["path"] == "/metrics"
        host = headers.get(b"host", b"").decode("latin-1")
        if not host_allowed(host, self.bound, self.names):
            await _refuse(send, 400, f"Host {host[:80]!r} is not a name this service is bound to (tune serve --allow-host)")
            return
        if self.token is not None and not _is_open(scope["path"]) and not _bearer_is(Request(scope), self.token):
            await _refuse(send, 401, "this needs 'Authorization: Bearer <token>' (tune serve --token)",
                          extra=[(b"www-authenticate", b"Bearer"), *_PRIVATE])  # fmt: skip
            return
        length = headers.get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            await _refuse(send, 413, f"request body over the service's limit of {self.limit} bytes")
            return
        body = scope["method"] in ("POST", "PUT", "PATCH") and (length is None or length != b"0")
        upload = body and (length is None or not length.isdigit() or int(length) > SMALL_BODY)  # a form of options is none
        loop = asyncio.get_running_loop()
        if upload and self.receiving >= self.uploads and not self._make_room(loop.time()):
            await _refuse(send, 429, f"{self.uploads} uploads are being received already (tune serve --max-uploads): "
                          "try again when one has finished", retry=True)  # fmt: skip
            return
        seen, started, received = 0, False, not body
        deadline = loop.time() + self.body_timeout
        me = _Receiving(loop.time())

        async def counted() -> Any:
            nonlocal seen, received
            if received:  # the body is in (or there is none): a response may wait for the disconnect as long as it likes
                return await receive()
            message_task = asyncio.ensure_future(receive())
            room_task = asyncio.ensure_future(me.evicted.wait())
            done, _ = await asyncio.wait({message_task, room_task}, return_when=asyncio.FIRST_COMPLETED,
                                         timeout=max(deadline + seen / BODY_RATE - loop.time(), 0.0))  # fmt: skip
            room_task.cancel()
            if message_task not in done:
                message_task.cancel()
                raise _TooSlow
            message = message_task.result()
            seen += len(message.get("body", b""))
            me.seen = seen
            received = message["type"] != "http.request" or not message.get("more_body", False)
            me.whole = received
            if seen > self.limit:
                raise _TooLarge
            return message

        async def with_headers(message: Any) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                have = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in _HEADERS if k not in have]
                if private:  # the jobs' data, token-gated when a token is set: no cache keeps it past the session
                    extra += [(k, v) for k, v in _PRIVATE if k not in have]
                if b"content-security-policy" not in have:
                    extra.append((b"content-security-policy", PAGE_CSP.encode()))
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        if upload:
            self.receiving += 1  # one event loop: no lock needed
            self.active.add(me)
        try:
            await self.app(scope, counted, with_headers)
        except ClientDisconnect:  # the client went away (or was closed to make room) while its body was read: no bug
            client = scope.get("client") or ("?", 0)
            _log.info("%s %s: the client %s disconnected before its request body was in", scope["method"],
                      scope["path"], client[0])  # fmt: skip
        except _TooLarge:
            if not started:
                await _refuse(send, 413, f"request body over the service's limit of {self.limit} bytes")
        except _TooSlow:
            if not started and me.evicted.is_set():
                await _refuse(send, 408, f"request body not received in time: {seen} bytes in {loop.time() - me.start:.0f} s, "
                              f"slower than {ROOM_RATE} bytes/s while every upload slot was taken (tune serve --max-uploads)",
                              close=True)  # fmt: skip
            elif not started:
                await _refuse(send, 408, f"request body not received in time: {seen} bytes in {self.body_timeout:g} s "
                              f"plus 1 s per {BODY_RATE} bytes (tune serve --body-timeout)", close=True)  # fmt: skip
        finally:
            if upload and me.counted:
                self.receiving -= 1
                self.active.discard(me)

    def _make_room(self, now: float) -> bool:
        """With every upload slot taken, stop the slowest upload of those behind :data:`ROOM_RATE` since
        :data:`ROOM_AFTER` after they began, young ones included, and give its slot to the new one; False if none is
        behind (every slot is in use at that rate or faster, or younger than :data:`ROOM_AFTER`)."""
        behind = [u for u in self.active if not u.evicted.is_set() and not u.whole and now - u.start > ROOM_AFTER
                  and u.seen < (now - u.start - ROOM_AFTER) * ROOM_RATE]  # fmt: skip
        if not behind:
            return False
        slowest = min(behind, key=lambda u: u.seen / (now - u.start))
        slowest.evicted.set()
        self.receiving -= 1  # its slot is the new upload's from now on (it gives it back as a plain request)
        self.active.discard(slowest)
        slowest.counted = False
        return True


def _is_open(path: str) -> bool:
    """Whether ``path`` is one a token server answers without the token: the page, its files and the schema."""
    return path in ("/", "/openapi.json") or path.startswith("/static/")


async def _refuse(send: Callable[[Any], Awaitable[None]], status: int, detail: str, *, retry: bool = False,
                  close: bool = False, extra: list[tuple[bytes, bytes]] | None = None) -> None:  # fmt: skip
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *_HEADERS,
               (b"content-security-policy", PAGE_CSP.encode())]  # fmt: skip
    headers += extra or []
    if retry:
        headers.append((b"retry-after", b"5"))
    if close:  # the rest of the body is not read: the connection cannot carry another request
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
