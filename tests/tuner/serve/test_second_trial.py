"""The second hostile trial of issue 22, on a real `tune serve` over loopback HTTP (raw sockets where a client is cut off).

Each case is one the trial found: a cut-off multipart body queued as another job, a slow body holding the
upload slots, small forms counted as uploads, the cluster's address on the health page, a hidden rig file
name, ``Sec-Fetch-Site: none`` let through, a cancel of a finished job, a JSON object with a key twice.
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from serving import Served, free_port, start_server, stop_server, wait_for

from tuner.serve.guard import ROOM_AFTER

BOUNDARY = "zzz"


def part(name: str, body: bytes, filename: str | None = None) -> bytes:
    """One multipart part, opening delimiter included, as curl writes it (without the CRLF that ends its body)."""
    disposition = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
    return f"--{BOUNDARY}\r\nContent-Disposition: {disposition}\r\n\r\n".encode() + body


def multipart(*parts: bytes, closed: bool = True) -> bytes:
    return b"\r\n".join(parts) + (f"\r\n--{BOUNDARY}--\r\n".encode() if closed else b"")


def post(http: httpx.Client, command: str, body: bytes, **headers: str) -> httpx.Response:
    kind = {"Content-Type": f"multipart/form-data; boundary={BOUNDARY}"}
    return http.post(f"/api/jobs/{command}", content=body, headers=kind | headers)


def queued(http: httpx.Client) -> int:
    return sum(http.get("/api/health").json()["jobs"].values())  # type: ignore[no-any-return]


def test_a_cut_off_multipart_body_is_refused_not_queued_as_another_job(http: httpx.Client) -> None:
    rig = (Path(__file__).parents[3] / "plant" / "rigs" / "paper.toml").read_bytes()
    options = part("options", json.dumps({"axis": "pitch"}).encode())
    before = queued(http)
    cut = {
        "the trial's repro (options part without its boundary)": part("options", b"{}"),
        "a rig upload cut mid-file": multipart(options, closed=False) + b"\r\n" + part("rig", rig[: len(rig) // 2], "lab.toml"),
        "an options part cut off": part("options", b'{"axis": "pit'),
        "an empty body": b"",
        "a closing delimiter with no CRLF before it, inside a file": multipart(options, closed=False) + b"\r\n"
        + part("rig", b"x--" + BOUNDARY.encode() + b"--", "lab.toml"),
    }  # fmt: skip
    for what, body in cut.items():
        reply = post(http, "design", body)
        assert reply.status_code == 422, (what, reply.text)
        assert reply.json()["detail"].startswith("request: body = ") and "closing boundary" in reply.json()["detail"], what
    no_options = post(http, "design", multipart(part("rig", rig, "lab.toml")))
    assert no_options.status_code == 422, no_options.text
    assert no_options.json()["detail"].startswith("request: options = (missing): expected a JSON object")
    closed_empty = post(http, "design", f"--{BOUNDARY}--\r\n".encode())  # a whole form with no fields: no options
    assert closed_empty.status_code == 422 and "options = (missing)" in closed_empty.json()["detail"]
    assert queued(http) == before
    # the same form, whole, with an epilogue after the closing delimiter (RFC 2046 allows one) is a job
    whole = post(http, "excite", multipart(part("options", json.dumps({"axis": "pitch", "duration": 1}).encode()))
                 + b"an epilogue\r\n")  # fmt: skip
    assert whole.status_code in (200, 201), whole.text
    assert whole.json()["job"]["options"]["axis"] == "pitch"


def test_a_hidden_rig_file_name_to_write_is_422(http: httpx.Client) -> None:
    log = part("log", b"t,u_pitch,pitch\n0.0,0.0,0.0\n", "run.csv")
    for name in (".hidden.toml", "..x.toml", "._.toml"):  # identify would write it, the artifacts never show it
        options = part("options", json.dumps({"axis": "pitch", "write": name}).encode())
        reply = post(http, "identify", multipart(options, log))
        assert reply.status_code == 422, (name, reply.text)
        assert reply.json()["detail"].startswith("option: --write = ") and "not starting with '.'" in reply.json()["detail"]


def test_sec_fetch_site_none_is_no_write_without_the_token(http: httpx.Client) -> None:
    before = queued(http)
    options = part("options", json.dumps({"axis": "pitch", "duration": 1, "seed": 71}).encode())
    reply = post(http, "excite", multipart(options), **{"Sec-Fetch-Site": "none"})  # a loopback server without --token
    assert reply.status_code == 403 and "Sec-Fetch-Site: none" in reply.json()["detail"], reply.text
    assert http.post("/api/jobs/20261221-000000-00000000/cancel", headers={"Sec-Fetch-Site": "none"}).status_code == 403
    assert queued(http) == before


def test_cancel_of_a_finished_job_is_409_and_leaves_it_done(http: httpx.Client) -> None:
    options = part("options", json.dumps({"axis": "roll", "duration": 1, "seed": 73}).encode())
    job_id = post(http, "excite", multipart(options)).json()["job"]["id"]
    job = wait_for(http, job_id)
    assert job["state"] == "done", job
    reply = http.post(f"/api/jobs/{job_id}/cancel")
    assert reply.status_code == 409 and "is done" in reply.json()["detail"], reply.text
    assert http.get(f"/api/jobs/{job_id}").json()["state"] == "done"


def test_an_option_twice_in_the_json_is_422(http: httpx.Client) -> None:
    before = queued(http)
    for text in ('{"axis": "pitch", "axis": "roll"}', '{"axis": "pitch", "duration": 1, "duration": 2}'):
        reply = post(http, "excite", multipart(part("options", text.encode())))
        assert reply.status_code == 422 and "twice" in reply.json()["detail"], (text, reply.text)
        assert reply.json()["detail"].startswith("request: options = ")
    assert queued(http) == before


def test_the_cluster_serves_no_page_is_on_loopback_and_its_address_is_not_served(http: httpx.Client, served: Served) -> None:
    health = http.get("/api/health")
    (address,) = re.findall(r"dask LocalCluster at (tcp://\S+)", served.log.read_text())  # the operator's, on stderr
    assert "scheduler" not in health.json() and address not in health.text and address.split("//")[1] not in health.text
    assert address.startswith("tcp://127.0.0.1:")
    from distributed import Client

    with Client(address, timeout=30) as dask:
        info = dask.scheduler_info()
    assert info["workers"], info
    for worker in info["workers"]:
        assert worker.startswith("tcp://127.0.0.1:"), worker
    # distributed always runs an HTTP server (dask's :8787 and one per worker): none of its pages may answer
    ports = [info["services"]["dashboard"], *(w["services"]["dashboard"] for w in info["workers"].values())]
    for port in ports:
        for page in ("/", "/status", "/info/main/workers.html", "/json/identity.json", "/metrics", "/health",
                     "/info/logs/" + address.replace("/", "%2F")):  # fmt: skip
            reply = httpx.get(f"http://127.0.0.1:{port}{page}", headers={"Host": "attacker.example"}, timeout=30)
            assert reply.status_code == 404, (port, page, reply.status_code)


def held(port: int, length: int | None, first: bytes) -> socket.socket:
    """A POST that sends its headers and ``first`` bytes of its body, then nothing (Content-Length ``length``, or chunked)."""
    sized = f"Content-Length: {length}" if length is not None else "Transfer-Encoding: chunked"
    head = (f"POST /api/jobs/excite HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n{sized}\r\n"
            f"Content-Type: multipart/form-data; boundary={BOUNDARY}\r\n\r\n")  # fmt: skip
    body = first if length is not None else f"{len(first):x}\r\n".encode() + first + b"\r\n"
    sock = socket.create_connection(("127.0.0.1", port), timeout=300)
    sock.sendall(head.encode() + body)
    return sock


def status_of(sock: socket.socket) -> int:
    """The status of the response the server sends on ``sock`` (waiting for it), the socket closed after."""
    with sock:
        reply = b""
        while b"\r\n" not in reply:
            chunk = sock.recv(4096)
            assert chunk, f"closed without a response: {reply!r}"
            reply += chunk
    return int(reply.split(b" ", 2)[1])


def test_a_slow_body_is_cut_off_with_408_and_a_small_form_is_no_upload(tmp_path: Path) -> None:
    port = free_port()
    proc = start_server(tmp_path / "store", port, "--workers", "1", "--max-uploads", "1", "--body-timeout", "20",
                        log=tmp_path / "serve.log")  # fmt: skip
    try:
        bad = multipart(part("options", json.dumps({"axis": "sideways"}).encode()))  # a 422 once read: nothing runs
        small = [held(port, len(bad), bad[:10]) for _ in range(3)]  # the trial's 1 byte/s clients, small forms
        upload = held(port, None, bad[:10])  # chunked, of no stated length: an upload, holding the one slot
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120.0) as http:
            assert http.get("/api/health").status_code == 200  # the server took all four connections and still answers

            def chunked() -> Iterator[bytes]:
                yield bad

            time.sleep(ROOM_AFTER + 1.0)  # the held upload is behind ROOM_RATE and old enough to be stopped for another
            taken = post(http, "excite", chunked())  # type: ignore[arg-type]  # its slot: not the 429 of a slot in use
            assert taken.status_code == 422 and "--axis" in taken.json()["detail"], taken.text
            with ThreadPoolExecutor(8) as pool:  # the trial's 20 small submits at once: none is an upload
                replies = list(pool.map(lambda _: post(http, "excite", bad), range(20)))
            assert [r.status_code for r in replies] == [422] * 20, [r.text for r in replies if r.status_code != 422]
            # the held bodies never arrive: each is cut off (before the fix they held their slots for ever)
            assert [status_of(s) for s in (*small, upload)] == [408] * 4
            whole = post(http, "excite", chunked())  # type: ignore[arg-type]  # the slot is free again
            assert whole.status_code == 422 and "--axis" in whole.json()["detail"], whole.text
    finally:
        stop_server(proc)
