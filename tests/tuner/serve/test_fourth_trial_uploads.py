"""The fourth hostile trial of issue 22, finding 2, against a real `tune serve` over loopback: only uploads older than a
second could be stopped to make room, so 8 uploads that send a head and no body, each reopened every 0.9 s, held every
upload slot (--max-uploads 8) for some 2 kB/s, and every real upload was a 429."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
from serving import free_port, start_server, stop_server

HEAD = (b"POST /api/jobs/identify HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=XX\r\n"
        b"Content-Length: 33554000\r\n\r\n"
        b'--XX\r\nContent-Disposition: form-data; name="log"; filename="a.csv"\r\n\r\n')  # fmt: skip


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    where = tmp_path_factory.mktemp("serve")
    port = free_port()
    proc = start_server(where / "store", port, "--workers", "1", log=where / "serve.log")  # the default --max-uploads 8
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_server(proc)


def test_uploads_reopened_every_0_9_s_leave_slots_to_real_uploads(url: str) -> None:
    port = int(url.rsplit(":", 1)[1])
    stop = threading.Event()
    opened = [0]

    def young(first: float) -> None:  # the trial's young.py: a head, no body, closed after 0.9 s and opened again
        stop.wait(first)
        while not stop.is_set():
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port)) as s:
                s.sendall(HEAD)
                opened[0] += 1
                stop.wait(0.9)

    threads = [threading.Thread(target=young, args=(i * 0.9 / 8,), daemon=True) for i in range(8)]
    for t in threads:
        t.start()
    try:
        time.sleep(3.0)
        spec = (b"# not a spec\n" * 10000)[:120_000]  # over 64 kB: an upload; refused by the spec reader once it is in
        codes = []
        with httpx.Client(base_url=url, timeout=60.0) as http:
            for _ in range(6):
                reply = http.post("/api/jobs/design", files={"spec": ("lab.toml", spec)}, data={"options": "{}"})
                codes.append((reply.status_code, reply.text[:120]))
                time.sleep(0.5)
        assert opened[0] >= 16  # the attack ran, its uploads reopened
        # the trial: 429 "8 uploads are being received already (tune serve --max-uploads)", 0 of 18 served
        assert all(code == 422 and "lab.toml" in text for code, text in codes), codes
    finally:
        stop.set()
        for t in threads:
            t.join(10.0)
