"""Who may write, what may be read, how much may be sent: the service's guards, on the real app."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from serving import cli_error, wait_for

from tuner.serve.app import Settings, create_app

TOKEN = "s3cret-token-of-the-lab"


@pytest.fixture(scope="module")
def public(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """The app as bound to 0.0.0.0 with a token and a 64 kB upload limit (TestClient calls it without a socket)."""
    settings = Settings(data=tmp_path_factory.mktemp("serve"), host="0.0.0.0", token=TOKEN, workers=1, max_upload=64_000)
    with TestClient(create_app(settings), base_url="http://192.0.2.10:8765") as c:
        yield c


AUTH = {"Authorization": f"Bearer {TOKEN}"}


def test_a_write_without_the_token_off_loopback_is_401(public: TestClient) -> None:
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
        reply = public.post("/api/jobs/excite", files={"options": (None, json.dumps({"axis": "pitch"}))}, headers=headers)
        assert reply.status_code == 401 and reply.headers["www-authenticate"] == "Bearer"
    assert public.get("/api/jobs", headers=AUTH).json() == []  # nothing was queued
    for read in ("/api/health", "/api/jobs", "/metrics", "/api/commands"):  # with a token set, reads need it too
        assert public.get(read).status_code == 401, read
        assert public.get(read, headers=AUTH).status_code == 200, read


def test_no_token_given_off_loopback_means_no_writes(tmp_path: Path, public: TestClient) -> None:
    scheduler = public.app.state.scheduler  # type: ignore[attr-defined]  # reuse the running cluster
    with TestClient(create_app(Settings(data=tmp_path, host="192.0.2.1", scheduler=scheduler)),
                    base_url="http://192.0.2.1:8765") as c:  # fmt: skip
        reply = c.post("/api/jobs/excite", files={"options": (None, "{}")}, headers={"Authorization": "Bearer "})
        assert reply.status_code == 401
        assert c.post("/api/jobs/20261221-000000-00000000/cancel").status_code == 401


def test_path_traversal_in_an_artifact_name_is_404(public: TestClient, tmp_path: Path) -> None:
    reply = public.post("/api/jobs/excite", files={"options": (None, json.dumps({"axis": "pitch", "duration": 1}))}, headers=AUTH)
    assert reply.status_code == 201, reply.text
    job = wait_for(public, reply.json()["job"]["id"], headers=AUTH)
    assert job["state"] == "done"
    base = f"/api/jobs/{job['id']}/artifacts/"
    assert public.get(base + "excite-pitch-prbs.csv", headers=AUTH).status_code == 200
    assert public.get(base + "excite-pitch-prbs.csv").status_code == 401
    for name in ("../../jobs.sqlite", "..%2F..%2Fjobs.sqlite", "%2e%2e/%2e%2e/jobs.sqlite", "/etc/passwd", "%2Fetc%2Fpasswd",
                 "../inputs", ".stdout.txt", "nothing.csv"):  # fmt: skip
        assert public.get(base + name, headers=AUTH).status_code == 404, name
    assert public.get("/api/jobs/..%2F..%2Fetc/artifacts/passwd", headers=AUTH).status_code == 404
    for name in ("excite-pitch-prbs.csv%00.txt", "%00"):  # no file name holds a NUL: a 404, not the file system's 500
        assert public.get(base + name, headers=AUTH).status_code == 404, name


def test_an_option_holding_a_nul_is_422_not_a_failed_job(public: TestClient) -> None:
    reply = public.post("/api/jobs/excite", files={"options": (None, json.dumps({"axis": "pitch\u0000"}))}, headers=AUTH)
    assert reply.status_code == 422 and "--axis" in reply.json()["detail"] and "NUL" in reply.json()["detail"], reply.text


def test_an_upload_over_the_limit_is_413(public: TestClient, tmp_path: Path) -> None:
    log = tmp_path / "big.csv"
    log.write_text("t,u_pitch,pitch\n" + "0.0,0.0,0.0\n" * 10_000)  # 120 kB
    reply = public.post("/api/jobs/identify", headers=AUTH,
                        files={"options": (None, json.dumps({"axis": "pitch"})), "log": (log.name, log.read_bytes())})
    assert reply.status_code == 413

    def chunks() -> Iterator[bytes]:  # no Content-Length: the stream is counted
        yield b'--b\r\nContent-Disposition: form-data; name="log"; filename="big.csv"\r\n\r\n'
        for _ in range(4):
            yield b"0.0,0.0,0.0\n" * 2_000

    multipart = {"Content-Type": "multipart/form-data; boundary=b"}
    streamed = public.post("/api/jobs/identify", content=chunks(), headers=AUTH | multipart)
    assert streamed.status_code == 413


def test_a_malformed_rig_file_is_422_with_the_readers_line(public: TestClient, tmp_path: Path) -> None:
    rig = tmp_path / "lab-rig.toml"
    rig.write_text('name = "lab"\nsample_time = 0.01\n[params\ninertia = 0.01\n')  # a TOML syntax error
    reply = public.post("/api/jobs/design", headers=AUTH,
                        files={"options": (None, json.dumps({"axis": "pitch"})), "rig": (rig.name, rig.read_bytes())})
    assert reply.status_code == 422
    assert reply.json() == {"detail": cli_error("design", "--axis", "pitch", "--rig", "lab-rig.toml", cwd=tmp_path)}
    assert "lab-rig.toml" in reply.json()["detail"] and "Traceback" not in reply.text
    rig.write_bytes(b"\xff\xfe not utf-8")
    reply = public.post("/api/jobs/design", files={"options": (None, "{}"), "rig": (rig.name, rig.read_bytes())}, headers=AUTH)
    assert reply.status_code == 422 and reply.json()["detail"] == cli_error("design", "--rig", "lab-rig.toml", cwd=tmp_path)


def test_an_upload_name_cannot_leave_the_jobs_directory(public: TestClient, tmp_path: Path) -> None:
    reply = public.post("/api/jobs/design", headers=AUTH,
                        files={"options": (None, json.dumps({"axis": "pitch"})), "rig": ("../../../evil.toml", b"not = [toml")})
    assert reply.status_code == 422 and reply.json()["detail"].startswith("evil.toml:")
    assert not any(tmp_path.parents[2].glob("evil.toml"))
    named = public.post("/api/jobs/design", files={"options": (None, json.dumps({"rig": "../../etc/passwd"}))}, headers=AUTH)
    assert named.status_code == 422 and "embedded rig name" in named.json()["detail"]


def test_sec_fetch_site_none_writes_only_with_the_token(public: TestClient) -> None:
    excite = {"options": (None, json.dumps({"axis": "pitch", "duration": 1, "seed": 72}))}
    none = {"Sec-Fetch-Site": "none"}
    assert public.post("/api/jobs/excite", files=excite, headers=none).status_code == 401  # the token is checked first
    assert public.post("/api/jobs/excite", files=excite, headers=none | {"Authorization": "Bearer wrong"}).status_code == 401
    reply = public.post("/api/jobs/excite", files=excite, headers=none | AUTH)
    assert reply.status_code in (200, 201), reply.text
