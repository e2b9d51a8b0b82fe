"""The third hostile trial of issue 22 (findings 2 to 13), each against a real `tune serve` over loopback HTTP.

Finding 1 (half request heads) is tests/tuner/serve/test_connections.py.
"""

from __future__ import annotations

import contextlib
import json
import select
import socket
import threading
import time
from pathlib import Path

import httpx
import pytest
from serving import Served, free_port, start_server, stop_server, wait_for

REPO = Path(__file__).parents[3]
SECURITY = ("x-content-type-options", "x-frame-options", "content-security-policy", "referrer-policy")


def submit(http: httpx.Client, command: str, options: str, **files: Path) -> httpx.Response:
    """A job's form as curl sends it (multipart): ``options`` as its text (sent as written), each file by its path."""
    parts = [b'--zzz\r\nContent-Disposition: form-data; name="options"\r\n\r\n' + options.encode("utf-8", "surrogatepass")]
    for name, path in files.items():
        parts.append(f'--zzz\r\nContent-Disposition: form-data; name="{name}"; filename="{path.name}"\r\n\r\n'.encode()
                     + path.read_bytes())  # fmt: skip
    body = b"\r\n".join(parts) + b"\r\n--zzz--\r\n"
    return http.post(f"/api/jobs/{command}", content=body, headers={"Content-Type": "multipart/form-data; boundary=zzz"})


def jobs(http: httpx.Client) -> int:
    return sum(http.get("/api/health").json()["jobs"].values())  # type: ignore[no-any-return]


@pytest.mark.parametrize(
    ("command", "options", "name"),
    [
        ("excite", '{"axis":"yaw","seed":' + "9" * 5000 + "}", "--seed"),
        ("design", '{"axis":"pitch","controller":"pid","settling":' + "1" * 4301 + "}", "--settling"),
    ],
)
def test_an_integer_longer_than_python_converts_is_a_422_naming_the_option(
    http: httpx.Client, command: str, options: str, name: str
) -> None:
    before = jobs(http)
    reply = submit(http, command, options)
    assert reply.status_code == 422, reply.text
    value = options.rsplit(":", 1)[1].rstrip("}")
    expected = "expected an integer of at most 4300 digits (the option's own range is far smaller)"
    assert reply.json()["detail"] == f"option: {name} = {value[:6]}...{value[-4:]} ({len(value)} digits): {expected}"
    assert jobs(http) == before


def test_a_lone_surrogate_in_an_option_name_is_a_422(http: httpx.Client) -> None:
    reply = submit(http, "excite", '{"\\ud800":"x"}')
    assert reply.status_code == 422, reply.text
    line = reply.json()["detail"]
    assert line.startswith("option: --\\ud800 = 'x': expected one of the options a tune excite job takes: --rig, "), line


@pytest.mark.parametrize(
    ("options", "shown"),
    [
        ('{"axis":"pitch","write":"\\ud800.toml"}', "--write = '\\ud800.toml'"),
        ('{"axis":"pitch","input":"\\ud800"}', "--input = '\\ud800'"),
        ('{"axis":"pitch","output":"x\\udfff"}', "--output = 'x\\udfff'"),
        ('{"axis":"pitch","write":["a", {"\\udc00": 1}]}', "--write = ['a', {'\\udc00': 1}]"),
    ],
)
def test_a_lone_surrogate_in_an_option_value_is_a_422_and_the_job_list_still_answers(
    http: httpx.Client, tmp_path: Path, options: str, shown: str
) -> None:
    log = tmp_path / "run.csv"
    log.write_text("t,u_pitch,pitch\n" + "".join(f"{k / 100:.2f},0,0\n" for k in range(500)))
    before = jobs(http)
    reply = submit(http, "identify", options, log=log)
    assert reply.status_code == 422, reply.text
    assert reply.json()["detail"].startswith(f"option: {shown}: expected text of valid UTF-8"), reply.json()
    assert jobs(http) == before
    assert http.get("/api/jobs").status_code == 200
    assert http.get("/api/jobs", params={"state": "queued"}).status_code == 200


def test_a_500_carries_the_security_headers_of_every_response(http: httpx.Client, served: Served) -> None:
    reply = submit(http, "excite", '{"axis":"yaw","duration":1}')
    assert reply.status_code in (200, 201), reply.text
    job = wait_for(http, reply.json()["job"]["id"])
    assert job["state"] == "done", job
    results = served.store / "jobs" / job["id"] / "results.json"
    kept = results.read_bytes()
    results.write_text("{not json")  # a store the disk corrupted: a fault of the service, not of the request
    try:
        broken = http.get(f"/api/jobs/{job['id']}")
    finally:
        results.write_bytes(kept)
    assert broken.status_code == 500
    assert broken.json() == {"detail": "internal error of the service (its traceback is on the server's stderr)"}
    for header in SECURITY:
        assert header in broken.headers, (header, broken.headers)
    assert broken.headers["cache-control"] == "no-store" and broken.headers["vary"] == "Authorization"  # the second trial's 3
    assert json.loads(http.get(f"/api/jobs/{job['id']}").text)["state"] == "done"


def test_uploads_whose_bodies_never_come_give_their_slot_to_a_real_one(http: httpx.Client, served: Served) -> None:
    port = int(served.url.rsplit(":", 1)[1])
    head = (b"POST /api/jobs/identify HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=XX\r\n"
            b"Content-Length: 1000000\r\n\r\n")  # fmt: skip
    held = []
    for _ in range(8):  # the default --max-uploads: every slot taken by a body that never comes
        s = socket.create_connection(("127.0.0.1", port))
        s.sendall(head)
        held.append(s)
    try:
        time.sleep(3.0)  # older than ROOM_AFTER, and every one of them inside the service
        spec = (b"# not a spec\n" * 8000)[:100_000]  # over 64 kB: an upload; refused by the spec reader once it is in
        reply = http.post("/api/jobs/design", files={"spec": ("lab.toml", spec)}, data={"options": "{}"})
        assert reply.status_code == 422, reply.text  # not the trial's 429 "8 uploads are being received already"
        assert reply.json()["detail"].startswith("lab.toml"), reply.text
        readable, _, _ = select.select(held, [], [], 25.0)  # less than --body-timeout: only one made room
        assert len(readable) == 1
        answer = readable[0].recv(65536)
        assert answer.startswith(b"HTTP/1.1 408 "), answer
        assert b"slower than 1048576 bytes/s while every upload slot was taken" in answer
    finally:
        for s in held:
            s.close()


def test_uploads_slower_than_the_room_rate_give_their_slot_to_a_real_one(http: httpx.Client, served: Served) -> None:
    """The fourth trial's finding 2: 8 uploads at 70 kB/s (over BODY_RATE, so never timed out) held every slot for 9 min."""
    port = int(served.url.rsplit(":", 1)[1])
    head = (b"POST /api/jobs/identify HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: multipart/form-data; boundary=XX\r\n"
            b"Content-Length: 33554000\r\n\r\n"
            b'--XX\r\nContent-Disposition: form-data; name="log"; filename="a.csv"\r\n\r\n')  # fmt: skip
    stop = threading.Event()

    def trickle(s: socket.socket) -> None:  # 150 kB/s: above 64 kB/s, far below 1 MB/s
        with contextlib.suppress(OSError):
            while not stop.wait(0.1):
                s.sendall(b"1" * 15_000)

    held = [socket.create_connection(("127.0.0.1", port)) for _ in range(8)]  # the default --max-uploads
    for s in held:
        s.sendall(head)
    senders = [threading.Thread(target=trickle, args=(s,), daemon=True) for s in held]
    for t in senders:
        t.start()
    try:
        time.sleep(3.0)  # older than ROOM_AFTER, and every one of them inside the service
        spec = (b"# not a spec\n" * 8000)[:100_000]  # over 64 kB: an upload; refused by the spec reader once it is in
        reply = http.post("/api/jobs/design", files={"spec": ("lab.toml", spec)}, data={"options": "{}"})
        assert reply.status_code == 422, reply.text  # not the trial's 429 "8 uploads are being received already"
        readable, _, _ = select.select(held, [], [], 25.0)
        assert len(readable) == 1  # one new upload: one slot made
        answer = readable[0].recv(65536)
        assert answer.startswith(b"HTTP/1.1 408 "), answer
        assert b"slower than 1048576 bytes/s while every upload slot was taken" in answer
    finally:
        stop.set()
        for s in held:
            s.close()
        for t in senders:
            t.join(timeout=10)


def test_a_host_other_than_the_binds_own_names_spelt_exactly_is_a_400(http: httpx.Client, served: Served) -> None:
    """The fourth trial's finding 3: any 127.x literal and odd spellings of the bind's names were accepted."""
    port = served.url.rsplit(":", 1)[1]
    for host in (f"127.0.0.2:{port}", f"127.0.0.1.:{port}", f"localhost.:{port}", f"127.0.0.1:{port}@evil.com",
                 f"[::1]:{port}", f"127.000.0.1:{port}", f"127.0.0.1:x{port}", f"[127.0.0.1]:{port}",
                 f"localhost:{port}:1"):  # fmt: skip
        assert http.get("/api/jobs", headers={"Host": host}).status_code == 400, host
        write = http.post("/api/jobs/nosuch/cancel", headers={"Host": host, "Origin": f"http://{host}"})
        assert write.status_code == 400, (host, write.text)  # the trial's: a 404, the write let through
        assert write.json()["detail"].startswith("Host "), write.text
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", "127.0.0.1", f"LocalHost:{port}"):
        assert http.get("/api/jobs", headers={"Host": host}).status_code == 200, host
        assert http.post("/api/jobs/nosuch/cancel", headers={"Host": host, "Origin": f"http://{host}"}).status_code == 404


def test_a_robustness_list_longer_than_the_cap_is_a_422_at_submit(http: httpx.Client, tmp_path: Path) -> None:
    from tuner.judge.spec import MAX_LIST

    paper = (REPO / "tuner/specs/paper.toml").read_text()
    assert "actuator_tau = [0.05, 0.15]" in paper
    taus = ", ".join(f"{0.05 + i * 1e-6:.6f}" for i in range(5000))  # the trial's: 160,002 scenarios, 130 s of a worker
    spec = tmp_path / "spec-tau.toml"
    spec.write_text(paper.replace("actuator_tau = [0.05, 0.15]", f"actuator_tau = [{taus}]"))
    before = jobs(http)
    reply = submit(http, "evaluate", "{}", gains=REPO / "tuner/examples/paper-pid-pitch.json", spec=spec)
    assert reply.status_code == 422, reply.text
    expected = f"a list of at most {MAX_LIST} values (each one multiplies the scenarios a design is judged on)"
    assert reply.json()["detail"] == f"spec-tau.toml: robustness.actuator_tau = 'a list of 5000 values': expected {expected}"
    assert jobs(http) == before


@pytest.mark.parametrize("hold", ["0", "1e-9", "1000"])
def test_an_excite_hold_out_of_range_is_a_422_with_the_clis_line(http: httpx.Client, tmp_path: Path, hold: str) -> None:
    from serving import cli_error

    before = jobs(http)
    reply = submit(http, "excite", '{"axis":"pitch","hold":' + hold + "}")
    assert reply.status_code == 422, reply.text
    assert reply.json()["detail"] == cli_error("excite", "--axis", "pitch", "--hold", hold, cwd=tmp_path)
    assert jobs(http) == before


def test_an_identify_order_other_than_1_or_2_is_a_422(http: httpx.Client, tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    log.write_text("t,u_pitch,pitch\n" + "".join(f"{k / 100:.2f},0,0\n" for k in range(500)))
    before = jobs(http)
    reply = submit(http, "identify", '{"axis":"pitch","order":1000000}', log=log)
    assert reply.status_code == 422, reply.text
    assert reply.json()["detail"] == "option: order = 1000000: expected 1 (rate axis, Eq. 20) or 2 (angle axis, Eq. 15)"
    assert jobs(http) == before


@pytest.mark.parametrize("name", ["Origin", "Sec-Fetch-Site", "Host", "Authorization"])
def test_a_security_header_sent_twice_is_refused(http: httpx.Client, served: Served, name: str) -> None:
    port = served.url.rsplit(":", 1)[1]
    good = {"Origin": served.url, "Sec-Fetch-Site": "same-origin", "Host": f"127.0.0.1:{port}", "Authorization": "Bearer x"}
    bad = {"Origin": "http://evil.com", "Sec-Fetch-Site": "cross-site", "Host": "evil.com", "Authorization": "Bearer y"}
    with socket.create_connection(("127.0.0.1", int(port))) as s:  # raw: a client library merges or refuses the pair
        head = f"POST /api/jobs/excite HTTP/1.1\r\n{name}: {good[name]}\r\n{name}: {bad[name]}\r\n"
        head += "" if name == "Host" else f"Host: 127.0.0.1:{port}\r\n"
        s.sendall(head.encode() + b"Content-Type: multipart/form-data; boundary=zzz\r\nContent-Length: 0\r\n\r\n")
        s.shutdown(socket.SHUT_WR)
        reply = b""
        while chunk := s.recv(65536):
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 400 "), reply
    assert b"x-content-type-options: nosniff" in reply
    if name != "Host":  # two Hosts: h11 refuses the request itself (RFC 9112 section 3.2), as "Invalid HTTP request"
        assert f"the header {name.lower()} more than once".encode() in reply


def test_head_answers_wherever_get_does_with_no_body(http: httpx.Client) -> None:
    for path in ("/", "/api/health", "/api/jobs", "/static/app.js"):
        got, head = http.get(path), http.head(path)
        assert got.status_code == 200 and head.status_code == 200, (path, head.status_code)
        assert head.content == b"" and head.headers["content-type"] == got.headers["content-type"]


def test_the_jobs_data_is_never_cached(http: httpx.Client) -> None:
    reply = submit(http, "excite", '{"axis":"yaw","duration":1}')
    job = wait_for(http, reply.json()["job"]["id"])
    (artifact,) = http.get(f"/api/jobs/{job['id']}/artifacts").json()
    for path in ("/api/jobs", f"/api/jobs/{job['id']}", "/metrics", artifact["url"], f"/api/jobs/{job['id']}/log/stdout"):
        headers = http.get(path).headers
        assert headers["cache-control"] == "no-store" and headers["vary"] == "Authorization", (path, headers)


def test_a_new_data_directory_is_the_service_users_alone(served: Served) -> None:
    assert served.store.stat().st_mode & 0o777 == 0o700  # start_server's --data did not exist: tune serve made it
    assert (served.store / "serve.lock").stat().st_mode & 0o077 == 0


def test_an_unknown_embedded_rig_name_offers_no_path(http: httpx.Client) -> None:
    reply = submit(http, "design", '{"rig":"heavy"}')
    assert reply.status_code == 422
    assert reply.json()["detail"] == ("option: --rig = 'heavy': expected an embedded rig name (paper); upload a rig file "
                                      "as the field rig")  # fmt: skip


@pytest.mark.parametrize(("name", "plot"), [(".x.csv", "x-pitch-fit.png"), ("..csv", "log-pitch-fit.png")])
def test_the_fit_plot_of_a_log_named_with_a_leading_dot_is_no_hidden_file(
    http: httpx.Client, tmp_path: Path, name: str, plot: str
) -> None:
    log = tmp_path / name
    log.write_text("t,u_pitch,pitch\n" + "".join(f"{k / 100:.2f},{k % 7},0\n" for k in range(400)))
    reply = submit(http, "identify", '{"axis":"pitch"}', log=log)
    assert reply.status_code == 201, reply.text
    job = reply.json()["job"]
    argv = job["argv"]
    assert argv[argv.index("--plot") + 1] == f"../out/{plot}"  # a name /artifacts lists, not a hidden one
    http.post(f"/api/jobs/{job['id']}/cancel")  # its fit is not what this is about: free the worker


def test_a_token_server_checks_the_token_before_redirects_405s_and_404s(tmp_path: Path) -> None:
    """The fourth trial's finding 4: /api/health/ (307) and OPTIONS (405) were answered before the token check."""
    token = "a-token-of-16-chars"
    port = free_port()
    proc = start_server(tmp_path / "store", port, "--workers", "1", "--token", token, log=tmp_path / "serve.log")
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0) as c:
            for method, path in (("GET", "/api/health/"), ("GET", "/metrics%2f"), ("OPTIONS", "/api/jobs"),
                                 ("TRACE", "/api/health"), ("GET", "/api/nosuch"), ("GET", "/metrics")):  # fmt: skip
                reply = c.request(method, path)
                assert reply.status_code == 401, (method, path, reply.status_code)
                assert reply.headers["www-authenticate"] == "Bearer" and reply.headers["cache-control"] == "no-store"
            bearer = {"Authorization": f"Bearer {token}"}
            assert c.get("/api/health/", headers=bearer).status_code == 307  # with it, as any server answers
            assert c.get("/api/health", headers=bearer).status_code == 200
            for path in ("/", "/openapi.json", "/static/app.js"):  # open, as docs/serve.md says
                assert c.get(path).status_code == 200, path
    finally:
        stop_server(proc)
